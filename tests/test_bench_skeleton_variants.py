"""bench/skeleton_variants.py: every transformed copy carries its ground truth with it
(the accuracy bench scores the copies with the official scorer, so a wrong transform of
the truth would read as an error of the product)."""

from __future__ import annotations

import numpy as np
import pytest

from armature.synthetic.mannequin import make_mannequin
from bench.skeleton_variants import VARIANTS, axis_vector, make_variant, swap_side

NAMES = {"Hips": "Hip", "LeftShoulder": "LShoulder", "RightShoulder": "RShoulder",
         "LeftWrist": "LWrist", "RightWrist": "RWrist", "LeftAnkle": "LAnkle",
         "RightAnkle": "RAnkle", "Head": "Head"}


@pytest.fixture(scope="module")
def case():
    m = make_mannequin("a")
    gt = {"joints": {NAMES[k]: v.tolist() for k, v in m.joints.items() if k in NAMES},
          "height": float(m.height), "up": "+y", "forward": "+z", "missing": ["LElbow"]}
    return np.asarray(m.vertices), np.asarray(m.faces), gt


def _frame(gt):
    up, fw = axis_vector(gt["up"]), axis_vector(gt["forward"])
    return up, fw, np.cross(up, fw)


def _truth_on_the_surface(V, gt):
    # every joint lies inside the copy's vertex cloud (the truth moved with the mesh)
    lo, hi = V.min(0), V.max(0)
    for k, p in gt["joints"].items():
        assert np.all(np.asarray(p) >= lo - 1e-9) and np.all(np.asarray(p) <= hi + 1e-9), k


@pytest.mark.parametrize("name", [v for v in VARIANTS if v != "decimated"])
def test_each_copy_keeps_the_truth_with_the_mesh(case, name):
    V, F, gt = case
    V2, F2, g = make_variant(name, V, F, gt)
    _truth_on_the_surface(V2, g)
    # the height scales with the copy (the scorer's errors are per height)
    ratio = float(np.ptp(V2 @ axis_vector(g["up"]))) / float(np.ptp(V[:, 1]))
    assert g["height"] / gt["height"] == pytest.approx(ratio, rel=1e-6)
    if "forward" in g:
        up, fw, left = _frame(g)
        # the character's own left shoulder is on its left, whatever the copy did
        mid = np.asarray(g["joints"]["Hip"]) @ left
        assert np.asarray(g["joints"]["LShoulder"]) @ left > mid
        assert np.asarray(g["joints"]["RShoulder"]) @ left < mid
        assert np.asarray(g["joints"]["Head"]) @ up > np.asarray(g["joints"]["Hip"]) @ up


def test_mirrored_copy_swaps_the_sides(case):
    V, F, gt = case
    V2, F2, g = make_variant("mirrored", V, F, gt)
    assert np.allclose(V2, V * [-1, 1, 1]) and np.array_equal(F2, F[:, ::-1])
    assert np.allclose(g["joints"]["LShoulder"], np.asarray(gt["joints"]["RShoulder"]) * [-1, 1, 1])
    assert g["missing"] == ["RElbow"] and swap_side("Head") == "Head"


def test_up_swapped_and_turned_copies(case):
    V, F, gt = case
    _, _, g = make_variant("up-swapped", V, F, gt)
    assert (g["up"], g["forward"]) == ("+z", "-y")
    _, _, back = make_variant("up-swapped", *make_variant("up-swapped", V, F, gt)[:2], g)
    assert (back["up"], back["forward"]) == ("+y", "+z")
    assert np.allclose(back["joints"]["LWrist"], gt["joints"]["LWrist"])
    V3, _, t = make_variant("turned:30", V, F, gt)
    assert "forward" not in t  # off the axes
    assert np.allclose(V3[:, 1], V[:, 1])
    a, b = (np.asarray(x["joints"]["LWrist"]) for x in (gt, t))
    assert np.degrees(np.arctan2(b[0], b[2]) - np.arctan2(a[0], a[2])) == pytest.approx(30.0)


def test_subdivided_and_decimated_copies(case):
    V, F, gt = case
    _, F2, g = make_variant("subdivided", V, F, gt)
    assert len(F2) == 4 * len(F) and g == gt
    _, F3, _ = make_variant("decimated", V, F, gt)
    assert abs(len(F3) - len(F) / 2) < 0.05 * len(F)
    assert make_variant("decimated", V, F[:100], gt) is None
    with pytest.raises(ValueError, match="unknown variant"):
        make_variant("sheared", V, F, gt)
