"""The viewer and the rigged GLB through the real app (create_app: SQLite, local storage,
jobs run by the real worker function): skeleton job + motion job → rigged.glb → viewer."""

from __future__ import annotations

import io
import os
import tempfile

import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from fastapi.testclient import TestClient  # noqa: E402

from app.main import create_app  # noqa: E402
from app.settings import Settings  # noqa: E402
from armature.rig.validate import validate_glb, validator_available  # noqa: E402
from tests.test_gltf_export import read_back  # noqa: E402


@pytest.fixture(scope="module")
def jobs(tmp_path_factory):
    import trimesh

    from armature.bvh import format_bvh
    from armature.synthetic.mannequin import make_mannequin
    from tests.test_gltf_export import wave_motion
    from tests.test_rig_weights import skeleton_of_mannequin
    from workers.tasks import execute

    settings = Settings(data_dir=tmp_path_factory.mktemp("svc") / "var")
    m = make_mannequin("a", target_vertices=3000, resolution=100)
    ply = io.BytesIO()
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(ply, file_type="ply")
    bvh = format_bvh(wave_motion(skeleton_of_mannequin(m), frames=45))
    with TestClient(create_app(settings)) as client:
        s = client.post("/v1/skeletons", files={"mesh": ("body.ply", ply.getvalue())})
        mo = client.post("/v1/motions", files={"recording": ("wave.bvh", bvh.encode())})
        assert s.status_code == 202 and mo.status_code == 202, (s.text, mo.text)
        sid, mid = s.json()["id"], mo.json()["id"]
        unfinished = client.get(f"/v1/skeletons/{sid}/rigged.glb")
        assert execute(sid, settings) == "succeeded"
        assert execute(mid, settings) == "succeeded"
        yield client, sid, mid, unfinished


def test_rigged_glb_of_a_skeleton_job_with_a_motion(jobs):
    client, sid, mid, unfinished = jobs
    assert unfinished.status_code == 409
    r = client.get(f"/v1/skeletons/{sid}/rigged.glb", params={"motion": mid})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "model/gltf-binary"
    g, _ = read_back(r.content)
    assert len(g.skins[0].joints) == 17 and len(g.animations) == 1
    if validator_available() or os.environ.get("CI"):
        issues = validate_glb(r.content)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    etag = r.headers["etag"]
    again = client.get(f"/v1/skeletons/{sid}/rigged.glb", params={"motion": mid},
                       headers={"If-None-Match": etag})
    assert again.status_code == 304
    static = client.get(f"/v1/skeletons/{sid}/rigged.glb")
    assert static.status_code == 200 and static.headers["etag"] != etag
    assert not read_back(static.content)[0].animations


def test_rigged_glb_problems(jobs):
    client, sid, mid, _ = jobs
    r = client.get("/v1/skeletons/nope/rigged.glb")
    assert r.status_code == 404 and r.headers["content-type"].startswith("application/problem+json")
    assert client.get(f"/v1/skeletons/{sid}/rigged.glb", params={"motion": sid}).status_code == 404
    assert client.get(f"/v1/skeletons/{mid}/rigged.glb").status_code == 404


def test_viewer_page_is_served_by_the_app(jobs):
    client, sid, mid, _ = jobs
    links = client.get(f"/v1/skeletons/{sid}").json()["links"]
    assert links["viewer"] == f"/v1/view?skeleton={sid}"
    assert client.get(links["rigged.glb"]).status_code == 200
    r = client.get("/v1/view", params={"skeleton": sid, "motion": mid})
    assert r.status_code == 200, r.text
    assert f"/v1/skeletons/{sid}/rigged.glb?motion={mid}" in r.text
    assert client.get("/v1/view/assets/viewer.js").status_code == 200
    assert "/v1/skeletons/{job_id}/rigged.glb" in client.get("/openapi.json").json()["paths"]


def test_retarget_as_glb(jobs):
    client, sid, mid, _ = jobs
    r = client.get("/v1/retarget", params={"skeleton": sid, "motion": mid, "format": "glb"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "model/gltf-binary"
    same = client.get(f"/v1/skeletons/{sid}/rigged.glb", params={"motion": mid})
    assert same.content == r.content and same.headers["etag"] == r.headers["etag"]
    bvh = client.get("/v1/retarget", params={"skeleton": sid, "motion": mid})
    assert bvh.status_code == 200 and bvh.content.startswith(b"HIERARCHY")
