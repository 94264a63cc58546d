"""Mixed load on the service: C concurrent clients for D seconds doing uploads, polls,
downloads and retargets; then every accepted job is followed to its end (issue 9, item 6).

    .venv/bin/python bench/load.py [--setup serve|servers|both] [--clients 100] [--duration 60]
        [--baseline REV] [--rounds N]
    .venv/bin/python bench/load.py --url http://127.0.0.1:8000 [--api-key K]

``--baseline REV`` (e.g. ``4d88239``, the main before issue 26) runs that revision's
service (a temporary git worktree, :class:`bench.Baseline`) and this tree's back to back
on each setup, ``--rounds`` times alternating, and ends with one table of both.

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

Prints requests/s, latency p50/p99 overall and per action (as the client waited, and as
the server's ``Server-Timing: app;dur`` says it worked on it: the difference is time in
queues -- the listen backlog, the event loop, the CPU), status counts, 5xx count, jobs
accepted / succeeded / failed / lost (still unfinished after the drain), sha256
mismatches, and the CPU time each part used during the load (API processes, workers, this
client; "compute" is the API's child processes computing first-time retargets and rigged
GLBs, when the API runs several uvicorn processes; and on ``servers`` the PostgreSQL and Redis servers, which share the same cores)
per request: on a shared machine the steadier figure, and their sum times the request
rate is what the cores must give. The load average before and after each run says how
busy the machine was.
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
    """The processes of one setup; ``close()`` stops only what it started (by pid).

    ``baseline``: a :class:`bench.Baseline` whose revision runs instead of this tree."""

    def __init__(self, kind: str, baseline=None):
        self.kind = kind
        self.procs: list[subprocess.Popen] = []
        self.roles: list[str] = []
        self.cleanup = []
        self.data = Path(tempfile.mkdtemp(prefix=f"armature-load-{kind}-"))
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("ARMATURE_")}
        self.env.update(ARMATURE_DATA_DIR=str(self.data), PYTHONUNBUFFERED="1",
                        ARMATURE_SWEEP_INTERVAL="5", ARMATURE_QUEUED_GRACE="10")
        self.python, self.cwd = sys.executable, ROOT
        if baseline is not None:
            self.env = baseline.env(self.env)
            self.python, self.cwd = baseline.python, baseline.tree
        port = free_port()
        self.url = f"http://127.0.0.1:{port}"
        log = open(self.data / "service.log", "ab")
        if kind == "serve":
            self._start(self._cli("serve", "--port", str(port), "--log-level", "warning"), log,
                        "serve")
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
            self._start(self._cli("serve", "--port", str(port), "--no-worker", "--log-level",
                                  "warning"), log, "api")
            for i in range(2):
                self._start(self._cli("worker", "--queues", "mesh,motion", "--hostname",
                                      f"load{i}@%h", "--log-level", "warning"), log, "worker")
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

    def _cli(self, *args: str) -> list[str]:
        return [self.python, *_cli(*args)[1:]]

    def _start(self, cmd, log, role: str) -> None:
        self.procs.append(subprocess.Popen(cmd, env=self.env, cwd=self.cwd, stdout=log,
                                           stderr=subprocess.STDOUT, start_new_session=True))
        self.roles.append(role)

    def cpu(self) -> dict[str, float]:
        """CPU seconds (user + system) used so far by the processes of each role: every
        process started and its descendants (uvicorn workers, the Celery pool, the worker
        ``armature serve`` starts), a process whose command line names ``worker`` (and
        its pool children) counted as worker, the rest as API."""
        tick = os.sysconf("SC_CLK_TCK")
        stat: dict[int, tuple[int, float]] = {}
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                try:
                    f = (d / "stat").read_text().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                stat[int(d.name)] = (int(f[1]), (int(f[11]) + int(f[12])) / tick)
        kids: dict[int, list[int]] = defaultdict(list)
        for pid, (ppid, _) in stat.items():
            kids[ppid].append(pid)
        out = {"api": 0.0, "worker": 0.0}
        if self.kind == "servers":  # the servers share these cores too
            out.update(database=0.0, broker=0.0)
            for pid in stat:
                role = _server_role(pid)
                if role:
                    out[role] += stat[pid][1]
        out["compute"] = 0.0
        todo = [(p.pid, "api", False) for p in self.procs]
        while todo:
            pid, role, spawned_parent = todo.pop()
            if pid not in stat:
                continue
            spawned = _is_spawned(pid)
            if role == "api" and _is_worker(pid):
                role = "worker"
            elif role == "api" and spawned and spawned_parent:
                role = "compute"  # a spawned child of a uvicorn worker: app.compute's pool
            out[role] += stat[pid][1]
            todo += [(k, role, spawned) for k in kids.get(pid, [])]
        return out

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


def _server_role(pid: int) -> str | None:
    """"database" for a PostgreSQL process (the postmaster and every backend, of any
    client: nothing else uses it during a run), "broker" for redis-server, else None."""
    try:
        comm = Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None
    return {"postgres": "database", "redis-server": "broker"}.get(comm)


def _cmdline(pid: int) -> list[bytes]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return []


def _is_spawned(pid: int) -> bool:
    """A child made by multiprocessing's spawn (a uvicorn worker, or a child of one)."""
    return any(b"spawn_main" in a for a in _cmdline(pid))


