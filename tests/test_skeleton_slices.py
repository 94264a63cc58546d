"""The surface reading (armature.skeleton.slices) on generated bodies and leg profiles."""

from __future__ import annotations

import numpy as np
import pytest

from armature.skeleton import JOINTS
from armature.skeleton.placement import sample_surface
from armature.skeleton.slices import FOOT_BIN, _foot_top, read_joints
from armature.synthetic.mannequin import make_mannequin

LIMBS = [j for j in JOINTS if j.startswith(("Left", "Right"))]
UP, FW = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("pose", ["a", "t"])
def test_reading_of_a_mannequin(pose):
    """The mannequin's joints from its surface alone, in its known frame (measured: limb
    error 2.4 % of the height in A-pose, 2.5 % in T-pose)."""
    m = make_mannequin(pose)
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces)
    r = read_joints(np.vstack([V, sample_surface(V, F, 30000, seed=1)]), UP, FW)
    err = {j: np.linalg.norm(r.joints[j] - m.joints[j]) / m.height for j in LIMBS}
    assert np.mean(list(err.values())) < 0.035, err
    assert r.joints["LeftWrist"][0] > 0 > r.joints["RightWrist"][0]  # +x is its left


def _leg(profile, height=1.0, n=4000, seed=0):
    """Points of one leg whose depth at height h is profile(h) (fractions of height)."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(0, 0.45, n) * height
    d = np.array([profile(v / height) for v in h]) * height
    z = (rng.uniform(-0.5, 0.5, n)) * d
    return h, z


@pytest.mark.parametrize("name,profile,top", [
    # a shoe: a 15 %-long foot up to 4 % of the height, a 5 % shin above it
    ("shoe", lambda h: 0.15 if h < 0.04 else 0.05, 0.04),
    # a boot that stays deep up the calf (rigify_sophia, gdquest_gobot): its top at 10 %
    ("boot", lambda h: 0.22 if h < 0.10 else 0.12, 0.10),
    # a boot tapering from 23 % to 12 % between 6 % and 13 % of the height
    ("tapering boot", lambda h: 0.23 if h < 0.06 else max(0.12, 0.23 - 1.57 * (h - 0.06)),
     0.095),
])
def test_foot_top_of_shoes_and_boots(name, profile, top):
    h, z = _leg(profile)
    assert _foot_top(h, z, 0.45, 1.0) == pytest.approx(top, abs=0.012), name


def test_foot_top_without_a_foot_or_a_sole():
    """A straight stump has no foot slab, and a leg with no surface near the sole (a
    side whose foot was cut off by the leg mask) gives the lowest row, not an error (it
    raised "All-NaN slice encountered" on makehuman)."""
    h, z = _leg(lambda h: 0.06)
    assert _foot_top(h, z, 0.45, 1.0) == FOOT_BIN
    keep = h > 0.05
    assert _foot_top(h[keep], z[keep], 0.45, 1.0) == FOOT_BIN
