"""The clip library (issue 13 item 7): ``clip:NAME`` wherever a motion is taken (CLI
retarget and rig, GET /v1/retarget, the rigged GLB, the viewer), ``GET /v1/clips``,
``armature clips``. These tests install libraries of their own through ``$ARMATURE_CLIPS``
(one generated, whose ``wave`` replaces the product's, and the CMU takes of ../shared/data
read in place); the product's own clips are tested in tests/test_clips_library.py."""

from __future__ import annotations

import io
import json
import os
import tempfile

import numpy as np
import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from armature import clips as C  # noqa: E402
from armature.bvh import Motion, read_bvh, write_bvh  # noqa: E402
from armature.cli import main  # noqa: E402
from tests.test_gltf_export import read_back, wave_motion  # noqa: E402
from tests.test_rig_weights import skeleton_of_mannequin  # noqa: E402


@pytest.fixture(scope="module")
def mannequin():
    from armature.synthetic.mannequin import make_mannequin

    return make_mannequin("a", target_vertices=2000, resolution=80)


@pytest.fixture(scope="module")
def library(mannequin, tmp_path_factory):
    """A library folder with a manifest, a licence file and one generated clip (a wave on
    a 1.3x larger skeleton, so using it means retargeting)."""
    d = tmp_path_factory.mktemp("clips")
    sk = skeleton_of_mannequin(mannequin)
    big = type(sk)(sk.names, sk.parents, sk.offsets * 1.3, sk.channels,
                   {k: v * 1.3 for k, v in sk.end_sites.items()})
    write_bvh(wave_motion(big, frames=30), d / "wave_take.bvh")
    (d / "LICENSE-TEST.txt").write_text("generated for the tests\n")
    (d / "clips.json").write_text(json.dumps({"clips": [
        {"name": "wave", "file": "wave_take.bvh", "title": "Wave", "source": "generated",
         "licence": "LICENSE-TEST.txt", "tags": ["gesture"]}]}))
    mp = pytest.MonkeyPatch()
    mp.setenv("ARMATURE_CLIPS", str(d))
    yield d
    mp.undo()


