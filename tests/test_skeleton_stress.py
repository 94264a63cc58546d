"""Stress tests of body recognition and joint placement through the whole pipeline.

Generated mannequins with unusual proportions go mesh file -> curve skeleton ->
recognition -> joints exactly as a user's upload does (`build_skeleton`), so the lazy
spur pruning, the choice of the five extremities, the up/facing detection and the
proportion-free crotch search are exercised together. Bounds are a little above what was
measured (see each test); a misnamed or mirrored body is 10-50 % off, far outside them.
"""

from __future__ import annotations

import numpy as np
import pytest

from armature.skeleton import JOINTS, build_skeleton
from armature.synthetic.mannequin import make_mannequin

LIMBS = [j for j in JOINTS if j.startswith(("Left", "Right"))]
TIPS = {"HeadTop": "HeadTop", "LeftHandTip": "LeftHandTip", "RightHandTip": "RightHandTip",
        "LeftToeTip": "LeftToeTip", "RightToeTip": "RightToeTip"}

# name: (pose, proportions, mean limb error bound in % of height or None)
# measured on this machine (limb %): stocky 2.3, stocky T 3.7, long 1.6, big head 2.4,
# chibi 2.0, heavy arms-down 1.7 (before the lazy pruning, the crotch bounded by the
# ankles and shoulders, leg-relative foot bands and the hips at the pelvis' deepest
# section: 4.2, 3.7, 1.6, 2.6, 22.9 (mirrored), 2.7). The mannequin's fat capsules put a
# stocky body's hips 12 % of the height above its crotch, more than real rigs do (2-6 %).
BODIES = {
    "stocky": ("a", {"leg_length": 0.6, "arm_length": 0.7, "girth": 1.5}, 3.0),
    "stocky_t": ("t", {"leg_length": 0.55, "arm_length": 0.65, "girth": 1.6,
                       "torso_length": 1.1}, 4.5),
    "long_limbed": ("a", {"leg_length": 1.3, "arm_length": 1.25, "girth": 0.8}, 2.2),
    "big_head": ("t", {"head_size": 1.8}, 3.0),
    "chibi": ("a", {"head_size": 2.2, "leg_length": 0.6, "arm_length": 0.7,
                    "girth": 1.3}, 2.6),
    "heavy_arms_down": ("down", {"girth": 1.4}, 2.4),
    # legs under 2 junction radii long: the curve skeleton's default clean-up loses one.
    # Recognized (named, sided, tips found) but its joints are not bounded: its thighs
    # merge down to 28 % of the height and the mannequin's hips sit 12 % above that,
    # its neck is buried in the shoulders (limb 4.3 %, hips 12 %, neck 12 % measured)
    "very_stocky": ("t", {"leg_length": 0.45, "arm_length": 0.6, "girth": 1.8}, None),
}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    cache = {}

    def get(name):
        if name not in cache:
            pose, props, _ = BODIES[name]
            m = make_mannequin(pose, proportions=props)
            path = tmp_path_factory.mktemp("stress") / f"{name}.ply"
            m.to_trimesh().export(path)
            cache[name] = (m, build_skeleton(path))
        return cache[name]

    return get


def _mirror(name: str) -> str:
    if name.startswith("Left"):
        return "Right" + name[4:]
    if name.startswith("Right"):
        return "Left" + name[5:]
    return name


@pytest.mark.parametrize("name", list(BODIES))
def test_unusual_bodies_end_to_end(built, name):
    m, res = built(name)
    H = m.height
    rep = res.report
    assert rep["recognition"]["extremities_found"] >= 5
    assert rep["up"]["axis"] == "+y", rep["up"]
    assert rep["forward"]["axis"] == "+z", rep["forward"]
    e = {j: 100 * float(np.linalg.norm(res.joints[j] - m.joints[j])) / H for j in JOINTS}
    # every limb joint is on its own side (nearer its true joint than the mirrored one)
    for j in LIMBS:
        assert np.linalg.norm(res.joints[j] - m.joints[j]) < \
            np.linalg.norm(res.joints[j] - m.joints[_mirror(j)]), (j, e)
    # the extremities were named right: each End Site near its true tip
    for site, true in TIPS.items():
        d = 100 * float(np.linalg.norm(res.end_sites[site] - m.joints[true])) / H
        assert d < 4.0, (site, d)
    bound = BODIES[name][2]
    if bound is not None:
        assert np.mean([e[j] for j in LIMBS]) <= bound, e
        assert max(e[j] for j in LIMBS) < 10.0, e


def test_hips_follow_a_low_crotch(built):
    """A short-legged body's crotch is under 20 % of its height: the hips are found
    there (the crotch search is bounded by the ankles and shoulders, not by a fixed
    fraction of the height)."""
    m, res = built("chibi")
    crotch_true = m.joints["LeftHip"][1] / m.height
    assert crotch_true < 0.35
    for side in ("Left", "Right"):
        j = f"{side}Hip"
        assert abs(res.joints[j][1] - m.joints[j][1]) < 0.05 * m.height, (j, res.joints[j])


