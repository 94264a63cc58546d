"""Mixed load on the service: C concurrent clients for D seconds doing uploads, polls,
downloads and retargets; then every accepted job is followed to its end (issue 9, item 6).

    .venv/bin/python bench/load.py [--setup serve|servers|both] [--clients 100] [--duration 60]
    .venv/bin/python bench/load.py --url http://127.0.0.1:8000 [--api-key K]

``serve``   : ``armature serve`` (API + one prefork worker; SQLite WAL, filesystem broker).
``servers`` : Redis (127.0.0.1:6379, a free db) + PostgreSQL
              (postgresql://postgres@127.0.0.1:5432/test, a private schema) + the API
              (``armature serve --no-worker``) + 2 ``armature worker`` processes.

Traffic goes to 127.0.0.1 only and stops at the deadline. The action mix per request
(weights, in this order): poll a job 45, download an artifact 20 (its body's sha256 must
match the job record), retarget a finished motion onto the skeleton 20 (cached after the
first time per pair), upload a new motion 15 (``?force=true``, so each is a new job: three
in four a small BVH kept as is, one in four a 2 s Kinect v2 CSV that the worker converts).
Inputs are generated (a mannequin mesh for the skeleton, synthetic recordings): no shared
data needed.

Prints requests/s, latency p50/p99 overall and per action, status counts, 5xx count, jobs
accepted / succeeded / failed / lost (still unfinished after the drain), sha256 mismatches.
Exit status 1 when there was a 5xx, a lost job, or a mismatch.
"""

from __future__ import annotations

import argparse
import asyncio
import hashlib
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

MIX = (("poll", 45), ("download", 20), ("retarget", 20), ("upload", 15))
FINISHED = ("succeeded", "failed", "canceled")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from armature.cli import main; "
            "sys.exit(main(sys.argv[1:]))", *args]


class Stack:
    """The processes of one setup; ``close()`` stops only what it started (by pid)."""

    def __init__(self, kind: str):
        self.kind = kind
        self.procs: list[subprocess.Popen] = []
        self.cleanup = []
        self.data = Path(tempfile.mkdtemp(prefix=f"armature-load-{kind}-"))
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("ARMATURE_")}
        self.env.update(ARMATURE_DATA_DIR=str(self.data), PYTHONUNBUFFERED="1",
                        ARMATURE_SWEEP_INTERVAL="5", ARMATURE_QUEUED_GRACE="10")
        port = free_port()
        self.url = f"http://127.0.0.1:{port}"
        log = open(self.data / "service.log", "ab")
        if kind == "serve":
            self._start(_cli("serve", "--port", str(port), "--log-level", "warning"), log)
        else:
            from tests.test_service_support import (
                PgSchema,
                RedisDb,
                postgres_available,
                redis_available,
            )

            if not (redis_available() and postgres_available()):
                raise SystemExit("Redis on 127.0.0.1:6379 or PostgreSQL on 127.0.0.1:5432 is not reachable")
            pg, rdb = PgSchema(), RedisDb()
            self.cleanup += [pg.drop, rdb.release]
            self.env.update(ARMATURE_DATABASE_URL=pg.url, ARMATURE_BROKER_URL=rdb.url)
            self._start(_cli("serve", "--port", str(port), "--no-worker", "--log-level", "warning"), log)
            for i in range(2):
                self._start(_cli("worker", "--queues", "mesh,motion", "--hostname",
                                 f"load{i}@%h", "--log-level", "warning"), log)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/readyz", timeout=2).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        self.close()
        raise SystemExit(f"the {kind} setup did not become ready; see {self.data}/service.log")

    def _start(self, cmd, log) -> None:
        self.procs.append(subprocess.Popen(cmd, env=self.env, cwd=ROOT, stdout=log,
                                           stderr=subprocess.STDOUT, start_new_session=True))

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for fn in self.cleanup:
            fn()


# -- inputs ---------------------------------------------------------------------------------

def make_inputs() -> dict[str, bytes]:
    from armature.synthetic import make_mannequin
    from tests.test_bad_input_corpus import BVH_OK, v2_csv

    man = make_mannequin("t", target_vertices=3000)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in man.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in man.faces]
    return {"mesh.obj": ("\n".join(lines) + "\n").encode(), "walk.bvh": BVH_OK.encode(),
            "take.csv": v2_csv(60).encode()}


