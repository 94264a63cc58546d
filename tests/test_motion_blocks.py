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


def test_euler_blocks_of_frames_continue_exactly():
    # a long motion given a block of frames at a time (armature.motion.chunked): the same
    # angles, bit for bit, including gimbal-locked frames and unwrapping past ±180°
    rng = np.random.default_rng(4)
    F, J = 1500, 5
    rv = np.cumsum(rng.normal(0, 0.3, (F, J, 3)), axis=0)
    q = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(F, J, 4)
    lock = np.c_[np.linspace(0, 50, 30), np.full(30, 90.0), np.linspace(0, 20, 30)]
    q[100:130, 2] = Rotation.from_euler("ZXY", lock, degrees=True).as_quat()
    q2 = Rotation.from_euler("XY", np.cumsum(rng.normal(0, 20, (F * J, 2)), axis=0),
                             degrees=True).as_quat().reshape(F, J, 4)
    for order, qq in (("ZXY", q), ("XY", q2)):
        whole = euler.quat_to_euler_continuous(qq, order)
        assert np.abs(whole).max() > 360.0
        for B in (1, 7, 128, 1000):
            state: dict = {}
            parts = [euler.quat_to_euler_continuous(qq[s:s + B], order, state)
                     for s in range(0, F, B)]
            np.testing.assert_array_equal(np.concatenate(parts), whole)
    # the 2-axis path is numpy's unwrap
    np.testing.assert_array_equal(euler.quat_to_euler_continuous(q2, "XY"),
                                  np.unwrap(euler.quat_to_euler(q2, "XY"), axis=0, period=360))


def test_one_euro_stream_continues_the_whole_take_filter():
    rng = np.random.default_rng(5)
    x = np.cumsum(rng.normal(0, 0.01, (3000, 6, 3)), axis=0)
    x[:, 2] = np.nan  # a joint never seen stays so
    whole = filters.one_euro(x, 30.0)
    for B in (1, 2, 100, 700, 5000):
        stream = filters.OneEuroStream(30.0)
        out = np.concatenate([stream(x[s:s + B]) for s in range(0, len(x), B)])
        # the whole take's prefix scan adds in another order: a few units in the last place
        np.testing.assert_allclose(out, whole, rtol=0, atol=1e-14)
        assert np.array_equal(np.isnan(out), np.isnan(whole))


def test_limited_rotations_mask_counts_what_limit_rotation_rate_counts():
    from armature.motion.rotations import limit_rotation_rate, limited_rotations

    rng = np.random.default_rng(6)
    q = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.03, (300, 3)), axis=0)).as_quat()
    q[150:] = (Rotation.from_rotvec([0, 2.5, 0]) * Rotation.from_quat(q[150:])).as_quat()
    out, n = limit_rotation_rate(q, np.radians(20))
    out2, mask = limited_rotations(q, np.radians(20))
    np.testing.assert_array_equal(out, out2)
    assert n == mask.sum() > 0 and not mask[:140].any()
