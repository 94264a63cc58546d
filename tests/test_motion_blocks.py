"""The motion pipeline's memory-bounding blocks change no value (armature.motion.filters,
armature.bvh.euler.motion_euler): same arrays whatever the block size."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from armature.bvh import Motion, Skeleton, euler
from armature.motion import filters


def test_one_euro_blocks_of_joints_give_the_same_values(monkeypatch):
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.normal(0, 0.01, (400, 7, 3)), axis=0)
    whole = filters.one_euro(x, 30.0)
    monkeypatch.setattr(filters, "_JOINT_FRAMES_PER_PASS", 3 * 400)  # 3 joints per pass
    blocks = filters.one_euro(x, 30.0)
    np.testing.assert_array_equal(blocks, whole)
    monkeypatch.setattr(filters, "_JOINT_FRAMES_PER_PASS", 1)  # one joint per pass
    np.testing.assert_array_equal(filters.one_euro(x, 30.0), whole)
    assert not np.array_equal(whole, x)  # it does filter


def test_motion_euler_blocks_of_joints_give_the_same_angles(monkeypatch):
    rng = np.random.default_rng(2)
    F, J = 300, 6
    skel = Skeleton([f"j{i}" for i in range(J)], [-1, 0, 1, 2, 1, 4], np.ones((J, 3)),
                    [("Zrotation", "Xrotation", "Yrotation")] * (J - 1) + [("Xrotation", "Yrotation", "Zrotation")])
    rv = np.cumsum(rng.normal(0, 0.2, (F, J, 3)), axis=0)  # long turns: unwrapping matters
    q = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(F, J, 4)
    m = Motion(skel, 1 / 30, q, np.broadcast_to(skel.offsets, (F, J, 3)).copy())
    whole = euler.motion_euler(m)
    assert np.abs(whole).max() > 360.0  # continuous beyond ±180°
    monkeypatch.setattr(euler, "_JOINT_FRAMES_PER_PASS", 2 * F)
    np.testing.assert_array_equal(euler.motion_euler(m), whole)
    monkeypatch.setattr(euler, "_JOINT_FRAMES_PER_PASS", 1)
    np.testing.assert_array_equal(euler.motion_euler(m), whole)


def test_make_continuous_in_place_flips_the_same_signs():
    from armature.motion.rotations import make_continuous

    rng = np.random.default_rng(3)
    q = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.3, (200 * 4, 3)), axis=0)).as_quat()
    q = q.reshape(200, 4, 4) * rng.choice([-1.0, 1.0], (200, 4, 1))  # random hemispheres
    new = make_continuous(q)
    assert (np.einsum("fji,fji->fj", new[1:], new[:-1]) >= 0).all()
    same = q.copy()
    assert make_continuous(same, inplace=True) is same
    np.testing.assert_array_equal(same, new)
