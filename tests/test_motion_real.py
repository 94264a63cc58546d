"""Conversion of the real recordings in ../shared/data/kinect (skips when absent)."""

from __future__ import annotations

import numpy as np
import pytest

from armature.bvh import forward_kinematics, read_bvh
from armature.cli import main
from armature.errors import ArmatureError
from armature.kinect import MISSING, read_recording
from armature.motion import convert_file

pytestmark = pytest.mark.shared

SEGMENTS = [("LeftShoulder", "LeftElbow"), ("LeftElbow", "LeftWrist"),
            ("RightShoulder", "RightElbow"), ("RightElbow", "RightWrist"),
            ("LeftHip", "LeftKnee"), ("LeftKnee", "LeftAnkle"), ("RightHip", "RightKnee"),
            ("RightKnee", "RightAnkle"), ("Hips", "Neck"), ("Neck", "Head"),
            ("LeftShoulder", "RightShoulder"), ("LeftHip", "RightHip")]
RECORDINGS = ["v2_csv/Ges01_wavehand.csv", "v2_csv/Ges02_balancinghands.csv",
              "v2_csv/Ges03_drawlines.csv", "v1_utkinect/joints_s01_e01.txt",
              "msr_action3d/a01_s01_e01_skeleton3D.txt", "azure_json/azure_dychair1.json"]


def _segment_error(rec, motion) -> float:
    """Mean angle (degrees) between recorded and reproduced segments, in the recording's
    own frame (no alignment: the motion keeps the recording's world frame), matching
    frames by time, over tracked joints only."""
    fk, _ = forward_kinematics(motion)
    rows = np.rint(rec.timestamps / motion.frame_time).astype(int)
    errs = []
    for a, b in SEGMENTS:
        ia, ib = rec.index(a), rec.index(b)
        ok = (rec.confidence[:, ia] != MISSING) & (rec.confidence[:, ib] != MISSING)
        want = rec.positions[ok, ib] - rec.positions[ok, ia]
        got = fk[rows[ok], motion.skeleton.index(b)] - fk[rows[ok], motion.skeleton.index(a)]
        cos = np.sum(want * got, 1) / np.linalg.norm(want, axis=1) / np.linalg.norm(got, axis=1)
        errs.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return float(np.concatenate(errs).mean())


@pytest.mark.parametrize("rel", RECORDINGS)
def test_real_recording_reproduced(shared_data, rel):
    path = shared_data / "kinect" / rel
    rec = read_recording(path)
    motion, report = convert_file(path, filter="none", units="m", origin="keep")
    assert _segment_error(rec, motion) < 0.5
    assert report["frames_out"] == motion.num_frames and report["body"] in (0, 1)
    for name in report["joints_added"]:  # helper joints: zero length or a girdle
        assert name.endswith(("Collar", "Pelvis", "Root", "Girdle")), name
    # joints keep fixed lengths: the rest offsets are the reported bone lengths
    L = np.linalg.norm(motion.skeleton.offsets, axis=1)
    for name, length in report["bone_lengths_m"].items():
        assert L[motion.skeleton.index(name)] == pytest.approx(length, abs=1e-4)
    filtered, rep = convert_file(path, units="m", origin="keep")
    assert _segment_error(rec, filtered) < 3.0 and rep["filter"]["name"] == "one-euro"


def test_all_zero_msr_fails_with_the_exact_error(shared_data, tmp_path):
    path = shared_data / "kinect/msr_action3d/a13_s09_e02_skeleton3D.txt"
    with pytest.raises(ArmatureError) as e:
        convert_file(path)
    assert str(e.value) == f"no tracked body in {path}"
    out = tmp_path / "o.bvh"
    assert main(["motion", str(path), "-o", str(out), "--report", str(tmp_path / "r.json")]) == 2
    assert list(tmp_path.iterdir()) == []


def test_cli_on_a_real_file(shared_data, tmp_path):
    path = shared_data / "kinect/v1_utkinect/joints_s01_e01.txt"
    out = tmp_path / "o.bvh"
    assert main(["motion", str(path), "-o", str(out), "--fps", "15", "--units", "m"]) == 0
    m = read_bvh(out)
    assert m.fps == pytest.approx(15.0)
    assert {"Hips", "Spine", "Neck", "Head", "LeftShoulder", "RightAnkle"} <= set(m.skeleton.names)
    pos, _ = forward_kinematics(m)
    height = np.ptp(pos[0, :, 1])
    assert 1.0 < height < 2.2  # metres
