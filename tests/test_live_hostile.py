"""Hostile live streams (issue 25, classes 1-3 on the WebSocket): what a session may
declare is bounded (joints, message size, frame rate, the time its frames span), a joint
tree without a root is refused with a reason, no rig is built on the event loop — and
meanwhile the service answers ``/healthz`` within 100 ms and its process stays within its
memory budget. The service is ``armature serve`` in its own process, as deployed.

The machine may be shared (other benchmarks running): nine /healthz answers in ten (all
but one of fewer) must come within 100 ms and none after 2 s (see :func:`healthz_ok`); ``bench/hostile.py``
prints the worst on a quiet machine."""

from __future__ import annotations

import json

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app.main import create_app
from app.settings import Settings
from tests.live_support import (
    HealthProbe,
    ServeProcess,
    add_skeleton_job,
    generated_take,
    generated_target_bvh,
)

HEALTHZ_S = 0.1
BUDGET_MB = 150


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("live-hostile") / "var")
    app = create_app(settings)  # the database and storage the server process opens
    add_skeleton_job(app, settings, "skel", generated_target_bvh(), None)
    # a small frame bucket, so that a flood trips it whatever this machine's speed
    with ServeProcess(settings, {"ARMATURE_LIVE_MAX_FRAME_RATE": "50",
                                 "ARMATURE_LIVE_MAX_FRAME_BURST": "100"}) as srv:
        # one good take first: the live path warm (compiled solve, builder processes)
        detail, code, _ = _session(srv, [*_good_take()], "kinect-v2-csv")
        assert code == 1000, detail
        yield srv


def _good_take(frames: int = 30):
    start, fr = generated_take(frames=frames)
    return [start, *fr, {"type": "end"}]


