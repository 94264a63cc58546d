"""armature.bvh on generated data: hand-checked FK, rotation orders against scipy, lenient
reading, deterministic writing, Euler continuity and the utilities."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from armature.bvh import (
    BVHParseError,
    BVHWarning,
    Motion,
    Skeleton,
    _compiled,
    bone_lengths,
    channel_values,
    depth_first_order,
    end_site_positions,
    euler_to_quat,
    format_bvh,
    forward_kinematics,
    motion_euler,
    motion_from_euler,
    parse,
    parse_bvh,
    quat_to_euler,
    quat_to_euler_continuous,
    read_bvh,
    rename_joints,
    resample,
    rest_motion,
    rest_positions,
    set_rotation_order,
    skeleton_from_positions,
    write_bvh,
)
from armature.bvh.euler import euler_to_quat_cm

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]

TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 1 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 2 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.5
1 2 3 90 0 0 0 0 0
1 2 3 0 0 0 0 90 0
1 2 3 90 0 0 0 90 0
"""


def same_rotation(q1, q2, atol=1e-12) -> bool:
    q1, q2 = np.asarray(q1), np.asarray(q2)
    err = np.minimum(np.abs(q1 - q2).max(axis=-1), np.abs(q1 + q2).max(axis=-1))
    return bool(np.all(err <= atol))


def reference_fk(skeleton: Skeleton, values: np.ndarray) -> np.ndarray:
    """Independent FK from raw (F, C) channel values: scipy Euler → 4x4 matrices per joint,
    ``T(offset or position channels) · R(channels in listed order)``, parent · local."""
    F = values.shape[0]
    glob = []
    col = 0
    for j, chans in enumerate(skeleton.channels):
        t = np.broadcast_to(skeleton.offsets[j], (F, 3)).copy()
        rot_axes, rot_vals = "", []
        for c in chans:
            if c.endswith("position"):
                t[:, "XYZ".index(c[0])] = values[:, col]
            else:
                rot_axes += c[0]
                rot_vals.append(values[:, col])
            col += 1
        m = np.tile(np.eye(4), (F, 1, 1))
        if rot_axes:
            m[:, :3, :3] = Rotation.from_euler(rot_axes, np.stack(rot_vals, 1), degrees=True).as_matrix()
        m[:, :3, 3] = t
        p = skeleton.parents[j]
        glob.append(m if p < 0 else glob[p] @ m)
    return np.stack([g[:, :3, 3] for g in glob], axis=1)


def raw_values(text: str) -> np.ndarray:
    """The MOTION rows of a BVH text, parsed with plain Python (for reference checks)."""
    lines = text.replace("\r", "\n").split("\n")
    k = next(i for i, ln in enumerate(lines) if ln.strip().lower().startswith("frame time"))
    rows = [[float(x) for x in ln.split()] for ln in lines[k + 1 :] if ln.strip()]
    return np.array(rows)


# -- forward kinematics ---------------------------------------------------------------------


def test_tiny_fk_by_hand():
    m = parse_bvh(TINY)
    pos, rot = forward_kinematics(m)
    ends = end_site_positions(m)[1]
    # frame 0: root at (1,2,3) turned 90° about Z: the Spine offset (0,1,0) -> (-1,0,0)
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [0, 2, 3]], atol=1e-12)
    np.testing.assert_allclose(ends[0], [-2, 2, 3], atol=1e-12)
    # frame 1: Spine turned 90° about X: its end (0,2,0) -> (0,0,2)
    np.testing.assert_allclose(pos[1], [[1, 2, 3], [1, 3, 3]], atol=1e-12)
    np.testing.assert_allclose(ends[1], [1, 3, 5], atol=1e-12)
    # frame 2: both: Rz90 · Rx90 · (0,2,0) = Rz90 · (0,0,2) = (0,0,2)
    np.testing.assert_allclose(pos[2], [[1, 2, 3], [0, 2, 3]], atol=1e-12)
    np.testing.assert_allclose(ends[2], [0, 2, 5], atol=1e-12)
    s = np.sqrt(0.5)
    assert same_rotation(rot[0, 0], [0, 0, s, s])
    assert same_rotation(rot[2, 1], (Rotation.from_euler("z", 90, degrees=True)
                                     * Rotation.from_euler("x", 90, degrees=True)).as_quat())


