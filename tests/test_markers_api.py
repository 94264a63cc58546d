"""The API behind the viewer's marker mode (issue 24 part 3), through the real app (SQLite,
local storage, jobs run by the worker's own function, API keys):

- ``POST /v1/skeletons`` with ``mesh_from=<job id>`` instead of a file: a new job on the
  same stored upload (with markers), only for the key that owns the source job;
- ``GET /v1/skeletons/{id}/mesh.glb``: the upload as a plain GLB in the mesh's own
  coordinates, for a job in any state (a failed one too);
- the viewer page's ``mode``."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from app.settings import Settings
from tests.test_gltf_export import read_back

KEY1, KEY2 = "markers-key-one-0123456789", "markers-key-two-0123456789"
PROBLEM = "application/problem+json"


def problem(r, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM), r.headers
    body = r.json()
    assert body["status"] == status and body["title"] and body["detail"]
    return body


def mannequin_ply() -> tuple[bytes, np.ndarray]:
    import trimesh

    from armature.synthetic.mannequin import make_mannequin

    m = make_mannequin("a", target_vertices=1500, resolution=80)
    buf = io.BytesIO()
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(buf, file_type="ply")
    return buf.getvalue(), np.asarray(m.vertices)


@pytest.fixture(scope="module")
def svc(tmp_path_factory):
    settings = Settings(data_dir=tmp_path_factory.mktemp("markers") / "var",
                        api_keys=[KEY1, KEY2])
    with TestClient(create_app(settings)) as client:
        yield client, settings


def h(key):
    return {"X-API-Key": key}


def test_mesh_from_reuses_the_upload_with_markers_for_its_owner_only(svc):
    client, settings = svc
    ply, _ = mannequin_ply()
    src = client.post("/v1/skeletons", files={"mesh": ("body.ply", ply)},
                      data={"target_vertices": "1500"}, headers=h(KEY1))
    assert src.status_code == 202, src.text
    src = src.json()
    markers = {"chin": [0, 1.5, 0.02], "left_wrist": [0.56, 1.03, -0.01]}
    r = client.post("/v1/skeletons", data={"mesh_from": src["id"], "target_vertices": "1500",
                                           "markers": json.dumps(markers)}, headers=h(KEY1))
    assert r.status_code == 202, r.text
    new = r.json()
    assert new["id"] != src["id"] and r.headers["location"] == f"/v1/skeletons/{new['id']}"
    assert new["input"] == src["input"]  # the same bytes, name and size
    assert new["parameters"]["markers"] == {"chin": [0.0, 1.5, 0.02],
                                            "leftwrist": [0.56, 1.03, -0.01]}
    assert new["parameters"]["target_vertices"] == 1500
    assert new["links"]["mesh.glb"] == f"/v1/skeletons/{new['id']}/mesh.glb"
    assert new["links"]["markers"] == f"/v1/view?skeleton={new['id']}&mode=markers"
    # the same source and markers again: the same job answers (200), as for an upload
    again = client.post("/v1/skeletons", data={"mesh_from": src["id"], "target_vertices": "1500",
                                               "markers": json.dumps(markers)}, headers=h(KEY1))
    assert again.status_code == 200 and again.json()["id"] == new["id"]
    # another key cannot reuse the mesh: 404 as for an unknown id, no job made
    other = problem(client.post("/v1/skeletons", data={"mesh_from": src["id"]},
                                headers=h(KEY2)), 404)
    assert src["id"] in other["detail"]
    assert client.get("/v1/jobs", headers=h(KEY2)).json()["total"] == 0
    problem(client.post("/v1/skeletons", data={"mesh_from": src["id"]}), 401)
    # the job runs on the stored upload and honours the markers
    from workers.tasks import execute

    assert execute(new["id"], settings) == "succeeded"
    rep = client.get(f"/v1/skeletons/{new['id']}/report.json", headers=h(KEY1)).json()
    assert rep["joints"]["LeftWrist"] == pytest.approx([0.56, 1.03, -0.01], abs=1e-9)
    assert rep["joints"]["Neck"][1] == pytest.approx(1.5, abs=1e-9)
    assert sorted(rep["markers"]) == ["LeftWrist", "Neck"]


@pytest.mark.parametrize("data,files,status,words", [
    ({}, None, 422, "mesh is required"),
    ({"mesh_from": "abc"}, {"mesh": ("m.obj", b"v 0 0 0\n")}, 422, "not both"),
    ({"mesh_from": "no-such-job"}, None, 404, "no-such-job"),
    ({"mesh_from": "../etc/passwd"}, None, 422, "mesh_from"),
    ({"mesh_from": "x" * 37}, None, 422, "mesh_from"),
])
def test_mesh_from_errors_are_problems(svc, data, files, status, words):
    client, _ = svc
    body = problem(client.post("/v1/skeletons", data=data, files=files, headers=h(KEY1)), status)
    assert words in body["detail"], body


def test_mesh_from_checks_the_markers_like_an_upload(svc):
    client, _ = svc
    ply, _ = mannequin_ply()
    src = client.post("/v1/skeletons", files={"mesh": ("body.ply", ply)}, headers=h(KEY1)).json()
    body = problem(client.post("/v1/skeletons", data={"mesh_from": src["id"],
                                                      "markers": '{"nose": [0, 1, 0]}'},
                               headers=h(KEY1)), 422)
    assert "nose" in body["detail"]


def test_mesh_glb_is_the_upload_in_its_own_coordinates_for_any_job_state(svc):
    client, settings = svc
    ply, verts = mannequin_ply()
    # a Z-up copy: the GLB must keep the file's coordinates (not turn it to glTF's Y-up)
    import trimesh

    zup = verts[:, [0, 2, 1]] * [1, -1, 1]
    m = trimesh.load(io.BytesIO(ply), file_type="ply", process=False)
    buf = io.BytesIO()
    trimesh.Trimesh(zup, m.faces, process=False).export(buf, file_type="ply")
    job = client.post("/v1/skeletons", files={"mesh": ("zup.ply", buf.getvalue())},
                      headers=h(KEY1)).json()
    assert job["status"] == "queued"
    r = client.get(f"/v1/skeletons/{job['id']}/mesh.glb", headers=h(KEY1))
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary", r.text
    g, blob = read_back(r.content)
    acc = g.accessors[g.meshes[0].primitives[0].attributes.POSITION]
    assert acc.count == len(zup) and g.nodes[0].matrix is None and g.nodes[0].rotation is None
    assert np.allclose(acc.min, zup.min(0), atol=1e-6) and np.allclose(acc.max, zup.max(0), atol=1e-6)
    from armature.rig.validate import validate_glb, validator_available

    if validator_available():  # a valid glTF 2.0 file (Khronos' validator)
        issues = validate_glb(r.content)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]
    extras = g.scenes[0].extras["armature"]
    assert extras["frame"]["up_axis"] == "+z" and extras["frame"]["source"] == "surface cues"
    assert extras["height"] == pytest.approx(np.ptp(zup[:, 2]), rel=1e-6)
    # cached with a strong ETag
    etag = r.headers["etag"]
    assert client.get(f"/v1/skeletons/{job['id']}/mesh.glb",
                      headers={**h(KEY1), "If-None-Match": etag}).status_code == 304
    # another key: 404 problem
    problem(client.get(f"/v1/skeletons/{job['id']}/mesh.glb", headers=h(KEY2)), 404)


def test_mesh_glb_of_a_failed_job_and_of_an_unreadable_upload(svc):
    client, settings = svc
    import trimesh

    from workers.tasks import execute

    box = trimesh.creation.box((1.0, 2.0, 0.5))
    buf = io.BytesIO()
    box.export(buf, file_type="ply")
    job = client.post("/v1/skeletons", files={"mesh": ("box.ply", buf.getvalue())},
                      headers=h(KEY1)).json()
    assert execute(job["id"], settings) == "failed"
    r = client.get(f"/v1/skeletons/{job['id']}/mesh.glb", headers=h(KEY1))
    assert r.status_code == 200, r.text
    g, _ = read_back(r.content)
    assert g.accessors[g.meshes[0].primitives[0].attributes.POSITION].count == 8
    # a failed job's mesh can be marked and tried again
    again = client.post("/v1/skeletons", data={"mesh_from": job["id"],
                                               "markers": '{"groin": [0, 0, 0]}'},
                        headers=h(KEY1))
    assert again.status_code == 202 and again.json()["input"] == job["input"]
    bad = client.post("/v1/skeletons", files={"mesh": ("bad.obj", b"v 0 0 0\nf 1 2 9\n")},
                      headers=h(KEY1)).json()
    body = problem(client.get(f"/v1/skeletons/{bad['id']}/mesh.glb", headers=h(KEY1)), 422)
    assert "bad.obj" in body["detail"] and "/tmp" not in body["detail"], body


def test_view_page_modes():
    from app.api.routes import view
    from tests.test_viewer import make_app

    def config(r):
        assert r.status_code == 200, r.text
        return json.loads(r.text.split('id="armature-config">')[1].split("</script>")[0])

    if view.three_dir() is None:
        pytest.skip("three.js not installed")
    with TestClient(make_app()) as c:
        cfg = config(c.get("/v1/view?skeleton=s1"))
        assert cfg["mode"] == "auto" and cfg["meshSrc"] == "/v1/skeletons/s1/mesh.glb"
        assert cfg["jobSrc"] == "/v1/skeletons/s1"
        assert config(c.get("/v1/view?skeleton=s1&mode=markers"))["mode"] == "markers"
        assert config(c.get("/v1/view?src=/a.glb&mode=markers"))["mode"] == "play"
        assert config(c.get("/v1/view?skeleton=s1&live=m1&mode=markers"))["mode"] == "play"
        r = c.get("/v1/view?skeleton=s1&mode=edit")
        assert r.status_code == 422 and r.headers["content-type"].startswith(PROBLEM)
        assert c.get("/v1/view/assets/markers.js").status_code == 200
