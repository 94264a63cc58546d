"""End to end with real worker processes (`armature worker`), on both embedded defaults
(filesystem broker + SQLite) and servers (Redis + PostgreSQL): a shared mesh and Kinect
recording go through to a downloaded, retargeted BVH that the scorer accepts; a worker
SIGKILLed mid-job loses nothing; a job that crashes its worker ends ``failed``.

The API runs in-process (httpx ASGI client) on the same database, broker and storage.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from fastapi.testclient import TestClient  # noqa: E402

from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402
from tests.test_service_support import (  # noqa: E402
    ROOT,
    PgSchema,
    RedisDb,
    env_for,
    postgres_available,
    redis_available,
    start_worker,
    stop,
    wait_job,
)

pytestmark = pytest.mark.slow

# short intervals so recovery is quick, but a heartbeat timeout wide enough for a machine
# whose cores are shared with other work (a late beat must not look like a dead worker)
FAST = {"heartbeat_interval": "0.3", "heartbeat_timeout": "5", "sweep_interval": "1",
        "queued_grace": "2", "max_attempts": "2"}


def _core_ready() -> bool:
    try:
        from armature.curve_skeleton import compute_curve_skeleton  # noqa: F401
        from armature.motion import convert_file  # noqa: F401
        from armature.retarget import retarget  # noqa: F401
        from armature.skeleton import build_skeleton  # noqa: F401
    except ImportError:
        return False
    return True


class Service:
    def __init__(self, tmp: Path, name: str, **urls: str):
        self.tmp, self.name = tmp, name
        values = {**FAST, **urls}
        self.env = env_for(tmp / "var", **{f"ARMATURE_{k.upper()}": v for k, v in values.items()})
        self.settings = Settings(data_dir=tmp / "var", **values)
        self.client = TestClient(create_app(self.settings))
        self.log = tmp / "worker.log"
        self.worker = None

    def start(self):
        self.worker = start_worker(self.env, self.log)
        return self

    def kill(self):
        stop(self.worker, signal.SIGKILL)

    def close(self):
        if self.worker is not None:
            stop(self.worker)
        self.client.close()

    def logs(self, tail: int | None = 4000) -> str:
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        return text[-tail:] if tail else text


@pytest.fixture(scope="module", params=["filesystem+sqlite", "redis+postgresql"])
def service(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(request.param.replace("+", "-"))
    cleanup = []
    if request.param == "filesystem+sqlite":
        svc = Service(tmp, request.param)
    else:
        if not (redis_available() and postgres_available()):
            pytest.skip("Redis on 127.0.0.1:6379 or PostgreSQL on 127.0.0.1:5432 is not reachable")
        pg, rdb = PgSchema(), RedisDb()
        cleanup += [pg.drop, rdb.release]
        svc = Service(tmp, request.param, database_url=pg.url, broker_url=rdb.url)
    svc.start()
    yield svc
    svc.close()
    for fn in cleanup:
        fn()


def _post(svc, route, field, path: Path, force=False, **data):
    with open(path, "rb") as f:
        r = svc.client.post(f"/v1/{route}" + ("?force=true" if force else ""), data=data,
                            files={field: (path.name, f.read())})
    assert r.status_code in (200, 202), r.text
    return r.json()


def _wait(svc, job, timeout=120, **kw):
    try:
        return wait_job(svc.client, job["links"]["self"], timeout=timeout, **kw)
    except AssertionError:
        print(svc.logs())
        raise


def test_mesh_and_recording_to_a_scored_retargeted_bvh(service, shared_data, tmp_path):
    if not _core_ready():
        pytest.skip("the core's skeleton/motion/retarget entry points are not all present yet")
    rec = _post(service, "motions", "recording", shared_data / "kinect/v2_csv/Ges01_wavehand.csv")
    mesh = _post(service, "skeletons", "mesh", shared_data / "cases/cesiumman/mesh.ply")
    rec, mesh = _wait(service, rec), _wait(service, mesh, timeout=150)
    assert rec["status"] == "succeeded", rec["error"]
    assert mesh["status"] == "succeeded", mesh["error"]
    assert mesh["result"]["joints"] >= 17 and mesh["result"]["up"]
    assert {"skeleton.bvh", "curve_skeleton.json", "report.json"} <= {
        a["name"] for a in mesh["artifacts"]}
    c = service.client
    q = f"/v1/retarget?skeleton={mesh['id']}&motion={rec['id']}"
    r = c.get(q)
    assert r.status_code == 200, r.text
    etag = r.headers["etag"]
    assert c.get(q, headers={"If-None-Match": etag}).status_code == 304
    again = c.get(q)
    assert again.content == r.content and again.headers["etag"] == etag
    out = tmp_path / "retargeted.bvh"
    out.write_bytes(r.content)
    src = tmp_path / "motion.bvh"
    src.write_bytes(c.get(rec["links"]["motion.bvh"]).content)
    from armature.bvh import read_bvh

    res = read_bvh(out)
    assert res.num_frames == read_bvh(src).num_frames
    assert res.skeleton.names[:1] == ["Hips"]  # the target's (canonical) skeleton
    score = subprocess.run([sys.executable, str(shared_data.parent / "tools/score_retarget.py"),
                            "--bvh", str(out), str(src)], capture_output=True, text=True,
                           timeout=120, cwd=ROOT)
    print(score.stdout)
    assert score.returncode == 0, score.stdout + score.stderr


def _long_job(service, shared_data, force):
    if _core_ready():
        return _post(service, "skeletons", "mesh", shared_data / "cases/makehuman/mesh.ply",
                     force=force)
    return _post(service, "motions", "recording",
                 shared_data / "kinect/azure_json/azure_dychair1.json", force=force)


def test_worker_sigkilled_mid_job_is_recovered(service, shared_data):
    for _ in range(3):
        job = _long_job(service, shared_data, force=True)
        running = _wait(service, job, until=("running", "succeeded", "failed"))
        if running["status"] == "running":
            break
    assert running["status"] == "running", "the job never ran long enough to be killed"
    service.kill()  # the whole worker: main process and its pool child, no cleanup
    assert service.client.get(job["links"]["self"]).json()["status"] == "running"
    service.start()
    done = _wait(service, job, timeout=150)
    assert done["status"] == "succeeded", (done["error"], service.logs())
    assert done["attempts"] >= 2  # the killed run, then the recovered one


def test_a_job_that_crashes_its_worker_ends_failed(service, shared_data):
    """The pool process dies (SIGSEGV, as pymeshlab does on some malformed OBJ files) every
    time it runs this job: after ``max_attempts`` the job is failed, not looped on."""
    job = _long_job(service, shared_data, force=True)
    killed = set()
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        cur = service.client.get(job["links"]["self"]).json()
        if cur["status"] in ("succeeded", "failed", "canceled"):
            break
        from app.db.models import Job
        from app.db.session import session_scope

        with session_scope(service.settings.resolved_database_url) as s:
            row = s.get(Job, job["id"])
            pid = row.worker_pid if row.status == "running" else None
        if pid and pid not in killed:
            try:
                os.kill(pid, signal.SIGSEGV)
                killed.add(pid)
            except ProcessLookupError:
                pass
        time.sleep(0.05)
    final = service.client.get(job["links"]["self"]).json()
    assert final["status"] == "failed", (final, service.logs())
    assert final["error"]["type"].endswith("worker-crashed")
    assert "died" in final["error"]["detail"]
    assert len(killed) == int(FAST["max_attempts"])
    # the worker itself survived and still serves jobs
    ok = _post(service, "motions", "recording", shared_data / "kinect/v2_csv/Ges03_drawlines.csv",
               force=True)
    assert _wait(service, ok)["status"] == "succeeded"


def test_deleting_a_running_job_stops_it(service, shared_data):
    for _ in range(3):
        job = _long_job(service, shared_data, force=True)
        cur = _wait(service, job, until=("running", "succeeded", "failed"))
        if cur["status"] == "running":
            break
    assert cur["status"] == "running"
    assert service.client.delete(job["links"]["self"]).status_code == 204
    time.sleep(float(FAST["heartbeat_interval"]) * 4)  # the heartbeat notices and interrupts
    final = service.client.get(job["links"]["self"]).json()
    assert final["status"] == "canceled" and final["artifacts"] == []
    assert not (service.settings.resolved_storage_dir / "jobs" / job["id"]).exists()
    # the worker is free again at once (it did not finish the canceled job first)
    ok = _post(service, "motions", "recording", shared_data / "kinect/v2_csv/Ges03_drawlines.csv",
               force=True)
    assert _wait(service, ok, timeout=30)["status"] == "succeeded"
    assert "canceled while running" in service.logs(tail=None)


def test_soft_time_limit_fails_the_job(tmp_path, shared_data):
    svc = Service(tmp_path, "filesystem+sqlite", soft_time_limit="0.5", hard_time_limit="30")
    svc.start()
    try:
        # a mesh job (seconds): the motion converter got fast enough to beat 0.5 s
        job = _long_job(svc, shared_data, force=True)
        done = _wait(svc, job, timeout=60)
        assert done["status"] == "failed", done
        assert done["error"]["type"].endswith("time-limit"), done["error"]
    finally:
        svc.close()


def test_api_and_worker_share_only_s3_database_and_broker(tmp_path, shared_data, monkeypatch):
    """Storage on an S3-compatible server (moto): the worker process and the API share no
    artifact directory, only the bucket (plus the database and the broker)."""
    if not _core_ready():
        pytest.skip("the core's skeleton/motion/retarget entry points are not all present yet")
    from tests.test_service_support import start_moto

    moto, endpoint = start_moto()
    creds = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing"}
    for k, v in creds.items():
        monkeypatch.setenv(k, v)
    svc = Service(tmp_path, "s3", storage="s3", s3_endpoint_url=endpoint,
                  s3_bucket="armature-e2e")
    svc.env.update(creds)
    svc.start()
    try:
        rec = _post(svc, "motions", "recording", shared_data / "kinect/v2_csv/Ges03_drawlines.csv")
        mesh = _post(svc, "skeletons", "mesh", shared_data / "cases/cesiumman/mesh.ply")
        rec, mesh = _wait(svc, rec), _wait(svc, mesh, timeout=150)
        assert rec["status"] == "succeeded" and mesh["status"] == "succeeded", (rec, mesh)
        r = svc.client.get(f"/v1/retarget?skeleton={mesh['id']}&motion={rec['id']}")
        assert r.status_code == 200 and r.content.startswith(b"HIERARCHY")
        bvh = svc.client.get(mesh["links"]["skeleton.bvh"])
        import hashlib

        sha = {a["name"]: a["sha256"] for a in mesh["artifacts"]}["skeleton.bvh"]
        assert hashlib.sha256(bvh.content).hexdigest() == sha
        assert not (tmp_path / "var" / "artifacts").exists()
    finally:
        svc.close()
        moto.terminate()
        moto.wait(10)
