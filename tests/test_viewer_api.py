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


def test_rigged_glb_height_names_and_placement(jobs):
    """Issue 13: ``height`` on the rigged GLB; names from the uploaded files; Y-up metres."""
    import numpy as np

    client, sid, mid, _ = jobs
    r = client.get(f"/v1/skeletons/{sid}/rigged.glb", params={"motion": mid, "height": 1.75})
    assert r.status_code == 200, r.text
    g, acc = read_back(r.content)
    pos = acc(g.meshes[0].primitives[0].attributes.POSITION)
    np.testing.assert_allclose([pos[:, 1].min(), np.ptp(pos[:, 1])], [0.0, 1.75], atol=1e-5)
    assert (g.nodes[0].name, g.skins[0].name, g.animations[0].name) == \
        ("body", "body_skeleton", "wave")
    plain = client.get(f"/v1/skeletons/{sid}/rigged.glb", params={"motion": mid})
    assert plain.headers["etag"] != r.headers["etag"]
    bad = client.get(f"/v1/skeletons/{sid}/rigged.glb", params={"height": 0})
    assert bad.status_code == 422 and bad.headers["content-type"].startswith("application/problem+json")


def test_retarget_map_and_fps_reach_the_core(jobs):
    """Issue 13: ``map`` (JSON) and ``fps`` on GET /v1/retarget, as on the CLI."""
    from armature.bvh import parse_bvh

    client, sid, mid, _ = jobs
    q = {"skeleton": sid, "motion": mid}
    base = client.get("/v1/retarget", params=q)
    assert base.status_code == 200, base.text
    slow = client.get("/v1/retarget", params={**q, "fps": 15})
    assert slow.status_code == 200, slow.text
    a, b = parse_bvh(base.text), parse_bvh(slow.text)
    assert abs(b.fps - 15) < 1e-6 and b.num_frames < a.num_frames
    unmapped = client.get("/v1/retarget", params={**q, "map": '{"LeftElbow": null}'})
    assert unmapped.status_code == 200 and unmapped.headers["etag"] != base.headers["etag"]
    assert unmapped.content != base.content
    glb = client.get("/v1/retarget", params={**q, "format": "glb", "fps": 15, "height": 1.6})
    assert glb.status_code == 200, glb.text
    bvh_height = client.get("/v1/retarget", params={**q, "height": 1.7})  # ignored for BVH
    assert bvh_height.status_code == 200 and bvh_height.content == base.content
    for params, what in [({"map": "{not json"}, "map"), ({"map": '["a"]'}, "map"),
                         ({"map": '{"a": 1}'}, "map"), ({"map": '{"Nope": "Hips"}'}, "Nope"),
                         ({"fps": 0}, "fps")]:
        r = client.get("/v1/retarget", params={**q, **params})
        assert r.status_code == 422, (params, r.text)
        assert r.headers["content-type"].startswith("application/problem+json")
        assert what in r.text, (params, r.text)


def test_openapi_documents_the_new_options_with_examples(jobs):
    client, *_ = jobs
    spec = client.get("/openapi.json").json()

    def param(path, name):
        (p,) = [p for p in spec["paths"][path]["get"]["parameters"] if p["name"] == name]
        return p

    for path, name in [("/v1/retarget", "map"), ("/v1/retarget", "fps"),
                       ("/v1/retarget", "height"), ("/v1/skeletons/{job_id}/rigged.glb", "height")]:
        p = param(path, name)
        assert p.get("examples") and p.get("description"), (path, name)
