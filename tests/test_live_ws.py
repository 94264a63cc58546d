"""``WS /v1/live`` with a real WebSocket client (``websockets``) against uvicorn on an
ephemeral port: the protocol, its errors and close codes, API keys, the saved BVHs, and a
real shared take whose live poses agree with the offline pipeline."""

from __future__ import annotations

import json
import subprocess
import sys

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app.main import create_app
from app.settings import Settings
from tests.live_support import (
    KEY1,
    KEY2,
    Server,
    add_skeleton_job,
    generated_take,
    generated_target_bvh,
)


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("live") / "var", api_keys=[KEY1, KEY2])
    app = create_app(settings)
    add_skeleton_job(app, settings, "skel-gen", generated_target_bvh(), KEY1)
    with Server(app) as srv:
        srv.settings = settings
        yield srv


def _url(srv, skeleton="skel-gen", fmt="kinect-v2-csv", **q):
    query = "&".join(f"{k}={v}" for k, v in {"skeleton": skeleton, "format": fmt, **q}.items())
    return f"{srv.ws}/v1/live?{query}"


def _stream(ws, start, frames, *, end=True):
    ws.send(json.dumps(start))
    poses = []
    for f in frames:
        ws.send(json.dumps(f))
    if end:
        ws.send(json.dumps({"type": "end"}))
    while True:
        msg = json.loads(ws.recv(timeout=60))
        if msg["type"] == "pose":
            poses.append(msg)
        else:
            return poses, msg


def _expect_error(ws, code: int) -> str:
    msg = json.loads(ws.recv(timeout=30))
    while msg["type"] == "pose":  # frames before the bad one were posed
        msg = json.loads(ws.recv(timeout=30))
    assert msg["type"] == "error" and msg["detail"], msg
    with pytest.raises(ConnectionClosed) as e:
        ws.recv(timeout=30)
    assert e.value.rcvd is not None and e.value.rcvd.code == code, e.value
    return msg["detail"]


def test_generated_take_streams_poses_and_saves_both_bvhs(service):
    start, frames = generated_take(frames=60)
    with connect(_url(service, filter="one-euro"), additional_headers={"X-API-Key": KEY1}) as ws:
        poses, end = _stream(ws, start, frames)
    assert end["type"] == "end" and end["frames"] == 60
    assert sorted([p["frame"] for p in poses] + sum((p.get("skipped", []) for p in poses), [])) \
        == list(range(60))
    p = poses[-1]
    names = {"Hips", "Spine", "Chest", "Neck", "Head", "LeftShoulder", "RightWrist", "LeftAnkle"}
    assert names <= set(p["rotations"]) and names <= set(p["positions"])
    q = np.array(list(p["rotations"].values()))
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    assert p["tracked"] is True and len(p["root"]) == 3 and p["server_ms"] >= 0
    h = {"X-API-Key": KEY1}
    bvh = httpx.get(service.http + end["links"]["motion.bvh"], headers=h)
    assert bvh.status_code == 200 and bvh.text.startswith("HIERARCHY")
    from armature.bvh import parse_bvh

    assert parse_bvh(bvh.text).num_frames == 60
    rt = httpx.get(service.http + end["links"]["retarget.bvh"], headers=h)
    assert rt.status_code == 200 and parse_bvh(rt.text).skeleton.names[0] == "Hips"
    rep = httpx.get(service.http + end["links"]["report.json"], headers=h).json()
    assert rep["motion"]["filter"]["name"] == "one-euro"
    # a key sees only its own sessions; no key, no session
    assert httpx.get(service.http + end["links"]["motion.bvh"],
                     headers={"X-API-Key": KEY2}).status_code == 404
    assert httpx.get(service.http + end["links"]["motion.bvh"]).status_code == 401


def test_the_pose_follows_the_positions_on_the_generated_take(service):
    """The pose's segments point where the streamed ones do (filter none, one body)."""
    start, frames = generated_take(frames=40, seed=3)
    with connect(_url(service, filter="none"), additional_headers={"X-API-Key": KEY1}) as ws:
        poses, _ = _stream(ws, start, frames)
    from armature.live import layout_for

    lay = layout_for("kinect-v2-csv")
    i = {n: k for k, n in enumerate(lay.names)}
    for p in poses[5:]:
        src = np.array(frames[p["frame"]]["positions"])
        P = p["positions"]
        for a, b in (("LeftShoulder", "LeftElbow"), ("RightElbow", "RightWrist"),
                     ("LeftKnee", "LeftAnkle"), ("RightHip", "RightKnee")):
            d1 = np.subtract(P[b], P[a])
            d2 = src[i[b]] - src[i[a]]
            cos = d1 @ d2 / np.linalg.norm(d1) / np.linalg.norm(d2)
            assert np.degrees(np.arccos(min(1.0, cos))) < 1.0, (p["frame"], a, b)