def healthz_ok(times: list[float]) -> bool:
    """9 answers in 10 within 100 ms (all but one of fewer), none beyond 2 s: a stalled
    event loop shows as many seconds (15-40 s before issue 25); a single slow answer is
    this shared machine's (load averages of 10-15 on 2 cores while this was written)."""
    slow = sum(t > HEALTHZ_S for t in times)
    return bool(times) and slow <= max(1, len(times) // 10) and max(times) <= 2.0


def _shown(times: list[float]) -> str:
    s = sorted(times)
    return (f"{len(s)} answers, median {s[len(s) // 2] * 1000:.0f} ms, "
            f"90th {s[int(0.9 * (len(s) - 1))] * 1000:.0f} ms, worst {s[-1] * 1000:.0f} ms")


def _session(srv, messages, fmt="generic-json", raw: str | None = None):
    """Send ``messages`` (and ``raw`` text last); (error detail or None, close code, poses)."""
    poses, detail, code = 0, None, None
    with connect(f"{srv.ws}/v1/live?skeleton=skel&format={fmt}", max_size=None,
                 close_timeout=30) as ws:
        try:
            for m in messages:
                ws.send(json.dumps(m))
            if raw is not None:
                ws.send(raw)
            while True:
                msg = json.loads(ws.recv(timeout=120))
                if msg["type"] == "pose":
                    poses += 1
                elif msg["type"] == "error":
                    detail = msg["detail"]
                else:
                    return None, 1000, poses
        except ConnectionClosed as e:
            code = e.rcvd.code if e.rcvd is not None else None
            while detail is None:  # closed while we were sending: the error came first
                try:
                    msg = json.loads(ws.recv(timeout=5))
                except (ConnectionClosed, TimeoutError):
                    break
                if msg.get("type") == "error":
                    detail = msg["detail"]
            detail = detail or (e.rcvd.reason if e.rcvd is not None else None)
    return detail, code, poses


def _chain(n):
    return [{"name": "Hips", "parent": None}] + [
        {"name": f"J{i}", "parent": "Hips" if i == 1 else f"J{i - 1}"} for i in range(1, n)]


def _frames(n, joints, dt=1 / 30, t0=0.0):
    pos = [[0.0, 1.0 + 0.01 * i, 2.0] for i in range(joints)]
    return [{"type": "frame", "t": t0 + k * dt, "positions": pos} for k in range(n)]


CASES = {
    # class 2: bound what a session declares
    "1000-joint chain": ([{"type": "start", "joints": _chain(1_000)}], None, "generic-json",
                         ("256", "limit"), 1008),
    "10k-joint chain": ([{"type": "start", "joints": _chain(10_000)}], None, "generic-json",
                        ("limit",), 1009),  # beyond the message size already
    "message too big": ([{"type": "start", "joints": _chain(20)}],
                        json.dumps({"type": "frame", "t": 0, "positions": [[0, 0, 0]] * 20,
                                    "pad": "x" * 400_000}), "generic-json", ("limit",), 1009),
    "frame flood": ([generated_take(frames=1)[0]] + [
        {**generated_take(frames=1)[1][0], "t": k * 1e-3} for k in range(600)], None,
        "kinect-v2-csv", ("faster than 50",), 1008),
    # class 1: sizes derived from the frames' times
    "t jumps 8000 s": ([generated_take(frames=1)[0], *generated_take(frames=20)[1],
                        {**generated_take(frames=21)[1][20], "t": 8000.0}], None,
                       "kinect-v2-csv", ("limit", "frames"), 1008),
    "t = 1e300": ([generated_take(frames=1)[0], *generated_take(frames=5)[1],
                   {**generated_take(frames=6)[1][5], "t": 1e300}], None, "kinect-v2-csv",
                  ("limit",), 1008),
    "sparse t": ([generated_take(frames=1)[0]] + [
        {**f, "t": 30.0 * k} for k, f in enumerate(generated_take(frames=40)[1])], None,
        "kinect-v2-csv", ("made-up",), 1008),
    # class 3: a joint tree with no root
    "rootless": ([{"type": "start", "joints": [{"name": "A", "parent": "C"},
                                               {"name": "B", "parent": "A"},
                                               {"name": "C", "parent": "B"}]}], None,
                 "generic-json", ("own ancestor", "root"), 1008),
    "self-parent": ([{"type": "start", "joints": [{"name": "A", "parent": "A"}]}], None,
                    "generic-json", ("own parent",), 1008),
}


@pytest.mark.parametrize("name", list(CASES))
def test_hostile_session_is_refused_and_the_service_keeps_answering(service, name):
    messages, raw, fmt, words, code = CASES[name]
    rss = service.reset_peak()
    with HealthProbe(service.http) as probe:
        detail, got, _ = _session(service, messages, fmt, raw)
    mb = service.peak_mb() - rss
    assert got == code, (name, got, detail)
    assert detail and any(w in detail for w in words), (name, detail)
    assert "\n" not in detail and "internal" not in detail
    assert healthz_ok(probe.times), f"{name}: /healthz: {_shown(probe.times)}"
    assert mb <= BUDGET_MB, f"{name}: the server's peak grew {mb:.0f} MB"


def test_an_unmappable_wide_body_builds_no_rig_on_the_event_loop(service):
    """256 joints (the limit) in one chain, no body the rig can map: the first rig is
    retried in the builder process every 15 frames and never built on the loop (it was, at
    every frame: 0.7 s each with 2,000 joints, /healthz waited 15-40 s). 200 frames at 30
    fps; the session then ends saying why."""
    import time

    start = {"type": "start", "joints": _chain(256)}
    frames = _frames(200, 256)

    def paced():
        yield start
        for f in frames:  # at the sensor's rate
            yield f
            time.sleep(1 / 30)
        yield {"type": "end"}

    with HealthProbe(service.http) as probe:
        detail, code, poses = _session(service, paced())
    assert code == 1008 and "no recognisable body" in detail, (code, detail)
    assert poses > 0 and probe.n >= 50
    assert healthz_ok(probe.times), f"/healthz: {_shown(probe.times)}"


def test_a_good_take_after_the_hostile_ones(service):
    start, frames = generated_take(frames=45)
    detail, code, poses = _session(service, [start, *frames, {"type": "end"}], "kinect-v2-csv")
    assert detail is None and code == 1000 and poses > 0


def test_the_live_take_bounds_its_grid_before_it_exists():
    """The core: a frame whose t would make the grid too long, too sparse, or not a number
    at all is refused before anything is recorded (the take stays as it was)."""
    from armature.bvh import parse_bvh
    from armature.live import LiveInputError, LiveTake, layout_for

    take = LiveTake(parse_bvh(generated_target_bvh()).skeleton, layout_for("kinect-v2-csv"))
    _, frames = generated_take(frames=3)
    take.push(frames[0]["t"], frames[0]["positions"], frames[0]["confidence"])
    for t in (1e300, 8000.0, float(take.max_grid) / 30 + 1):
        with pytest.raises(LiveInputError, match="limit"):
            take.push(t, frames[1]["positions"], frames[1]["confidence"])
        assert take.num_frames == 1 and take.slot == 0
    assert take.max_grid == 1_500_000 // (25 + 8 + 17)
    take.push(9.0, frames[1]["positions"], frames[1]["confidence"])  # within the grace
    assert np.isfinite(take.filtered).any() and take.num_frames == 2
