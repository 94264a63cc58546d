"""MSRC-12 and KERAAL readers (issue 14), and content detection among every format's
neighbours: each format's file is recognised as itself, and a neighbour's near miss is
not taken for it."""

from __future__ import annotations

import numpy as np
import pytest

from armature.errors import InputFormatError, UnsupportedFormatError
from armature.kinect import MISSING, TRACKED, detect_format, read_recording
from armature.kinect.joints import KINECT_V1, KINECT_V2
from armature.kinect.writers import format_recording

from .test_motion_synthetic import truth_recording


def _msrc_line(t_us: int, joints: np.ndarray) -> str:
    return f"{t_us} " + " ".join(f"{x:.6f} {y:.6f} {z:.6f} 1.000000" for x, y, z in joints) + "\n"


def _keraal_line(joints: np.ndarray, quats: np.ndarray) -> str:
    vals = np.concatenate([joints, quats], axis=1).ravel()
    return " ".join(f"{v:.6f}" for v in vals) + " \r\n"


def test_msrc12_layout_leading_zero_rows_and_microseconds(tmp_path):
    rng = np.random.default_rng(0)
    j = rng.uniform(-0.8, 0.8, (20, 3)) + [0, 0, 2.5]
    lines = [_msrc_line(1000 + 33000 * k, np.zeros((20, 3))) for k in range(3)]
    lines += [_msrc_line(1000 + 33000 * k, j + 0.01 * k) for k in range(3, 8)]
    p = tmp_path / "P1_1_1_p01.csv"
    p.write_text("".join(lines))
    rec = read_recording(p)
    assert rec.format == "msrc-12" and rec.positions.shape == (8, 20, 3)
    assert rec.joint_names[0] == "Hips" and rec.source_joint_names == KINECT_V1
    assert rec.joint_names[KINECT_V1.index("ShoulderCenter")] == "Neck"
    # the leading all-zero rows are frames without a body, not a body at the origin
    assert list(rec.body_ids) == [-1, -1, -1, 0, 0, 0, 0, 0]
    assert (rec.confidence[:3] == MISSING).all() and (rec.confidence[3:] == TRACKED).all()
    assert np.allclose(rec.positions[4], j + 0.04, atol=1e-6)
    assert np.allclose(rec.timestamps, np.arange(8) * 0.033)  # microseconds -> seconds
    assert rec.nominal_fps == 30.0 and rec.body_frame_counts() == {0: 5}


def test_msrc12_errors_name_the_line(tmp_path):
    j = np.ones((20, 3))
    p = tmp_path / "bad.csv"
    lines = [_msrc_line(33000 * k, j) for k in range(5)]
    lines[2] = lines[2].replace("1.000000 1.000000", "1.000000", 1)
    p.write_text("".join(lines))
    with pytest.raises(InputFormatError, match=r"bad\.csv: line 3: expected 81 values, got 80"):
        read_recording(p, format="msrc-12")
    lines = [_msrc_line(33000 * k, j) for k in range(5)]
    lines[3] = lines[3].replace("1.000000", "inf", 1)
    p.write_text("".join(lines))
    with pytest.raises(InputFormatError, match=r"line 4: frame 3: value 2 \(inf\) is not a finite"):
        read_recording(p)
    lines = [_msrc_line(33000 * k, j) for k in (0, 1, 1, 2)]
    p.write_text("".join(lines))
    with pytest.raises(InputFormatError, match="line 3: timestamps do not increase"):
        read_recording(p)


def test_keraal_layout_crlf_trailing_space_and_unused_quaternions(tmp_path):
    rng = np.random.default_rng(1)
    j = rng.uniform(-0.8, 0.8, (25, 3)) + [0.9, 0, 3.0]
    q = np.zeros((25, 4))
    q[:, 3] = 1.0
    q[[3, 15, 19, 21, 22, 23, 24]] = 0.0  # leaf joints carry 0 0 0 0, as in the dataset
    p = tmp_path / "G3-Kinect-RTK-P1T1-Unknown-C-0.txt"
    p.write_bytes("".join(_keraal_line(j + 0.002 * k, q) for k in range(6)).encode())
    rec = read_recording(p)
    assert rec.format == "keraal" and rec.positions.shape == (6, 25, 3)
    assert rec.source_joint_names == KINECT_V2 and rec.joint_names[20] == "Chest"
    assert np.allclose(rec.positions[5], j + 0.01, atol=1e-6)
    assert np.allclose(rec.timestamps, np.arange(6) / 30.0) and rec.nominal_fps == 30.0
    assert (rec.confidence == TRACKED).all() and list(rec.body_ids) == [0] * 6


