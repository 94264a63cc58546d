"""Hostile recordings and BVH files (issue 14, item 6): deep nesting, huge numbers and
non-finite values give one line naming the file and the line or frame (CLI exit 2, no
output left), and a 4xx problem from the API, never a traceback or an internal error.
Also the motion options the API gained (origin, units) and the bodies in the job result."""

from __future__ import annotations

import json
import os
import tempfile

import numpy as np
import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from fastapi.testclient import TestClient  # noqa: E402

from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402
from armature.bvh import forward_kinematics, parse_bvh  # noqa: E402
from armature.kinect.writers import format_recording  # noqa: E402
from tests.test_bad_input_api import submit_and_run  # noqa: E402
from tests.test_bad_input_cli import check_refused, run_cli  # noqa: E402
from tests.test_bad_input_corpus import BVH_OK, Bad  # noqa: E402
from tests.test_motion_synthetic import truth_recording  # noqa: E402


def _text(fmt: str, F: int = 40) -> str:
    truth, _ = truth_recording("v1" if fmt in ("kinect-v1-text", "msr-action3d", "msrc-12")
                               else "azure" if fmt == "azure-json" else "v2", F=F)
    return format_recording(truth, fmt)


def _azure_with(value: str) -> bytes:
    doc = json.loads(_text("azure-json", 10))
    s = json.dumps(doc)
    first = s.index('"joint_positions": [[') + len('"joint_positions": [[')
    return (s[:first] + value + s[s.index(",", first):]).encode()


def _deep(depth: int) -> bytes:
    return (b'{"joint_names": ["PELVIS"], "frames": [{"bodies": [{"joint_positions": '
            + b"[" * depth + b"]" * depth + b"}]}]}")


def _deep_bvh(depth: int) -> bytes:
    head = "HIERARCHY\nROOT J0\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
    body = "".join(f"JOINT J{i}\n{{\nOFFSET 0 1 0\n" for i in range(1, depth))
    tail = "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * depth
    return (head + body + tail + "MOTION\nFrames: 1\nFrame Time: 0.0333\n0 0 0\n").encode()


def _replace_nth(text: str, old: str, new: str, n: int) -> str:
    at = -1
    for _ in range(n + 1):
        at = text.index(old, at + 1)
    return text[:at] + new + text[at + len(old):]


_V2 = _text("kinect-v2-csv")
_NTU = _text("ntu-skeleton")
HOSTILE = [
    # deep nesting
    Bad("deep.json", _deep(100_000), ("nested too deeply",), "recording"),
    Bad("deep_generic.json", b'{"joints": ["Hips"], "frames": [{"positions": '
        + b"[" * 100_000 + b"]" * 100_000 + b"}]}", ("nested too deeply",), "recording"),
    Bad("deep.bvh", _deep_bvh(5000), ("nested more than", "line"), "bvh"),
    # huge numbers
    Bad("huge.json", _azure_with("1e400"), ("frame 0: joint position is not a finite",), "recording"),
    Bad("huge_generic.json", json.dumps({"fps": 30, "joints": ["Hips", "Spine"], "frames": [
        {"positions": [[0, 1, 2], [0, 1.2, 2]]}, {"positions": [[0, 1, 2], [0, 1.2, 2]]}]})
        .replace("1.2, 2]]}]", "1e999, 2]]}]").encode(), ("frame 1: joint position",), "recording"),
    Bad("huge_finite.json", _azure_with("1e300"), ("frame 0", "plausible"), "recording"),
    Bad("huge_id.json", _text("azure-json", 5).replace('"body_id": 0', '"body_id": 1' + "0" * 30, 1)
        .encode(), ("frame 0", "id"), "recording"),
    Bad("huge.csv", _replace_nth(_V2, ",2,", ",2,", 0).replace("0.2", "1e300", 1).encode()
        if "0.2" in _V2 else _V2.encode(), ("line 1", "plausible"), "recording"),
    Bad("huge_offset.bvh", BVH_OK.replace("OFFSET 0 10 0", "OFFSET 0 1e308 0", 1).encode()
        if "OFFSET 0 10 0" in BVH_OK else BVH_OK.encode(), ("line", "beyond"), "bvh"),
    Bad("spin.bvh", BVH_OK.replace("1 90 0 5", "1 9e9 0 5").encode(), ("line", "beyond"), "bvh"),
    # non-finite values in every text layout
    Bad("inf.csv", _V2.replace(_V2.split(",")[5], "inf", 1).encode(), ("line 1", "finite"),
        "recording"),
    Bad("nan_v1.txt", _text("kinect-v1-text").replace(_text("kinect-v1-text").split()[7], "nan", 1)
        .encode(), ("line 1", "finite"), "recording"),
    Bad("inf_msrc.csv", _text("msrc-12").replace(_text("msrc-12").split()[9], "-inf", 1).encode(),
        ("line 1", "finite"), "recording"),
    Bad("nan_keraal.txt", _text("keraal").replace(_text("keraal").split()[2], "nan", 1).encode(),
        ("line 1", "finite"), "recording"),
    Bad("nan_a01_skeleton3D.txt", _text("msr-action3d").replace(
        _text("msr-action3d").split()[0], "nan", 1).encode(), ("line 1", "finite"), "recording"),
    Bad("inf.skeleton", _NTU.replace(_NTU.splitlines()[4].split()[0], "inf", 1).encode(),
        ("line 5", "finite"), "recording"),
]
assert all(c.data for c in HOSTILE)


