"""Helpers shared by the service tests (no tests here; the name keeps it among the service files)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
REDIS_URL = os.environ.get("ARMATURE_TEST_REDIS", "redis://127.0.0.1:6379")
PG_URL = os.environ.get("ARMATURE_TEST_POSTGRES", "postgresql://postgres@127.0.0.1:5432/test")

TINY_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.033333
0 90 0 0 0 0 0 0 0
1 90 0 5 0 0 10 0 0
2 90 0 10 0 0 20 0 0
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def redis_available() -> bool:
    try:
        import redis

        redis.Redis.from_url(REDIS_URL, socket_connect_timeout=1).ping()
        return True
    except Exception:
        return False


def postgres_available() -> bool:
    try:
        import psycopg

        psycopg.connect(PG_URL, connect_timeout=2).close()
        return True
    except Exception:
        return False


class PgSchema:
    """A private PostgreSQL schema per test run, so parallel runs never share tables."""

    def __init__(self):
        import psycopg

        self.name = f"t_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(PG_URL, autocommit=True) as c:
            c.execute(f'CREATE SCHEMA "{self.name}"')
        sep = "&" if "?" in PG_URL else "?"
        self.url = f"{PG_URL}{sep}options=-csearch_path%3D{self.name}"

    def drop(self):
        import psycopg

        with psycopg.connect(PG_URL, autocommit=True) as c:
            c.execute(f'DROP SCHEMA IF EXISTS "{self.name}" CASCADE')


class RedisDb:
    """A Redis URL on a database number nobody else uses right now (a lock key per db)."""

    def __init__(self):
        import redis

        for db in range(15, 1, -1):
            r = redis.Redis.from_url(f"{REDIS_URL}/{db}")
            if r.set("armature-test-lock", uuid.uuid4().hex, nx=True, ex=600):
                self.db, self.client = db, r
                self.url = f"{REDIS_URL}/{db}"
                for key in r.scan_iter():
                    if key != b"armature-test-lock":
                        r.delete(key)
                return
        raise RuntimeError("no free Redis database for tests")

    def release(self):
        self.client.flushdb()


def env_for(data_dir: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ARMATURE_")}
    if "ARMATURE_SHARED_DATA" in os.environ:
        env["ARMATURE_SHARED_DATA"] = os.environ["ARMATURE_SHARED_DATA"]
    env.update(ARMATURE_DATA_DIR=str(data_dir), PYTHONUNBUFFERED="1")
    env.update(extra)
    return env


def start_worker(env: dict, log: Path, queues: str = "mesh,motion") -> subprocess.Popen:
    cmd = [sys.executable, "-c", "import sys; from armature.cli import main; "
           "sys.exit(main(sys.argv[1:]))", "worker", "--queues", queues, "--log-level", "info"]
    return subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=open(log, "ab"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen, sig=None, timeout: float = 20) -> None:
    import signal

    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, sig or signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def wait_job(client, href: str, timeout: float = 120, until=("succeeded", "failed", "canceled")):
    deadline = time.monotonic() + timeout
    while True:
        r = client.get(href)
        assert r.status_code == 200, r.text
        job = r.json()
        if job["status"] in until:
            return job
        if time.monotonic() > deadline:
            raise AssertionError(f"job still {job['status']} after {timeout}s: {job}")
        time.sleep(0.1)


def wait_http(url: str, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if httpx.get(url, timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"{url} did not answer within {timeout}s")


def start_moto() -> tuple[subprocess.Popen, str]:
    """moto's standalone S3-compatible server on a free port: (process, endpoint URL)."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p",
                             str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while True:
        try:
            httpx.get(url, timeout=1)
            return proc, url
        except httpx.HTTPError:
            if time.monotonic() > deadline or proc.poll() is not None:
                proc.kill()
                raise RuntimeError("moto server did not start") from None
            time.sleep(0.2)


def process_alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie (Linux /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def still_running(pids, timeout: float) -> list[int]:
    """The ``pids`` still alive after waiting up to ``timeout`` s for them to end."""
    deadline = time.monotonic() + timeout
    while (left := [p for p in pids if process_alive(p)]) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left
