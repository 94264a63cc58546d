"""GLB export (armature.rig.gltf): structure read back with pygltflib, skinning read back
matches ours, and every file passes the Khronos validator (npm gltf-validator, offline)
with 0 errors and 0 warnings."""

from __future__ import annotations

import io
import os
import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armature.bvh.model import Motion, Skeleton
from armature.errors import ArmatureError
from armature.rig.gltf import build_glb, continuous_quaternions, export_glb
from armature.rig.validate import validate_glb, validator_available
from armature.rig.weights import rest_joint_positions, skin_weights
from tests.test_rig_weights import CH3, CH6, chain_skeleton, skeleton_of_mannequin, tube

needs_validator = pytest.mark.skipif(
    not validator_available() and not os.environ.get("CI"),
    reason="node / npm gltf-validator not installed (make node-deps)",
)


def assert_valid(data):
    report = validate_glb(data)
    issues = report["issues"]
    msgs = [(m["code"], m["message"], m.get("pointer")) for m in issues["messages"]
            if m["severity"] <= 1]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, msgs
    return report


def read_back(data: bytes):
    import pygltflib

    g = pygltflib.GLTF2.load_from_bytes(data)
    blob = g.binary_blob()

    def acc(i):
        a = g.accessors[i]
        bv = g.bufferViews[a.bufferView]
        dt = {5126: np.float32, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32}[a.componentType]
        n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a.type]
        arr = np.frombuffer(blob, dt, count=a.count * n, offset=bv.byteOffset + (a.byteOffset or 0))
        return arr.reshape(a.count, n) if n > 1 else arr

    return g, acc


def wave_motion(sk: Skeleton, frames=60, fps=30.0):
    t = np.arange(frames) / fps
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (frames, sk.num_joints, 1))
    for j in range(1, sk.num_joints):
        ang = 40 * np.sin(2 * np.pi * (t + 0.1 * j))
        rot[:, j] = Rotation.from_euler("ZXY", np.column_stack([ang, ang / 2, ang / 3]),
                                        degrees=True).as_quat()
    tr = np.tile(sk.offsets, (frames, 1, 1))
    tr[:, 0, 0] += np.linspace(0, 1, frames)
    return Motion(sk, 1 / fps, rot, tr)


@pytest.fixture(scope="module")
def tube_rig():
    v, f = tube(edge=0.12)
    sk = chain_skeleton()
    idx, w = skin_weights(v, f, sk)
    return v, f, sk, idx, w


@needs_validator
def test_static_rig_is_valid_and_reads_back(tube_rig, tmp_path):
    v, f, sk, idx, w = tube_rig
    out = tmp_path / "tube.glb"
    export_glb(out, v, f, sk, idx, w)
    data = out.read_bytes()
    assert data[:4] == b"glTF" and struct.unpack("<I", data[8:12])[0] == len(data)
    assert_valid(data)
    g, acc = read_back(data)
    prim = g.meshes[0].primitives[0]
    pos = acc(prim.attributes.POSITION)
    np.testing.assert_allclose(pos, v, atol=1e-6)
    a = g.accessors[prim.attributes.POSITION]
    np.testing.assert_allclose(a.min, v.min(axis=0), atol=1e-6)
    np.testing.assert_allclose(a.max, v.max(axis=0), atol=1e-6)
    np.testing.assert_array_equal(acc(prim.indices).reshape(-1, 3), f)
    wr = acc(prim.attributes.WEIGHTS_0)
    jr = acc(prim.attributes.JOINTS_0)
    np.testing.assert_allclose(wr, w, atol=1e-6)
    np.testing.assert_array_equal(jr, idx)
    skin = g.skins[0]
    assert [g.nodes[n].name for n in skin.joints] == sk.names
    ibm = acc(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    np.testing.assert_allclose(ibm[:, :3, 3], -rest_joint_positions(sk), atol=1e-6)
    assert not g.animations


@needs_validator
def test_animated_rig_is_valid_and_its_keys_are_the_motion(tube_rig):
    v, f, sk, idx, w = tube_rig
    motion = wave_motion(sk)
    data = build_glb(v, f, sk, idx, w, motion=motion)
    assert_valid(data)
    g, acc = read_back(data)
    (anim,) = g.animations
    paths = {(g.nodes[c.target.node].name, c.target.path) for c in anim.channels}
    assert paths == {("J0", "rotation"), ("J1", "rotation"), ("J2", "rotation"), ("J0", "translation")}
    for c in anim.channels:
        s = anim.samplers[c.sampler]
        assert s.interpolation == "LINEAR"
        times = acc(s.input)
        np.testing.assert_allclose(times, np.arange(60) / 30.0, atol=1e-6)
        j = sk.index(g.nodes[c.target.node].name)
        out = acc(s.output)
        if c.target.path == "rotation":
            dots = np.abs(np.einsum("fk,fk->f", out, motion.rotations[:, j]))
            np.testing.assert_allclose(dots, 1.0, atol=1e-6)
        else:
            np.testing.assert_allclose(out, motion.translations[:, j], atol=1e-6)


@needs_validator
def test_mannequin_with_uvs_texture_and_motion_is_valid():
    from PIL import Image

    from armature.synthetic.mannequin import make_mannequin

    m = make_mannequin("a", target_vertices=2000, resolution=80)
    sk = skeleton_of_mannequin(m)
    idx, w = skin_weights(m.vertices, m.faces, sk)
    uv = (m.vertices[:, :2] - m.vertices[:, :2].min(0)) / np.ptp(m.vertices[:, :2], axis=0)
    img = Image.fromarray((np.indices((16, 16)).sum(0) % 2 * 255).astype(np.uint8)).convert("RGB")
    data = build_glb(m.vertices, m.faces, sk, idx, w, uvs=uv, texture=img, motion=wave_motion(sk))
    report = assert_valid(data)
    info = report["info"]
    assert info["animationCount"] == 1 and info["hasTextures"] and info["hasSkins"]
    assert info["maxInfluences"] == 4
    g, acc = read_back(data)
    assert g.images[0].mimeType == "image/png"
    prim = g.meshes[0].primitives[0]
    np.testing.assert_allclose(acc(prim.attributes.TEXCOORD_0)[:, 1], 1 - uv[:, 1], atol=1e-6)
    n = acc(prim.attributes.NORMAL)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)


