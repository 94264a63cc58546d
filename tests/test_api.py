"""The HTTP API in-process (httpx via Starlette's TestClient) on SQLite + the filesystem
broker + local storage; jobs are run by calling the real worker task function."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from datetime import timedelta

import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from fastapi.testclient import TestClient  # noqa: E402

from app import jobs as J  # noqa: E402
from app.db.models import Job  # noqa: E402
from app.db.session import session_scope  # noqa: E402
from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402
from tests.test_service_support import TINY_BVH  # noqa: E402

PROBLEM = "application/problem+json"


@pytest.fixture()
def settings(tmp_path):
    return Settings(data_dir=tmp_path / "var", max_upload_bytes=64 * 1024,
                    heartbeat_interval=0.2, heartbeat_timeout=1.0, queued_grace=0.0)


@pytest.fixture()
def client(settings):
    with TestClient(create_app(settings)) as c:
        yield c


def run_job(settings, job_id):
    from workers.tasks import execute

    return execute(job_id, settings)


def post_bvh(client, text=TINY_BVH, name="walk.bvh", **params):
    return client.post("/v1/motions", data=params,
                       files={"recording": (name, text.encode(), "application/octet-stream")})


def assert_problem(r, status):
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["status"] == status and body["title"]
    return body


def test_submit_returns_202_job_with_location(client):
    r = post_bvh(client)
    assert r.status_code == 202
    job = r.json()
    assert r.headers["location"] == f"/v1/motions/{job['id']}"
    assert job["status"] == "queued" and job["progress"] == 0
    assert job["input"] == {"filename": "walk.bvh", "size": len(TINY_BVH.encode()),
                            "sha256": hashlib.sha256(TINY_BVH.encode()).hexdigest()}
    assert job["parameters"]["filter"] == "one-euro"
    assert r.headers["retry-after"] == "1"
    got = client.get(r.headers["location"])
    assert got.json()["id"] == job["id"] and got.json()["created_at"] == job["created_at"]
    assert got.headers["retry-after"] == "1"


def test_same_bytes_and_parameters_return_the_existing_job(client):
    a = post_bvh(client).json()
    b = post_bvh(client, name="other-name.bvh")
    assert b.status_code == 200 and b.json()["id"] == a["id"]
    c = post_bvh(client, fps="60")
    assert c.status_code == 202 and c.json()["id"] != a["id"]
    d = client.post("/v1/motions?force=true",
                    files={"recording": ("walk.bvh", TINY_BVH.encode())})
    assert d.status_code == 202 and d.json()["id"] != a["id"]
    # the forced job now answers repeated submissions
    assert post_bvh(client).json()["id"] == d.json()["id"]


def test_client_filename_is_never_a_path(client, settings):
    r = post_bvh(client, name="../../../etc/evil.bvh")
    assert r.status_code == 202
    assert r.json()["input"]["filename"] == "evil.bvh"
    stored = [p.relative_to(settings.resolved_storage_dir).as_posix()
              for p in settings.resolved_storage_dir.rglob("*") if p.is_file()]
    digest = hashlib.sha256(TINY_BVH.encode()).hexdigest()
    assert stored == [f"uploads/{digest[:2]}/{digest}"]
    assert not (settings.data_dir.parent / "etc").exists()


def test_unsupported_type_is_415_listing_supported(client):
    body = assert_problem(client.post("/v1/motions", files={"recording": ("a.exe", b"MZ")}), 415)
    assert ".bvh" in body["detail"] and ".csv" in body["detail"]
    body = assert_problem(client.post("/v1/skeletons", files={"mesh": ("m.docx", b"x")}), 415)
    assert ".obj" in body["supported"]


def test_too_large_is_413_problem_with_and_without_content_length(client, settings):
    big = b"0" * (settings.max_upload_bytes + 10)
    assert_problem(client.post("/v1/motions", files={"recording": ("a.bvh", big)}), 413)

    def chunks():
        for _ in range(4):
            yield b"x" * (settings.max_upload_bytes // 2)

    r = client.post("/v1/motions", content=chunks(),
                    headers={"content-type": "multipart/form-data; boundary=zz"})
    assert "content-length" not in r.request.headers
    assert_problem(r, 413)


def test_invalid_parameters_are_422_problem(client):
    body = assert_problem(post_bvh(client, fps="-3"), 422)
    assert "fps" in body["detail"]
    assert_problem(client.post("/v1/skeletons", data={"up": "sideways"},
                               files={"mesh": ("m.obj", b"v 0 0 0\n")}), 422)
    assert_problem(client.post("/v1/motions"), 422)  # no file
    assert_problem(client.get("/v1/jobs?limit=0"), 422)
    assert_problem(post_bvh(client, text=""), 422)  # empty upload
    assert_problem(client.post("/v1/skeletons", data={"naming": "unreal"},
                               files={"mesh": ("m.obj", b"v 0 0 0\n")}), 422)


def test_mixamo_naming_and_64_bit_body_ids_are_accepted(client):
    # `armature skeleton --naming mixamo` and NTU's 64-bit body ids must reach the API too
    r = client.post("/v1/skeletons", data={"naming": "mixamo"},
                    files={"mesh": ("m.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")})
    assert r.status_code == 202, r.text
    assert r.json()["parameters"]["naming"] == "mixamo"
    body = 72057594037965211  # an NTU RGB+D body id
    r = post_bvh(client, body=str(body))
    assert r.status_code == 202, r.text
    assert r.json()["parameters"]["body"] == body


def test_unknown_ids_404_and_405_keeps_allow(client):
    assert_problem(client.get("/v1/skeletons/nope"), 404)
    assert_problem(client.get("/v1/motions/nope/motion.bvh"), 404)
    assert_problem(client.delete("/v1/motions/nope"), 404)
    r = client.put("/v1/jobs")
    assert_problem(r, 405)
    assert r.headers["allow"] == "GET, HEAD"
    r = client.put("/v1/motions/x")
    assert set(r.headers["allow"].split(", ")) == {"GET", "HEAD", "DELETE"}
    # a motion id is not a skeleton id
    mid = post_bvh(client).json()["id"]
    assert_problem(client.get(f"/v1/skeletons/{mid}"), 404)


def test_bvh_motion_job_runs_and_serves_the_file_as_is(client, settings):
    job = post_bvh(client, name="my walk.bvh").json()
    assert_problem(client.get(f"/v1/motions/{job['id']}/motion.bvh"), 409)
    assert run_job(settings, job["id"]) == "succeeded"
    r = client.get(f"/v1/motions/{job['id']}")
    assert "retry-after" not in r.headers
    done = r.json()
    assert done["status"] == "succeeded" and done["progress"] == 1
    assert done["started_at"] and done["finished_at"] and done["attempts"] == 1
    assert done["result"]["frames"] == 3 and done["result"]["joints"] == 2
    names = {a["name"]: a for a in done["artifacts"]}
    assert set(names) == {"motion.bvh", "report.json"}
    r = client.get(done["links"]["motion.bvh"])
    assert r.status_code == 200 and r.content == TINY_BVH.encode()
    head = client.head(done["links"]["motion.bvh"])
    assert head.status_code == 200 and head.content == b""
    assert head.headers["etag"] == r.headers["etag"]
    assert r.headers["server-timing"].startswith("app;dur=")
    assert head.headers["content-length"] == str(len(TINY_BVH.encode()))
    assert r.headers["content-type"] == "application/octet-stream"
    assert r.headers["content-disposition"].startswith('attachment; filename="my walk.motion.bvh"')
    assert r.headers["etag"] == f'"{names["motion.bvh"]["sha256"]}"'
    assert hashlib.sha256(r.content).hexdigest() == names["motion.bvh"]["sha256"]
    # a duplicate message for a finished job does nothing
    assert run_job(settings, job["id"]) == "succeeded"
    assert client.get(f"/v1/motions/{job['id']}").json()["attempts"] == 1


def test_malformed_bvh_fails_with_a_problem_naming_the_line(client, settings):
    bad = TINY_BVH.replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation")
    job = post_bvh(client, text=bad).json()
    assert run_job(settings, job["id"]) == "failed"
    done = client.get(f"/v1/motions/{job['id']}").json()
    assert done["status"] == "failed"
    err = done["error"]
    assert err["status"] == 422 and err["type"].endswith("input-format")
    assert "line" in err["detail"]
    # a failed job does not capture later submissions
    assert post_bvh(client, text=bad).status_code == 202


def test_delete_cancels_queued_and_forgets_finished(client, settings):
    queued = post_bvh(client).json()
    assert client.delete(f"/v1/motions/{queued['id']}").status_code == 204
    assert client.get(f"/v1/motions/{queued['id']}").json()["status"] == "canceled"
    assert run_job(settings, queued["id"]) == "canceled"  # its message is a no-op
    done = post_bvh(client).json()  # canceled jobs do not answer resubmissions
    assert done["id"] != queued["id"]
    run_job(settings, done["id"])
    art_dir = settings.resolved_storage_dir / "jobs" / done["id"]
    assert art_dir.is_dir()
    assert client.delete(f"/v1/motions/{done['id']}").status_code == 204
    assert_problem(client.get(f"/v1/motions/{done['id']}"), 404)
    assert not art_dir.exists()


def test_jobs_listing_filters_and_paginates(client, settings):
    ids = [post_bvh(client, fps=str(10 + i)).json()["id"] for i in range(5)]
    run_job(settings, ids[0])
    page = client.get("/v1/jobs?limit=2").json()
    assert page["total"] == 5 and len(page["items"]) == 2 and page["next"]
    assert [j["id"] for j in page["items"]] == ids[::-1][:2]  # newest first
    rest = client.get(page["next"]).json()
    assert [j["id"] for j in rest["items"]] == ids[::-1][2:4]
    assert client.get("/v1/jobs?status=succeeded").json()["total"] == 1
    assert client.get("/v1/jobs?kind=skeleton").json()["total"] == 0
    assert_problem(client.get("/v1/jobs?status=bogus"), 422)


def test_retarget_needs_finished_known_jobs(client, settings):
    motion = post_bvh(client).json()
    body = assert_problem(client.get(f"/v1/retarget?skeleton=nope&motion={motion['id']}"), 404)
    assert "nope" in body["detail"]
    # a motion id used as the skeleton is unknown as a skeleton
    assert_problem(client.get(f"/v1/retarget?skeleton={motion['id']}&motion={motion['id']}"), 404)
    skel = client.post("/v1/skeletons", files={"mesh": ("m.obj", b"v 0 0 0\n")}).json()
    assert_problem(client.get(f"/v1/retarget?skeleton={skel['id']}&motion={motion['id']}"), 409)
    assert_problem(client.get("/v1/retarget?skeleton=a"), 422)


def test_health_readiness_metrics(client, settings):
    assert client.get("/healthz").json()["status"] == "ok"
    ready = client.get("/readyz")
    assert ready.status_code == 200
    assert all(c["ok"] for c in ready.json()["checks"].values())
    job = post_bvh(client).json()
    run_job(settings, job["id"])
    post_bvh(client, fps="24")
    text = client.get("/metrics").text
    assert 'armature_jobs{kind="motion",state="succeeded"} 1' in text
    assert 'armature_queue_depth{queue="motion"} 1' in text
    assert 'armature_job_duration_seconds_count{kind="motion",status="succeeded"} 1' in text


def test_readyz_reports_an_unreachable_broker(tmp_path):
    s = Settings(data_dir=tmp_path, broker_url="redis://127.0.0.1:1/0")
    with TestClient(create_app(s)) as c:
        r = c.get("/readyz")
    assert r.status_code == 503
    checks = r.json()["checks"]
    assert not checks["broker"]["ok"] and checks["database"]["ok"] and checks["storage"]["ok"]


def test_api_keys_when_configured(tmp_path):
    from app.api.deps import key_digest

    s = Settings(data_dir=tmp_path, api_keys=f"k1,sha256:{key_digest('k2')}")
    k1, k2 = {"X-API-Key": "k1"}, {"Authorization": "Bearer k2"}
    with TestClient(create_app(s)) as c:
        r = c.get("/v1/jobs")
        assert_problem(r, 401)
        assert r.headers["www-authenticate"] == "Bearer"
        assert_problem(c.get("/v1/jobs", headers={"X-API-Key": "k3"}), 401)
        assert c.get("/v1/jobs", headers=k1).status_code == 200
        assert c.get("/v1/jobs", headers=k2).status_code == 200  # stored only as a hash
        assert c.get("/healthz").status_code == 200
        files = {"recording": ("w.bvh", TINY_BVH.encode())}
        mine = c.post("/v1/motions", files=files, headers=k1).json()
        theirs = c.post("/v1/motions", files=files, headers=k2)
        assert theirs.status_code == 202 and theirs.json()["id"] != mine["id"]  # no sharing
        assert c.get(f"/v1/motions/{mine['id']}", headers=k1).status_code == 200
        assert_problem(c.get(f"/v1/motions/{mine['id']}", headers=k2), 404)
        assert_problem(c.delete(f"/v1/motions/{mine['id']}", headers=k2), 404)
        assert [j["id"] for j in c.get("/v1/jobs", headers=k1).json()["items"]] == [mine["id"]]
        assert_problem(c.get(f"/v1/retarget?skeleton=x&motion={mine['id']}", headers=k2), 404)


# -- the job record as the source of truth ------------------------------------------------

def test_claim_is_exclusive_and_attempts_are_bounded(client, settings):
    job_id = post_bvh(client).json()["id"]
    url = settings.resolved_database_url
    with session_scope(url) as s:
        assert J.claim(s, job_id, settings, pid=os.getpid())[0] == "run"
    with session_scope(url) as s:  # a second message while it runs: skipped
        assert J.claim(s, job_id, settings, pid=os.getpid() + 1)[0] == "skip"
    for _ in range(settings.max_attempts - 1):  # the runner dies each time (stale heartbeat)
        with session_scope(url) as s:
            s.get(Job, job_id).heartbeat_at = J.utcnow() - timedelta(seconds=60)
        with session_scope(url) as s:
            assert J.claim(s, job_id, settings, pid=1)[0] == "run"
    with session_scope(url) as s:
        s.get(Job, job_id).heartbeat_at = J.utcnow() - timedelta(seconds=60)
    with session_scope(url) as s:
        verdict, job = J.claim(s, job_id, settings, pid=1)
    assert verdict == "failed"
    out = client.get(f"/v1/motions/{job_id}").json()
    assert out["status"] == "failed" and out["attempts"] == settings.max_attempts
    assert out["error"]["type"].endswith("worker-crashed")


def test_sweep_resends_orphans(client, settings):
    from workers.celery_app import make_celery, message_counts

    app = make_celery(settings)
    job_id = post_bvh(client).json()["id"]
    assert message_counts(app)["motion"] == 1
    # the broker lost the message (what kombu's filesystem transport does on SIGKILL)
    for f in (settings.broker_dir / "queue").iterdir():
        f.unlink()
    assert message_counts(app)["motion"] == 0
    with session_scope(settings.resolved_database_url) as s:
        assert J.sweep(s, settings, app, message_counts(app)) == 1
    assert message_counts(app)["motion"] == 1
    # a running job whose heartbeat stopped goes back to the queue
    with session_scope(settings.resolved_database_url) as s:
        J.claim(s, job_id, settings, pid=12345)
        s.get(Job, job_id).heartbeat_at = J.utcnow() - timedelta(seconds=60)
    with session_scope(settings.resolved_database_url) as s:
        assert J.sweep(s, settings, app, {"mesh": 0, "motion": 5}) == 1
        assert s.get(Job, job_id).status == "queued"
    assert run_job(settings, job_id) == "succeeded"


def test_retarget_is_cached_with_a_strong_etag(tmp_path, shared_data):
    from app.db.models import RetargetEntry

    settings = Settings(data_dir=tmp_path / "var")
    client = TestClient(create_app(settings))

    mesh = (shared_data / "cases/cesiumman/mesh.ply").read_bytes()
    rec = (shared_data / "kinect/v2_csv/Ges03_drawlines.csv").read_bytes()
    skel = client.post("/v1/skeletons", files={"mesh": ("cesium.ply", mesh)}).json()
    mot = client.post("/v1/motions", files={"recording": ("draw.csv", rec)}).json()
    assert run_job(settings, skel["id"]) == "succeeded"
    assert run_job(settings, mot["id"]) == "succeeded"
    q = f"/v1/retarget?skeleton={skel['id']}&motion={mot['id']}"
    first = client.get(q)
    assert first.status_code == 200, first.text
    etag = first.headers["etag"]
    assert etag == f'"{hashlib.sha256(first.content).hexdigest()}"'
    assert first.headers["content-type"] == "application/octet-stream"
    assert first.headers["content-disposition"].startswith("attachment;")
    assert first.content.startswith(b"HIERARCHY")
    assert client.get(q, headers={"If-None-Match": etag}).status_code == 304
    assert client.get(q, headers={"If-None-Match": f'"x", W/{etag}'}).status_code == 304
    assert client.get(q, headers={"If-None-Match": '"other"'}).status_code == 200
    assert client.head(q).headers["etag"] == etag
    assert client.get(q).content == first.content
    with session_scope(settings.resolved_database_url) as s:
        assert s.query(RetargetEntry).count() == 1  # computed once
    in_place = client.get(q + "&in_place=true")
    assert in_place.status_code == 200 and in_place.headers["etag"] != etag
    assert client.delete(f"/v1/motions/{mot['id']}").status_code == 204
    assert_problem(client.get(q), 404)  # the hot cache does not outlive its inputs
    with session_scope(settings.resolved_database_url) as s:
        assert s.query(RetargetEntry).count() == 0


def test_a_runner_presumed_dead_cannot_touch_its_successor(client, settings):
    job_id = post_bvh(client).json()["id"]
    url = settings.resolved_database_url
    with session_scope(url) as s:  # attempt 1 starts elsewhere, then goes silent
        assert J.claim(s, job_id, settings, pid=999_999)[0] == "run"
        s.get(Job, job_id).heartbeat_at = J.utcnow() - timedelta(seconds=60)
    assert run_job(settings, job_id) == "succeeded"  # attempt 2 takes over and finishes
    done = client.get(f"/v1/motions/{job_id}").json()
    assert done["attempts"] == 2
    keys = [a["href"] for a in done["artifacts"]]
    assert keys and all("/a2/" not in k for k in keys)  # hrefs stay stable…
    with session_scope(url) as s:
        arts = s.get(Job, job_id).artifacts
        assert all(a["key"].startswith(f"jobs/{job_id}/a2/") for a in arts.values())  # …keys per attempt
        # the late attempt 1 can neither overwrite the record nor its files
        assert not J.finish(s, job_id, 999_999, status="failed", error={"title": "x"})
        assert not J.heartbeat(s, job_id, 999_999)
    assert client.get(f"/v1/motions/{job_id}").json()["status"] == "succeeded"
    assert client.get(done["links"]["motion.bvh"]).content == TINY_BVH.encode()


def test_malformed_multipart_is_a_documented_400_problem(client):
    # found by schemathesis: a broken multipart body is refused by the form parser with 400
    for path in ("/v1/skeletons", "/v1/motions"):
        r = client.post(path, content=b"--b0\r\nTrue--b0--\r\n",
                        headers={"content-type": "multipart/form-data; boundary=b0"})
        assert_problem(r, 400)
        spec = client.get("/openapi.json").json()
        assert "400" in spec["paths"][path]["post"]["responses"]


def test_skeleton_markers_reach_the_job_and_bad_markers_are_422(client):
    mesh = {"mesh": ("m.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")}
    r = client.post("/v1/skeletons", files=mesh,
                    data={"markers": '{"chin": [0, 1.5, 0.05], "left_wrist": [0.7, 1.4, 0]}'})
    assert r.status_code == 202, r.text
    assert r.json()["parameters"]["markers"] == {"chin": [0, 1.5, 0.05],
                                                 "leftwrist": [0.7, 1.4, 0]}
    for bad in ('{"nose": [0, 0, 0]}', '{"chin": [0, 1]}', "[1, 2, 3]", "{not json"):
        assert_problem(client.post("/v1/skeletons", files=mesh, data={"markers": bad}), 422)


def test_skeleton_job_result_reports_facing_confidence_warnings_and_markers(tmp_path):
    """The job result carries what --report says about the reading: the facing with its
    confidence and cues, the warnings and the joints the markers moved."""
    from armature.synthetic.mannequin import make_mannequin

    settings = Settings(data_dir=tmp_path / "var", heartbeat_interval=0.2,
                        heartbeat_timeout=1.0, queued_grace=0.0)
    with TestClient(create_app(settings)) as client:
        _skeleton_job_result(client, settings, make_mannequin)


def _skeleton_job_result(client, settings, make_mannequin):
    import io

    m = make_mannequin("a")
    buf = io.BytesIO()
    m.to_trimesh().export(buf, file_type="ply")
    knee = [float(x) for x in m.joints["LeftKnee"] + [0.0, 0.02, 0.0]]
    r = client.post("/v1/skeletons", files={"mesh": ("m.ply", buf.getvalue())},
                    data={"markers": json.dumps({"left_knee": knee})})
    assert r.status_code == 202, r.text
    job = r.json()
    assert run_job(settings, job["id"]) == "succeeded"
    res = client.get(f"/v1/skeletons/{job['id']}").json()["result"]
    assert res["forward"]["axis"] == "+z" and 0.5 < res["forward"]["confidence"] <= 1.0
    assert {c["cue"] for c in res["forward"]["cues"]} >= {"toes", "heels", "convention"}
    assert res["warnings"] == [] and res["markers"] == ["LeftKnee"]
    # a one-piece mannequin: read by both methods, no pivot pieces
    assert res["method"] == "curve skeleton and surface slices" and res["joint_pieces"] == []