def test_keraal_errors(tmp_path):
    q = np.tile([0.0, 0.0, 0.0, 1.0], (25, 1))
    lines = [_keraal_line(np.ones((25, 3)), q) for _ in range(4)]
    lines[1] = " ".join(lines[1].split()[:170]) + " \r\n"
    p = tmp_path / "k.txt"
    p.write_text("".join(lines), newline="")
    with pytest.raises(InputFormatError, match=r"k\.txt: line 2: expected 175 values, got 170"):
        read_recording(p, format="keraal")
    lines = [_keraal_line(np.ones((25, 3)), q) for _ in range(4)]
    lines[2] = lines[2].replace("1.000000", "1e300", 1)
    p.write_text("".join(lines), newline="")
    with pytest.raises(InputFormatError, match=r"line 3: frame 2: value 1 \(1e\+300\)"):
        read_recording(p)


def _table(width: int, rows: int = 3, sep: str = " ", end: str = "\n") -> str:
    rng = np.random.default_rng(width)
    return "".join(sep.join(f"{v:.6f}" for v in rng.uniform(0.1, 1, width)) + end
                   for _ in range(rows))


# (text, expected) for every whitespace/comma table layout and its near neighbours
NEIGHBOURS = [
    (_table(61), "kinect-v1-text"), (_table(81), "msrc-12"), (_table(175), "keraal"),
    (_table(4, rows=40), "msr-action3d"), (_table(101, sep=",", end=",\n"), "kinect-v2-csv"),
    (_table(175, end=" \r\n"), "keraal"),  # KERAAL's own line ends
    # one value short or long: no layout has that width
    (_table(80), None), (_table(82), None), (_table(174), None), (_table(176), None),
    (_table(60), None), (_table(62), None), (_table(5), None),
    # commas where the format has spaces (and the reverse)
    (_table(81, sep=","), None), (_table(175, sep=","), None), (_table(101), None),
    # a table whose first lines (those detection reads) do not all have one width
    (_table(81, rows=1) + _table(61, rows=1) + _table(81, rows=1), None), (_table(175, rows=1) + _table(81, rows=2), None),
]


@pytest.mark.parametrize("text,fmt", NEIGHBOURS,
                         ids=[f"{i}-{f}" for i, (_, f) in enumerate(NEIGHBOURS)])
def test_detection_tells_every_table_from_its_neighbours(text, fmt):
    assert detect_format(text) == fmt


@pytest.mark.parametrize("fmt", ["msrc-12", "keraal", "kinect-v1-text", "kinect-v2-csv",
                                 "msr-action3d", "ntu-skeleton"])
def test_written_files_are_detected_and_a_neighbours_force_fails(tmp_path, fmt):
    truth, _ = truth_recording("v1" if fmt in ("msrc-12", "kinect-v1-text", "msr-action3d")
                               else "v2", F=5)
    p = tmp_path / "take.dat"
    p.write_text(format_recording(truth, fmt), newline="")
    assert read_recording(p).format == fmt
    wrong = {"msrc-12": "keraal", "keraal": "msrc-12", "kinect-v1-text": "msrc-12",
             "kinect-v2-csv": "msrc-12", "msr-action3d": "keraal", "ntu-skeleton": "msrc-12"}[fmt]
    with pytest.raises(InputFormatError, match="line"):
        read_recording(p, format=wrong)


def test_a_bare_header_line_is_no_format(tmp_path):
    p = tmp_path / "h.csv"
    p.write_text("timestamp x0 y0 z0 w0\n" + _table(81))
    with pytest.raises(UnsupportedFormatError, match="not a recognised recording"):
        read_recording(p)


@pytest.mark.shared
def test_the_real_msrc12_and_keraal_takes(shared_data):
    k = shared_data / "dev" / "kinect"
    m = read_recording(k / "msrc12" / "P1_1_1_p22.csv")
    assert (m.format, m.num_rows, m.num_joints) == ("msrc-12", 943, 20)
    assert list(m.body_ids[:26]) == [-1] * 26 and m.body_frame_counts() == {0: 917}
    assert np.median(np.diff(m.timestamps)) == pytest.approx(0.033026, abs=1e-6)
    kr = read_recording(k / "keraal" / "G3-Kinect-RTK-P1T1-Unknown-C-0.txt")
    assert (kr.format, kr.num_rows, kr.num_joints) == ("keraal", 193, 25)
    for rec in (m, kr):  # Y up, metres; the subject's left has the smaller x (facing the sensor)
        head, hips = rec.positions[:, rec.index("Head")], rec.positions[:, rec.index("Hips")]
        assert np.nanmedian(head[:, 1] - hips[:, 1]) > 0.3
        ls, rs = rec.index("LeftShoulder"), rec.index("RightShoulder")
        assert np.nanmedian(rec.positions[:, ls, 0] - rec.positions[:, rs, 0]) < 0
