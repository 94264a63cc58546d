"""Load test of `armature serve`: N concurrent clients submit and poll motion jobs for a
fixed time, while one more client (a separate process) fetches a cached
`GET /v1/retarget` every 50 ms; then the cached retarget latency on the idle service.

    .venv/bin/python bench/service.py [--clients 50] [--duration 60] [--workers 1] [--url URL]

Starts `armature serve` on a free port with a fresh data directory (embedded defaults:
SQLite WAL + filesystem broker + local storage) unless --url is given. Every submission
uses ?force=true so each one is a new job (no deduplication shortcut). Prints submission
p50/p99 latency, completed jobs/s, errors, and retarget p50/p99 (cached, with and
without If-None-Match), under the load and after it, with the machine's load average. Needs ../shared/data (Kinect CSVs, a case mesh).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from armature.shared_data import shared_data_dir  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_serve(workers: int) -> tuple[subprocess.Popen, str, str]:
    data = tempfile.mkdtemp(prefix="armature-bench-")
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARMATURE_")}
    env["ARMATURE_DATA_DIR"] = data
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from armature.cli import main; "
         "sys.exit(main(sys.argv[1:]))", "serve", "--port", str(port), "--concurrency",
         str(workers), "--log-level", "warning"],
        env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=open(Path(data) / "serve.log", "wb"))
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(url + "/readyz", timeout=1).status_code == 200:
                return proc, url, data
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise SystemExit("armature serve did not become ready")


def pct(a, q) -> float:
    return float(np.percentile(np.asarray(a) * 1000.0, q)) if len(a) else float("nan")


async def client_loop(c: httpx.AsyncClient, files: list[tuple[str, bytes]], stop_at: float,
                      k: int, stats: dict) -> None:
    i = k
    while time.monotonic() < stop_at:
        name, data = files[i % len(files)]
        i += 1
        t0 = time.perf_counter()
        try:
            r = await c.post("/v1/motions?force=true", files={"recording": (name, data)})
        except httpx.HTTPError as e:
            stats["errors"].append(f"submit: {type(e).__name__}")
            continue
        stats["submit"].append(time.perf_counter() - t0)
        stats["submit_server"].append(server_ms(r) / 1000.0)
        if r.status_code != 202:
            stats["errors"].append(f"submit {r.status_code}: {r.text[:120]}")
            continue
        href = r.headers["location"]
        while True:
            await asyncio.sleep(0.25)
            t1 = time.perf_counter()
            try:
                p = await c.get(href)
            except httpx.HTTPError as e:
                stats["errors"].append(f"poll: {type(e).__name__}")
                break
            stats["poll"].append(time.perf_counter() - t1)
            if p.status_code != 200:
                stats["errors"].append(f"poll {p.status_code}")
                break
            job = p.json()
            if job["status"] == "succeeded":
                stats["done"] += 1
                break
            if job["status"] in ("failed", "canceled"):
                stats["errors"].append(f"job {job['status']}: {job['error']}")
                break
            if time.monotonic() > stop_at + 120:  # the tail: still queued long after the end
                stats["unfinished"] += 1
                break


async def load(url: str, clients: int, duration: float, files) -> dict:
    stats = {"submit": [], "submit_server": [], "poll": [], "errors": [], "done": 0,
             "unfinished": 0}
    limits = httpx.Limits(max_connections=clients + 5, max_keepalive_connections=clients + 5)
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits) as c:
        t0 = time.monotonic()
        stop_at = t0 + duration
        await asyncio.gather(*(client_loop(c, files, stop_at, k, stats) for k in range(clients)))
        stats["elapsed"] = time.monotonic() - t0
    return stats


def server_ms(r: httpx.Response) -> float:
    """The API's own time for a request (its Server-Timing header), in ms."""
    for part in r.headers.get("server-timing", "").split(","):
        if part.strip().startswith("app;dur="):
            return float(part.strip()[8:])
    return float("nan")


def wait(c: httpx.Client, href: str, timeout=300) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = c.get(href).json()
        if job["status"] in ("succeeded", "failed", "canceled"):
            return job
        time.sleep(0.2)
    raise SystemExit(f"{href} did not finish")


def setup_retarget(url: str, shared: Path) -> tuple[str, float]:
    """A finished skeleton + motion and their retarget computed once: (query, seconds)."""
    with httpx.Client(base_url=url, timeout=300) as c:
        mesh = shared / "cases/cesiumman/mesh.ply"
        rec = shared / "kinect/v2_csv/Ges01_wavehand.csv"
        s = c.post("/v1/skeletons", files={"mesh": (mesh.name, mesh.read_bytes())})
        m = c.post("/v1/motions", files={"recording": (rec.name, rec.read_bytes())})
        s, m = wait(c, s.headers["location"]), wait(c, m.headers["location"])
        if s["status"] != "succeeded" or m["status"] != "succeeded":
            raise SystemExit(f"setup jobs failed: {s['error']} {m['error']}")
        q = f"/v1/retarget?skeleton={s['id']}&motion={m['id']}"
        t0 = time.perf_counter()
        first = c.get(q)
        assert first.status_code == 200, first.text
        return q, time.perf_counter() - t0


