"""Property tests (hypothesis) on random skeletons and motions: write → read round trips,
FK against an independent reference, Euler continuity, resampling."""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armature.bvh import (
    Motion,
    Skeleton,
    channel_values,
    euler_to_quat,
    format_bvh,
    forward_kinematics,
    motion_from_euler,
    parse_bvh,
    quat_to_euler_continuous,
    resample,
    rest_positions,
    set_rotation_order,
)
from tests.test_bvh import reference_fk, same_rotation

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]
POS = ("Xposition", "Yposition", "Zposition")
# BVH_HYPOTHESIS_EXAMPLES=500 for a deeper run by hand
SETTINGS = settings(max_examples=int(os.environ.get("BVH_HYPOTHESIS_EXAMPLES", "40")), deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def motions(draw) -> Motion:
    J = draw(st.integers(1, 9))
    F = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    # depth-first parents: each joint hangs under one of the open chain's joints
    parents = [-1]
    for j in range(1, J):
        parents.append(-1 if draw(st.integers(0, 9)) == 0 else int(rng.integers(0, j)))
    parents = _depth_first(parents)
    channels = []
    for j in range(J):
        order = draw(st.sampled_from(ORDERS + ["", "ZX", "Y"]))
        with_pos = parents[j] < 0 or draw(st.integers(0, 4)) == 0
        channels.append((POS if with_pos else ()) + tuple(f"{a}rotation" for a in order))
    offsets = rng.normal(0, 10, (J, 3))
    offsets[rng.random(J) < 0.2] = 0.0  # zero-length bones
    ends = {j: rng.normal(0, 5, 3) for j in range(J) if rng.random() < 0.5}
    skel = Skeleton([f"j{j}" for j in range(J)], parents, offsets, channels, ends)
    angles = rng.uniform(-400, 400, (F, J, 3))
    tr = np.broadcast_to(offsets, (F, J, 3)).copy()
    for j in range(J):
        if skel.has_position(j):
            tr[:, j] = rng.normal(0, 20, (F, 3))
    return motion_from_euler(skel, float(draw(st.sampled_from([1 / 24, 1 / 30, 0.01, 1 / 120]))), angles,
                             translations=tr)


def _depth_first(parents: list[int]) -> list[int]:
    """Renumber a forest so that every subtree is contiguous (what a BVH file lists)."""
    n = len(parents)
    kids = [[c for c in range(n) if parents[c] == j] for j in range(n)]
    order, stack = [], [r for r in reversed(range(n)) if parents[r] < 0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(kids[j]))
    new = {old: i for i, old in enumerate(order)}
    return [-1 if parents[o] < 0 else new[parents[o]] for o in order]


def _scale(m: Motion) -> float:
    pos = forward_kinematics(m)[0]
    return max(float(np.ptp(pos.reshape(-1, 3), axis=0).max()), float(np.ptp(rest_positions(m.skeleton), axis=0).max()), 1.0)


@SETTINGS
@given(motions())
def test_write_read_round_trip(m):
    m2 = parse_bvh(format_bvh(m))
    assert m2.skeleton.names == m.skeleton.names and m2.skeleton.channels == m.skeleton.channels
    np.testing.assert_array_equal(m2.skeleton.parents, m.skeleton.parents)
    assert abs(channel_values(m2) - channel_values(m)).max(initial=0) <= 1e-6
    assert np.abs(forward_kinematics(m2)[0] - forward_kinematics(m)[0]).max() <= 1e-6 * _scale(m)
    assert set(m2.skeleton.end_sites) == set(m.skeleton.end_sites)


@SETTINGS
@given(motions())
def test_fk_matches_reference(m):
    ref = reference_fk(m.skeleton, channel_values(m))
    assert np.abs(forward_kinematics(m)[0] - ref).max() <= 1e-9 * _scale(m)


@SETTINGS
@given(motions(), st.sampled_from(ORDERS))
def test_any_order_rewrite_keeps_the_pose(m, order):
    m2 = parse_bvh(format_bvh(set_rotation_order(m, order)))
    assert np.abs(forward_kinematics(m2)[0] - forward_kinematics(m)[0]).max() <= 1e-6 * _scale(m)


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.sampled_from(ORDERS))
def test_continuous_euler_reproduces_rotations_and_steps_least(seed, order):
    rng = np.random.default_rng(seed)
    # a random walk of rotations with small steps
    steps = rng.normal(0, 4, (60, 3))
    q = euler_to_quat(np.cumsum(steps, axis=0) * [3, 1, 2], order)
    e = quat_to_euler_continuous(q, order)
    assert same_rotation(euler_to_quat(e, order), q, atol=1e-9)
    # no representation of frame f+1 is closer to frame f than the chosen one (up to gimbal)
    alt = e[1:] + [180, 0, 180]
    alt[:, 1] = 180 - e[1:, 1]
    wrap = lambda d: (d + 180) % 360 - 180  # noqa: E731
    chosen = np.sum((e[1:] - e[:-1]) ** 2, axis=1)
    other = np.sum(wrap(alt - e[:-1]) ** 2, axis=1)
    locked = np.abs(np.abs(wrap(e[1:, 1])) - 90) < 1e-3
    assert np.all((chosen <= other + 1e-6) | locked)


