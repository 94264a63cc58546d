"""Hostile requests against ``armature serve`` (issue 25): how long each takes to be
answered, how slow /healthz gets meanwhile (probed every 20 ms from another process), and
how much the server's peak resident size grows.

    .venv/bin/python bench/hostile.py                 # this tree
    .venv/bin/python bench/hostile.py --tree /tmp/old # another checkout (PYTHONPATH), e.g.
                                                      # `git archive 4d88239 | tar -x -C /tmp/old`
    .venv/bin/python bench/hostile.py --only live-2000

Cases that would take gigabytes from an unpatched server (a resample to 240,001 frames, a
take gap-filled to 480,000 frames) run only with ``--heavy``: on a shared machine an old
tree's server could take the machine's memory with it.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _chain(n):
    return [{"name": "Hips", "parent": None}] + [
        {"name": f"J{i}", "parent": "Hips" if i == 1 else f"J{i - 1}"} for i in range(1, n)]


def live_case(srv, messages, fmt="generic-json", timeout=120.0) -> str:
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    t_end = time.monotonic() + timeout
    try:
        with connect(f"{srv.ws}/v1/live?skeleton=skel&format={fmt}", max_size=None,
                     close_timeout=10, open_timeout=30) as ws:
            for m in messages:
                ws.send(json.dumps(m))
            while time.monotonic() < t_end:
                msg = json.loads(ws.recv(timeout=max(0.1, t_end - time.monotonic())))
                if msg["type"] in ("error", "end"):
                    return f"{msg['type']}: {str(msg.get('detail', ''))[:70]}"
            return "timeout"
    except ConnectionClosed as e:
        return f"closed {e.rcvd.code if e.rcvd else '?'}"
    except TimeoutError:
        return "timeout"


def main() -> int:
    from app.main import create_app
    from app.settings import Settings
    from tests.live_support import (
        HealthProbe,
        ServeProcess,
        add_skeleton_job,
        generated_take,
        generated_target_bvh,
    )
    from tests.test_bad_input_api import add_mesh_skeleton_job
    from tests.test_bad_input_corpus import MESHES3, RECORDINGS3, slow_bvh

    ap = argparse.ArgumentParser()
    ap.add_argument("--tree", default=None, help="run the server of this checkout")
    ap.add_argument("--only", default=None, help="comma-separated case names")
    ap.add_argument("--heavy", action="store_true", help="also the cases an old tree pays GBs for")
    args = ap.parse_args()

    start, frames = generated_take(frames=20)
    pos = [[0.0, 1.0 + 0.01 * i, 2.0] for i in range(2000)]
    fan = next(c for c in MESHES3 if c.name == "fan.obj")
    values = next(c for c in RECORDINGS3 if c.name == "values.json")
    cases = {
        "live-2000-joint chain": lambda srv: live_case(srv, [
            {"type": "start", "joints": _chain(2000)},
            *({"type": "frame", "t": k / 30, "positions": pos} for k in range(20)),
            {"type": "end"}]),
        "live-10k-joint chain": lambda srv: live_case(srv, [
            {"type": "start", "joints": _chain(10_000)}]),
        "live-rootless": lambda srv: live_case(srv, [
            {"type": "start", "joints": [{"name": "A", "parent": "B"},
                                         {"name": "B", "parent": "A"}]}]),
        "http-polygon fan upload": lambda srv: _http(srv, "POST", "/v1/skeletons",
                                                     files={"mesh": (fan.name, fan.data)}),
        "http-33 MB of JSON values": lambda srv: _http(
            srv, "POST", "/v1/motions", files={"recording": (values.name, values.data)}),
        "http-view src=/%09/evil": lambda srv: _http(srv, "GET",
                                                     "/v1/view?src=/%09/evil.example/x.glb"),
        "http-rigged GLB (real work)": lambda srv: _http(
            srv, "GET", "/v1/skeletons/skel-h/rigged.glb", params={"motion": srv.mid}),
    }
    if args.heavy:
        cases["live-t jumps 8000 s"] = lambda srv: live_case(srv, [
            start, *frames, {**frames[-1], "t": 8000.0}, {"type": "end"}], "kinect-v2-csv")
        cases["http-retarget at 1000 fps"] = lambda srv: _http(
            srv, "GET", "/v1/retarget", params={"skeleton": "skel-h", "motion": srv.mid,
                                                "fps": 1000})
    if args.only:
        keep = args.only.split(",")
        cases = {k: v for k, v in cases.items() if any(s in k for s in keep)}

    with tempfile.TemporaryDirectory() as d:
        settings = Settings(data_dir=Path(d) / "var", max_upload_bytes=64 << 20)
        app = create_app(settings)
        add_skeleton_job(app, settings, "skel", generated_target_bvh(), None)
        add_mesh_skeleton_job(app, settings, "skel-h")
        from fastapi.testclient import TestClient

        from workers.tasks import execute

        with TestClient(app) as c:
            mid = c.post("/v1/motions", files={"recording": (
                "slow.bvh", slow_bvh(60.0, 5).encode())}).json()["id"]
        execute(mid, settings)
        env = {"PYTHONPATH": args.tree} if args.tree else {}
        with ServeProcess(settings, env, cwd=args.tree) as srv:
            srv.mid = mid
            live_case(srv, [start, *frames, {"type": "end"}], "kinect-v2-csv")  # warm
            import subprocess

            rev = subprocess.run(["git", "-C", args.tree or str(ROOT), "rev-parse", "--short",
                                  "HEAD"], capture_output=True, text=True).stdout.strip()
            print(f"server: {args.tree or ROOT} {rev or ''}; load {Path('/proc/loadavg').read_text().split()[:3]}")
            print(f"{'case':30s} {'answer':54s} {'took':>7s} {'healthz n':>9s} "
                  f"{'median':>7s} {'worst':>7s} {'RSS +MB':>8s}")
            for name, fn in cases.items():
                rss = srv.reset_peak()
                t0 = time.perf_counter()
                with HealthProbe(srv.http) as probe:
                    answer = fn(srv)
                took = time.perf_counter() - t0
                s = sorted(probe.times) or [0.0]
                print(f"{name:30s} {answer[:54]:54s} {took:6.2f}s {len(probe.times):9d} "
                      f"{s[len(s) // 2] * 1000:6.0f}ms {s[-1] * 1000:6.0f}ms "
                      f"{srv.peak_mb() - rss:8.0f}", flush=True)
    return 0


def _http(srv, method, url, **kw) -> str:
    import httpx

    try:
        r = httpx.request(method, srv.http + url, timeout=300, **kw)
    except httpx.HTTPError as e:
        return f"{type(e).__name__}"
    detail = ""
    if r.headers.get("content-type", "").startswith("application/problem+json"):
        detail = r.json().get("detail", "")
    return f"{r.status_code} {detail[:60]}"


if __name__ == "__main__":
    sys.exit(main())