@pytest.mark.parametrize("compiled", [False, True])
def test_fk_matches_reference_on_frame_major_motion(compiled, monkeypatch):
    from armature.bvh import fk

    monkeypatch.setattr(fk, "_COMPILED_MIN_JOINT_FRAMES", 0 if compiled else 1 << 62)
    rng = np.random.default_rng(3)
    skel = skeleton_from_positions([f"j{i}" for i in range(6)], [-1, 0, 1, 1, 3, 0],
                                   rng.normal(size=(6, 3)), rotation_order="YXZ")
    angles = rng.uniform(-180, 180, (7, 6, 3))
    m = motion_from_euler(skel, 0.1, angles, root_translation=rng.normal(size=(7, 3)))
    # a frame-major copy goes through the transposing path
    m2 = Motion(skel, 0.1, np.ascontiguousarray(m.rotations), np.ascontiguousarray(m.translations))
    ref = reference_fk(skel, channel_values(m))
    np.testing.assert_allclose(forward_kinematics(m)[0], ref, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(m2)[0], ref, atol=1e-12)


def test_rest_positions_and_rest_motion():
    m = parse_bvh(TINY)
    np.testing.assert_allclose(rest_positions(m.skeleton), [[0, 0, 0], [0, 1, 0]])
    r = rest_motion(m.skeleton, frames=2)
    np.testing.assert_allclose(forward_kinematics(r)[0], [[[0, 0, 0], [0, 1, 0]]] * 2)
    assert "0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000 0.000000" in format_bvh(r)


# -- rotation orders ------------------------------------------------------------------------


@pytest.mark.parametrize("order", ORDERS)
def test_euler_to_quat_matches_scipy(order):
    a = np.random.default_rng(0).uniform(-720, 720, (500, 3))
    assert same_rotation(euler_to_quat(a, order), Rotation.from_euler(order, a, degrees=True).as_quat())
    # the compiled kernel computes the same product
    cols = np.ascontiguousarray(a.T)
    out = np.empty((1, 4, 500))
    _compiled.euler_columns_to_quat(cols, np.array([[0, 1, 2]]), np.array([["XYZ".index(c) for c in order]]), out)
    assert same_rotation(out[0].T, Rotation.from_euler(order, a, degrees=True).as_quat())


@pytest.mark.parametrize("order", ORDERS)
def test_bvh_channel_order_matches_scipy(order, tmp_path):
    chans = " ".join(f"{ax}rotation" for ax in order)
    vals = np.array([[30.0, -50.0, 120.0], [-170.0, 85.0, 10.0]])
    text = (f"HIERARCHY\nROOT r\n{{\nOFFSET 0 0 0\nCHANNELS 3 {chans}\nEnd Site\n{{\nOFFSET 1 2 3\n}}\n}}\n"
            "MOTION\nFrames: 2\nFrame Time: 0.1\n" + "\n".join(" ".join(map(str, v)) for v in vals) + "\n")
    m = parse_bvh(text)
    assert m.skeleton.rotation_order(0) == order
    ref = Rotation.from_euler(order, vals, degrees=True)
    assert same_rotation(m.rotations[:, 0], ref.as_quat())
    np.testing.assert_allclose(end_site_positions(m)[0], ref.apply([1, 2, 3]), atol=1e-12)
    # rewritten in every other order, the rotations stay the same
    for other in ORDERS:
        m2 = parse_bvh(format_bvh(m, order=other))
        assert m2.skeleton.rotation_order(0) == other
        assert same_rotation(m2.rotations[:, 0], ref.as_quat(), atol=1e-8)


def test_short_rotation_orders():
    text = ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 2 Yrotation Xrotation\n"
            "JOINT c\n{\nOFFSET 0 1 0\nCHANNELS 1 Zrotation\n}\n}\nMOTION\nFrames: 1\nFrame Time: 1\n10 20 30\n")
    m = parse_bvh(text)
    assert m.skeleton.rotation_order(0) == "YX" and m.skeleton.rotation_order(1) == "Z"
    assert same_rotation(m.rotations[0, 0], Rotation.from_euler("YX", [10, 20], degrees=True).as_quat())
    assert same_rotation(m.rotations[0, 1], Rotation.from_euler("Z", [30], degrees=True).as_quat())
    np.testing.assert_allclose(channel_values(parse_bvh(format_bvh(m))), [[10, 20, 30]], atol=1e-9)