@SETTINGS
@given(motions(), st.sampled_from([10.0, 24.0, 50.0, 240.0]))
def test_resample_keeps_endpoints_and_unit_quaternions(m, fps):
    r = resample(m, fps)
    assert r.frame_time == 1 / fps
    assert r.num_frames == int(np.floor(m.duration * fps + 1e-9)) + 1
    np.testing.assert_allclose(np.linalg.norm(r.rotations, axis=-1), 1.0, atol=1e-12)
    assert same_rotation(r.rotations[0], m.rotations[0], atol=1e-12)
    np.testing.assert_allclose(r.translations[0], m.translations[0])


def _all_compiled():
    """Every compiled kernel on, whatever the input size."""
    from contextlib import ExitStack
    from unittest import mock

    from armature.bvh import euler, fk, parse, write

    stack = ExitStack()
    for mod, name in ((parse, "_FAST_MIN_BYTES"), (parse, "_FAST_MIN_JOINT_FRAMES"),
                      (euler, "_COMPILED_MIN_JOINT_FRAMES"), (fk, "_COMPILED_MIN_JOINT_FRAMES"),
                      (write, "_COMPILED_MIN_VALUES"), (write, "_COMPILED_COLD_MIN_VALUES")):
        stack.enter_context(mock.patch.object(mod, name, 0))
    return stack


@SETTINGS
@given(motions())
def test_compiled_kernels_agree_with_numpy(m):
    text = format_bvh(m)
    back = parse_bvh(text)
    pos, rot = forward_kinematics(back)
    with _all_compiled():
        text_c = format_bvh(m)
        back_c = parse_bvh(text_c)
        pos_c, rot_c = forward_kinematics(back_c)
        uncached = Motion(m.skeleton, m.frame_time, m.rotations, m.translations)  # fresh angles
        fresh_c = format_bvh(uncached)
    assert text_c == text
    np.testing.assert_array_equal(back_c.translations, back.translations)
    assert same_rotation(back_c.rotations, back.rotations, atol=1e-15)
    np.testing.assert_allclose(pos_c, pos, rtol=0, atol=1e-12 * _scale(m))
    assert same_rotation(rot_c, rot, atol=1e-12)
    assert fresh_c == format_bvh(uncached)


_FUZZ_BASE = None


def _fuzz_base() -> bytes:
    global _FUZZ_BASE
    if _FUZZ_BASE is None:
        rng = np.random.default_rng(0)
        skel = Skeleton(["a", "b", "c"], [-1, 0, 1], [[0, 0, 0], [0, 1, 0], [0, 2, 0]],
                        [POS + ("Zrotation", "Xrotation", "Yrotation"), ("Yrotation", "Xrotation"), POS],
                        {2: np.array([0, 3.0, 0])})
        tr = np.broadcast_to(skel.offsets, (8, 3, 3)).copy()
        tr[:, [0, 2]] = rng.normal(size=(8, 2, 3))  # the joints with position channels
        m = motion_from_euler(skel, 0.1, rng.uniform(-200, 200, (8, 3, 3)), translations=tr)
        _FUZZ_BASE = format_bvh(m).encode()
    return _FUZZ_BASE


@SETTINGS
@given(st.lists(st.tuples(st.floats(0, 1), st.sampled_from(["set", "del", "ins"]),
                          st.sampled_from(list(b"0123456789.-+eE \t\n\rxn_{}") + [0xFF])),
                min_size=1, max_size=4))
def test_both_parsers_agree_on_mutated_input(edits):
    """Whatever the bytes, the numpy and the compiled MOTION parser give the same motion or
    the same one-line error."""
    import warnings

    from armature.errors import ArmatureError

    d = bytearray(_fuzz_base())
    for where, op, byte in edits:
        i = min(int(where * len(d)), len(d) - 1)
        if op == "set":
            d[i] = byte
        elif op == "del":
            del d[i : i + 3]
        else:
            d[i:i] = bytes([byte])

    def run():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                return parse_bvh(bytes(d), "f.bvh")
            except ArmatureError as e:
                assert "\n" not in str(e)
                return str(e)

    slow = run()
    with _all_compiled():
        fast = run()
    if isinstance(slow, str) or isinstance(fast, str):
        assert slow == fast
    else:
        np.testing.assert_array_equal(fast.translations, slow.translations)
        assert same_rotation(fast.rotations, slow.rotations, atol=1e-15)