@pytest.fixture(scope="module")
def files(mannequin, tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("clipuse")
    trimesh.Trimesh(mannequin.vertices, mannequin.faces, process=False).export(d / "body.ply")
    sk = skeleton_of_mannequin(mannequin)
    write_bvh(Motion(sk, 1 / 30, np.tile([0.0, 0, 0, 1], (1, 17, 1)), sk.offsets[None]),
              d / "skel.bvh")
    return d


def test_the_product_library_is_what_its_manifest_lists(monkeypatch):
    monkeypatch.delenv("ARMATURE_CLIPS", raising=False)
    listed = json.loads((C.BUILTIN / "clips.json").read_text())["clips"]
    assert sorted(C.library()) == sorted(e["name"] for e in listed)
    assert (C.BUILTIN / "README.md").is_file()
    with pytest.raises(C.UnknownClipError, match="walk_loop"):
        C.find_clip("clip:nope")


def test_library_lists_the_clip_with_its_licence(library):
    clip = C.library()["wave"]
    info = clip.info()
    assert (info["name"], info["ref"], info["frames"], info["licence"]) == \
        ("wave", "clip:wave", 30, "LICENSE-TEST.txt")
    assert abs(info["fps"] - 30) < 1e-6 and abs(info["duration_s"] - 1.0) < 1e-6
    assert C.load_clip("clip:wave").num_frames == 30
    with pytest.raises(C.UnknownClipError, match="wave"):
        C.find_clip("clip:nope")


def test_a_manifest_cannot_point_outside_its_folder(tmp_path, monkeypatch):
    (tmp_path / "clips.json").write_text(json.dumps({"clips": [
        {"name": "evil", "file": "../../etc/passwd"}]}))
    monkeypatch.setenv("ARMATURE_CLIPS", str(tmp_path))
    with pytest.raises(C.InputFormatError, match="clip entry 1 .evil.: file leads outside"):
        C.library()


def test_cli_clips_retarget_and_rig_take_clip_refs(library, files, capsys):
    assert main(["clips", "--json"]) == 0
    listed = {c["ref"]: c for c in json.loads(capsys.readouterr().out)}
    assert listed["clip:wave"]["source"] == "generated" and "clip:walk" in listed
    out = files / "wave_on_body.bvh"
    assert main(["retarget", "--skeleton", str(files / "skel.bvh"), "--motion", "clip:wave",
                 "-o", str(out)]) == 0
    assert read_bvh(out).num_frames == 30
    glb, rep = files / "body.glb", files / "rig.json"
    assert main(["rig", str(files / "body.ply"), "--skeleton", str(files / "skel.bvh"),
                 "--motion", "clip:wave", "-o", str(glb), "--report", str(rep)]) == 0
    g, _ = read_back(glb.read_bytes())
    assert g.animations[0].name == "wave"
    assert json.loads(rep.read_text())["motion"]["retargeted"] is True
    capsys.readouterr()
    assert main(["retarget", "--skeleton", str(files / "skel.bvh"), "--motion", "clip:nope",
                 "-o", str(files / "x.bvh")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no built-in clip 'nope'" in err and "wave" in err and "\n" not in err
    assert not (files / "x.bvh").exists()


@pytest.fixture(scope="module")
def service(library, mannequin, tmp_path_factory):
    import trimesh
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings
    from workers.tasks import execute

    settings = Settings(data_dir=tmp_path_factory.mktemp("svc") / "var")
    ply = io.BytesIO()
    trimesh.Trimesh(mannequin.vertices, mannequin.faces, process=False).export(ply, file_type="ply")
    with TestClient(create_app(settings)) as client:
        s = client.post("/v1/skeletons", files={"mesh": ("body.ply", ply.getvalue())})
        assert s.status_code == 202, s.text
        assert execute(s.json()["id"], settings) == "succeeded"
        yield client, s.json()["id"]


def test_api_lists_clips_and_serves_their_files(service, library):
    client, _ = service
    r = client.get("/v1/clips")
    assert r.status_code == 200
    (c,) = [c for c in r.json() if c["name"] == "wave"]
    assert c["ref"] == "clip:wave" and c["links"]["licence"] == "/v1/clips/wave/licence"
    assert client.get("/v1/clips/wave/motion.bvh").content == \
        (library / "wave_take.bvh").read_bytes()
    assert client.get("/v1/clips/wave/licence").text == "generated for the tests\n"
    nope = client.get("/v1/clips/nope")
    assert nope.status_code == 404 and nope.headers["content-type"].startswith("application/problem")


def test_api_motion_clip_ref_works_wherever_a_motion_id_does(service):
    client, sid = service
    r = client.get("/v1/retarget", params={"skeleton": sid, "motion": "clip:wave"})
    assert r.status_code == 200, r.text
    from armature.bvh import parse_bvh

    assert parse_bvh(r.text).num_frames == 30
    again = client.get("/v1/retarget", params={"skeleton": sid, "motion": "clip:wave"},
                       headers={"If-None-Match": r.headers["etag"]})
    assert again.status_code == 304
    glb = client.get(f"/v1/skeletons/{sid}/rigged.glb", params={"motion": "clip:wave"})
    assert glb.status_code == 200, glb.text
    assert read_back(glb.content)[0].animations[0].name == "wave"
    via = client.get("/v1/retarget", params={"skeleton": sid, "motion": "clip:wave",
                                             "format": "glb"})
    assert via.status_code == 200 and via.content == glb.content
    page = client.get("/v1/view", params={"skeleton": sid, "motion": "clip:wave"})
    if page.status_code != 503:  # three.js installed
        assert page.status_code == 200
        assert f"/v1/skeletons/{sid}/rigged.glb?motion=clip:wave" in page.text
    for path in ("/v1/retarget", f"/v1/skeletons/{sid}/rigged.glb"):
        params = {"motion": "clip:nope"} | ({"skeleton": sid} if path == "/v1/retarget" else {})
        bad = client.get(path, params=params)
        assert bad.status_code == 404, bad.text
        assert "no built-in clip" in bad.json()["detail"]


@pytest.mark.shared
def test_cmu_takes_of_the_shared_data_as_a_library(shared_data, files, monkeypatch, capsys):
    """A real CMU take used as a clip, read from the shared data folder (not copied)."""
    monkeypatch.setenv("ARMATURE_CLIPS", str(shared_data / "bvh" / "cmu"))
    clips = C.library()
    assert "cmu_02_01_walk_mb" in clips
    assert clips["cmu_02_01_walk_mb"].licence.name.startswith("cgspeed_READMEFIRST")
    out = files / "cmu_walk.bvh"
    assert main(["retarget", "--skeleton", str(files / "skel.bvh"), "--motion",
                 "clip:cmu_02_01_walk_mb", "-o", str(out)]) == 0, capsys.readouterr().err
    walked = read_bvh(out)
    assert walked.num_frames > 300
    travel = np.ptp(walked.translations[:, 0, [0, 2]], axis=0).max()
    assert travel > 1.0  # metres: the take walks a few steps