# -- Euler continuity ------------------------------------------------------------------------


@pytest.mark.parametrize("order", ORDERS)
def test_continuous_euler_has_no_jumps(order):
    # a smooth path that spins past ±180° and swings the middle axis through ±90°
    t = np.linspace(0, 1, 400)
    mid = 120 * np.sin(2 * np.pi * t)
    angles = np.stack([400 * t - 200, mid, 30 * np.cos(6 * t)], axis=1)
    q = Rotation.from_euler(order, angles, degrees=True).as_quat()
    e = quat_to_euler_continuous(q, order)
    assert same_rotation(euler_to_quat(e, order), q, atol=1e-9)
    steps = np.abs(np.diff(e, axis=0)).max()
    assert steps < 20, steps  # the naive conversion jumps by ~180-360°
    naive = quat_to_euler(q, order)
    assert np.abs(np.diff(naive, axis=0)).max() > 150


def test_continuous_euler_through_gimbal_lock():
    # frames exactly in gimbal lock: scipy puts the whole free angle in the first axis
    t = np.linspace(0, 1, 50)
    angles = np.stack([20 * t, np.full_like(t, 90.0), 40 * t + 10], axis=1)
    q = Rotation.from_euler("ZXY", angles, degrees=True).as_quat()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no gimbal warning escapes
        e = quat_to_euler_continuous(q, "ZXY")
    assert same_rotation(euler_to_quat(e, "ZXY"), q, atol=1e-9)
    np.testing.assert_allclose(e[:, 2], e[0, 2])  # the third angle holds still
    assert np.abs(np.diff(e, axis=0)).max() < 5


def test_written_angles_are_reused_only_while_valid():
    m = motion_from_euler(parse_bvh(TINY).skeleton, 0.5, np.array([[[190.0, 0, 0], [0, 0, 0]]]))
    assert "190.000000" in format_bvh(m)  # the given angles, not the principal -170
    edited = Motion(m.skeleton, m.frame_time, m.rotations.copy(), m.translations, m.source_euler)
    edited.rotations[0, 0] = Rotation.from_euler("z", 10, degrees=True).as_quat()
    vals = channel_values(edited)
    np.testing.assert_allclose(vals[0, 3:6], [10, 0, 0], atol=1e-9)


# -- lenient reading ------------------------------------------------------------------------


def test_reads_any_case_crlf_tabs_blank_lines_and_bom():
    text = TINY.replace("HIERARCHY", "hierarchy").replace("ROOT", "root").replace("JOINT", "Joint")
    text = text.replace("End Site", "end site HeadTop_end").replace("OFFSET", "offset").replace("CHANNELS", "channels")
    text = text.replace("Zrotation", "zROTATION").replace("MOTION", "motion").replace("Frames:", "FRAMES:")
    text = text.replace("  ", "\t").replace("\n1 2 3 0", "\n\n  1\t2 3 0")
    text = "\ufeff" + text.replace("\n", "\r\n") + "\r\n\r\n"
    ref = parse_bvh(TINY)
    m = parse_bvh(text)
    np.testing.assert_allclose(forward_kinematics(m)[0], forward_kinematics(ref)[0], atol=1e-12)
    assert m.skeleton.channels == ref.skeleton.channels
    # classic Mac line ends
    m2 = parse_bvh(TINY.replace("\n", "\r"))
    np.testing.assert_allclose(forward_kinematics(m2)[0], forward_kinematics(ref)[0])


