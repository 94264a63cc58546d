"""Malformed BVH input: one-line BVHParseError naming the source, line and what was expected,
with the numpy and the compiled MOTION parser alike."""

from __future__ import annotations

import pytest

from armature.bvh import BVHParseError, parse_bvh, read_bvh
from armature.bvh import parse as bvh_parse
from armature.errors import InputFormatError
from tests.test_bvh import TINY

# TINY's lines: 1 HIERARCHY, 2 ROOT Hips, 3 {, 4 OFFSET, 5 CHANNELS 6, 6 JOINT Spine, 7 {,
# 8 OFFSET, 9 CHANNELS 3, 10 End Site, 11 {, 12 OFFSET, 13 }, 14 }, 15 }, 16 MOTION,
# 17 Frames, 18 Frame Time, 19-21 data rows.
CASES = {
    "missing opening brace": (
        TINY.replace("JOINT Spine\n  {\n", "JOINT Spine\n"),
        7, r"expected '\{' after JOINT Spine, found 'OFFSET'"),
    "missing closing brace": (
        TINY.replace("  }\n}\nMOTION", "  }\n\n\nMOTION"),
        17, r"expected '\}' closing ROOT Hips \(opened at line 2\) before MOTION"),
    "unmatched closing brace": (
        TINY.replace("}\nMOTION", "}\n}\nMOTION"),
        16, r"found '\}' with no open ROOT, JOINT or End Site"),
    "too few values": (
        TINY.replace("1 2 3 0 0 0 0 90 0", "1 2 3 0 0 0 0 90"),
        20, r"expected 9 values in frame 2 \(one per channel\), found 8"),
    "too many values": (
        TINY.replace("1 2 3 90 0 0 0 90 0", "1 2 3 90 0 0 0 90 0 4"),
        21, r"expected 9 values in frame 3 \(one per channel\), found 10"),
    "non-numeric value": (
        TINY.replace("1 2 3 0 0 0 0 90 0", "1 2 3 0 0 abc 0 90 0"),
        20, r"expected a number, found 'abc' \(value 6 of frame 2\)"),
    "nan value": (
        TINY.replace("1 2 3 0 0 0 0 90 0", "1 2 3 0 0 0 nan 90 0"),
        20, r"expected a number, found 'nan' \(value 7 of frame 2\)"),
    "underscore in a number": (
        TINY.replace("1 2 3 0 0 0 0 90 0", "1 2 3 0 0 0 0 9_0 0"),
        20, r"expected a number, found '9_0' \(value 8 of frame 2\)"),
    "infinity": (
        TINY.replace("1 2 3 0 0 0 0 90 0", "1 2 3 0 0 0 0 infinity 0"),
        20, r"expected a number, found 'infinity' \(value 8 of frame 2\)"),
    "underscore in an offset": (
        TINY.replace("OFFSET 0 1 0", "OFFSET 0 1_0 0"),
        8, r"expected a number after OFFSET, found '1_0'"),
    "underscore in frames": (
        TINY.replace("Frames: 3", "Frames: 1_0"),
        17, r"expected a frame count after 'Frames:', found '1_0'"),
    "glued numbers": (
        TINY.replace("1 2 3 0 0 0 0 90 0", "1 2 3 0 0 0 0 90-1"),
        20, r"expected a number, found '90-1'"),
    "unknown channel": (
        TINY.replace("CHANNELS 3 Zrotation Xrotation", "CHANNELS 3 Zrotation Xrot"),
        9, r"unknown channel 'Xrot': CHANNELS 3 expects 3 names among Xposition"),
    "channel count short": (
        TINY.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 4 Zrotation Xrotation Yrotation"),
        10, r"unknown channel 'End': CHANNELS 4 expects 4 names"),
    "channel count too big": (
        TINY.replace("CHANNELS 6", "CHANNELS 7"),
        5, r"expected a channel count from 0 to 6 after CHANNELS, found '7'"),
    "channel twice": (
        TINY.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Xrotation Zrotation"),
        9, r"channel Zrotation listed twice in JOINT Spine"),
    "non-numeric offset": (
        TINY.replace("OFFSET 0 1 0", "OFFSET 0 one 0"),
        8, r"expected a number after OFFSET, found 'one'"),
    "missing offset": (
        TINY.replace("    OFFSET 0 1 0\n", ""),
        13, r"expected OFFSET in JOINT Spine before '\}'"),
    "missing end site offset": (
        TINY.replace("      OFFSET 0 2 0\n", ""),
        12, r"expected OFFSET in the End Site of Spine before '\}'"),
    "no hierarchy keyword": (
        TINY.replace("HIERARCHY\n", "HIERARCH\n"),
        1, r"expected HIERARCHY, found 'HIERARCH'"),
    "joint without name": (
        TINY.replace("JOINT Spine", "JOINT"),
        6, r"expected a joint name after JOINT"),
    "duplicate joint name": (
        TINY.replace("JOINT Spine", "JOINT Hips"),
        6, r"duplicate joint name 'Hips' \(first at line 2\)"),
    "stray word": (
        TINY.replace("    OFFSET 0 1 0\n", "    OFFSET 0 1 0\n    SCALE 2\n"),
        9, r"expected JOINT, End Site, OFFSET, CHANNELS or '\}' in JOINT Spine, found 'SCALE'"),
    "no motion section": (
        TINY.split("MOTION")[0],
        15, r"expected MOTION after the hierarchy"),
    "bad frame count": (
        TINY.replace("Frames: 3", "Frames: three"),
        17, r"expected a frame count after 'Frames:', found 'three'"),
    "missing frame time": (
        TINY.replace("Frame Time: 0.5\n", ""),
        18, r"expected 'Frame Time: seconds', found '1 2 3 90 0 0 0 0 0'"),
    "zero frame time": (
        TINY.replace("Frame Time: 0.5", "Frame Time: 0"),
        18, r"expected a positive number of seconds after 'Frame Time:', found '0'"),
    "empty file": ("", 1, r"expected HIERARCHY, the file is empty"),
}