# -- the load --------------------------------------------------------------------------------

class Stats:
    def __init__(self):
        self.lat = defaultdict(list)      # action -> seconds
        self.status = Counter()           # (action, status)
        self.errors = Counter()           # transport errors
        self.jobs: dict[str, str] = {}    # accepted job id -> href
        self.done: dict[str, dict] = {}   # job id -> last seen finished record
        self.mismatch = 0
        self.examples_5xx: list[str] = []


async def _wait_ok(c: httpx.AsyncClient, href: str, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = (await c.get(href)).json()
        if job["status"] in FINISHED or time.monotonic() > deadline:
            return job
        await asyncio.sleep(0.3)


async def client_loop(c: httpx.AsyncClient, st: Stats, inputs, skeleton: str, stop_at: float,
                      rng: random.Random) -> None:
    actions, weights = zip(*MIX, strict=True)
    while time.monotonic() < stop_at:
        action = rng.choices(actions, weights)[0]
        ids = list(st.jobs)
        done_ok = [j for j, rec in st.done.items() if rec["status"] == "succeeded"]
        t0 = time.perf_counter()
        try:
            if action == "upload" or not ids:
                action = "upload"
                name = "take.csv" if rng.random() < 0.25 else "walk.bvh"
                r = await c.post("/v1/motions?force=true", files={"recording": (name, inputs[name])})
                if r.status_code in (200, 202):
                    job = r.json()
                    st.jobs[job["id"]] = job["links"]["self"]
            elif action == "poll":
                jid = rng.choice(ids)
                r = await c.get(st.jobs[jid])
                if r.status_code == 200 and r.json()["status"] in FINISHED:
                    st.done[jid] = r.json()
            elif action == "download":
                if not done_ok:
                    continue
                rec = st.done[rng.choice(done_ok)]
                art = rec["artifacts"][0]
                r = await c.get(art["href"])
                if r.status_code == 200 and hashlib.sha256(r.content).hexdigest() != art["sha256"]:
                    st.mismatch += 1
            else:  # retarget: only motions from the CSV have a body to retarget
                body = [j for j in done_ok if st.done[j]["input"]["filename"] == "take.csv"]
                if not body:
                    continue
                r = await c.get("/v1/retarget", params={"skeleton": skeleton, "motion": rng.choice(body)})
        except httpx.HTTPError as e:
            st.errors[f"{action}: {type(e).__name__}"] += 1
            continue
        st.lat[action].append(time.perf_counter() - t0)
        st.status[(action, r.status_code)] += 1
        if r.status_code >= 500 and len(st.examples_5xx) < 5:
            st.examples_5xx.append(f"{action} {r.request.url.path} -> {r.status_code}: {r.text[:200]}")


async def run(url: str, clients: int, duration: float, drain: float, api_key: str | None) -> dict:
    inputs = make_inputs()
    headers = {"X-API-Key": api_key} if api_key else {}
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(base_url=url, timeout=60, limits=limits, headers=headers) as c:
        # the skeleton every retarget uses (a mannequin: a few seconds of mesh work)
        r = await c.post("/v1/skeletons?force=true", files={"mesh": ("mannequin.obj", inputs["mesh.obj"])})
        r.raise_for_status()
        sk = await _wait_ok(c, r.json()["links"]["self"], 300)
        if sk["status"] != "succeeded":
            raise SystemExit(f"the setup skeleton job did not succeed: {sk['error']}")
        st = Stats()
        t_start = time.monotonic()
        stop_at = t_start + duration
        await asyncio.gather(*(client_loop(c, st, inputs, sk["id"], stop_at, random.Random(i))
                               for i in range(clients)))
        elapsed = time.monotonic() - t_start
        # drain: follow every accepted job to its end
        t_drain = time.monotonic()
        pending = [j for j in st.jobs if j not in st.done]
        while pending and time.monotonic() - t_drain < drain:
            recs = await asyncio.gather(*(c.get(st.jobs[j]) for j in pending[:200]))
            for j, rr in zip(pending[:200], recs, strict=True):
                if rr.status_code == 200 and rr.json()["status"] in FINISHED:
                    st.done[j] = rr.json()
            pending = [j for j in st.jobs if j not in st.done]
            if pending:
                await asyncio.sleep(1.0)
        drain_s = time.monotonic() - t_drain
    return summarize(st, elapsed, drain_s, clients)


def pct(a, q) -> float:
    return float(np.percentile(np.asarray(a) * 1000.0, q)) if a else float("nan")


def summarize(st: Stats, elapsed: float, drain_s: float, clients: int) -> dict:
    all_lat = [x for v in st.lat.values() for x in v]
    n5 = sum(n for (_, s), n in st.status.items() if s >= 500)
    outcome = Counter(rec["status"] for rec in st.done.values())
    return {
        "clients": clients, "seconds": round(elapsed, 1), "requests": len(all_lat),
        "rps": round(len(all_lat) / elapsed, 1), "p50_ms": round(pct(all_lat, 50), 1),
        "p99_ms": round(pct(all_lat, 99), 1),
        "per_action": {a: {"n": len(v), "p50_ms": round(pct(v, 50), 1), "p99_ms": round(pct(v, 99), 1)}
                       for a, v in sorted(st.lat.items())},
        "status": {f"{a} {s}": n for (a, s), n in sorted(st.status.items())},
        "transport_errors": dict(st.errors), "5xx": n5, "examples_5xx": st.examples_5xx,
        "jobs_accepted": len(st.jobs), "jobs_succeeded": outcome.get("succeeded", 0),
        "jobs_failed": outcome.get("failed", 0), "jobs_canceled": outcome.get("canceled", 0),
        "jobs_lost": len(st.jobs) - len(st.done), "drain_s": round(drain_s, 1),
        "sha256_mismatches": st.mismatch,
    }


def report(name: str, s: dict) -> None:
    load = os.getloadavg()
    print(f"\n== {name}: {s['clients']} clients, {s['seconds']} s (load average {load[0]:.1f} on "
          f"{os.cpu_count()} cores)")
    print(f"requests {s['requests']}  {s['rps']} req/s  p50 {s['p50_ms']} ms  p99 {s['p99_ms']} ms  "
          f"5xx {s['5xx']}  transport errors {sum(s['transport_errors'].values())}")
    for a, v in s["per_action"].items():
        print(f"  {a:9s} n={v['n']:6d}  p50 {v['p50_ms']:8.1f} ms  p99 {v['p99_ms']:8.1f} ms")
    print("  status: " + ", ".join(f"{k}: {n}" for k, n in s["status"].items()))
    print(f"jobs accepted {s['jobs_accepted']}  succeeded {s['jobs_succeeded']}  failed "
          f"{s['jobs_failed']}  lost {s['jobs_lost']}  (drained in {s['drain_s']} s)  "
          f"sha256 mismatches {s['sha256_mismatches']}")
    for ex in s["examples_5xx"]:
        print("  5xx:", ex)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setup", choices=["serve", "servers", "both"], default="both")
    ap.add_argument("--url", help="an already running service on 127.0.0.1 (no setup started)")
    ap.add_argument("--api-key", help="X-API-Key to send (a service with ARMATURE_API_KEYS)")
    ap.add_argument("--clients", type=int, default=100)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--drain", type=float, default=300.0, help="seconds to wait for accepted jobs")
    a = ap.parse_args()
    if not 0 < a.duration <= 600:
        ap.error("--duration must be in (0, 600] seconds")
    ok = True
    if a.url:
        host = httpx.URL(a.url).host
        if host not in ("127.0.0.1", "localhost", "::1"):
            ap.error("load traffic goes to this machine only (127.0.0.1)")
        runs = [("url", None)]
    else:
        runs = [(k, k) for k in (["serve", "servers"] if a.setup == "both" else [a.setup])]
    for name, kind in runs:
        stack = Stack(kind) if kind else None
        try:
            s = asyncio.run(run(stack.url if stack else a.url, a.clients, a.duration, a.drain, a.api_key))
        finally:
            if stack:
                stack.close()
        report(name, s)
        ok &= s["5xx"] == 0 and s["jobs_lost"] == 0 and s["sha256_mismatches"] == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
