"""Materials kept in the rigged GLB (issue 13 item 1): one primitive per input material,
each with its own base-colour texture (they used to become vertex colours), read by
armature.mesh.materials in the geometry reader's order; and a skinned glTF whose scene
scales its stored vertices (a scale-100 armature node) is written at its scene size."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from armature.bvh import Motion, write_bvh
from armature.mesh import load_mesh
from armature.mesh.gltf_scale import scene_scale
from armature.mesh.materials import Material, Surface, gltf_surface
from armature.rig import build_glb, rig_file, skin_weights
from armature.rig.validate import validate_glb, validator_available
from tests.test_gltf_export import read_back
from tests.test_rig_weights import skeleton_of_mannequin


def png(rgb) -> bytes:
    from PIL import Image

    img = Image.new("RGB", (8, 8), tuple(int(c) for c in rgb))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


@pytest.fixture(scope="module")
def body(tmp_path_factory):
    from armature.synthetic.mannequin import make_mannequin

    d = tmp_path_factory.mktemp("mat")
    m = make_mannequin("a", target_vertices=2000, resolution=80)
    sk = skeleton_of_mannequin(m)
    write_bvh(Motion(sk, 1 / 30, np.tile([0.0, 0, 0, 1], (1, 17, 1)), sk.offsets[None]),
              d / "skel.bvh")
    idx, w = skin_weights(m.vertices, m.faces, sk)
    return d, m, sk, idx, w


def two_material_surface(m):
    """Upper body red-textured, lower body blue-textured, the head a flat green colour."""
    y = m.vertices[m.faces].mean(axis=1)[:, 1]
    lo, hi = np.quantile(m.vertices[:, 1], [0.45, 0.85])
    fm = np.where(y > hi, 2, np.where(y > lo, 0, 1)).astype(np.int64)
    uv = (m.vertices[:, [0, 1]] - m.vertices[:, [0, 1]].min(0)) / np.ptp(m.vertices[:, [0, 1]], axis=0)
    mats = [Material("shirt", image=png((200, 30, 30))), Material("trousers", image=png((30, 30, 200))),
            Material("skin", base_color=(0.2, 0.8, 0.3, 1.0))]
    return Surface(uv, mats, fm)


def test_a_glb_with_several_textures_keeps_one_per_primitive(body):
    d, m, sk, idx, w = body
    surf = two_material_surface(m)
    data = build_glb(m.vertices, m.faces, sk, idx, w, surface=surf, name="dressed")
    if validator_available():
        issues = validate_glb(data)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    (d / "dressed.glb").write_bytes(data)
    mesh = load_mesh(d / "dressed.glb")
    read = gltf_surface(d / "dressed.glb", mesh.n_vertices, mesh.n_faces)
    assert [x.name for x in read.materials] == ["shirt", "trousers", "skin"]
    assert [x.image for x in read.materials[:2]] == [x.image for x in surf.materials[:2]]
    assert read.materials[2].base_color == pytest.approx((0.2, 0.8, 0.3, 1.0))
    # the reader's face order is the load order: primitive by primitive
    order = np.concatenate([np.flatnonzero(surf.face_material == k) for k in range(3)])
    np.testing.assert_array_equal(read.face_material, surf.face_material[order])
    assert gltf_surface(d / "dressed.glb", mesh.n_vertices + 1, mesh.n_faces) is None

    # rigged again: still three materials, two textures, UVs as they were
    rig = rig_file(d / "dressed.glb", skeleton=d / "skel.bvh")
    assert rig.report["materials"] == 3 and rig.report["textures"] == 2
    out = rig.glb_bytes()
    g, acc = read_back(out)
    prims = g.meshes[0].primitives
    assert len(prims) == 3 and len(g.images) == 2 and prims[0].attributes.COLOR_0 is None
    tex = [g.materials[p.material].pbrMetallicRoughness.baseColorTexture for p in prims]
    assert tex[0].index != tex[1].index and tex[2] is None
    from scipy.spatial import cKDTree

    placed = rig.placement().points(m.vertices)
    for p in prims[:2]:  # each textured vertex keeps its UV (glTF's V is flipped)
        dist, near = cKDTree(placed).query(acc(p.attributes.POSITION))
        assert dist.max() < 1e-5
        uv = acc(p.attributes.TEXCOORD_0)
        np.testing.assert_allclose(uv[:, 0], surf.uvs[near, 0], atol=1e-6)
        np.testing.assert_allclose(uv[:, 1], 1.0 - surf.uvs[near, 1], atol=1e-6)
    assert sum(g.accessors[p.indices].count for p in prims) == 3 * len(m.faces)
    if validator_available():
        issues = validate_glb(out)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def test_bad_surface_is_refused(body):
    from armature.errors import ArmatureError

    _, m, sk, idx, w = body
    bad = Surface(None, [Material()], np.zeros(len(m.faces) - 1, np.int64))
    with pytest.raises(ArmatureError, match="face materials"):
        build_glb(m.vertices, m.faces, sk, idx, w, surface=bad)


def test_a_scaled_armature_node_sets_the_size(body, tmp_path):
    """Stored 1/100 of the size, shown ×100 by the armature node (Blender's FBX→glTF):
    the rigged GLB is the scene's size, not 1.7 cm."""
    import pygltflib

    from armature.synthetic.mannequin import transform

    _, m, _, _, _ = body
    tiny = transform(m, scale=0.01)
    sk = skeleton_of_mannequin(tiny)
    idx, w = skin_weights(tiny.vertices, tiny.faces, sk)
    g = pygltflib.GLTF2.load_from_bytes(build_glb(tiny.vertices, tiny.faces, sk, idx, w))
    top = g.scenes[0].nodes[1]
    g.nodes.append(pygltflib.Node(name="Armature", scale=[100.0, 100.0, 100.0], children=[top]))
    g.scenes[0].nodes = [0, len(g.nodes) - 1]
    g.save_binary(str(tmp_path / "tiny.glb"))
    assert scene_scale(tmp_path / "tiny.glb") == pytest.approx(100.0, rel=1e-6)
    write_bvh(Motion(sk, 1 / 30, np.tile([0.0, 0, 0, 1], (1, 17, 1)), sk.offsets[None]),
              tmp_path / "skel.bvh")
    rig = rig_file(tmp_path / "tiny.glb", skeleton=tmp_path / "skel.bvh")
    gl = rig.report["gltf"]
    assert gl["scale_source"] == "file+inferred" and gl["scale"] == pytest.approx(100.0, rel=1e-6)
    height = float(np.ptp(m.vertices @ m.up))
    assert gl["height_m"] == pytest.approx(height, rel=1e-5)
    json.dumps(rig.report)  # JSON-ready


def test_scene_scale_is_none_for_rigid_or_unscaled_files(body, tmp_path):
    import trimesh

    d, m, sk, idx, w = body
    (tmp_path / "plain.glb").write_bytes(build_glb(m.vertices, m.faces, sk, idx, w))
    assert scene_scale(tmp_path / "plain.glb") == pytest.approx(1.0, abs=1e-9)
    trimesh.Trimesh(m.vertices, m.faces).export(tmp_path / "rigid.glb")
    assert scene_scale(tmp_path / "rigid.glb") is None
