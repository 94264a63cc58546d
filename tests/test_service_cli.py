"""`armature serve` starts uvicorn + one worker, prints the URL, runs a job end to end and
stops both on SIGTERM; `armature worker` rejects unknown queues in one line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import httpx

from tests.test_service_support import (
    ROOT,
    TINY_BVH,
    env_for,
    free_port,
    still_running,
    wait_job,
)


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                if int(fields[1]) == pid:
                    out.append(int(d))
            except OSError:
                continue
    return out


def _describe(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmd = f.read().replace(b"\0", b" ").decode(errors="replace")[:160]
        with open(f"/proc/{pid}/stat") as f:
            rest = f.read().rsplit(")", 1)[1].split()
        return f"{pid} state={rest[0]} ppid={rest[1]} {cmd}"
    except OSError:
        return f"{pid} (gone)"


def test_serve_runs_a_job_and_stops_cleanly_on_sigterm(tmp_path):
    port = free_port()
    env = env_for(tmp_path / "var", ARMATURE_HEARTBEAT_INTERVAL="0.5")
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from armature.cli import main; "
                             "sys.exit(main(sys.argv[1:]))", "serve", "--port", str(port)],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        first = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}" in first, first
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 30
        while True:
            try:
                if httpx.get(base + "/readyz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "serve did not become ready"
            time.sleep(0.2)
        with httpx.Client(base_url=base, timeout=10) as c:
            r = c.post("/v1/motions", files={"recording": ("w.bvh", TINY_BVH.encode())})
            assert r.status_code == 202
            job = wait_job(c, r.headers["location"], timeout=60)
            assert job["status"] == "succeeded", job
            assert c.get(job["links"]["motion.bvh"]).content == TINY_BVH.encode()
        workers = _children(proc.pid)
        assert workers, "no worker process"
        grand = [g for w in workers for g in _children(w)]
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
        assert proc.returncode == 0
        # children may take a moment to finish exiting on a loaded machine; left behind
        # means still running well after their parent returned
        left = still_running(workers + grand, 15)
        assert not left, f"worker processes left behind: {[_describe(p) for p in left]}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in _children(proc.pid):
            os.kill(p, signal.SIGKILL)


def test_worker_rejects_unknown_queue(tmp_path):
    r = subprocess.run([sys.executable, "-c", "import sys; from armature.cli import main; "
                        "sys.exit(main(sys.argv[1:]))", "worker", "--queues", "mesh,bogus"],
                       env=env_for(tmp_path / "var"), cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "bogus" in r.stderr


def test_migrations_go_up_and_down(tmp_path, monkeypatch):
    """The Alembic chain (app/alembic.ini, as an operator runs it) upgrades, downgrades to
    nothing and upgrades again, on SQLite and PostgreSQL."""
    from alembic import command
    from alembic.config import Config
    from alembic.runtime.migration import MigrationContext
    from sqlalchemy import inspect

    from app.db.session import get_engine
    from app.settings import Settings
    from tests.test_service_support import PgSchema, postgres_available

    cfg = Config(str(ROOT / "app/alembic.ini"))
    pg = PgSchema() if postgres_available() else None
    urls = [None] + ([pg.url] if pg else [])
    try:
        for url in urls:
            monkeypatch.setenv("ARMATURE_DATA_DIR", str(tmp_path / "var"))
            if url:
                monkeypatch.setenv("ARMATURE_DATABASE_URL", url)
            engine = get_engine(Settings().resolved_database_url)

            def state(engine=engine):
                with engine.connect() as c:
                    return (MigrationContext.configure(c).get_current_revision(),
                            set(inspect(c).get_table_names()))

            command.upgrade(cfg, "head")
            rev, tables = state()
            assert rev == "0002" and {"jobs", "retarget_cache"} <= tables
            command.downgrade(cfg, "base")
            rev, tables = state()
            assert rev is None and not ({"jobs", "retarget_cache"} & tables)
            command.upgrade(cfg, "head")
            assert state()[0] == "0002"
    finally:
        if pg is not None:
            pg.drop()