def _is_worker(pid: int) -> bool:
    """A Celery worker process (``armature worker``), not the API."""
    return b"worker" in _cmdline(pid)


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
        self.server = defaultdict(list)   # action -> seconds the server says it worked
        self.status = Counter()           # (action, status)
        self.errors = Counter()           # transport errors
        self.jobs: dict[str, str] = {}    # accepted job id -> href
        self.done: dict[str, dict] = {}   # job id -> last seen finished record
        self.mismatch = 0
        self.examples_5xx: list[str] = []
        # kept as lists as they grow, so that picking one costs nothing per request
        self.ids: list[str] = []
        self.ok: list[str] = []           # succeeded jobs
        self.ok_csv: list[str] = []       # succeeded jobs of a Kinect take (retargetable)

    def finished(self, jid: str, rec: dict) -> None:
        if jid not in self.done and rec["status"] == "succeeded":
            self.ok.append(jid)
            if rec["input"]["filename"] == "take.csv":
                self.ok_csv.append(jid)
        self.done[jid] = rec


class Reply:
    """What the load needs of a response: status, headers, body (read in full)."""

    __slots__ = ("status_code", "headers", "content", "path")

    def __init__(self, status: int, headers, content: bytes, path: str):
        self.status_code, self.headers, self.content, self.path = status, headers, content, path

    def json(self):
        import json

        return json.loads(self.content)


class Client:
    """The load's HTTP client: aiohttp, one keep-alive connection per simulated client.

    Why not httpx (the service's tests use it): its asyncio client cost ~3.5 ms of CPU a
    request here against ~0.2 ms for aiohttp's, and the load runs on the machine it
    measures -- at 100 req/s httpx alone took a core, so the client, not the service, set
    the pace (the figures before issue 26 were taken with it)."""

    def __init__(self, base: str, clients: int, headers: dict):
        import aiohttp

        self.base = base
        self.session = aiohttp.ClientSession(
            connector=aiohttp.TCPConnector(limit=clients, force_close=False),
            timeout=aiohttp.ClientTimeout(total=60), headers=headers)
        self.errors = (aiohttp.ClientError, asyncio.TimeoutError)

    async def get(self, path: str, params: dict | None = None) -> Reply:
        async with self.session.get(self.base + path, params=params) as r:
            return Reply(r.status, r.headers, await r.read(), path)

    async def post_file(self, path: str, field: str, name: str, data: bytes) -> Reply:
        import aiohttp

        form = aiohttp.FormData()
        form.add_field(field, data, filename=name, content_type="application/octet-stream")
        async with self.session.post(self.base + path, data=form) as r:
            return Reply(r.status, r.headers, await r.read(), path)

    async def close(self) -> None:
        await self.session.close()


def server_time(r: Reply) -> float | None:
    """Seconds from ``Server-Timing: app;dur=<ms>``."""
    v = r.headers.get("server-timing", "")
    if v.startswith("app;dur="):
        try:
            return float(v[8:].split(",")[0]) / 1000.0
        except ValueError:
            return None
    return None


