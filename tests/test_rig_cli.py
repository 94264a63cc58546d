"""``armature rig``: mesh (+ skeleton, + motion) → validated GLB, atomic, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armature.bvh import Motion, read_bvh, write_bvh
from armature.cli import main
from armature.rig.validate import validate_glb, validator_available
from tests.test_gltf_export import read_back, wave_motion
from tests.test_rig_weights import skeleton_of_mannequin


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    import trimesh

    from armature.synthetic.mannequin import make_mannequin

    d = tmp_path_factory.mktemp("rig")
    m = make_mannequin("a", target_vertices=2000, resolution=80)
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(d / "body.ply")
    sk = skeleton_of_mannequin(m)
    rest = Motion(sk, 1 / 30, np.tile([0.0, 0, 0, 1], (1, sk.num_joints, 1)), sk.offsets[None])
    write_bvh(rest, d / "skel.bvh")
    write_bvh(wave_motion(sk, frames=40), d / "wave.bvh")
    return d


def test_rig_with_skeleton_and_motion(files, capsys):
    out, rep = files / "out.glb", files / "r.json"
    code = main(["rig", str(files / "body.ply"), "--skeleton", str(files / "skel.bvh"),
                 "--motion", str(files / "wave.bvh"), "-o", str(out), "--report", str(rep)])
    assert code == 0, capsys.readouterr().err
    report = json.loads(rep.read_text())
    assert report["joints"] == 17 and report["motion"]["frames"] == 40
    assert report["motion"]["retargeted"] is False
    g, acc = read_back(out.read_bytes())
    assert len(g.skins[0].joints) == 17 and len(g.animations) == 1
    if validator_available():
        issues = validate_glb(out)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    # every vertex weighted, at most 4 influences, summing to 1; how they were made is in
    # the report and travels in the GLB
    prim = g.meshes[0].primitives[0]
    w, j = acc(prim.attributes.WEIGHTS_0), acc(prim.attributes.JOINTS_0)
    assert w.shape[1] == 4 and np.all(w >= 0) and np.all(j < 17)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    assert np.all(w[:, 0] > 0)
    weights = report["weights"]
    assert weights["method"] == "geodesic voxel binding" and weights["voxel_size"] > 0
    assert weights["pieces"] == 1 and weights["warnings"] == [] and weights["seconds"] > 0
    assert g.skins[0].extras["armature_weights"]["voxel_grid"] == weights["voxel_grid"]


def test_rig_retargets_a_motion_from_another_skeleton(files, capsys):
    sk = read_bvh(files / "skel.bvh").skeleton
    big = type(sk)(sk.names, sk.parents, sk.offsets * 1.3, sk.channels,
                   {k: v * 1.3 for k, v in sk.end_sites.items()})
    write_bvh(wave_motion(big, frames=20), files / "big.bvh")
    out, rep = files / "rt.glb", files / "rt.json"
    code = main(["rig", str(files / "body.ply"), "--skeleton", str(files / "skel.bvh"),
                 "--motion", str(files / "big.bvh"), "-o", str(out), "--report", str(rep)])
    assert code == 0, capsys.readouterr().err
    assert json.loads(rep.read_text())["motion"]["retargeted"] is True
    g, acc = read_back(out.read_bytes())
    # The animation drives the target's nodes, whose rest offsets stay the target's.
    np.testing.assert_allclose(g.nodes[1 + sk.index("LeftElbow")].translation,
                               sk.offsets[sk.index("LeftElbow")], atol=1e-6)


@pytest.mark.parametrize("case", ["missing-mesh", "bad-motion"])
def test_rig_bad_input_exits_2_with_one_line_and_no_output(files, capsys, case):
    out = files / f"{case}.glb"
    args = ["rig", str(files / "body.ply"), "--skeleton", str(files / "skel.bvh"), "-o", str(out)]
    if case == "missing-mesh":
        args[1] = str(files / "nope.obj")
    else:
        (files / "bad.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
        args += ["--motion", str(files / "bad.bvh")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("armature rig: error:") and "\n" not in err
    assert not out.exists()


def test_rig_in_place_removes_horizontal_root_travel(files, capsys):
    # (a motion from another skeleton: retarget's same-skeleton path keeps the source's
    # translations even with in_place, reported to its owner)
    sk = read_bvh(files / "skel.bvh").skeleton
    small = type(sk)(sk.names, sk.parents, sk.offsets * 0.8, sk.channels,
                     {k: v * 0.8 for k, v in sk.end_sites.items()})
    write_bvh(wave_motion(small, frames=20), files / "small.bvh")
    out = files / "inplace.glb"
    code = main(["rig", str(files / "body.ply"), "--skeleton", str(files / "skel.bvh"),
                 "--motion", str(files / "small.bvh"), "--in-place", "-o", str(out)])
    assert code == 0, capsys.readouterr().err
    g, acc = read_back(out.read_bytes())
    (anim,) = g.animations
    (ch,) = [c for c in anim.channels if c.target.path == "translation"]
    root = acc(anim.samplers[ch.sampler].output)
    assert np.ptp(root[:, 0]) < 1e-4 and np.ptp(root[:, 2]) < 1e-4  # the source travels 1 m in x


def test_rig_keeps_obj_uvs_and_texture(files, tmp_path, capsys):
    import trimesh
    from PIL import Image

    from armature.synthetic.mannequin import make_mannequin

    m = make_mannequin("a", target_vertices=2000, resolution=80)  # same body as body.ply
    uv = (m.vertices[:, :2] - m.vertices[:, :2].min(0)) / np.ptp(m.vertices[:, :2], axis=0)
    img = Image.fromarray((np.indices((32, 32)).sum(0) % 2 * 200 + 30).astype(np.uint8)).convert("RGB")
    mesh = trimesh.Trimesh(m.vertices, m.faces, process=False,
                           visual=trimesh.visual.TextureVisuals(uv=uv, image=img))
    mesh.export(tmp_path / "body.obj")
    assert (tmp_path / "body.obj").read_text().count("mtllib") == 1
    out = tmp_path / "tex.glb"
    code = main(["rig", str(tmp_path / "body.obj"), "--skeleton", str(files / "skel.bvh"),
                 "-o", str(out)])
    assert code == 0, capsys.readouterr().err
    g, acc = read_back(out.read_bytes())
    prim = g.meshes[0].primitives[0]
    assert prim.attributes.TEXCOORD_0 is not None and len(g.images) == 1
    assert g.materials[0].pbrMetallicRoughness.baseColorTexture.index == 0
    if validator_available():
        issues = validate_glb(out)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def test_rig_keeps_gltf_uvs_and_texture(files, tmp_path, capsys):
    """A textured GLB (our own writer's) rigged again: UVs and image come along."""
    from PIL import Image

    from armature.rig import build_glb, skin_weights
    from armature.synthetic.mannequin import make_mannequin

    m = make_mannequin("a", target_vertices=2000, resolution=80)
    sk = read_bvh(files / "skel.bvh").skeleton
    idx, w = skin_weights(m.vertices, m.faces, sk)
    uv = (m.vertices[:, :2] - m.vertices[:, :2].min(0)) / np.ptp(m.vertices[:, :2], axis=0)
    img = Image.fromarray((np.indices((32, 32)).sum(0) % 2 * 200 + 30).astype(np.uint8)).convert("RGB")
    (tmp_path / "in.glb").write_bytes(build_glb(m.vertices, m.faces, sk, idx, w, uvs=uv, texture=img))
    out, rep = tmp_path / "out.glb", tmp_path / "r.json"
    code = main(["rig", str(tmp_path / "in.glb"), "--skeleton", str(files / "skel.bvh"),
                 "-o", str(out), "--report", str(rep)])
    assert code == 0, capsys.readouterr().err
    report = json.loads(rep.read_text())
    assert report["uvs"] and report["texture"]
    g, acc = read_back(out.read_bytes())
    got = acc(g.meshes[0].primitives[0].attributes.TEXCOORD_0)
    np.testing.assert_allclose(got[:, 1], 1 - uv[:, 1], atol=1e-6)  # glTF top-left origin
    assert len(g.images) == 1


@pytest.mark.shared
def test_multi_material_gltf_keeps_one_primitive_per_material(shared_data, tmp_path, capsys):
    """Quaternius Adventurer: 4 skinned meshes, 70 open pieces, flat-colour materials: each
    material stays a material (issue 13; they used to be flattened to vertex colours)."""
    out, rep = tmp_path / "q.glb", tmp_path / "q.json"
    code = main(["rig", str(shared_data / "meshes" / "Quaternius_Adventurer.gltf"),
                 "-o", str(out), "--report", str(rep)])
    assert code == 0, capsys.readouterr().err
    report = json.loads(rep.read_text())
    assert not report["colors"] and report["materials"] >= 5
    g, acc = read_back(out.read_bytes())
    prims = g.meshes[0].primitives
    assert len(prims) == report["materials"] and prims[0].attributes.COLOR_0 is None
    colours = {tuple(np.round(g.materials[p.material].pbrMetallicRoughness.baseColorFactor, 3))
               for p in prims}
    assert len(colours) >= 5
    faces = sum(g.accessors[p.indices].count for p in prims) // 3
    assert faces == report["faces"]
    if validator_available():
        issues = validate_glb(out)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
