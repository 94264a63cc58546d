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


# -- round 3 (issue 25): sizes derived from the input, frame times, the viewer's src --------

from tests.test_bad_input_corpus import (  # noqa: E402
    BVHS3,
    MESHES3,
    RECORDINGS3,
    REFUSAL_MB,
    slow_bvh,
)


def _rss_mb(field: str = "VmRSS") -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def peak_mb(fn):
    """(result, peak resident MB of this process above its size before ``fn``): the jobs
    run here (the real worker function), so a reader's allocation shows."""
    import ctypes
    import gc

    gc.collect()
    ctypes.CDLL("libc.so.6").malloc_trim(0)
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # VmHWM := VmRSS
    base = _rss_mb()
    out = fn()
    return out, _rss_mb("VmHWM") - base


@pytest.fixture(scope="module")
def big(tmp_path_factory):
    """A service that takes the round-3 files (up to 33 MB), jobs run in this process."""
    settings = Settings(data_dir=tmp_path_factory.mktemp("bad-api-3") / "var",
                        max_upload_bytes=64 << 20, heartbeat_interval=0.2,
                        heartbeat_timeout=1.0, queued_grace=0.0)
    app = create_app(settings)
    with TestClient(app, raise_server_exceptions=False) as c:
        yield c, settings, app


@pytest.mark.parametrize("case", MESHES3 + RECORDINGS3 + BVHS3, ids=ids(MESHES3 + RECORDINGS3 + BVHS3))
def test_inputs_declaring_too_much_are_a_4xx_in_bounded_memory(big, case):
    client, settings, _ = big
    route, field = ("skeletons", "mesh") if case.kind == "mesh" else ("motions", "recording")
    problem, mb = peak_mb(lambda: submit_and_run(client, settings, route, field, case))
    _precise(case, problem)
    # the upload itself is held by the test client and parsed: a few times its size
    allowed = REFUSAL_MB + 4 * len(case.data) / 2**20
    assert mb <= allowed, f"{case.name}: {mb:.0f} MB at its peak (allowed {allowed:.0f})"


def add_mesh_skeleton_job(app, settings, job_id: str) -> None:
    """A succeeded skeleton job of a generated mannequin (its mesh stored as the upload, its
    canonical skeleton as skeleton.bvh), as a worker would leave it."""
    import hashlib
    import io

    import trimesh

    from app import jobs as J
    from app.db.models import Job
    from app.db.session import session_scope
    from armature.bvh import format_bvh
    from armature.bvh.ops import rest_motion
    from armature.synthetic.mannequin import make_mannequin
    from tests.test_rig_weights import skeleton_of_mannequin

    m = make_mannequin("a", target_vertices=1500, resolution=70)
    ply = io.BytesIO()
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(ply, file_type="ply")
    data = ply.getvalue()
    storage = app.state.storage
    up = storage.put_bytes(f"uploads/{job_id}.ply", data)
    skel = storage.put_bytes(f"jobs/{job_id}/skeleton.bvh",
                             format_bvh(rest_motion(skeleton_of_mannequin(m))).encode())
    with session_scope(settings.resolved_database_url) as s:
        s.add(Job(id=job_id, kind="skeleton", status="succeeded", progress=1.0,
                  created_at=J.utcnow(), attempts=1, input_filename="body.ply",
                  input_ext=".ply", input_size=len(data),
                  input_sha256=hashlib.sha256(data).hexdigest(), input_key=up.key,
                  params={}, owner=None, result={},
                  artifacts={"skeleton.bvh": {"key": skel.key, "sha256": skel.sha256,
                                              "media_type": "application/octet-stream",
                                              "size": skel.size}}))