def test_several_roots_zero_channels_and_position_channels_on_children():
    text = """HIERARCHY
ROOT A
{
\tOFFSET 1 0 0
\tCHANNELS 3 Xposition Yposition Zposition
\tJOINT A1
\t{
\t\tOFFSET 0 5 0
\t\tCHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
\t\tJOINT A2
\t\t{
\t\t\tOFFSET 0 0 0
\t\t\tCHANNELS 0
\t\t}
\t}
}
ROOT B
{
\tOFFSET 0 0 7
\tCHANNELS 1 Yposition
}
MOTION
Frames: 1
Frame Time: 0.04
10 20 30 0 2 0 0 0 90 3
"""
    m = parse_bvh(text)
    assert m.skeleton.roots == [0, 3] and m.skeleton.names == ["A", "A1", "A2", "B"]
    pos = forward_kinematics(m)[0][0]
    np.testing.assert_allclose(pos, [[10, 20, 30], [10, 22, 30], [10, 22, 30], [0, 3, 7]], atol=1e-12)
    np.testing.assert_allclose(m.translations_of("A1")[0], [0, 2, 0])
    assert bone_lengths(m.skeleton)[1] == 5.0 and bone_lengths(m)[0, 1] == 2.0
    again = parse_bvh(format_bvh(m))
    np.testing.assert_allclose(forward_kinematics(again)[0][0], pos, atol=1e-9)
    assert again.skeleton.channels == m.skeleton.channels


def test_frame_count_disagreement_warns_and_uses_rows():
    with pytest.warns(BVHWarning, match=r"Frames: 5 but there are 3 data rows") as rec:
        m = parse_bvh(TINY.replace("Frames: 3", "Frames: 5"), source="t.bvh")
    assert m.num_frames == 3
    assert rec[0].filename == __file__  # the warning points at the caller


def test_zero_frames():
    text = TINY.split("MOTION")[0] + "MOTION\nFrames: 0\nFrame Time: 0.1\n"
    m = parse_bvh(text)
    assert m.num_frames == 0 and forward_kinematics(m)[0].shape == (0, 2, 3)
    assert parse_bvh(format_bvh(m)).num_frames == 0


def test_compiled_and_numpy_parsers_agree(monkeypatch):
    rng = np.random.default_rng(5)
    vals = rng.normal(0, 100, (40, 9))
    tokens = [f"{v:.6f}" for v in vals.ravel()]
    tokens[3], tokens[10], tokens[11], tokens[12] = "1e3", "-2.5E-2", "+.5", "7."
    tokens[20], tokens[21] = "-0", "0.000001234"
    rows = [" ".join(tokens[i * 9 : (i + 1) * 9]) for i in range(40)]
    body = "\n".join(rows[:20]) + "\n\n\t" + "\r\n".join(rows[20:]) + "\n \n"
    text = TINY.split("MOTION")[0] + f"MOTION\nFrames: 40\nFrame Time: 0.1\n{body}"
    slow = parse_bvh(text)
    expected = np.fromstring(body, sep=" ").reshape(40, 9)
    for hint in (0, 40, 3):  # 3: the header undercounts, the output buffer grows
        fast_vals, status, _ = _compiled.parse_rows(("xx" + body).encode(), 2, 9, hint)
        assert status == _compiled.OK
        np.testing.assert_array_equal(fast_vals, expected)
    monkeypatch.setattr(parse, "_FAST_MIN_BYTES", 0)
    monkeypatch.setattr(parse, "_FAST_MIN_JOINT_FRAMES", 0)
    fast = parse_bvh(text)
    np.testing.assert_array_equal(fast.translations, slow.translations)
    assert same_rotation(fast.rotations, slow.rotations, atol=1e-15)
    # more digits than the exact fast path takes: falls back to numpy, same values
    long_body = "0.12345678901234567890 " * 9 + "\n"
    assert _compiled.parse_rows(long_body.encode(), 0, 9)[1] == _compiled.NEEDS_SLOW
    m = parse_bvh(TINY.split("MOTION")[0] + "MOTION\nFrames: 1\nFrame Time: 1\n" + long_body)
    np.testing.assert_array_equal(m.translations[0, 0], [0.12345678901234567890] * 3)


# -- writing --------------------------------------------------------------------------------


GOLDEN_TINY = """HIERARCHY
ROOT Hips
{
\tOFFSET 0.000000 0.000000 0.000000
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0.000000 1.000000 0.000000
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0.000000 2.000000 0.000000
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.5
1.000000 2.000000 3.000000 90.000000 0.000000 0.000000 0.000000 0.000000 0.000000
1.000000 2.000000 3.000000 0.000000 0.000000 0.000000 0.000000 90.000000 0.000000
1.000000 2.000000 3.000000 90.000000 0.000000 0.000000 0.000000 90.000000 0.000000
"""


