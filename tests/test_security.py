"""Access control (issue 9, item 5): API keys hashed at rest and scoping every job lookup,
CORS off unless origins are configured, per-key rate limits with 429 + Retry-After,
and the memory cap of worker processes (item 2)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from fastapi.testclient import TestClient  # noqa: E402

from app.api.deps import RateLimiter, key_digest  # noqa: E402
from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402
from tests.test_service_support import TINY_BVH  # noqa: E402

PROBLEM = "application/problem+json"
A, B = {"X-API-Key": "alpha-key-1"}, {"Authorization": "Bearer beta-key-2"}


def _settings(tmp_path, **kw) -> Settings:
    return Settings(data_dir=tmp_path / "var", heartbeat_interval=0.2, heartbeat_timeout=1.0,
                    queued_grace=0.0, **kw)


def _post(c, headers, name="w.bvh", text=TINY_BVH):
    r = c.post("/v1/motions?force=true", files={"recording": (name, text.encode())}, headers=headers)
    assert r.status_code == 202, r.text
    return r.json()


def test_keys_are_hashed_at_rest_and_scope_everything(tmp_path):
    from workers.tasks import execute

    keys = f"sha256:{key_digest('alpha-key-1')},sha256:{key_digest('beta-key-2')}"
    s = _settings(tmp_path, api_keys=keys)
    with TestClient(create_app(s)) as c:
        mine = _post(c, A)
        theirs = _post(c, B)
        for j in (mine, theirs):
            assert execute(j["id"], s) == "succeeded"
        mine = c.get(mine["links"]["self"], headers=A).json()
        # every route of another key's job is 404, as for an unknown id
        for href in (mine["links"]["self"], mine["links"]["motion.bvh"], mine["links"]["report.json"]):
            assert c.get(href, headers=A).status_code == 200
            r = c.get(href, headers=B)
            assert r.status_code == 404 and r.headers["content-type"].startswith(PROBLEM)
        assert c.delete(mine["links"]["self"], headers=B).status_code == 404
        assert c.get(mine["links"]["self"], headers=A).json()["status"] == "succeeded"
        assert [j["id"] for j in c.get("/v1/jobs", headers=B).json()["items"]] == [theirs["id"]]
        r = c.get("/v1/retarget", params={"skeleton": mine["id"], "motion": theirs["id"]}, headers=B)
        assert r.status_code == 404
        # no request without a key, none with a wrong one, and the health probes stay open
        for h in ({}, {"X-API-Key": "alpha-key-1 "}, {"Authorization": "Basic YTpi"},
                  {"X-API-Key": key_digest("alpha-key-1")}):
            assert c.get("/v1/jobs", headers=h).status_code == 401
        assert c.get("/healthz").status_code == 200
    # the database holds digests only: no key in clear anywhere in it
    raw = (s.data_dir / "armature.db").read_bytes()
    for wal in s.data_dir.glob("armature.db-wal"):
        raw += wal.read_bytes()
    assert b"alpha-key-1" not in raw and b"beta-key-2" not in raw


def test_cors_is_off_by_default(tmp_path):
    with TestClient(create_app(_settings(tmp_path))) as c:
        r = c.get("/v1/jobs", headers={"Origin": "https://evil.example"})
        assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
        r = c.options("/v1/motions", headers={"Origin": "https://evil.example",
                                              "Access-Control-Request-Method": "POST"})
        assert "access-control-allow-origin" not in r.headers


def test_cors_allows_only_configured_origins(tmp_path):
    s = _settings(tmp_path, cors_origins="https://app.example, https://admin.example",
                  api_keys="alpha-key-1")
    with TestClient(create_app(s)) as c:
        pre = c.options("/v1/motions", headers={"Origin": "https://app.example",
                                                "Access-Control-Request-Method": "POST",
                                                "Access-Control-Request-Headers": "x-api-key"})
        assert pre.status_code == 200  # a preflight needs no key
        assert pre.headers["access-control-allow-origin"] == "https://app.example"
        assert "x-api-key" in pre.headers["access-control-allow-headers"].lower()
        r = c.get("/v1/jobs", headers={"Origin": "https://admin.example", **A})
        assert r.headers["access-control-allow-origin"] == "https://admin.example"
        assert "retry-after" in r.headers["access-control-expose-headers"].lower()
        # errors carry the header too, so a browser app can read the problem
        r = c.get("/v1/jobs", headers={"Origin": "https://app.example"})
        assert r.status_code == 401 and r.headers["access-control-allow-origin"] == "https://app.example"
        bad = c.get("/v1/jobs", headers={"Origin": "https://evil.example", **A})
        assert "access-control-allow-origin" not in bad.headers
        bad = c.options("/v1/motions", headers={"Origin": "https://evil.example",
                                                "Access-Control-Request-Method": "POST"})
        assert bad.status_code == 400


def test_rate_limit_per_key_with_retry_after(tmp_path):
    s = _settings(tmp_path, api_keys="alpha-key-1,beta-key-2", rate_limit=0.5, rate_burst=3)
    with TestClient(create_app(s)) as c:
        codes = [c.get("/v1/jobs", headers=A).status_code for _ in range(5)]
        assert codes == [200, 200, 200, 429, 429]
        r = c.get("/v1/jobs", headers=A)
        assert r.status_code == 429 and r.headers["content-type"].startswith(PROBLEM)
        assert r.json()["type"].endswith("rate-limit") and "0.5" in r.json()["detail"]
        assert 1 <= int(r.headers["retry-after"]) <= 2
        # another key has its own bucket; health probes are never limited
        assert c.get("/v1/jobs", headers=B).status_code == 200
        assert all(c.get("/healthz").status_code == 200 for _ in range(10))
        # an unknown key is 401 (authentication comes first), not a free pass
        assert c.get("/v1/jobs", headers={"X-API-Key": "nope"}).status_code == 401


def test_open_service_limits_by_client_address(tmp_path):
    with TestClient(create_app(_settings(tmp_path, rate_limit=1, rate_burst=2))) as c:
        assert [c.get("/v1/jobs").status_code for _ in range(3)] == [200, 200, 429]
    with TestClient(create_app(_settings(tmp_path / "off"))) as c:  # off by default
        assert all(c.get("/v1/jobs").status_code == 200 for _ in range(50))


def test_token_bucket_refills_at_the_rate():
    lim = RateLimiter(rate=2.0, burst=4)
    assert [lim.take("k", now=0.0) for _ in range(4)] == [0.0] * 4
    assert lim.take("k", now=0.0) == pytest.approx(0.5)
    assert lim.take("k", now=0.5) == 0.0          # one token back after 1/rate
    assert lim.take("k", now=0.5) > 0
    assert [lim.take("k", now=10.0) for _ in range(4)] == [0.0] * 4  # capped at burst
    assert lim.take("other", now=10.0) == 0.0
    small = RateLimiter(rate=1.0, burst=1, max_callers=10)
    for i in range(100):
        small.take(f"caller{i}", now=float(i))
    assert len(small.buckets) <= 11  # idle callers are forgotten


def test_memory_limit_turns_a_huge_allocation_into_memory_error():
    """RLIMIT_AS as the worker's pool children get it: numpy raises MemoryError."""
    code = ("import numpy as np\n"
            "from workers.tasks import apply_memory_limit\n"
            "apply_memory_limit(1)\n"  # raised to the process size + 512 MiB\n
            "import resource\n"
            "assert resource.getrlimit(resource.RLIMIT_AS)[0] < 4 * 1024**3\n"
            "np.ones(64 * 1024**2 // 8)  # well under the headroom: fine\n"
            "try:\n    np.ones(4 * 1024**3 // 8)\nexcept MemoryError:\n    print('MemoryError')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    assert r.stdout.strip().endswith("MemoryError"), r.stderr[-2000:]


def test_a_job_out_of_memory_fails_with_a_clear_error(tmp_path, monkeypatch):
    from workers import runners
    from workers.tasks import execute

    s = _settings(tmp_path)

    def greedy(path, params, workdir, progress):
        raise MemoryError()

    monkeypatch.setitem(runners.RUNNERS, "motion", greedy)
    with TestClient(create_app(s)) as c:
        job = _post(c, {})
        assert execute(job["id"], s) == "failed"
        err = c.get(job["links"]["self"]).json()["error"]
        assert err["type"].endswith("out-of-memory") and "memory" in err["detail"]
        monkeypatch.undo()
        ok = _post(c, {}, name="again.bvh", text=TINY_BVH.replace("Frames: 3", "Frames: 3 "))
        assert execute(ok["id"], s) == "succeeded"


def test_limits_reach_the_core(tmp_path):
    """ARMATURE_MAX_MESH_FACES / ARMATURE_MAX_MOTION_FRAMES: a job above them is a 413
    problem, decided before any heavy work."""
    from workers.tasks import execute

    s = _settings(tmp_path, max_mesh_faces=1, max_motion_frames=2)
    mesh = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n"
    with TestClient(create_app(s)) as c:
        r = c.post("/v1/skeletons", files={"mesh": ("two.obj", mesh.encode())})
        assert execute(r.json()["id"], s) == "failed"
        err = c.get(r.json()["links"]["self"]).json()["error"]
        assert err["status"] == 413 and "limit of 1" in err["detail"] and "two.obj" in err["detail"]
        job = _post(c, {})
        assert execute(job["id"], s) == "failed"
        err = c.get(job["links"]["self"]).json()["error"]
        assert err["status"] == 413 and "w.bvh" in err["detail"], err


def test_soft_time_limit_is_exact(tmp_path, monkeypatch):
    """The job's own timer: a 0.3 s limit stops a job at once (Celery checks its soft
    limit only about once a second)."""
    import time

    from workers import runners
    from workers.tasks import execute

    s = _settings(tmp_path, soft_time_limit=0.3)

    def slow(path, params, workdir, progress):
        time.sleep(5)

    monkeypatch.setitem(runners.RUNNERS, "motion", slow)
    with TestClient(create_app(s)) as c:
        job = _post(c, {})
        t0 = time.monotonic()
        assert execute(job["id"], s) == "failed"
        assert time.monotonic() - t0 < 3
        err = c.get(job["links"]["self"]).json()["error"]
        assert err["type"].endswith("time-limit") and "0.3 s" in err["detail"]