def test_retarget_and_rigged_glb_beyond_the_frame_limit_are_413(big):
    """A valid 5-row BVH 60 s per frame, asked at 1000 fps: 240,001 frames (a 3 GB
    computation in the API before): 413 problems from both forms of the resource, the
    count checked before the resampling, and the service answers after."""
    from workers.tasks import execute

    client, settings, app = big
    add_mesh_skeleton_job(app, settings, "skel-round3")
    r = client.post("/v1/motions?force=true",
                    files={"recording": ("slow.bvh", slow_bvh(60.0, 5).encode())})
    assert r.status_code == 202, r.text
    mid = r.json()["id"]
    assert execute(mid, settings) == "succeeded"
    base = {"skeleton": "skel-round3", "motion": mid}
    for extra in ({"fps": 1000}, {"fps": 1000, "format": "glb"}):
        got, mb = peak_mb(lambda e=extra: client.get("/v1/retarget", params={**base, **e}))
        body = assert_problem(got, 413)
        assert "frames × joints" in body["detail"] and "limit" in body["detail"], body
        assert mb <= REFUSAL_MB, (extra, mb)
    ok = client.get("/v1/retarget", params={**base, "fps": 2})  # 241 frames: fine
    assert ok.status_code == 200 and "Frame Time: 0.5" in ok.text
    for fps in ("1e400", "inf", "nan", "0", "1e-300", "1001"):
        assert_problem(client.get("/v1/retarget", params={**base, "fps": fps}), 422)


@pytest.mark.parametrize("src", [
    "/%09/evil.example/x.glb", "/%0a/evil.example/x.glb", "/%0D/evil.example/x.glb",
    "/%09%0a/evil.example/x.glb", "%20//evil.example/x.glb", "%01//evil.example/x.glb",
    "//evil.example/x.glb", "/%5Cevil.example/x.glb", "https://evil.example/x.glb",
    "javascript:alert(1)", "/%09%5C/evil.example/x.glb"])
def test_viewer_src_is_read_as_a_browser_reads_it(client, src):
    """Browsers drop tabs and newlines from a URL and treat \\ as /: each of these loads
    another host's file (with the viewer's X-API-Key). Refused with a 422 problem."""
    r = client.get("/v1/view?src=" + src)
    body = assert_problem(r, 422)
    assert "src" in body["detail"], body


def test_viewer_src_on_this_server_is_passed_as_the_browser_will_request_it(client):
    import json as _json

    r = client.get("/v1/view?src=/a/../files/%20x.glb")
    if r.status_code == 503:  # three.js not installed here: the check came first all the same
        return
    assert r.status_code == 200, r.text
    config = _json.loads(r.text.split('id="armature-config">', 1)[1].split("</script>", 1)[0])
    assert config["src"] == "/files/%20x.glb"