@pytest.mark.shared
def test_elephant_is_a_biped_with_a_trunk(shared_data):
    """The libigl elephant (an upright cartoon biped: a head with a long trunk and big
    ears, stocky legs 1.9 junction radii long) is recognized: two arms, two legs, the
    head branch out to the trunk, up +Y (feet to neck: the trunk's tip is off the body's
    line), facing the trunk's way (+Z)."""
    import json

    case = shared_data / "cases" / "elephant"
    res = build_skeleton(case / "mesh.ply")
    rep = res.report
    assert rep["up"]["axis"] == "+y" and rep["forward"]["axis"] == "+z", rep
    gt = json.loads((case / "gt.json").read_text())
    G = np.array(gt["joints"]["_all"])
    P = np.array([res.joints[j] for j in JOINTS])
    d = np.linalg.norm(P[:, None] - G[None], axis=2)
    chamfer = 0.5 * (d.min(1).mean() + d.min(0).mean()) / gt["height"]
    assert chamfer < 0.06, chamfer
    H = gt["height"]
    # hands at the arm tips (|x| ~ 35-45), feet on the floor, hips at the thighs' top
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        assert sign * res.joints[f"{side}Wrist"][0] > 0.25 * H
        assert res.joints[f"{side}Ankle"][1] < 0.06 * H
        assert 0.1 * H < res.joints[f"{side}Hip"][1] < 0.3 * H
    assert res.end_sites["HeadTop"][1] > 0.85 * H  # the top of the head, not the trunk
    # the neck and head joints on the neck's own section, not pulled towards the trunk
    # hanging in front of it (measured z = -1.3 for an artist's -0.8; 13.5 before)
    for j in ("Neck", "Head"):
        assert abs(res.joints[j][2]) < 0.04 * H, (j, res.joints[j])


def test_stocky_legs_survive_the_lazy_pruning():
    """The curve skeleton's default clean-up (branches under 2 junction radii cut) loses a
    leg of a very stocky body; the skeleton builder's lazier pruning keeps all five
    extremities and leaves the choice to the recognizer."""
    from armature.curve_skeleton import compute_curve_skeleton
    from armature.mesh.model import Mesh
    from armature.skeleton.api import PRUNE_FACTOR

    _, props, _ = BODIES["very_stocky"]
    m = make_mannequin("t", proportions=props)
    mesh = Mesh(vertices=m.vertices, faces=m.faces)
    assert compute_curve_skeleton(mesh).stats["leaves"] == 4
    assert compute_curve_skeleton(mesh, prune_factor=PRUNE_FACTOR).stats["leaves"] == 5


def test_arms_glued_to_the_body_hang_from_the_shoulders(tmp_path):
    """Arms hanging 86° down touch the hips and close two loops in the curve skeleton.
    Opened at the thinnest-for-its-length edge, one arm hung from the hip with its
    "hand" at the shoulder (wrist 45 % of the height off); the other openings next to a
    junction are tried and the recognizer's cheapest body has both arms from the
    shoulders (measured: limb 2.4 %, before 8.4 %)."""
    m = make_mannequin("down", proportions={"arm_angle": 86})
    path = tmp_path / "glued.ply"
    m.to_trimesh().export(path)
    res = build_skeleton(path)
    assert res.report["recognition"]["loops_opened"] >= 1
    e = {j: 100 * float(np.linalg.norm(res.joints[j] - m.joints[j])) / m.height
         for j in JOINTS}
    assert max(e[j] for j in ("LeftWrist", "RightWrist")) < 6.0, e
    assert np.mean([e[j] for j in LIMBS]) <= 3.2, e


def test_loop_cut_candidates_touch_junctions():
    """Each independent loop offers the edges next to its junctions as openings."""
    from armature.skeleton.graph import build_tree, loop_cut_candidates

    # a ring of 8 nodes with one tail at node 0 and one at node 4 (junctions 0 and 4)
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(8)], 1)
    nodes = np.vstack([ring, [[2.0, 0, 0], [-2.0, 0, 0]]])
    edges = np.array([(i, (i + 1) % 8) for i in range(8)] + [(0, 8), (4, 9)])
    cands = loop_cut_candidates(nodes, edges)
    assert len(cands) == 1
    assert set(cands[0]) == {(0, 1), (0, 7), (3, 4), (4, 5)}
    tree = build_tree(nodes, edges, np.full(10, 0.1), drop_edges=[(3, 4)])
    assert tree.loops == 1 and tree.adj[3, 4] == 0 and tree.adj[0, 1] > 0