async def _wait_ok(c: Client, href: str, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = (await c.get(href)).json()
        if job["status"] in FINISHED or time.monotonic() > deadline:
            return job
        await asyncio.sleep(0.3)


async def client_loop(c: Client, st: Stats, inputs, skeleton: str, stop_at: float,
                      rng: random.Random) -> None:
    actions, weights = zip(*MIX, strict=True)
    while time.monotonic() < stop_at:
        action = rng.choices(actions, weights)[0]
        if (action == "download" and not st.ok) or (action == "retarget" and not st.ok_csv):
            await asyncio.sleep(0.01)  # nothing to fetch yet: do not spin
            continue
        t0 = time.perf_counter()
        try:
            if action == "upload" or not st.ids:
                action = "upload"
                name = "take.csv" if rng.random() < 0.25 else "walk.bvh"
                r = await c.post_file("/v1/motions?force=true", "recording", name, inputs[name])
                if r.status_code in (200, 202):
                    job = r.json()
                    st.jobs[job["id"]] = job["links"]["self"]
                    st.ids.append(job["id"])
            elif action == "poll":
                jid = rng.choice(st.ids)
                r = await c.get(st.jobs[jid])
                if r.status_code == 200:
                    rec = r.json()
                    if rec["status"] in FINISHED:
                        st.finished(jid, rec)
            elif action == "download":
                rec = st.done[rng.choice(st.ok)]
                art = rec["artifacts"][0]
                r = await c.get(art["href"])
                if r.status_code == 200 and hashlib.sha256(r.content).hexdigest() != art["sha256"]:
                    st.mismatch += 1
            else:  # retarget: only motions from the CSV have a body to retarget
                r = await c.get("/v1/retarget", params={"skeleton": skeleton,
                                                        "motion": rng.choice(st.ok_csv)})
        except c.errors as e:
            st.errors[f"{action}: {type(e).__name__}"] += 1
            continue
        st.lat[action].append(time.perf_counter() - t0)
        srv = server_time(r)
        if srv is not None:
            st.server[action].append(srv)
        st.status[(action, r.status_code)] += 1
        if r.status_code >= 500 and len(st.examples_5xx) < 5:
            st.examples_5xx.append(f"{action} {r.path} -> {r.status_code}: {r.content[:200]!r}")


async def run(url: str, clients: int, duration: float, drain: float, api_key: str | None,
              cpu=None) -> dict:
    inputs = make_inputs()
    headers = {"X-API-Key": api_key} if api_key else {}
    c = Client(url, clients, headers)
    try:
        # the skeleton every retarget uses (a mannequin: a few seconds of mesh work)
        r = await c.post_file("/v1/skeletons?force=true", "mesh", "mannequin.obj", inputs["mesh.obj"])
        if r.status_code not in (200, 202):
            raise SystemExit(f"the setup skeleton upload failed: {r.status_code} {r.content[:300]!r}")
        sk = await _wait_ok(c, r.json()["links"]["self"], 300)
        if sk["status"] != "succeeded":
            raise SystemExit(f"the setup skeleton job did not succeed: {sk['error']}")
        st = Stats()
        cpu0 = cpu() if cpu else {}
        client0 = time.process_time()
        t_start = time.monotonic()
        stop_at = t_start + duration
        await asyncio.gather(*(client_loop(c, st, inputs, sk["id"], stop_at, random.Random(i))
                               for i in range(clients)))
        elapsed = time.monotonic() - t_start
        used = {k: v - cpu0[k] for k, v in cpu().items()} if cpu else {}
        used["client"] = time.process_time() - client0
        # drain: follow every accepted job to its end
        t_drain = time.monotonic()
        pending = [j for j in st.jobs if j not in st.done]
        while pending and time.monotonic() - t_drain < drain:
            recs = await asyncio.gather(*(c.get(st.jobs[j]) for j in pending[:200]))
            for j, rr in zip(pending[:200], recs, strict=True):
                if rr.status_code == 200 and rr.json()["status"] in FINISHED:
                    st.finished(j, rr.json())
            pending = [j for j in st.jobs if j not in st.done]
            if pending:
                await asyncio.sleep(1.0)
        drain_s = time.monotonic() - t_drain
    finally:
        await c.close()
    return summarize(st, elapsed, drain_s, clients, used)


def pct(a, q) -> float:
    return float(np.percentile(np.asarray(a) * 1000.0, q)) if a else float("nan")


def summarize(st: Stats, elapsed: float, drain_s: float, clients: int, cpu: dict) -> dict:
    all_lat = [x for v in st.lat.values() for x in v]
    all_srv = [x for v in st.server.values() for x in v]
    n5 = sum(n for (_, s), n in st.status.items() if s >= 500)
    outcome = Counter(rec["status"] for rec in st.done.values())
    return {
        "clients": clients, "seconds": round(elapsed, 1), "requests": len(all_lat),
        "rps": round(len(all_lat) / elapsed, 1), "p50_ms": round(pct(all_lat, 50), 1),
        "p99_ms": round(pct(all_lat, 99), 1),
        "server_p50_ms": round(pct(all_srv, 50), 1), "server_p99_ms": round(pct(all_srv, 99), 1),
        "per_action": {a: {"n": len(v), "p50_ms": round(pct(v, 50), 1), "p99_ms": round(pct(v, 99), 1),
                           "server_p50_ms": round(pct(st.server[a], 50), 1),
                           "server_p99_ms": round(pct(st.server[a], 99), 1)}
                       for a, v in sorted(st.lat.items())},
        "cpu_ms_per_request": {k: round(1000.0 * v / max(1, len(all_lat)), 2) for k, v in cpu.items()},
        "status": {f"{a} {s}": n for (a, s), n in sorted(st.status.items())},
        "transport_errors": dict(st.errors), "5xx": n5, "examples_5xx": st.examples_5xx,
        "jobs_accepted": len(st.jobs), "jobs_succeeded": outcome.get("succeeded", 0),
        "jobs_failed": outcome.get("failed", 0), "jobs_canceled": outcome.get("canceled", 0),
        "jobs_lost": len(st.jobs) - len(st.done), "drain_s": round(drain_s, 1),
        "sha256_mismatches": st.mismatch,
    }


def report(name: str, s: dict) -> None:
    print(f"\n== {name}: {s['clients']} clients, {s['seconds']} s (load average "
          f"{s.get('load_before', 0):.1f} before, {s.get('load_after', 0):.1f} after, on "
          f"{os.cpu_count()} cores)")
    print(f"requests {s['requests']}  {s['rps']} req/s  p50 {s['p50_ms']} ms  p99 {s['p99_ms']} ms  "
          f"(server: p50 {s['server_p50_ms']} ms, p99 {s['server_p99_ms']} ms)  "
          f"5xx {s['5xx']}  transport errors {sum(s['transport_errors'].values())}")
    for a, v in s["per_action"].items():
        print(f"  {a:9s} n={v['n']:6d}  p50 {v['p50_ms']:8.1f} ms  p99 {v['p99_ms']:8.1f} ms   "
              f"server p50 {v['server_p50_ms']:7.1f} ms  p99 {v['server_p99_ms']:7.1f} ms")
    print("  CPU per request: " + ", ".join(f"{k} {v:.2f} ms" for k, v in
                                           s["cpu_ms_per_request"].items()))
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
    ap.add_argument("--baseline", metavar="REV", help="also run this git revision's service "
                    "(e.g. 4d88239), back to back with this tree's, and print both")
    ap.add_argument("--rounds", type=int, default=1, help="with --baseline: alternate this many "
                    "times (baseline first in odd rounds, this tree first in even ones)")
    ap.add_argument("--json", help="also write every run's figures to this JSON file")
    a = ap.parse_args()
    if not 0 < a.duration <= 600:
        ap.error("--duration must be in (0, 600] seconds")
    ok = True
    if a.url:
        host = httpx.URL(a.url).host
        if host not in ("127.0.0.1", "localhost", "::1"):
            ap.error("load traffic goes to this machine only (127.0.0.1)")
        runs = [("url", None, None)]
    else:
        kinds = ["serve", "servers"] if a.setup == "both" else [a.setup]
        runs = []
        for k in kinds:
            for i in range(max(1, a.rounds) if a.baseline else 1):
                pair = [("baseline", k), ("this tree", k)] if a.baseline else [("this tree", k)]
                runs += [(f"{who} / {k}", k, who) for who, k in (pair if i % 2 == 0 else pair[::-1])]
    base = None
    if a.baseline:
        sys.path.insert(0, str(ROOT))
        from bench import Baseline

        base = Baseline(a.baseline)
    results = []
    try:
        for name, kind, who in runs:
            if who == "baseline":
                name = f"{base.rev} ({base.commit}) / {kind}"
            load_before = os.getloadavg()[0]
            stack = Stack(kind, base if who == "baseline" else None) if kind else None
            try:
                s = asyncio.run(run(stack.url if stack else a.url, a.clients, a.duration, a.drain,
                                    a.api_key, stack.cpu if stack else None))
            finally:
                if stack:
                    stack.close()
            s.update(name=name, load_before=load_before, load_after=os.getloadavg()[0])
            report(name, s)
            results.append(s)
            ok &= s["5xx"] == 0 and s["jobs_lost"] == 0 and s["sha256_mismatches"] == 0
    finally:
        if base is not None:
            base.close()
    if len(results) > 1:
        table(results)
    if a.json:
        import json

        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0 if ok else 1


def table(results: list[dict]) -> None:
    """All runs in one Markdown table (the README's and the closing notes' layout)."""
    print("\n| run | load avg | req/s | p50 | p99 | server p99 | 5xx | jobs accepted / done / lost "
          "| drained | CPU ms/request (API, its compute children, worker, client; database, broker) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s in results:
        c = s["cpu_ms_per_request"]
        done = s["jobs_succeeded"] + s["jobs_failed"] + s["jobs_canceled"]
        print(f"| {s['name']} | {s['load_before']:.1f}-{s['load_after']:.1f} | {s['rps']} | "
              f"{s['p50_ms']:.0f} ms | {s['p99_ms']:.0f} ms | {s['server_p99_ms']:.0f} ms | "
              f"{s['5xx']} | {s['jobs_accepted']} / {done} / {s['jobs_lost']} | {s['drain_s']} s | "
              f"{c.get('api', 0):.2f}, {c.get('compute', 0):.2f}, {c.get('worker', 0):.2f}, "
              f"{c.get('client', 0):.2f}"
              + (f"; {c['database']:.2f}, {c['broker']:.2f}" if "database" in c else "") + " |")


if __name__ == "__main__":
    sys.exit(main())