def test_key_in_the_start_message_for_browsers(service):
    start, frames = generated_take(frames=5)
    with connect(_url(service)) as ws:
        poses, end = _stream(ws, {**start, "key": KEY1}, frames)
    assert end["type"] == "end" and len(poses) >= 1


@pytest.mark.parametrize("case", ["no-key", "other-key", "unknown-skeleton", "bad-format",
                                  "bad-filter"])
def test_refused_sessions_say_why_with_1008(service, case):
    url = _url(service)
    headers = {"X-API-Key": KEY1}
    if case == "no-key":
        headers = {}
    elif case == "other-key":
        headers = {"X-API-Key": KEY2}
    elif case == "unknown-skeleton":
        url = _url(service, skeleton="nope")
    elif case == "bad-format":
        url = _url(service, fmt="kinect-v9")
    else:
        url = _url(service, filter="kalman")
    start, _ = generated_take(frames=1)
    with connect(url, additional_headers=headers) as ws:
        try:
            ws.send(json.dumps(start))
        except ConnectionClosed:
            pass
        detail = _expect_error(ws, 1008)
    assert {"no-key": "API key", "other-key": "no skeleton job", "unknown-skeleton": "nope",
            "bad-format": "kinect-v9", "bad-filter": "kalman"}[case] in detail


@pytest.mark.parametrize("bad", ["joints", "t", "order", "type", "json", "first", "position",
                                 "units", "confidence"])
def test_bad_messages_get_an_error_and_1008(service, bad):
    start, frames = generated_take(frames=3)
    msgs = [start] + frames[:2]
    if bad == "joints":
        msgs[1] = {**frames[0], "positions": frames[0]["positions"][:-1]}
    elif bad == "t":
        msgs[1] = {**frames[0], "t": "soon"}
    elif bad == "order":
        msgs[2] = {**frames[1], "t": frames[0]["t"]}
    elif bad == "type":
        msgs[2] = {"type": "dance"}
    elif bad == "first":
        msgs = frames[:1]
    elif bad == "position":
        msgs[1] = {**frames[0], "positions": [[0, 1]] + frames[0]["positions"][1:]}
    elif bad == "units":
        msgs[0] = {**start, "units": "furlong"}
    elif bad == "confidence":
        msgs[1] = {**frames[0], "confidence": [2]}
    with connect(_url(service), additional_headers={"X-API-Key": KEY1}) as ws:
        try:
            for m in msgs:
                ws.send("{not json" if bad == "json" and m is msgs[1] else json.dumps(m))
        except ConnectionClosed:
            pass
        detail = _expect_error(ws, 1008)
    assert detail


def test_binary_messages_are_refused_with_1003(service):
    with connect(_url(service), additional_headers={"X-API-Key": KEY1}) as ws:
        ws.send(b"\x00\x01")
        _expect_error(ws, 1003)


def test_frames_arriving_faster_than_poses_are_skipped_not_queued(service):
    """A burst of frames sent at once: every frame is recorded (the saved BVH has them all),
    poses go to the newest ones; no pose is older than one already sent."""
    start, frames = generated_take(frames=150)
    with connect(_url(service), additional_headers={"X-API-Key": KEY1}) as ws:
        poses, end = _stream(ws, start, frames)
    nums = [p["frame"] for p in poses]
    assert nums == sorted(nums) and nums[-1] == 149
    skipped = sum((p.get("skipped", []) for p in poses), [])
    assert sorted(nums + skipped) == list(range(150))
    assert end["frames"] == 150 and end["skipped"] == len(skipped)


def test_frames_arriving_while_the_first_rig_is_built_are_all_posed(service):
    """The first rig takes tens of ms to build from frame 0: the frames sent meanwhile (here
    at once, as ten sessions starting together make them late) are posed in order once it
    is ready, not skipped (bench/live.py lost 1-2 of 6000 frames that way)."""
    start, frames = generated_take(frames=6)
    with connect(_url(service), additional_headers={"X-API-Key": KEY1}) as ws:
        poses, end = _stream(ws, start, frames)
    assert [p["frame"] for p in poses] == list(range(6))
    assert end["skipped"] == 0 and not any("skipped" in p for p in poses)