@pytest.fixture(params=["numpy", "compiled"])
def parser_path(request, monkeypatch):
    if request.param == "compiled":
        monkeypatch.setattr(bvh_parse, "_FAST_MIN_BYTES", 0)
        monkeypatch.setattr(bvh_parse, "_FAST_MIN_JOINT_FRAMES", 0)
    return request.param


@pytest.mark.parametrize("case", sorted(CASES))
def test_malformed_input_names_line_and_expectation(case, parser_path):
    text, line, pattern = CASES[case]
    with pytest.raises(BVHParseError, match=rf"^bad\.bvh: line {line}: {pattern}") as info:
        parse_bvh(text, source="bad.bvh")
    assert "\n" not in str(info.value)
    assert isinstance(info.value, InputFormatError)


def test_error_far_into_a_large_block_is_located(monkeypatch):
    rows = ["1 2 3 0 0 0 0 0 0"] * 3000
    rows[2500] = "1 2 3 0 0 0 0 x 0"
    text = TINY.split("MOTION")[0] + "MOTION\nFrames: 3000\nFrame Time: 0.1\n" + "\n".join(rows) + "\n"
    for threshold in (1 << 40, 0):
        monkeypatch.setattr(bvh_parse, "_FAST_MIN_BYTES", threshold)
        with pytest.raises(BVHParseError, match=r"line 2519: expected a number, found 'x' \(value 8 of frame 2501\)"):
            parse_bvh(text, source="big.bvh")
    # the chunked search for the failing line
    first = bvh_parse._first_unparsable_line(("1 2\n" * 10 + "1 y\n").encode(), chunk=8)
    assert 8 <= first <= 10


def test_read_bvh_names_the_file(tmp_path):
    p = tmp_path / "walk.bvh"
    p.write_bytes(CASES["unknown channel"][0].encode())
    with pytest.raises(BVHParseError, match=r"walk\.bvh: line 9: unknown channel"):
        read_bvh(p)


def test_frame_limits(monkeypatch):
    from armature.errors import LimitExceededError

    with pytest.raises(LimitExceededError, match=r"t\.bvh: 3 frames, more than the limit of 2"):
        parse_bvh(TINY, source="t.bvh", max_frames=2)
    assert parse_bvh(TINY, max_frames=3).num_frames == 3
    # a lying Frames count does not size any buffer beyond what the data can hold
    monkeypatch.setattr(bvh_parse, "_FAST_MIN_BYTES", 0)
    with pytest.warns(UserWarning, match="Frames: 999999999999 but there are 3"):
        assert parse_bvh(TINY.replace("Frames: 3", "Frames: 999999999999")).num_frames == 3
    empty = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\n}\nMOTION\nFrames: 999999999999\nFrame Time: 1\n"
    with pytest.raises(LimitExceededError, match="without channels"):
        parse_bvh(empty)
    assert parse_bvh(empty.replace("999999999999", "4")).num_frames == 4
