"""Live streams against `armature serve`: N simultaneous WebSocket clients each stream a real
Kinect v2 take at its own rate (30 fps, looped to --seconds) and time every pose.

    .venv/bin/python bench/live.py [--streams 10] [--seconds 20] [--url URL --skeleton ID]

Starts `armature serve` on a free port with a fresh data directory (unless --url is given),
makes a skeleton job from the MakeHuman case mesh, then opens the streams at once
(staggered by a fraction of a frame, as independent sensors would be). Per frame: round
trip = pose received - frame sent (client clock); server time = the pose's ``server_ms``
(frame message received -> pose sent, as the server measured it). A frame is lost when no
pose ever names it (the drop policy skips it) or the session ends without it. Prints
p50/p95/p99/max of both, frames sent/posed/skipped/lost, and the load average. Needs
../shared/data (the take and the mesh).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from armature.shared_data import shared_data_dir  # noqa: E402
from bench.service import start_serve  # noqa: E402


def skeleton_job(url: str, mesh: Path) -> str:
    with httpx.Client(base_url=url, timeout=60) as c:
        r = c.post("/v1/skeletons", files={"mesh": (mesh.name, mesh.read_bytes())})
        r.raise_for_status()
        job = r.json()
        deadline = time.monotonic() + 300
        while job["status"] not in ("succeeded", "failed", "canceled"):
            if time.monotonic() > deadline:
                raise SystemExit("the skeleton job did not finish in 5 minutes")
            time.sleep(0.5)
            job = c.get(f"/v1/skeletons/{job['id']}").json()
        if job["status"] != "succeeded":
            raise SystemExit(f"skeleton job {job['status']}: {job.get('error')}")
        return job["id"]


def looped(frames: list[dict], seconds: float, fps: float) -> list[dict]:
    """The take repeated until ``seconds`` long, its times continued."""
    out, n = [], int(seconds * fps)
    span = frames[-1]["t"] + 1.0 / fps
    k = 0
    while len(out) < n:
        for f in frames:
            if len(out) == n:
                break
            out.append({**f, "t": round(f["t"] + k * span, 6)})
        k += 1
    return out


async def stream(ws_url: str, start: dict, frames: list[dict], encoded: list[str], fps: float,
                 delay: float, res: dict) -> None:
    from websockets.asyncio.client import connect

    await asyncio.sleep(delay)
    sent: dict[int, float] = {}
    rtt, server, skipped, at = [], [], [], []
    t_first = [time.perf_counter()]
    async with connect(ws_url, max_size=2**22) as ws:
        await ws.send(json.dumps(start))

        async def reader():
            async for raw in ws:
                msg = json.loads(raw)
                if msg["type"] == "pose":
                    rtt.append(time.perf_counter() - sent[msg["frame"]])
                    at.append(sent[msg["frame"]] - t_first[0])
                    server.append(msg["server_ms"] / 1000.0)
                    skipped.extend(msg.get("skipped", []))
                elif msg["type"] == "end":
                    res["end"] = msg
                    return
                else:
                    res["error"] = msg
                    return

        task = asyncio.create_task(reader())
        t0 = t_first[0] = time.perf_counter()
        for i, f in enumerate(frames):
            due = t0 + f["t"] - frames[0]["t"]
            wait = due - time.perf_counter()
            if wait > 0:
                await asyncio.sleep(wait)
            sent[i] = time.perf_counter()
            await ws.send(encoded[i])
        await ws.send(json.dumps({"type": "end"}))
        await asyncio.wait_for(task, 120)
    res.update(sent=len(frames), rtt=rtt, server=server, skipped=skipped, at=at,
               late=max(0.0, time.perf_counter() - t0 - (frames[-1]["t"] - frames[0]["t"])))


def q(a, p) -> float:
    return float(np.percentile(np.asarray(a) * 1000.0, p)) if len(a) else float("nan")


async def run(url: str, skeleton: str, n: int, seconds: float, take: Path) -> dict:
    from armature.live.replay import replay_messages

    doc = replay_messages(take)
    fps = float(doc["fps"] or 30.0)
    frames = looped(doc["frames"], seconds, fps)
    ws_url = url.replace("http", "ws", 1) + f"/v1/live?skeleton={skeleton}&format={doc['format']}"
    results = [dict() for _ in range(n)]
    # encoded once, before any stream starts: encoding 600 frames takes the client's one
    # event loop ~20 ms per stream, which would hold back the replies of the streams
    # already running and count as their round trip
    encoded = [json.dumps(f) for f in frames]
    t0 = time.perf_counter()
    await asyncio.gather(*(stream(ws_url, doc["start"], frames, encoded, fps, k / (n * fps),
                                  results[k])
                           for k in range(n)))
    return {"results": results, "wall": time.perf_counter() - t0, "fps": fps,
            "frames_per_stream": len(frames)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--streams", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--url")
    ap.add_argument("--skeleton", help="a succeeded skeleton job id (with --url)")
    args = ap.parse_args()
    data = shared_data_dir()
    take = data / "kinect/v2_csv/Ges01_wavehand.csv"
    mesh = data / "cases/makehuman/mesh.ply"
    proc = None
    if args.url:
        url, skel = args.url, args.skeleton
    else:
        proc, url, _ = start_serve(1)
        skel = None
    try:
        if skel is None:
            skel = skeleton_job(url, mesh)
        # one short stream first: the server loads its compiled kernel (not timed)
        asyncio.run(run(url, skel, 1, 1.0, take))
        load0 = os.getloadavg()
        out = asyncio.run(run(url, skel, args.streams, args.seconds, take))
        load1 = os.getloadavg()
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(30)
    res = out["results"]
    errors = [r.get("error") for r in res if r.get("error")]
    rtt = sum((r.get("rtt", []) for r in res), [])
    server = sum((r.get("server", []) for r in res), [])
    sent = sum(r.get("sent", 0) for r in res)
    posed = len(rtt)
    skipped = sum(len(r.get("skipped", [])) for r in res)
    saved = sum(r["end"]["frames"] for r in res if "end" in r)
    print(f"{args.streams} streams x {out['frames_per_stream']} frames at {out['fps']:g} fps "
          f"({take.name}, looped), wall {out['wall']:.1f} s")
    print(f"frames sent {sent}, posed {posed}, skipped {skipped}, lost {sent - posed}, "
          f"recorded in the saved takes {saved}")
    print(f"round trip ms: p50 {q(rtt, 50):.2f}  p95 {q(rtt, 95):.2f}  p99 {q(rtt, 99):.2f}  "
          f"max {q(rtt, 100):.2f}")
    print(f"server ms:     p50 {q(server, 50):.2f}  p95 {q(server, 95):.2f}  "
          f"p99 {q(server, 99):.2f}  max {q(server, 100):.2f}")
    steady = [x for r in res for x, a in zip(r.get("rtt", []), r.get("at", []), strict=True)
              if a >= 2.0]
    steady_s = [x for r in res for x, a in zip(r.get("server", []), r.get("at", []), strict=True)
                if a >= 2.0]
    print(f"after the first 2 s: round trip p99 {q(steady, 99):.2f} ms, server p99 "
          f"{q(steady_s, 99):.2f} ms ({len(steady)} poses)")
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f} (1 min; {os.cpu_count()} CPUs)")
    where = [(k, r["skipped"][:5]) for k, r in enumerate(res) if r.get("skipped")]
    if where:
        print("skipped frames (stream, first numbers):", where[:5])
    if errors:
        print("errors:", errors[:3])
    ok = (not errors and sent == posed and q(rtt, 99) <= 20.0 and q(server, 99) <= 5.0)
    print("targets (p99 round trip <= 20 ms, server <= 5 ms, no frame lost):",
          "met" if ok else "NOT met")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
