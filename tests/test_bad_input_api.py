"""Every bad input through the HTTP API (issue 9, item 1): refused at upload with a 4xx
problem+json, or accepted and then failed with a 4xx problem naming what is wrong; the
service keeps serving, and a good job submitted after the whole corpus still succeeds.

In-process (TestClient) on SQLite + the filesystem broker; jobs run by calling the real
worker function, as in tests/test_api.py."""

from __future__ import annotations

import os
import tempfile

import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from fastapi.testclient import TestClient  # noqa: E402

from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402
from tests.test_bad_input_corpus import BVH_OK, BVHS, MESHES, RECORDINGS, Bad, ids  # noqa: E402

PROBLEM = "application/problem+json"
LIMIT = 256 * 1024


@pytest.fixture(scope="module")
def settings(tmp_path_factory):
    return Settings(data_dir=tmp_path_factory.mktemp("bad-api") / "var", max_upload_bytes=LIMIT,
                    heartbeat_interval=0.2, heartbeat_timeout=1.0, queued_grace=0.0)


@pytest.fixture(scope="module")
def client(settings):
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


def assert_problem(r, status: int | None = None) -> dict:
    assert r.headers["content-type"].startswith(PROBLEM), (r.status_code, r.text)
    body = r.json()
    assert 400 <= r.status_code < 500, r.text
    if status is not None:
        assert r.status_code == status, r.text
    assert body["status"] == r.status_code and body["title"]
    return body


def submit_and_run(client, settings, route: str, field: str, case: Bad) -> dict:
    """The problem the service gives for ``case``: at upload, or as the failed job's error."""
    from workers.tasks import execute

    r = client.post(f"/v1/{route}?force=true", files={field: (case.name, case.data)})
    if r.status_code >= 400:
        return assert_problem(r)
    assert r.status_code == 202, r.text
    job = r.json()
    assert execute(job["id"], settings) == "failed", f"{case.name}: the job did not fail"
    done = client.get(job["links"]["self"]).json()
    assert done["status"] == "failed" and done["artifacts"] == []
    err = done["error"]
    assert 400 <= err["status"] < 500, f"{case.name}: {err}"
    assert err["type"].startswith("tag:armature") and err["title"] and err["detail"]
    assert "\n" not in err["detail"] and "Traceback" not in err["detail"]
    assert settings.data_dir.resolve().as_posix() not in err["detail"], err["detail"]
    return err


def _precise(case: Bad, problem: dict) -> None:
    text = (problem.get("detail") or "").lower()
    if problem["status"] in (413, 415):  # refused by type or size before reading
        return
    assert any(w in text for w in case.words), f"{case.name}: imprecise: {text}"


@pytest.mark.parametrize("case", MESHES, ids=ids(MESHES))
def test_bad_mesh_is_a_4xx_problem(client, settings, case):
    _precise(case, submit_and_run(client, settings, "skeletons", "mesh", case))


@pytest.mark.parametrize("case", RECORDINGS + BVHS, ids=ids(RECORDINGS + BVHS))
def test_bad_recording_or_bvh_is_a_4xx_problem(client, settings, case):
    _precise(case, submit_and_run(client, settings, "motions", "recording", case))


def test_job_errors_name_the_clients_file_not_the_server_path(client, settings):
    case = next(c for c in MESHES if c.name == "garbage.obj")
    err = submit_and_run(client, settings, "skeletons", "mesh", case)
    assert settings.tmp_dir.as_posix() not in err["detail"]
    assert case.name in err["detail"]


def test_wrong_and_missing_parameters(client):
    files = {"recording": ("w.bvh", BVH_OK.encode())}
    assert "recording" in assert_problem(client.post("/v1/motions"), 422)["detail"]
    assert assert_problem(client.post("/v1/motions", files={"nope": ("w.bvh", b"x")}), 422)
    for data in ({"fps": "-1"}, {"fps": "nan"}, {"fps": "1e309"}, {"filter": "kalman"},
                 {"body": "-5"}, {"body": "x"}, {"format": "word97"}):
        body = assert_problem(client.post("/v1/motions", data=data, files=files), 422)
        assert next(iter(data)) in body["detail"], body
    mesh = {"mesh": ("m.obj", b"v 0 0 0\n")}
    for data in ({"up": "sideways"}, {"target_vertices": "3"}, {"target_vertices": "1e9"},
                 {"part": "p" * 5000}):
        assert_problem(client.post("/v1/skeletons", data=data, files=mesh), 422)
    assert_problem(client.post("/v1/motions?force=maybe", files=files), 422)
    assert_problem(client.get("/v1/jobs?limit=-1"), 422)
    assert_problem(client.get("/v1/retarget?skeleton=a"), 422)


def test_huge_multipart_fields_and_bodies(client):
    big = b"x" * (LIMIT + 1)
    assert_problem(client.post("/v1/motions", data={"format": big.decode()},
                               files={"recording": ("w.bvh", BVH_OK.encode())}), 413)
    assert_problem(client.post("/v1/skeletons", files={"mesh": ("m.obj", big)}), 413)
    # a multipart header beyond Starlette's limits is a 400 problem
    assert_problem(client.post("/v1/motions", files={"recording": ("a" * 5000 + ".bvh", b"x")}), 400)
    # thousands of tiny fields
    many = {f"f{i}": "1" for i in range(3000)}
    r = client.post("/v1/motions", data=many, files={"recording": ("w.bvh", BVH_OK.encode())})
    assert r.status_code < 500
    # not multipart at all
    assert_problem(client.post("/v1/motions", content=b"{}", headers={"content-type": "application/json"}), 422)
    assert_problem(client.post("/v1/motions", content=b"--zz\r\n garbage",
                               headers={"content-type": "multipart/form-data; boundary=zz"}))


def test_a_long_file_name_is_cut_but_keeps_its_type(client):
    r = client.post("/v1/motions?force=true", files={"recording": ("a" * 300 + ".bvh", BVH_OK.encode())})
    assert r.status_code == 202, r.text
    name = r.json()["input"]["filename"]
    assert len(name) <= 200 and name.endswith(".bvh")


def test_unknown_ids_and_routes(client):
    for url in ("/v1/motions/00000000-0000-0000-0000-000000000000", "/v1/skeletons/nope",
                "/v1/motions/" + "x" * 36 + "/motion.bvh", "/v1/skeletons/%2e%2e%2fetc/report.json",
                "/v1/motions/" + "x" * 5000, "/v1/nothing", "/v1/jobs/../../etc/passwd"):
        r = client.get(url)
        assert r.status_code in (404, 422), (url, r.status_code)
        assert_problem(r)
    assert_problem(client.delete("/v1/motions/nope"), 404)
    assert_problem(client.get("/v1/retarget?skeleton=nope&motion=nope"), 404)
    r = client.put("/v1/motions")
    assert_problem(r, 405)
    assert "POST" in r.headers["allow"]


def test_the_service_still_serves_after_the_corpus(client, settings):
    """Runs after the matrix in this module: a good job still goes through."""
    from workers.tasks import execute

    r = client.post("/v1/motions?force=true", files={"recording": ("ok.bvh", BVH_OK.encode())})
    assert r.status_code == 202
    assert execute(r.json()["id"], settings) == "succeeded"
    got = client.get(r.json()["links"]["self"]).json()
    assert got["status"] == "succeeded"
    assert client.get("/healthz").status_code == 200