def test_format_is_deterministic_and_golden(tmp_path):
    m = parse_bvh(TINY)
    assert format_bvh(m) == GOLDEN_TINY
    path = tmp_path / "out.bvh"
    write_bvh(m, path)
    assert path.read_bytes() == GOLDEN_TINY.encode()
    assert "-0.000000" not in format_bvh(motion_from_euler(m.skeleton, 0.5, np.full((1, 2, 3), -1e-9)))


def test_write_per_joint_order_and_fresh_angles():
    m = parse_bvh(TINY)
    text = format_bvh(m, order={"Spine": "XYZ"})
    assert "CHANNELS 3 Xrotation Yrotation Zrotation" in text
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" in text
    m2 = parse_bvh(text)
    np.testing.assert_allclose(forward_kinematics(m2)[0], forward_kinematics(m)[0], atol=1e-9)
    with pytest.raises(ValueError, match="rotation order"):
        format_bvh(m, order="XXY")
    with pytest.raises(KeyError, match="Nope"):
        format_bvh(m, order={"Nope": "XYZ"})


def test_write_refuses_what_channels_cannot_hold_and_leaves_no_file(tmp_path):
    m = parse_bvh(TINY)
    tr = m.translations.copy()
    tr[:, 1, 0] += 1.0  # Spine has no position channels
    bad = Motion(m.skeleton, m.frame_time, m.rotations, tr)
    path = tmp_path / "bad.bvh"
    with pytest.raises(ValueError, match="Spine.*position"):
        write_bvh(bad, path)
    assert not path.exists() and list(tmp_path.iterdir()) == []
    skel = Skeleton(["a"], [-1], [[0, 0, 0]], [("Xposition", "Yposition", "Zposition")])
    rot = Rotation.from_euler("x", [[30]], degrees=True).as_quat().reshape(1, 1, 4)
    with pytest.raises(ValueError, match="no rotation channels"):
        format_bvh(Motion(skel, 1.0, rot, np.zeros((1, 1, 3))))
    # ... unless given some
    text = format_bvh(Motion(skel, 1.0, rot, np.zeros((1, 1, 3))), order={"a": "XYZ"})
    assert same_rotation(parse_bvh(text).rotations[0, 0], rot[0, 0], atol=1e-9)


def test_write_non_depth_first_skeleton_keeps_geometry():
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]], float)
    skel = Skeleton(["r", "a", "b", "a2"], [-1, 0, 0, 1], pos - pos[[0, 0, 0, 1]],
                    [("Zrotation", "Xrotation", "Yrotation")] * 4)
    m = rest_motion(skel)
    back = parse_bvh(format_bvh(m))
    assert back.skeleton.names == ["r", "a", "a2", "b"]  # files list joints depth-first
    np.testing.assert_allclose(rest_positions(back.skeleton), pos[[0, 1, 3, 2]])


def test_bad_joint_name_is_refused():
    skel = Skeleton(["bad\nname"], [-1], [[0, 0, 0]], [()])
    with pytest.raises(ValueError, match="cannot be written"):
        format_bvh(rest_motion(skel))


# -- utilities --------------------------------------------------------------------------------


def test_skeleton_from_positions():
    names = ["Hips", "LeftHip", "Spine", "LeftKnee"]
    parents = [-1, 0, 0, 1]  # not depth-first: LeftKnee belongs after LeftHip
    pos = np.array([[0, 1, 0], [0.1, 0.9, 0], [0, 1.2, 0], [0.1, 0.5, 0]])
    skel = skeleton_from_positions(names, parents, pos, end_sites={"LeftKnee": [0.1, 0.1, 0.05], 2: [0, 1.8, 0]},
                                   rotation_order="zxy")
    assert skel.names == ["Hips", "LeftHip", "LeftKnee", "Spine"]
    np.testing.assert_allclose(rest_positions(skel), pos[[0, 1, 3, 2]], atol=1e-15)
    assert skel.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    assert skel.channels[2] == ("Zrotation", "Xrotation", "Yrotation")
    np.testing.assert_allclose(skel.end_sites[skel.index("LeftKnee")], [0, -0.4, 0.05])
    np.testing.assert_allclose(skel.end_sites[skel.index("Spine")], [0, 0.6, 0])
    ends = end_site_positions(rest_motion(skel))
    np.testing.assert_allclose(ends[skel.index("LeftKnee")][0], [0.1, 0.1, 0.05])
    np.testing.assert_allclose(bone_lengths(skel), [0, np.hypot(0.1, 0.1), 0.4, 0.2], atol=1e-12)
    # already depth-first input keeps its order
    same = skeleton_from_positions(skel.names, skel.parents, rest_positions(skel))
    assert same.names == skel.names
    with pytest.raises(ValueError, match="forest"):
        skeleton_from_positions(["a", "b"], [1, 0], np.zeros((2, 3)))
    with pytest.raises(ValueError):
        skeleton_from_positions(["a", "a"], [-1, 0], np.zeros((2, 3)))
    assert depth_first_order([-1, 0, 0, 1]).tolist() == [0, 1, 3, 2]


