"""Durability (issue 9, item 4): with 20 jobs in flight, SIGKILL the API process and the
worker (main process and pool children, no cleanup), restart both: every accepted job ends
``succeeded`` or ``failed`` (none stuck), and every artifact downloads with the sha256 its
record holds. On the embedded defaults (filesystem broker + SQLite) and on Redis +
PostgreSQL. Real processes over HTTP on 127.0.0.1."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.test_bad_input_corpus import BVH_OK, v2_csv
from tests.test_service_support import (
    ROOT,
    PgSchema,
    RedisDb,
    env_for,
    free_port,
    postgres_available,
    redis_available,
    start_worker,
    stop,
    wait_http,
)

pytestmark = pytest.mark.slow

FAST = {"ARMATURE_HEARTBEAT_INTERVAL": "0.3", "ARMATURE_HEARTBEAT_TIMEOUT": "2",
        "ARMATURE_SWEEP_INTERVAL": "1", "ARMATURE_QUEUED_GRACE": "2",
        "ARMATURE_MAX_ATTEMPTS": "3"}
N_JOBS = 20


class Stack:
    def __init__(self, tmp: Path, **urls: str):
        self.tmp = tmp
        self.env = env_for(tmp / "var", **FAST, **urls)
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.api = self.worker = None

    def start_api(self):
        cmd = [sys.executable, "-c", "import sys; from armature.cli import main; "
               "sys.exit(main(sys.argv[1:]))", "serve", "--no-worker", "--port", str(self.port),
               "--log-level", "warning"]
        self.api = subprocess.Popen(cmd, env=self.env, cwd=ROOT, stdout=open(self.tmp / "api.log", "ab"),
                                    stderr=subprocess.STDOUT, start_new_session=True)
        wait_http(self.url + "/healthz", timeout=60)

    def start_worker(self):
        self.worker = start_worker(self.env, self.tmp / "worker.log")

    def kill_all(self):
        for p in (self.api, self.worker):
            stop(p, signal.SIGKILL)

    def close(self):
        for p in (self.api, self.worker):
            if p is not None:
                stop(p)

    def logs(self) -> str:
        return "".join((self.tmp / n).read_text(errors="replace")[-3000:]
                       for n in ("api.log", "worker.log") if (self.tmp / n).exists())


@pytest.fixture(params=["filesystem+sqlite", "redis+postgresql"])
def stack(request, tmp_path):
    cleanup = []
    if request.param == "filesystem+sqlite":
        st = Stack(tmp_path)
    else:
        if not (redis_available() and postgres_available()):
            pytest.skip("Redis on 127.0.0.1:6379 or PostgreSQL on 127.0.0.1:5432 is not reachable")
        pg, rdb = PgSchema(), RedisDb()
        cleanup += [pg.drop, rdb.release]
        st = Stack(tmp_path, ARMATURE_DATABASE_URL=pg.url, ARMATURE_BROKER_URL=rdb.url)
    yield st
    st.close()
    for fn in cleanup:
        fn()


def test_sigkill_api_and_worker_with_20_jobs_in_flight(stack):
    stack.start_api()
    stack.start_worker()
    # 2 min of 25 joints: long enough to be caught running (a 30 s take converts in ~50 ms)
    take = v2_csv(3600).encode()
    with httpx.Client(base_url=stack.url, timeout=30) as c:
        jobs = []
        for i in range(N_JOBS):
            name, data = (f"take{i}.csv", take) if i % 4 else (f"walk{i}.bvh", BVH_OK.encode())
            r = c.post("/v1/motions?force=true", files={"recording": (name, data)})
            assert r.status_code == 202, r.text
            jobs.append(r.json()["links"]["self"])
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            states = [c.get(h).json()["status"] for h in jobs]
            if "running" in states:
                break
            time.sleep(0.05)
        assert "running" in states, stack.logs()
        unfinished = sum(s in ("queued", "running") for s in states)
    stack.kill_all()  # mid-flight: no goodbye to the broker, no job record updated
    assert unfinished >= 5, f"only {unfinished} jobs were still in flight"
    stack.start_api()
    with httpx.Client(base_url=stack.url, timeout=30) as c:
        # what the records say with no worker alive: the job(s) killed mid-run. The kill can
        # also land between two jobs, when none was running.
        killed = [h for h in jobs if c.get(h).json()["status"] == "running"]
    stack.start_worker()
    with httpx.Client(base_url=stack.url, timeout=30) as c:
        deadline = time.monotonic() + 240
        while True:
            recs = [c.get(h).json() for h in jobs]
            if all(r["status"] in ("succeeded", "failed") for r in recs):
                break
            assert time.monotonic() < deadline, (
                [(r["status"], r["attempts"]) for r in recs], stack.logs())
            time.sleep(0.5)
        assert all(r["status"] == "succeeded" for r in recs), [
            (r["status"], r["error"]) for r in recs if r["status"] != "succeeded"]
        by_href = dict(zip(jobs, recs, strict=True))
        assert all(by_href[h]["attempts"] >= 2 for h in killed), killed  # they ran again
        for r in recs:
            assert r["artifacts"], r
            for art in r["artifacts"]:
                got = c.get(art["href"])
                assert got.status_code == 200
                assert hashlib.sha256(got.content).hexdigest() == art["sha256"]
                assert got.headers["etag"] == f'"{art["sha256"]}"' and len(got.content) == art["size"]
        # the restarted pair still takes new work
        r = c.post("/v1/motions?force=true", files={"recording": ("after.bvh", BVH_OK.encode())})
        href = r.json()["links"]["self"]
        deadline = time.monotonic() + 60
        while c.get(href).json()["status"] != "succeeded":
            assert time.monotonic() < deadline, stack.logs()
            time.sleep(0.2)
    assert os.path.exists(stack.tmp / "var")