@needs_validator
def test_several_roots_get_a_common_parent():
    v, f = tube(length=1.0, radius=0.2, edge=0.15)
    v2 = np.vstack([v, v + [1.0, 0, 0]])
    f2 = np.vstack([f, f + len(v)])
    sk = Skeleton(["A", "B"], [-1, -1], [[0, 0, 0], [1.0, 0, 0]], [CH6, CH6],
                  {0: [0, 0, 1.0], 1: [0, 0, 1.0]})
    idx, w = skin_weights(v2, f2, sk)
    data = build_glb(v2, f2, sk, idx, w, motion=wave_motion(sk, frames=5))
    assert_valid(data)
    g, _ = read_back(data)
    assert g.nodes[g.skins[0].skeleton].name == "Armature"


def test_quaternions_made_continuous():
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0, -1.0], [0, 0, 0.1, -0.99], [0, 0, 0.2, 0.98]])
    c = continuous_quaternions(q[:, None, :])[:, 0]
    assert np.all(np.einsum("fk,fk->f", c[1:], c[:-1]) > 0)
    np.testing.assert_allclose(np.abs(c), np.abs(q))


def test_export_is_atomic_and_rejects_bad_input(tube_rig, tmp_path):
    v, f, sk, idx, w = tube_rig
    out = tmp_path / "bad.glb"
    with pytest.raises(ArmatureError):
        export_glb(out, v, f, sk, idx + 5, w)
    other = Skeleton(["X", "Y", "Z"], [-1, 0, 1], sk.offsets, [CH6, CH3, CH3])
    with pytest.raises(ArmatureError, match="retarget"):
        export_glb(out, v, f, sk, idx, w, motion=wave_motion(other, frames=3))
    with pytest.raises(ArmatureError):
        export_glb(out, v, f, sk, idx, w, uvs=np.zeros((3, 2)))
    assert not out.exists() and not list(tmp_path.iterdir())


def test_texture_bytes_are_sniffed(tube_rig):
    from PIL import Image

    v, f, sk, idx, w = tube_rig
    buf = io.BytesIO()
    Image.new("RGB", (4, 4), (200, 10, 10)).save(buf, format="JPEG")
    uv = np.zeros((len(v), 2))
    import pygltflib

    g = pygltflib.GLTF2.load_from_bytes(build_glb(v, f, sk, idx, w, uvs=uv, texture=buf.getvalue()))
    assert g.images[0].mimeType == "image/jpeg"
    with pytest.raises(ArmatureError, match="PNG nor JPEG"):
        build_glb(v, f, sk, idx, w, uvs=uv, texture=b"GIF89a....")
