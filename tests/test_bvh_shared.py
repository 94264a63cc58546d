"""armature.bvh on the real files in ../shared/data/bvh (skipped when the folder is absent):
golden round trips, an independent FK reference, and each file's known peculiarity."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from armature.bvh import (
    BVHWarning,
    bone_lengths,
    channel_values,
    end_site_positions,
    format_bvh,
    forward_kinematics,
    motion_euler,
    parse_bvh,
    read_bvh,
    rest_positions,
    write_bvh,
)
from armature.shared_data import shared_data_dir
from tests.test_bvh import raw_values, reference_fk

_DATA = shared_data_dir()
FILES = sorted(str(p.relative_to(_DATA / "bvh")) for p in (_DATA / "bvh").rglob("*.bvh")) if _DATA else []


def _read(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BVHWarning)
        return read_bvh(path)


def _height(motion) -> float:
    return float(np.ptp(rest_positions(motion.skeleton), axis=0).max())


@pytest.mark.parametrize("rel", FILES or ["(none)"])
def test_golden_round_trip(shared_data, rel, tmp_path):
    path = shared_data / "bvh" / rel
    m = _read(path)
    pos, rot = forward_kinematics(m)
    assert np.isfinite(pos).all() and pos.shape == (m.num_frames, m.skeleton.num_joints, 3)
    out = tmp_path / "rt.bvh"
    write_bvh(m, out)
    m2 = read_bvh(out)  # no warning: the written Frames count is right
    pos2, _ = forward_kinematics(m2)
    tol = 1e-6 * _height(m)
    assert m2.skeleton.names == m.skeleton.names
    assert m2.skeleton.channels == m.skeleton.channels
    assert m2.num_frames == m.num_frames and m2.frame_time == m.frame_time
    assert np.abs(pos2 - pos).max() <= tol
    assert np.abs(channel_values(m2) - channel_values(m)).max() <= 1e-6
    # the file's own numbers survive: channels as read equal the raw text's
    text = path.read_bytes().decode("latin-1")
    np.testing.assert_allclose(channel_values(m), raw_values(text), rtol=0, atol=1e-9)
    # writing is deterministic: a second round gives the same bytes
    out2 = tmp_path / "rt2.bvh"
    write_bvh(m2, out2)
    assert out2.read_bytes() == out.read_bytes()


@pytest.mark.parametrize("rel", FILES or ["(none)"])
def test_fk_matches_independent_reference(shared_data, rel):
    path = shared_data / "bvh" / rel
    m = _read(path)
    ref = reference_fk(m.skeleton, raw_values(path.read_bytes().decode("latin-1")))
    assert np.abs(forward_kinematics(m)[0] - ref).max() <= 1e-9 * max(_height(m), 1.0)


@pytest.mark.parametrize("rel", FILES or ["(none)"])
def test_round_trip_in_another_order(shared_data, rel):
    m = _read(shared_data / "bvh" / rel)
    m2 = parse_bvh(format_bvh(m, order="XZY"))
    assert {m2.skeleton.rotation_order(j) for j in range(m2.skeleton.num_joints)} <= {"XZY", None}
    assert np.abs(forward_kinematics(m2)[0] - forward_kinematics(m)[0]).max() <= 1e-6 * _height(m)
    # re-derived angles are continuous: wherever the rotation itself moves little (and is
    # away from gimbal lock) the angles move little too -- no ±360° wraps, no flips
    if m2.num_frames > 1:
        e = motion_euler(m2)
        q = m2.rotations
        dots = np.abs(np.sum(q[1:] * q[:-1], axis=-1)).clip(0, 1)
        turn = np.degrees(2 * np.arccos(dots))  # (F-1, J) rotation change per frame
        calm = (turn < 5) & (np.abs(e[1:, :, 1]) < 75) & (np.abs(e[:-1, :, 1]) < 75)
        steps = np.abs(np.diff(e, axis=0)).max(axis=-1)
        assert steps[calm].max() < 20


def test_boxing_toes_frame_count_warning(shared_data):
    path = shared_data / "bvh/other/assimp_Boxing_Toes.bvh"
    with pytest.warns(BVHWarning, match=r"assimp_Boxing_Toes\.bvh: the header says Frames: 3069 but there are 3070 data rows"):
        m = read_bvh(path)
    assert m.num_frames == 3070 and m.skeleton.num_joints == 21 and m.fps == pytest.approx(100)


def test_cmu_131_01_mixed_rotation_orders(shared_data):
    m = _read(shared_data / "bvh/cmu/cmu_131_01_start_walk_stop_3dsmax.bvh")
    orders = {m.skeleton.rotation_order(j) for j in range(m.skeleton.num_joints)}
    assert len(orders - {None}) >= 2, orders
    assert {"LeftHip", "LeftKnee", "LeftCollar", "LeftShoulder", "LeftElbow"} <= set(m.skeleton.names)
    # angles beyond ±180° in the file come back unchanged
    assert np.abs(channel_values(parse_bvh(format_bvh(m))) - channel_values(m)).max() <= 5e-7


def test_cmu_02_01(shared_data):
    m = _read(shared_data / "bvh/cmu/cmu_02_01_walk_mb.bvh")
    assert m.skeleton.num_joints == 31 and m.fps == pytest.approx(120, rel=1e-3)
    assert {m.skeleton.rotation_order(j) for j in range(31)} == {"ZYX"}
    lengths = bone_lengths(m.skeleton)
    assert (lengths[1:] == 0).sum() >= 2  # several zero-length bones
    assert {"LeftUpLeg", "LeftArm", "LeftForeArm"} <= set(m.skeleton.names)


def test_makehuman_tpose(shared_data):
    m = _read(shared_data / "bvh/makehuman/tpose.bvh")
    skel = m.skeleton
    assert skel.num_joints == 173 and m.num_frames == 1
    with_pos = [j for j in range(173) if skel.has_position(j) and skel.parents[j] >= 0]
    assert len(with_pos) > 100  # position channels on non-root joints replace the OFFSET
    j = skel.index("upperleg01.R")
    first = sum(len(c) for c in skel.channels[:j])
    raw = raw_values((shared_data / "bvh/makehuman/tpose.bvh").read_text())
    assert skel.channels[j][:3] == ("Xposition", "Yposition", "Zposition")
    np.testing.assert_array_equal(m.translations[0, j], raw[0, first : first + 3])
    lengths = bone_lengths(m)[0]
    assert (lengths[1:] == 0).sum() >= 10  # zero-length bones (from the position channels)
    assert (bone_lengths(skel)[with_pos] != lengths[with_pos]).any()
    pos, _ = forward_kinematics(m)
    assert np.isfinite(pos).all()
    assert len(end_site_positions(m)) == len(skel.end_sites) > 0


def test_makehuman_walk1_is_z_up(shared_data):
    m = _read(shared_data / "bvh/makehuman/walk1.bvh")
    assert m.skeleton.num_joints == 75 and m.num_frames == 14
    extent = np.ptp(rest_positions(m.skeleton), axis=0)
    assert extent.argmax() == 2, extent  # tallest along Z