def test_set_rotation_order_keeps_motion():
    m = parse_bvh(TINY)
    m2 = set_rotation_order(m, "YZX")
    assert m2.skeleton.rotation_order(0) == "YZX" and m2.skeleton.has_position(0)
    assert m.skeleton.rotation_order(0) == "ZXY"  # input untouched
    assert same_rotation(motion_from_euler(m2.skeleton, 1, motion_euler(m2)).rotations, m.rotations, atol=1e-9)


def test_resample_slerp_and_linear():
    rng = np.random.default_rng(2)
    skel = skeleton_from_positions(["a", "b"], [-1, 0], [[0, 0, 0], [0, 1, 0]])
    angles = np.cumsum(rng.uniform(-20, 20, (11, 2, 3)), axis=0)
    m = motion_from_euler(skel, 0.1, angles, root_translation=rng.normal(size=(11, 3)))
    down = resample(m, 5.0)
    assert down.num_frames == 6 and down.frame_time == 0.2
    assert same_rotation(down.rotations, m.rotations[::2], atol=1e-12)
    np.testing.assert_allclose(down.translations, m.translations[::2], atol=1e-12)
    up = resample(m, 40.0)
    assert up.num_frames == 41
    times = np.arange(11) * 0.1
    for j in range(2):
        ref = Slerp(times, Rotation.from_quat(m.rotations[:, j]))(np.arange(41) / 40.0)
        assert same_rotation(up.rotations[:, j], ref.as_quat(), atol=1e-9)
    np.testing.assert_allclose(up.translations[1, 0], 0.75 * m.translations[0, 0] + 0.25 * m.translations[1, 0])
    with pytest.raises(ValueError):
        resample(m, 0)


def test_rename_joints():
    m = parse_bvh(TINY)
    r = rename_joints(m, {"Spine": "Chest"})
    assert r.skeleton.names == ["Hips", "Chest"] and m.skeleton.names == ["Hips", "Spine"]
    np.testing.assert_array_equal(r.rotations_of("Chest"), m.rotations_of("Spine"))
    assert "JOINT Chest" in format_bvh(r)
    assert rename_joints(m.skeleton, str.upper).names == ["HIPS", "SPINE"]
    with pytest.raises(ValueError, match="two joints"):
        rename_joints(m, {"Spine": "Hips"})
    with pytest.raises(KeyError):
        rename_joints(m, {"Nope": "X"})


def test_model_access_and_validation():
    m = parse_bvh(TINY)
    assert m.skeleton.index("Spine") == 1 and "Spine" in m.skeleton
    with pytest.raises(KeyError, match="Nope"):
        m.skeleton.index("Nope")
    assert m.fps == 2.0 and m.duration == 1.0 and m.root_translation.shape == (3, 3)
    with pytest.raises(ValueError, match="frame_time"):
        Motion(m.skeleton, 0.0, m.rotations, m.translations)


def test_read_bvh_from_path(tmp_path):
    p = tmp_path / "t.bvh"
    p.write_text(TINY)
    m = read_bvh(p)
    assert m.num_frames == 3
    with pytest.raises(BVHParseError, match=r"t\.bvh: line 5"):
        p.write_text(TINY.replace("CHANNELS 6", "CHANNELS 9"))
        read_bvh(p)


def test_component_major_euler_helper_accepts_rows():
    a = np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]])
    out = np.empty((4, 2))
    euler_to_quat_cm(list(a), "XYZ", out)
    assert same_rotation(out.T, Rotation.from_euler("XYZ", a.T, degrees=True).as_quat())