# -- the real take against the offline pipeline ---------------------------------------------

def _segment_errors(target, P_off, P_live):
    out = {}
    for j, p in enumerate(target.parents.tolist()):
        if p < 0:
            continue
        a, b = P_off[:, j] - P_off[:, p], P_live[:, j] - P_live[:, p]
        cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        out[f"{target.names[p]}->{target.names[j]}"] = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    return out


def test_real_take_agrees_with_offline_motion_and_retarget(service, shared_data, tmp_path):
    from armature.bvh import forward_kinematics, parse_bvh, read_bvh
    from armature.live.replay import replay_messages

    take = shared_data / "kinect/v2_csv/Ges01_wavehand.csv"
    mesh = shared_data / "cases/makehuman/mesh.ply"
    skel_path, off_path, rt_path = tmp_path / "s.bvh", tmp_path / "m.bvh", tmp_path / "r.bvh"
    cli = [sys.executable, "-c",
           "import sys; from armature.cli import main; sys.exit(main(sys.argv[1:]))"]
    subprocess.run(cli + ["skeleton", str(mesh), "-o", str(skel_path)], check=True)
    subprocess.run(cli + ["motion", str(take), "-o", str(off_path), "--filter", "none",
                          "--origin", "keep"], check=True)
    subprocess.run(cli + ["retarget", "--skeleton", str(skel_path), "--motion", str(off_path),
                          "-o", str(rt_path)], check=True)
    add_skeleton_job(service.app, service.settings, "skel-mh", skel_path.read_text(), KEY1)
    doc = replay_messages(take)
    with connect(_url(service, skeleton="skel-mh", filter="none"),
                 additional_headers={"X-API-Key": KEY1}) as ws:
        ws.send(json.dumps(doc["start"]))
        poses = []
        for f in doc["frames"]:  # one at a time, as a sensor would: every frame posed
            ws.send(json.dumps(f))
            poses.append(json.loads(ws.recv(timeout=30)))
        ws.send(json.dumps({"type": "end"}))
        end = json.loads(ws.recv(timeout=60))
    assert end["type"] == "end" and end["skipped"] == 0
    assert [p["frame"] for p in poses] == list(range(len(doc["frames"])))
    target = read_bvh(skel_path).skeleton
    offline = read_bvh(rt_path)
    P_off, _ = forward_kinematics(offline)
    # live frame -> offline grid frame (the sensor dropped a few frames: the grid has them)
    fps = offline.fps
    t = np.array([f["t"] for f in doc["frames"]])
    slot = np.rint((t - t[0]) * fps).astype(int)
    P_live = np.array([[p["positions"][n] for n in target.names] for p in poses])
    errs = _segment_errors(target, P_off[slot], P_live)
    worst = {k: float(e.max()) for k, e in errs.items()}
    assert max(worst.values()) <= 1.0, worst
    # the saved files: the take at the offline converter's fixed bone lengths, retargeted
    h = {"X-API-Key": KEY1}
    saved = parse_bvh(httpx.get(service.http + end["links"]["motion.bvh"], headers=h).text)
    ref = read_bvh(off_path)
    assert saved.num_frames == ref.num_frames
    assert np.allclose(saved.skeleton.offsets, ref.skeleton.offsets, atol=1e-3)
    saved_rt = parse_bvh(httpx.get(service.http + end["links"]["retarget.bvh"], headers=h).text)
    P_saved, _ = forward_kinematics(saved_rt)
    errs = _segment_errors(target, P_off, P_saved)
    assert max(float(e.max()) for e in errs.values()) < 0.05


def test_the_service_makes_the_live_path_ready_while_it_starts(tmp_path, monkeypatch):
    """ARMATURE_LIVE_WARM (on by default): the compiled solve and the rig-builder processes
    are made ready at start-up, so streams opened at once on a fresh server do not all wait
    for it; off, the first stream does it."""
    from app.api.routes import live

    monkeypatch.setattr(live, "_kernel_ready", False)
    off = create_app(Settings(data_dir=tmp_path / "off", live_warm=False))
    with Server(off):
        assert getattr(off.state, "live_warm", None) is None
    assert not live._kernel_ready
    app = create_app(Settings(data_dir=tmp_path / "on", live_warm=True))
    with Server(app):
        app.state.live_warm.join(timeout=300)
        assert live._kernel_ready