def retarget_latency(url: str, q: str, n: int, period: float = 0.0,
                     until: float | None = None) -> dict:
    """n cached GETs (or, with ``until``, one every ``period`` s until that monotonic
    time), each followed by the same GET with If-None-Match."""
    with httpx.Client(base_url=url, timeout=300) as c:
        first = c.get(q)
        etag = first.headers["etag"]
        full, cond, server, errors = [], [], [], 0
        i = 0
        while (i < n) if until is None else (time.monotonic() < until):
            i += 1
            if period:
                time.sleep(period)
            t0 = time.perf_counter()
            r = c.get(q)
            full.append(time.perf_counter() - t0)
            server.append(server_ms(r) / 1000.0)
            errors += r.status_code != 200 or r.content != first.content
            t0 = time.perf_counter()
            r = c.get(q, headers={"If-None-Match": etag})
            cond.append(time.perf_counter() - t0)
            errors += r.status_code != 304
        return {"full": full, "cond": cond, "server": server, "errors": errors,
                "bytes": len(first.content), "n": i}


def probe_main(url: str, q: str, seconds: float) -> int:
    """The under-load retarget client, run as its own process (so the 50 asyncio clients'
    event loop does not delay its requests): prints its samples as JSON."""
    import json

    rt = retarget_latency(url, q, 0, period=0.05, until=time.monotonic() + seconds)
    print(json.dumps(rt))
    return 0


def print_retarget(title: str, rt: dict) -> None:
    print(f"\n== GET /v1/retarget, cached: {title} ({rt['n']} x (200 + 304), {rt['bytes']} bytes)")
    print(f"200 full body    p50 {pct(rt['full'], 50):.1f} ms   p99 {pct(rt['full'], 99):.1f} ms")
    print(f"304 If-None-Match p50 {pct(rt['cond'], 50):.1f} ms   p99 {pct(rt['cond'], 99):.1f} ms")
    print(f"200, server side p50 {pct(rt['server'], 50):.1f} ms   p99 {pct(rt['server'], 99):.1f} ms"
          "   (Server-Timing: the API's own time, without client and scheduling delay)")
    print(f"errors           {rt['errors']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--workers", type=int, default=1, help="worker processes for `serve`")
    ap.add_argument("--retarget-requests", type=int, default=500)
    ap.add_argument("--url", help="an already running service")
    ap.add_argument("--probe", nargs=3, metavar=("URL", "QUERY", "SECONDS"),
                    help=argparse.SUPPRESS)  # internal: the under-load retarget client
    args = ap.parse_args()
    if args.probe:
        return probe_main(args.probe[0], args.probe[1], float(args.probe[2]))
    shared = shared_data_dir()
    if shared is None:
        raise SystemExit("needs ../shared/data")
    files = [(p.name, p.read_bytes()) for p in sorted((shared / "kinect/v2_csv").glob("*.csv"))]
    files.append(("joints_s01_e01.txt", (shared / "kinect/v1_utkinect/joints_s01_e01.txt").read_bytes()))
    proc = None
    if args.url:
        url = args.url
    else:
        proc, url, data = start_serve(args.workers)
        print(f"armature serve on {url}, data in {data}, {args.workers} worker process(es)")
    try:
        import json

        q, compute = setup_retarget(url, shared)
        print(f"retarget computed once in {compute * 1000:.0f} ms: {q}")
        load_avg = os.getloadavg()
        probe = subprocess.Popen([sys.executable, __file__, "--probe", url, q,
                                  str(args.duration)], stdout=subprocess.PIPE)
        st = asyncio.run(load(url, args.clients, args.duration, files))
        under = json.loads(probe.communicate(timeout=300)[0])
        load_after = os.getloadavg()
        print(f"\n== {args.clients} clients, {args.duration:.0f} s of submit+poll of motion jobs "
              f"(load average before: {load_avg[0]:.2f}, after: {load_after[0]:.2f}, "
              f"{os.cpu_count()} cores)")
        print(f"submissions      {len(st['submit'])}  ({len(st['submit']) / st['elapsed']:.1f}/s)")
        print(f"submit latency   p50 {pct(st['submit'], 50):.1f} ms   p99 {pct(st['submit'], 99):.1f} ms"
              f"   max {pct(st['submit'], 100):.1f} ms")
        print(f"submit, server   p50 {pct(st['submit_server'], 50):.1f} ms   p99 {pct(st['submit_server'], 99):.1f} ms"
              "   (Server-Timing)")
        print(f"poll latency     p50 {pct(st['poll'], 50):.1f} ms   p99 {pct(st['poll'], 99):.1f} ms"
              f"   ({len(st['poll'])} polls)")
        print(f"jobs completed   {st['done']} in {st['elapsed']:.1f} s = {st['done'] / st['elapsed']:.2f} jobs/s"
              f"   (unfinished at the end: {st['unfinished']})")
        print(f"errors           {len(st['errors'])}")
        for e in sorted(set(st["errors"]))[:10]:
            print(f"   {e}")
        print_retarget("under the load, one every 50 ms from a separate process", under)
        rt = retarget_latency(url, q, args.retarget_requests)
        print_retarget(f"after the load, sequential (load average {os.getloadavg()[0]:.2f})", rt)
        bad = len(st["errors"]) + rt["errors"] + under["errors"]
    finally:
        if proc is not None:
            proc.send_signal(signal.SIGTERM)
            proc.wait(60)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