def test_the_service_answers_healthz_while_hostile_requests_are_in_flight(tmp_path):
    """``armature serve`` in its own process: uploads declaring too much (33 MB of JSON
    values, a 10 MB polygon fan), retargets and rigged GLBs past the frame limit, a
    cross-origin viewer src, and a real rigged-GLB computation (a child process's work):
    every one answered (4xx, or 200 for the real one) while /healthz keeps answering, and
    the server's own peak grows by less than the budget."""
    import httpx

    from tests.live_support import HealthProbe, ServeProcess
    from tests.test_bad_input_corpus import MESHES3, RECORDINGS3
    from tests.test_live_hostile import _shown, healthz_ok
    from workers.tasks import execute

    settings = Settings(data_dir=tmp_path / "var", max_upload_bytes=64 << 20)
    app = create_app(settings)
    add_mesh_skeleton_job(app, settings, "skel-h")
    with TestClient(app) as c:
        mid = c.post("/v1/motions", files={"recording": ("slow.bvh", slow_bvh(60.0, 5).encode())}
                     ).json()["id"]
    assert execute(mid, settings) == "succeeded"
    fan = next(c for c in MESHES3 if c.name == "fan.obj")
    values = next(c for c in RECORDINGS3 if c.name == "values.json")
    base = {"skeleton": "skel-h", "motion": mid}
    requests = [
        ("POST", "/v1/skeletons", {"files": {"mesh": (fan.name, fan.data)}}, 202),
        ("POST", "/v1/motions", {"files": {"recording": (values.name, values.data)}}, 202),
        ("GET", "/v1/retarget", {"params": {**base, "fps": 1000}}, 413),
        ("GET", "/v1/retarget", {"params": {**base, "fps": 1000, "format": "glb"}}, 413),
        ("GET", "/v1/view?src=/%09/evil.example/x.glb", {}, 422),
        ("GET", "/v1/skeletons/skel-h/rigged.glb", {"params": {"motion": mid}}, 200),
    ]
    with ServeProcess(settings) as srv, httpx.Client(base_url=srv.http, timeout=300) as http:
        for method, url, kw, status in requests:
            rss = srv.reset_peak()
            with HealthProbe(srv.http) as probe:
                r = http.request(method, url, **kw)
            grown = srv.peak_mb() - rss
            assert r.status_code == status, (url, r.status_code, r.text[:300])
            if status >= 400:
                assert r.headers["content-type"].startswith(PROBLEM)
            assert healthz_ok(probe.times), f"{method} {url}: /healthz: {_shown(probe.times)}"
            # an upload is spooled to disk as it arrives; nothing else grows here
            assert grown <= REFUSAL_MB, (url, grown)


# -- issue 25 class 5: clip folders do not read outside themselves ------------------------

from tests.test_bad_input_corpus import CLIP_FOLDERS, SECRET, clip_folder  # noqa: E402


@pytest.fixture(scope="module")
def skeleton_job(client, settings):
    """A succeeded skeleton job (the generated mannequin) to retarget clips onto."""
    import io

    import trimesh

    from armature.synthetic.mannequin import make_mannequin
    from workers.tasks import execute

    m = make_mannequin("a", target_vertices=2000, resolution=80)
    ply = io.BytesIO()
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(ply, file_type="ply")
    r = client.post("/v1/skeletons?force=true", files={"mesh": ("body.ply", ply.getvalue())})
    assert r.status_code == 202, r.text
    assert execute(r.json()["id"], settings) == "succeeded"
    return r.json()["id"]


@pytest.mark.parametrize("case", CLIP_FOLDERS, ids=lambda c: c.name)
def test_a_clip_folder_that_reads_outside_itself_is_a_4xx_problem(client, skeleton_job, tmp_path,
                                                                   monkeypatch, case):
    """The clip list, the clip's licence and BVH, and a retarget of it: a 4xx problem (or,
    for a clip that is only bad inside, listed and refused when read); never the secret,
    never the server's folder path."""
    folder = clip_folder(tmp_path, case)
    monkeypatch.setenv("ARMATURE_CLIPS", str(folder))
    paths = ["/v1/clips", "/v1/clips/walk", "/v1/clips/walk/licence", "/v1/clips/walk/motion.bvh"]
    if case.use == "load":
        listed = {c["name"]: c for c in client.get("/v1/clips").json()}
        assert listed["walk"]["source"] == ""  # this folder's walk, over the product's
        paths = []
    elif case.use == "header":  # its licence and raw file are the folder's own: still served
        paths = paths[:2]
    answers = [client.get(p) for p in paths]
    answers += [client.get("/v1/retarget", params={"skeleton": skeleton_job, "motion": "clip:walk"}),
                client.get("/v1/retarget", params={"skeleton": skeleton_job, "motion": "clip:walk",
                                                   "format": "glb"})]
    for r in answers:
        body = assert_problem(r)
        detail = body["detail"].lower()
        assert any(w in detail for w in case.words), (case.name, r.url, detail)
        assert "\n" not in detail and SECRET.lower() not in r.text.lower() and "root:x" not in r.text
        assert str(tmp_path) not in r.text, r.text
    assert client.get("/healthz").status_code == 200