@pytest.mark.parametrize("decimals", [0, 1, 3, 6, 9])
def test_vectorized_row_formatter_matches_python(decimals):
    from armature.bvh import rows

    rng = np.random.default_rng(4)
    v = rng.normal(0, 1, (300, 7)) * 10.0 ** rng.integers(-8, 5, (300, 7))
    v[0] = [-1e-12, 5e-7, -5e-7, 0.1234565, -0.0, 0.9999995, -2.5e-7]
    v[1] = [9.5, -9.5, 99.99999999, -1e-300, 123456.0, -0.5, 0.5]
    fast = rows.digit_rows(v, decimals)
    assert fast == rows.percent_rows(v, decimals)
    assert _compiled.format_rows(v, decimals) == fast  # the kernel used for big motions
    zero = "0" + ("." + "0" * decimals if decimals else "")
    assert fast.split(b"\n")[0].split()[0].decode() == zero  # -1e-12 prints without a sign
    assert rows.digit_rows(np.array([[1e12]]), 6) is None  # too big for exact digits
    assert rows.digit_rows(np.array([[np.nan]]), 6) is None
    assert _compiled.format_rows(np.array([[1e12]]), 6) is None


def test_big_motions_use_the_compiled_formatter_in_blocks(monkeypatch):
    from armature.bvh import rows, write

    v = np.random.default_rng(5).normal(0, 50, (50, 3))
    v[7, 1] = np.nan  # its block falls back to %-formatting
    monkeypatch.setattr(write, "_COMPILED_MIN_VALUES", 0)
    monkeypatch.setattr(write, "_COMPILED_COLD_MIN_VALUES", 0)
    monkeypatch.setattr(write, "_COMPILED_BLOCK_VALUES", 30)  # 10 rows per block
    blocks = list(write._row_blocks(v, 6))
    assert len(blocks) == 5
    assert b"".join(blocks) == rows.percent_rows(v, 6)


def test_rows_are_written_in_blocks_with_fallback(monkeypatch):
    from armature.bvh import write

    monkeypatch.setattr(write, "_BLOCK_VALUES", 4)  # 2 rows of 2 values per block
    v = np.array([[1.0, -2.0], [3.25, 4.0], [1e12, -0.5], [np.inf, 0.0], [-0.0, 7.0]])
    blocks = list(write._row_blocks(v, 6))
    assert len(blocks) == 3
    assert b"".join(blocks) == (b"1.000000 -2.000000\n3.250000 4.000000\n"
                                b"1000000000000.000000 -0.500000\ninf 0.000000\n"
                                b"0.000000 7.000000\n")
    assert list(write._row_blocks(np.zeros((3, 0)), 6)) == [b"\n\n\n"]
    assert list(write._row_blocks(np.zeros((0, 4)), 6)) == []


def test_short_orders_refuse_rotations_they_cannot_hold():
    skel = Skeleton(["a"], [-1], [[0, 0, 0]], [("Zrotation",)])
    rz = Rotation.from_euler("z", [[40]], degrees=True).as_quat().reshape(1, 1, 4)
    assert "40.000000" in format_bvh(Motion(skel, 1.0, rz, np.zeros((1, 1, 3))))
    rx = Rotation.from_euler("xz", [[10, 40]], degrees=True).as_quat().reshape(1, 1, 4)
    with pytest.raises(ValueError, match="more axes than its channels"):
        format_bvh(Motion(skel, 1.0, rx, np.zeros((1, 1, 3))))
    text = format_bvh(Motion(skel, 1.0, rx, np.zeros((1, 1, 3))), order="ZXY")
    assert same_rotation(parse_bvh(text).rotations[0, 0], rx[0, 0], atol=1e-9)
    with pytest.raises(ValueError, match="unknown joint"):
        skeleton_from_positions(["a"], [-1], [[0, 0, 0]], end_sites={"b": [0, 1, 0]})


def test_two_axis_order_beyond_90_degrees():
    # Rz(30) · Rx(150): scipy's principal ZXY decomposition puts 180° on the unlisted Y
    q = euler_to_quat(np.array([[30.0, 150.0], [-100.0, -120.0]]), "ZX")
    e = quat_to_euler(q, "ZX")
    assert same_rotation(euler_to_quat(e, "ZX"), q, atol=1e-12)
    np.testing.assert_allclose(e, [[30, 150], [-100, -120]], atol=1e-9)