@pytest.mark.parametrize("case", HOSTILE, ids=[c.name for c in HOSTILE])
def test_cli_refuses_hostile_input_in_one_line(tmp_path, case):
    p = tmp_path / case.name
    p.write_bytes(case.data)
    out, rep = tmp_path / "out.bvh", tmp_path / "r.json"
    if case.kind == "bvh":
        argv = ["retarget", "--skeleton", str(p), "--motion", str(p), "-o", str(out)]
    else:
        argv = ["motion", str(p), "-o", str(out), "--report", str(rep)]
    rc, _, err = run_cli(argv)
    assert rc == 2, err
    check_refused(rc, err, case, p, [out, rep])


@pytest.fixture(scope="module")
def settings(tmp_path_factory):
    return Settings(data_dir=tmp_path_factory.mktemp("hostile") / "var",
                    max_upload_bytes=4 * 1024 * 1024, heartbeat_interval=0.2,
                    heartbeat_timeout=1.0, queued_grace=0.0)


@pytest.fixture(scope="module")
def client(settings):
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


@pytest.mark.parametrize("case", HOSTILE, ids=[c.name for c in HOSTILE])
def test_api_refuses_hostile_input_with_a_4xx_problem(client, settings, case):
    problem = submit_and_run(client, settings, "motions", "recording", case)
    assert problem["status"] == 422, problem
    text = problem["detail"].lower()
    assert any(w in text for w in case.words), problem["detail"]


def _two_people_ntu() -> bytes:
    """Two bodies: id 5 in every frame off-centre, id 9 in every frame on the centre line,
    id 7 in half of them."""
    truth, _ = truth_recording("v2", F=20)
    lines = format_recording(truth, "ntu-skeleton").splitlines()
    out = [lines[0]]
    k = 1
    for f in range(20):
        n = int(lines[k])
        body = lines[k + 1:k + 1 + 27 * n]
        k += 1 + 27 * n

        def shifted(bid, dx, body=body):
            rows = [f"{bid} 0 0 0 0 0 0 0 0 2", "25"]
            for ln in body[2:]:
                v = ln.split()
                rows.append(" ".join([f"{float(v[0]) + dx:.6f}", *v[1:]]))
            return rows
        bodies = [shifted(5, 1.2), shifted(9, 0.0)] + ([shifted(7, -0.6)] if f % 2 else [])
        out.append(str(len(bodies)))
        for b in bodies:
            out += b
    return ("\n".join(out) + "\n").encode()


def test_api_motion_origin_units_and_bodies_in_the_result(client, settings):
    from workers.tasks import execute

    data = _two_people_ntu()
    r = client.post("/v1/motions?force=true", data={"units": "m", "origin": "keep"},
                    files={"recording": ("S001C001P001R001A001.skeleton", data)})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["parameters"]["units"] == "m" and job["parameters"]["origin"] == "keep"
    assert execute(job["id"], settings) == "succeeded"
    done = client.get(job["links"]["self"]).json()
    res = done["result"]
    # most tracked frames first (5 and 9: 20 each), then nearest the centre line: 9
    assert res["body"] == 9
    assert [(b["id"], b["tracked_frames"]) for b in res["bodies"]] == [(9, 20), (5, 20), (7, 10)]
    bvh = client.get(f"/v1/motions/{job['id']}/motion.bvh").text
    m = parse_bvh(bvh)
    pos, _ = forward_kinematics(m)
    assert 2.0 < np.median(pos[:, 0, 2]) < 3.5  # metres, the sensor's placement kept
    report = client.get(f"/v1/motions/{job['id']}/report.json").json()
    assert report["placement"] == {"origin": "keep"} and report["units"] == "m"
    # the default: placed on the floor at the origin, centimetres; body picks another
    r = client.post("/v1/motions?force=true", data={"body": "7"},
                    files={"recording": ("S001C001P001R001A001.skeleton", data)})
    job = r.json()
    assert execute(job["id"], settings) == "succeeded"
    done = client.get(job["links"]["self"]).json()
    assert done["result"]["body"] == 7
    m = parse_bvh(client.get(f"/v1/motions/{job['id']}/motion.bvh").text)
    pos, _ = forward_kinematics(m)
    assert np.hypot(pos[0, 0, 0], pos[0, 0, 2]) < 1.0  # cm: at the origin
    bad = client.post("/v1/motions", data={"origin": "sensor"},
                      files={"recording": ("a.skeleton", data)})
    assert bad.status_code == 422 and bad.headers["content-type"].startswith("application/problem+json")


def test_cli_reports_every_body(tmp_path):
    p = tmp_path / "S001C001P001R001A001.skeleton"
    p.write_bytes(_two_people_ntu())
    out, rep = tmp_path / "o.bvh", tmp_path / "r.json"
    rc, _, err = run_cli(["motion", str(p), "-o", str(out), "--report", str(rep)])
    assert rc == 0, err
    assert "3 bodies: 9 (20 frames), 5 (20 frames), 7 (10 frames); converted body 9" in err
    report = json.loads(rep.read_text())
    assert report["body"] == 9 and [b["id"] for b in report["bodies"]] == [9, 5, 7]
    assert "most frames" in report["body_rule"] or "most" in report["body_rule"]
    rc, _, err = run_cli(["motion", str(p), "-o", str(out), "--body", "8"])
    assert rc == 2 and "no tracked body with id 8 (bodies: 9, 5, 7)" in err


@pytest.mark.parametrize("flag,value", [("--smoothing", "-1"), ("--smoothing", "0"),
                                        ("--speed", "nan"), ("--smoothing", "inf")])
def test_cli_refuses_bad_filter_parameters(tmp_path, flag, value):
    truth, _ = truth_recording("v2", F=10)
    p = tmp_path / "t.csv"
    p.write_text(format_recording(truth, "kinect-v2-csv"))
    out = tmp_path / "o.bvh"
    rc, _, err = run_cli(["motion", str(p), "-o", str(out), flag, value])
    assert rc == 2 and "must be a positive number" in err and not out.exists()
