"""Readers of Kinect-family recordings: layouts, axes, units, detection, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armature.errors import InputFormatError, UnsupportedFormatError
from armature.kinect import FORMATS, INFERRED, MISSING, TRACKED, read_recording
from armature.kinect.joints import KINECT_V2
from armature.kinect.writers import format_recording

from .test_motion_synthetic import truth_recording


def _v2_line(t, joints, state=2):
    return f"{t}," + ",".join(f"{x},{y},{z},{state}" for x, y, z in joints) + ",\n"


def test_kinect_v2_csv_layout_states_and_timestamps(tmp_path):
    j = np.arange(75, dtype=float).reshape(25, 3) / 100.0
    lines = [_v2_line(1000000 + k * 333333, j + k) for k in range(3)]
    lines[1] = lines[1].replace(",2,", ",1,", 1)  # SpineBase inferred in frame 1
    p = tmp_path / "a.csv"
    p.write_text("".join(lines))
    rec = read_recording(p)
    assert rec.format == "kinect-v2-csv" and rec.positions.shape == (3, 25, 3)
    assert rec.joint_names[0] == "Hips" and rec.joint_names[20] == "Chest"
    assert rec.joint_names[KINECT_V2.index("HandTipLeft")] == "LeftHandTip"
    assert rec.parents[rec.index("Neck")] == rec.index("Chest")
    assert np.allclose(rec.positions[2], j + 2)
    assert np.allclose(rec.timestamps, [0, 0.0333333, 0.0666666])
    assert rec.confidence[1, 0] == INFERRED and rec.confidence[0, 0] == TRACKED


def test_kinect_v2_two_bodies_in_one_frame(tmp_path):
    j = np.zeros((25, 3)) + 0.5
    p = tmp_path / "two.csv"
    p.write_text(_v2_line(0, j) + _v2_line(0, j + 1) + _v2_line(333333, j))
    rec = read_recording(p)
    assert list(rec.body_ids) == [0, 1, 0] and list(rec.frame_index) == [0, 0, 1]
    assert rec.body_frame_counts() == {0: 2, 1: 1}
    one = rec.select_body(1)
    assert one.num_rows == 2 and np.isnan(one.positions[1]).all()


def test_azure_axes_units_and_hierarchy(tmp_path):
    names = ["PELVIS", "SPINE_NAVEL", "HIP_LEFT"]
    doc = {"joint_names": names, "bone_list": [["SPINE_NAVEL", "PELVIS"], ["PELVIS", "HIP_LEFT"]],
           "frames": [
               {"frame_id": 0, "timestamp_usec": 5000, "num_bodies": 1, "bodies": [
                   {"body_id": 3, "joint_positions": [[10, -900, 2000], [10, -1100, 2000],
                                                      [100, -850, 2010]]}]},
               {"frame_id": 1, "timestamp_usec": 38333, "num_bodies": 0, "bodies": []}]}
    p = tmp_path / "take.json"
    p.write_text(json.dumps(doc))
    rec = read_recording(p)
    assert rec.format == "azure-json" and rec.joint_names == ["Hips", "Spine", "LeftHip"]
    # mm -> m; +Y down -> +Y up by a half turn about X (z flips too: no mirror)
    assert np.allclose(rec.positions[0, 0], [0.01, 0.9, -2.0])
    assert rec.positions[0, 1, 1] > rec.positions[0, 0, 1]  # spine above the pelvis
    assert list(rec.parents) == [-1, 0, 0]  # bone_list pairs are not (parent, child)
    assert list(rec.body_ids) == [3, -1] and np.isnan(rec.positions[1]).all()
    assert np.allclose(rec.timestamps, [0, 0.033333])


def test_msr_sides_follow_the_geometry(tmp_path):
    truth, _ = truth_recording("v1", F=10)
    text = format_recording(truth, "msr-action3d")
    p = tmp_path / "a01_skeleton3D.txt"
    p.write_text(text)
    rec = read_recording(p)
    lw = rec.index("LeftWrist")
    assert np.allclose(rec.positions[:, lw], truth.positions[:, truth.index("LeftWrist")], atol=1e-5)
    # mirrored subject: the A joints are now on the right side of the body
    mirrored = np.array([[float(v) for v in ln.split()] for ln in text.splitlines()])
    mirrored[:, 0] *= -1
    p.write_text("".join(" ".join(f"{v:.6f}" for v in row) + "\n" for row in mirrored))
    rec = read_recording(p)
    assert rec.source_joint_names[rec.index("RightWrist")] == "WristA"
    assert rec.nominal_fps == 15.0


def test_ntu_bodies_and_empty_frames(tmp_path):
    truth, _ = truth_recording("v2", F=3)
    text = format_recording(truth, "ntu-skeleton").splitlines(keepends=True)
    # insert an empty frame and give frame 0 a second body
    body = text[2:2 + 27]
    text = [text[0].replace("3", "4")] + ["2\n"] + body + \
        [ln.replace("0 0 0 0 0 0 0 0 2", "0 0 0 0 0 0 0 0 2", 1) for ln in body] + \
        ["0\n"] + text[2 + 27:]
    text[2 + 27] = "72057594037931101 0 0 0 0 0 0 0 0 2\n"
    p = tmp_path / "S001C001P001R001A001.skeleton"
    p.write_text("".join(text))
    rec = read_recording(p)
    assert rec.format == "ntu-skeleton"
    assert list(rec.body_ids) == [0, 72057594037931101, -1, 0, 0]
    assert list(rec.frame_index) == [0, 0, 1, 2, 3]


def test_generic_csv_words_missing_values_and_units(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("# units: cm\n# up: +z\n# fps: 10\n"
                 "frame,joint,parent,x,y,z,confidence\n"
                 "0,Hips,,0,0,100,tracked\n0,Spine,Hips,0,0,120,inferred\n"
                 "1,Hips,,0,0,101,1\n1,Spine,Hips,,,,0\n")
    rec = read_recording(p)
    assert rec.format == "generic-csv"
    assert np.allclose(rec.positions[0, 1], [0, 1.2, 0])  # +z up, cm -> +y up, m
    assert rec.confidence[0, 1] == INFERRED and rec.confidence[1, 1] == MISSING
    assert np.allclose(rec.timestamps, [0, 0.1])
    assert list(rec.parents) == [-1, 0]


def test_generic_json_with_unknown_names_needs_parents(tmp_path):
    doc = {"fps": 30, "units": "m", "joints": [{"name": "root"}, {"name": "tip"}],
           "frames": [{"positions": [[0, 0, 0], [0, 1, 0]]}]}
    p = tmp_path / "g.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputFormatError, match="hierarchy unknown"):
        read_recording(p)
    doc["joints"][1]["parent"] = "root"
    p.write_text(json.dumps(doc))
    rec = read_recording(p)
    assert rec.format == "generic-json" and list(rec.parents) == [-1, 0]


@pytest.mark.parametrize("fmt", FORMATS)
def test_detected_from_content_not_extension(tmp_path, fmt):
    truth, _ = truth_recording("azure" if fmt == "azure-json" else "v1" if fmt in (
        "kinect-v1-text", "msr-action3d", "msrc-12") else "v2", F=4)
    p = tmp_path / "misleading.csv"
    p.write_text(format_recording(truth, fmt))
    assert read_recording(p).format == fmt


def test_format_can_be_forced_and_wrong_force_is_an_error(tmp_path):
    truth, _ = truth_recording("v2", F=4)
    p = tmp_path / "t.txt"
    p.write_text(format_recording(truth, "kinect-v2-csv"))
    assert read_recording(p, format="kinect-v2-csv").num_rows == 4
    with pytest.raises(InputFormatError, match="line 1"):
        read_recording(p, format="kinect-v1-text")
    with pytest.raises(UnsupportedFormatError, match="unknown recording format"):
        read_recording(p, format="bvh")


def test_malformed_lines_are_named(tmp_path):
    truth, _ = truth_recording("v2", F=5)
    lines = format_recording(truth, "kinect-v2-csv").splitlines(keepends=True)
    lines[3] = lines[3].replace(",2,", ",abc,", 1)
    p = tmp_path / "bad.csv"
    p.write_text("".join(lines))
    with pytest.raises(InputFormatError, match=r"bad\.csv: line 4: value \d+ is not a number"):
        read_recording(p)
    lines = format_recording(truth, "kinect-v1-text").splitlines(keepends=True)
    lines[2] = " ".join(lines[2].split()[:30]) + "\n"
    p.write_text("".join(lines))
    with pytest.raises(InputFormatError, match="line 3: expected 61 values, got 30"):
        read_recording(p, format="kinect-v1-text")
    p.write_text("0.1 0.2 0.3 1\n" * 30)
    with pytest.raises(InputFormatError, match="not a whole number of 20-joint frames"):
        read_recording(p)


def test_unrecognised_content(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("hello, world\n")
    with pytest.raises(UnsupportedFormatError, match="not a recognised recording"):
        read_recording(p)
    p.write_bytes(b"\x00\xff\xfe binary")
    with pytest.raises(UnsupportedFormatError):
        read_recording(p)
    p.write_text("{not json")
    with pytest.raises(InputFormatError, match="invalid JSON"):
        read_recording(p)


@pytest.mark.shared
def test_real_recordings(shared_data):
    k = shared_data / "kinect"
    expect = {"v2_csv/Ges01_wavehand.csv": ("kinect-v2-csv", 154, 25),
              "v1_utkinect/joints_s01_e01.txt": ("kinect-v1-text", 545, 20),
              "msr_action3d/a01_s01_e01_skeleton3D.txt": ("msr-action3d", 54, 20),
              "azure_json/azure_dychair1.json": ("azure-json", 1000, 32)}
    for rel, (fmt, frames, joints) in expect.items():
        rec = read_recording(k / rel)
        assert (rec.format, rec.num_rows, rec.num_joints) == (fmt, frames, joints), rel
        head, hips = rec.positions[:, rec.index("Head")], rec.positions[:, rec.index("Hips")]
        assert np.nanmedian(head[:, 1] - hips[:, 1]) > 0.3, rel  # Y up, metres
    zero = read_recording(k / "msr_action3d/a13_s09_e02_skeleton3D.txt")
    assert (zero.confidence == MISSING).all() and zero.body_frame_counts() == {}


def test_recording_does_not_modify_the_callers_arrays():
    from armature.kinect import Recording

    pos = np.ones((2, 1, 3))
    conf = np.array([[TRACKED], [MISSING]], dtype=np.uint8)
    rec = Recording(pos, conf, [0, 1], ["Hips"], [-1], [0, 0], [0, 1])
    assert np.isnan(rec.positions[1]).all() and np.all(pos == 1.0)
    pos[0] = np.nan
    assert Recording(pos, np.full((2, 1), TRACKED), [0, 1], ["Hips"], [-1], [0, 0],
                     [0, 1]).confidence[0, 0] == MISSING
