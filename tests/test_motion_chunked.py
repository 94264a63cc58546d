"""A long Azure Kinect JSON take converted a block of frames at a time
(armature.motion.chunked) gives the whole-take pipeline's BVH and report: generated takes
cut into many chunks and blocks (small chunk_bytes / block_frames / margin), with two
bodies, dropped frames, tracking gaps, resampling; files the block reader cannot take
exactly fall back to the whole take, and a malformed file gives the same one-line error.
(Its memory is measured by bench/motion.py, not here.)"""

from __future__ import annotations

import json

import numpy as np
import pytest

from armature.kinect import INFERRED, MISSING, TRACKED, Recording
from armature.kinect import stream as kstream
from armature.kinect.writers import format_recording
from armature.motion import chunked, convert_file_to_bvh
from armature.motion.chunked import convert_azure_chunked
from tests.test_bad_input_cli import run_cli
from tests.test_motion_synthetic import truth_recording

# small pieces, so that a take of a few hundred frames crosses many of each; a margin
# too short for some seams, so that blocks are solved again with longer ones
SMALL = {"chunk_bytes": 30_000, "block_frames": 97, "margin_s": 0.5}


def _take(F: int = 700, seed: int = 0, two_bodies: bool = False, fps_file: float = 30.0,
          drop: bool = True) -> Recording:
    """A synthetic Azure take with sensor noise, dropped frames, untracked joints (short
    and long gaps), inferred joints and, optionally, a second person tracked part time."""
    rng = np.random.default_rng(seed)
    truth, _ = truth_recording("azure", F=F, seed=seed, speed=0.5)
    pos = truth.positions + rng.normal(0.0, 0.004, truth.positions.shape)
    conf = np.full(pos.shape[:2], TRACKED, dtype=np.uint8)
    J = pos.shape[1]
    for _ in range(F // 20):  # gaps of 1 to 40 frames (longer than max_gap: held)
        j, f0 = int(rng.integers(1, J)), int(rng.integers(0, F))
        conf[f0:f0 + int(rng.integers(1, 40)), j] = MISSING
    conf[rng.random(conf.shape) < 0.03] = INFERRED
    conf[: F // 10, J - 1] = MISSING  # a joint first seen late: held back to the start
    keep = np.ones(F, dtype=bool)
    if drop:
        keep[rng.integers(5, F - 5, F // 15)] = False  # frames the sensor dropped
    frames = np.flatnonzero(keep)
    t = frames / fps_file
    rows = [(pos[f], conf[f], t[i], 1, i) for i, f in enumerate(frames)]
    if two_bodies:
        other = pos[::-1] + np.array([1.2, 0.0, 0.4])
        rows += [(other[f], conf[f], t[i], 7, i) for i, f in enumerate(frames)
                 if 100 <= i < 100 + len(frames) // 3]
        rows.sort(key=lambda r: (r[4], r[3]))
    p, c, tt, b, fi = (np.array([r[k] for r in rows]) for k in range(5))
    return Recording(p, c, tt, truth.joint_names, truth.parents, b, fi, "azure-json", "", 30.0)


def _write(tmp_path, rec: Recording, name: str = "take.json") -> str:
    path = tmp_path / name
    path.write_text(format_recording(rec, "azure-json"))
    return str(path)


def _values(path) -> tuple[str, np.ndarray]:
    head, motion = open(path).read().split("MOTION\n")
    lines = motion.splitlines()
    return head + "\n".join(lines[:2]), np.array([ln.split() for ln in lines[2:]], dtype=float)


def _same(tmp_path, path: str, **kw) -> dict:
    """Convert whole and in blocks; assert the same BVH (to the last digit but rounding)
    and report; returns the report."""
    whole = convert_file_to_bvh(path, tmp_path / "whole.bvh", chunked=False, **kw)
    part = convert_azure_chunked(path, tmp_path / "part.bvh", **SMALL, **kw)
    head_w, val_w = _values(tmp_path / "whole.bvh")
    head_p, val_p = _values(tmp_path / "part.bvh")
    assert head_p == head_w
    assert val_p.shape == val_w.shape
    np.testing.assert_allclose(val_p, val_w, rtol=0, atol=2.5e-6)  # the 6th decimal
    assert set(part) == set(whole)
    for k in whole:
        if k == "placement":  # from frame 0's filtered root: equal to rounding
            assert part[k]["origin"] == whole[k]["origin"]
            for f in set(whole[k]) - {"origin"}:
                np.testing.assert_allclose(part[k][f], whole[k][f], rtol=1e-12, atol=1e-12)
        else:
            assert part[k] == whole[k], k
    return whole


def test_blocks_give_the_whole_take(tmp_path):
    path = _write(tmp_path, _take())
    chunks = list(kstream.AzureStream(path, SMALL["chunk_bytes"]).chunks())
    assert len(chunks) > 10  # many chunks, blocks and margins
    report = _same(tmp_path, path)
    assert report["gaps_filled"] and report["frames_out"] > report["frames_in"]  # dropped frames
    assert report["turn_rate_limited_frames"] is not None
    assert not report["resampled"] or report["frames_out"] > 600


def test_unfiltered_in_metres_at_the_sensors_place(tmp_path):
    path = _write(tmp_path, _take(seed=3))
    _same(tmp_path, path, filter="none", units="m", origin="keep", symmetric=True,
          max_gap=0.2)


def test_two_bodies_default_and_chosen(tmp_path):
    path = _write(tmp_path, _take(seed=1, two_bodies=True))
    report = _same(tmp_path, path)
    assert [b["id"] for b in report["bodies"]] == [1, 7] and report["body"] == 1
    report = _same(tmp_path, path, body=7)
    assert report["body"] == 7 and report["frames_trimmed"]["start"] >= 100


def test_resampled_take(tmp_path):
    # 25 samples a second converted at 30: the grid interpolates between samples
    path = _write(tmp_path, _take(seed=2, fps_file=25.0, drop=False))
    report = _same(tmp_path, path)
    assert report["resampled"]


def test_frames_with_a_tail_and_another_key_order(tmp_path):
    # bone_list after the frames, frames whose keys come in another order (the generic
    # cut candidates), a BOM and odd spacing
    doc = json.loads(format_recording(_take(F=300, seed=4), "azure-json"))
    bones = doc.pop("bone_list")
    for i, fr in enumerate(doc["frames"]):
        if i % 3 == 0:
            doc["frames"][i] = {"bodies": fr["bodies"], "frame_id": fr["frame_id"],
                                "timestamp_usec": fr["timestamp_usec"]}
    doc["bone_list"] = bones
    path = tmp_path / "tail.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(doc, indent=1).encode())
    _same(tmp_path, str(path))


def test_what_the_block_reader_cannot_take_falls_back(tmp_path):
    doc = json.loads(format_recording(_take(F=300, seed=5), "azure-json"))
    for fr in doc["frames"][::2]:  # confidence for some bodies only: the exact reader's
        for b in fr["bodies"]:
            del b["joint_confidence"]
    path = tmp_path / "mixed.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(chunked.NotStreamable):
        convert_azure_chunked(path, tmp_path / "x.bvh", **SMALL)
    assert not (tmp_path / "x.bvh").exists()
    whole = convert_file_to_bvh(path, tmp_path / "whole.bvh", chunked=False)
    assert convert_file_to_bvh(path, tmp_path / "auto.bvh", chunked=True) == whole
    assert (tmp_path / "auto.bvh").read_bytes() == (tmp_path / "whole.bvh").read_bytes()

    fr = doc["frames"][10]  # a body listed twice in a frame
    fr["bodies"].append(fr["bodies"][0])
    path.write_text(json.dumps(doc))
    with pytest.raises(chunked.NotStreamable):
        convert_azure_chunked(path, tmp_path / "x.bvh", **SMALL)


def _seams(monkeypatch) -> list[bool]:
    """Records each seam check's verdict (chunked._agree) from here on."""
    seen: list[bool] = []
    real = chunked._agree
    monkeypatch.setattr(chunked, "_agree", lambda *a: seen.append(real(*a)) or seen[-1])
    return seen


def test_margin_grows_where_a_seam_disagrees(tmp_path, monkeypatch):
    path = _write(tmp_path, _take(seed=9))
    seams = _seams(monkeypatch)
    _same(tmp_path, path, filter="none")
    assert False in seams and seams[-1]  # some margins were too short, and were grown


def test_reach_beyond_the_largest_margin_falls_back_to_the_whole_take(tmp_path, monkeypatch):
    path = _write(tmp_path, _take(seed=9))
    monkeypatch.setattr(chunked, "MAX_MARGIN_FRAMES", 0)  # no growth
    with pytest.raises(chunked.NotStreamable):
        convert_azure_chunked(path, tmp_path / "x.bvh", **SMALL, filter="none")
    assert not list(tmp_path.glob("*.bvh")) and not list(tmp_path.glob(".x*"))
    whole = convert_file_to_bvh(path, tmp_path / "whole.bvh", chunked=False, filter="none")
    monkeypatch.setattr(chunked, "SOLVE_MARGIN_S", SMALL["margin_s"])
    monkeypatch.setattr(chunked, "BLOCK_FRAMES", SMALL["block_frames"])
    assert convert_file_to_bvh(path, tmp_path / "auto.bvh", chunked=True, filter="none") == whole
    assert (tmp_path / "auto.bvh").read_bytes() == (tmp_path / "whole.bvh").read_bytes()


def _cli(path, out, monkeypatch, chunked_on: bool):
    monkeypatch.setattr(chunked, "STREAM_MIN_BYTES", 0 if chunked_on else 1 << 62)
    monkeypatch.setattr(kstream, "CHUNK_BYTES", SMALL["chunk_bytes"])
    return run_cli(["motion", str(path), "-o", str(out)])


@pytest.mark.parametrize("damage", ["truncated", "nan_late", "bad_time_late", "garbage_after"])
def test_malformed_take_gives_the_whole_readers_one_line(tmp_path, monkeypatch, damage):
    text = format_recording(_take(F=300, seed=6), "azure-json")
    if damage == "truncated":
        text = text[: int(len(text) * 0.7)]
    elif damage == "nan_late":  # a value beyond a double in a late chunk
        at = text.index('"joint_positions": [[', int(len(text) * 0.8)) + len('"joint_positions": [[')
        text = text[:at] + "1e400" + text[text.index(",", at):]
    elif damage == "bad_time_late":
        at = text.index('"timestamp_usec": ', int(len(text) * 0.6)) + len('"timestamp_usec": ')
        text = text[:at] + '"soon"' + text[text.index(",", at):]
    else:
        text += " x"
    path = tmp_path / "bad.json"
    path.write_text(text)
    got = [_cli(path, tmp_path / f"out{on}.bvh", monkeypatch, on) for on in (True, False)]
    (rc_p, _, err_p), (rc_w, _, err_w) = got
    assert rc_p == rc_w == 2
    assert err_p == err_w and len(err_p.strip().splitlines()) == 1, (err_p, err_w)
    assert "Traceback" not in err_p
    assert not list(tmp_path.glob("out*")) and not list(tmp_path.glob(".out*"))


def test_cli_uses_blocks_for_a_long_take_and_reports_the_same(tmp_path, monkeypatch):
    path = _write(tmp_path, _take(F=400, seed=8, two_bodies=True))
    calls = []
    real = chunked.convert_azure_chunked
    monkeypatch.setattr(chunked, "convert_azure_chunked",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    for on in (True, False):
        monkeypatch.setattr(chunked, "STREAM_MIN_BYTES", 0 if on else 1 << 62)
        rc, _, err = run_cli(["motion", path, "-o", str(tmp_path / f"o{on}.bvh"),
                              "--report", str(tmp_path / f"r{on}.json")])
        assert rc == 0, err
        assert "2 bodies" in err  # the performer choice, said the same way
    assert calls == [1]
    rp, rw = (json.loads((tmp_path / f"r{on}.json").read_text()) for on in (True, False))
    rp.pop("output"), rw.pop("output"), rp.pop("placement"), rw.pop("placement")
    assert rp == rw
    _, vp = _values(tmp_path / "oTrue.bvh")
    _, vw = _values(tmp_path / "oFalse.bvh")
    np.testing.assert_allclose(vp, vw, rtol=0, atol=2.5e-6)


@pytest.mark.parametrize("kw", [{}, {"filter": "none"}], ids=["one-euro", "none"])
def test_real_azure_take_in_blocks(tmp_path, shared_data, kw):
    path = shared_data / "kinect" / "azure_json" / "azure_dychair1.json"
    if not path.exists():
        pytest.skip("no shared Azure take")
    _same(tmp_path, str(path), **kw)


def _hostile_json():
    from tests.test_motion_hostile import HOSTILE

    return [c for c in HOSTILE if c.name.endswith(".json")]


@pytest.mark.parametrize("case", _hostile_json(), ids=lambda c: c.name)
def test_hostile_json_through_the_block_path_gives_the_same_line(tmp_path, monkeypatch, case):
    # the hostile-input suite's Azure / generic JSON files, every size taken as long
    from tests.test_bad_input_cli import check_refused

    p = tmp_path / case.name
    p.write_bytes(case.data)
    tried = []
    real = chunked.convert_azure_chunked
    monkeypatch.setattr(chunked, "convert_azure_chunked",
                        lambda *a, **k: tried.append(1) or real(*a, **k))
    (rc_p, _, err_p), (rc_w, _, err_w) = (
        _cli(p, tmp_path / "out.bvh", monkeypatch, on) for on in (True, False))
    assert rc_p == rc_w == 2 and err_p == err_w
    check_refused(rc_p, err_p, case, p, [tmp_path / "out.bvh"])
    if b'"joint_names"' in case.data:  # an Azure take: the block path was tried first
        assert tried


def test_stage_times_for_the_bench(tmp_path):
    path = _write(tmp_path, _take(F=300, seed=10))
    cpu: dict = {}
    convert_azure_chunked(path, tmp_path / "o.bvh", cpu=cpu, **SMALL)
    assert set(cpu) == {"read", "track", "rig", "solve", "write"}
    assert all(v >= 0 for v in cpu.values()) and cpu["solve"] > 0
