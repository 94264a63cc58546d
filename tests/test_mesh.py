"""Mesh loading (every format, parts, glTF rules), validation, limits and the proxy."""

import base64
import json
import struct

import numpy as np
import pytest

from armature.errors import InputFormatError, LimitExceededError, UnsupportedFormatError
from armature.mesh import load_mesh, mesh_from_arrays, prepare_proxy, validate_arrays
from armature.synthetic import make_mannequin


@pytest.fixture(scope="module")
def mannequin():
    return make_mannequin("a", resolution=70, target_vertices=1500)


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "off", "glb"])
def test_formats_round_trip(tmp_path, mannequin, ext):
    tm = mannequin.to_trimesh()
    path = tmp_path / f"m.{ext}"
    tm.export(path)
    m = load_mesh(path)
    assert m.n_faces == len(mannequin.faces)
    np.testing.assert_allclose(m.vertices.min(0), mannequin.vertices.min(0), atol=1e-5)
    np.testing.assert_allclose(m.vertices.max(0), mannequin.vertices.max(0), atol=1e-5)
    if ext in ("ply", "off", "obj"):  # vertex order kept
        np.testing.assert_allclose(m.vertices, mannequin.vertices, atol=1e-6)
        np.testing.assert_array_equal(m.faces, mannequin.faces)
    assert m.faces.dtype == np.int64 and m.vertices.dtype == np.float64


def write_obj(path, text):
    path.write_text(text)
    return path


def test_obj_groups_parts_quads_negative_indices(tmp_path):
    p = write_obj(
        tmp_path / "g.obj",
        "# two groups\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\ng body\nf 1/1/1 2/2/2 3/3/3 4/4/4\n"
        "v 5 5 5\nv 6 5 5\nv 6 6 5\ng helper-eye\nf -3 -2 -1\n",
    )
    m = load_mesh(p)
    assert m.n_faces == 3 and set(m.parts) == {"body", "helper-eye"}
    body = load_mesh(p, part="body")
    assert body.n_vertices == 4 and body.n_faces == 2
    eye = load_mesh(p, part="helper-eye")
    np.testing.assert_allclose(eye.vertices, [[5, 5, 5], [6, 5, 5], [6, 6, 5]])
    with pytest.raises(InputFormatError, match="no part named 'skin'.*body"):
        load_mesh(p, part="skin")


@pytest.mark.parametrize(
    "body, match",
    [
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 999999999999\n", r"line 4: face refers to vertex"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", r"line 4: vertex index 0"),
        ("v 0 0 0\nv 1 x 0\n", r"line 2: bad vertex"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", r"line 4: a face needs at least 3"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", r"no faces"),
        ("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n", r"vertex 1 has a non-finite"),
    ],
)
def test_obj_errors_name_the_line(tmp_path, body, match):
    p = write_obj(tmp_path / "bad.obj", body)
    with pytest.raises(InputFormatError, match=match) as e:
        load_mesh(p)
    assert "\n" not in str(e.value) and "bad.obj" in str(e.value)


def test_unsupported_archives_and_missing(tmp_path):
    with pytest.raises(UnsupportedFormatError, match=r"\.dae"):
        load_mesh(tmp_path / "x.dae")
    z = tmp_path / "x.obj"
    z.write_bytes(b"PK\x03\x04" + b"\0" * 100)
    with pytest.raises(UnsupportedFormatError, match="archive"):
        load_mesh(z)
    with pytest.raises(FileNotFoundError):
        load_mesh(tmp_path / "missing.ply")


def test_ply_header_lies(tmp_path):
    p = tmp_path / "huge.ply"
    p.write_text(
        "ply\nformat ascii 1.0\nelement vertex 2000000000\nproperty float x\n"
        "property float y\nproperty float z\nelement face 1\n"
        "property list uchar int vertex_indices\nend_header\n0 0 0\n"
    )
    with pytest.raises(LimitExceededError, match="2,000,000,000 vertices"):
        load_mesh(p)
    p.write_text(
        "ply\nformat ascii 1.0\nelement vertex 40\nproperty float x\n"
        "property float y\nproperty float z\nelement face 1\n"
        "property list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n"
    )
    with pytest.raises(InputFormatError):
        load_mesh(p)


def test_binary_stl_size_mismatch(tmp_path):
    p = tmp_path / "t.stl"
    p.write_bytes(b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 50)
    with pytest.raises(InputFormatError, match="1000 triangles"):
        load_mesh(p)


def test_limits(tmp_path, mannequin):
    path = tmp_path / "m.ply"
    mannequin.to_trimesh().export(path)
    with pytest.raises(LimitExceededError, match="vertices exceed the limit of 100"):
        load_mesh(path, max_vertices=100)
    with pytest.raises(LimitExceededError, match="faces exceed"):
        load_mesh(path, max_faces=100)


def test_validate_arrays():
    v = np.zeros((3, 3))
    v[1, 0] = v[2, 1] = 1
    with pytest.raises(InputFormatError, match="refers to vertex"):
        validate_arrays(v, [[0, 1, 3]])
    with pytest.raises(InputFormatError, match="no faces"):
        validate_arrays(v, np.zeros((0, 3), dtype=int))
    with pytest.raises(InputFormatError, match="no vertices"):
        validate_arrays(np.zeros((0, 3)), [[0, 1, 2]])
    with pytest.raises(InputFormatError, match="not integers"):
        validate_arrays(v, [[0, 1, 1.5]])
    with pytest.raises(InputFormatError, match="non-finite"):
        validate_arrays(np.array([[0, 0, 0], [1, 0, np.inf], [0, 1, 0]]), [[0, 1, 2]])
    vv, ff = validate_arrays(v.astype(np.float32), np.array([[0, 1, 2]], dtype=np.uint16))
    assert vv.dtype == np.float64 and ff.dtype == np.int64


def _gltf(tmp_path, *, skinned: bool, uri: str | None = None, name="t.gltf"):
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4")
    idx = np.array([0, 1, 2], dtype="<u2")
    blob = pos.tobytes() + idx.tobytes() + b"\0\0"
    node = {"mesh": 0, "name": "piece", "translation": [10, 0, 0], "scale": [2, 2, 2]}
    if skinned:
        node["skin"] = 0
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [1]}],
        "nodes": [node, {"children": [0], "translation": [0, 5, 0]}],
        "meshes": [{"name": "body", "primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 36},
            {"buffer": 0, "byteOffset": 36, "byteLength": 6},
        ],
        "buffers": [
            {
                "byteLength": len(blob),
                "uri": uri or "data:application/octet-stream;base64," + base64.b64encode(blob).decode(),
            }
        ],
    }
    if skinned:
        doc["skins"] = [{"joints": [1]}]
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def test_gltf_scene_transform_and_skin_rule(tmp_path):
    rigid = load_mesh(_gltf(tmp_path, skinned=False))
    np.testing.assert_allclose(rigid.vertices, [[10, 5, 0], [12, 5, 0], [10, 7, 0]])
    skinned = load_mesh(_gltf(tmp_path, skinned=True, name="s.gltf"))
    np.testing.assert_allclose(skinned.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert "body" in skinned.parts


def test_gltf_external_uri_refused(tmp_path):
    (tmp_path / "t.bin").write_bytes(b"\0" * 44)
    with pytest.raises(UnsupportedFormatError, match="external file"):
        load_mesh(_gltf(tmp_path, skinned=False, uri="t.bin"))
    with pytest.raises(UnsupportedFormatError, match="external file"):
        load_mesh(_gltf(tmp_path, skinned=False, uri="https://example.com/t.bin", name="u.gltf"))


def test_gltf_malformed(tmp_path):
    p = tmp_path / "bad.gltf"
    p.write_text('{"asset": {"version": "2.0"}, "meshes": [')
    with pytest.raises(InputFormatError, match="line 1: not valid glTF JSON"):
        load_mesh(p)
    p.write_bytes(b"glTF" + struct.pack("<II", 2, 999) + b"\0" * 8)
    p2 = tmp_path / "bad.glb"
    p2.write_bytes(p.read_bytes())
    with pytest.raises(InputFormatError, match="GLB header says"):
        load_mesh(p2)


def test_proxy_of_closed_mesh_is_not_enveloped(mannequin):
    m = mesh_from_arrays(mannequin.vertices, mannequin.faces)
    pr = prepare_proxy(m, target_vertices=1000)
    assert not pr.enveloped and pr.genus == 0
    assert 800 < len(pr.vertices) < 1200
    tm = __import__("trimesh").Trimesh(pr.vertices, pr.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0


def _soup(mannequin):
    """The mannequin cut into an open soup of three pieces with holes."""
    v, f = mannequin.vertices, mannequin.faces
    rng = np.random.default_rng(0)
    keep = f[rng.random(len(f)) > 0.05]  # 5 % of the triangles missing: open
    piece = np.argmax(np.abs(v[keep].mean(axis=1)), axis=1)  # split by a dominant axis
    vs, fs, off = [], [], 0
    for k in range(3):
        sub = keep[piece == k]
        used, inv = np.unique(sub, return_inverse=True)
        vs.append(v[used])
        fs.append(inv.reshape(-1, 3) + off)
        off += len(used)
    return mesh_from_arrays(np.concatenate(vs), np.concatenate(fs))


def test_proxy_envelopes_open_multi_piece_input(mannequin):
    """Cut the mannequin into an open soup of pieces with holes: one closed envelope."""
    v = mannequin.vertices
    soup = _soup(mannequin)
    pr = prepare_proxy(soup, target_vertices=1500)
    assert pr.enveloped and pr.stats["decimator"] == "fast-simplification"
    tm = __import__("trimesh").Trimesh(pr.vertices, pr.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and len(tm.split(only_watertight=False)) == 1
    # the envelope hugs the body: its bounding box is within a few cells of the input's
    d = soup.diagonal()
    np.testing.assert_allclose(pr.vertices.min(0), v.min(0), atol=0.02 * d)
    np.testing.assert_allclose(pr.vertices.max(0), v.max(0), atol=0.02 * d)


def test_an_envelope_fast_simplification_cannot_decimate_is_decimated_coarser(mannequin, monkeypatch):
    """Where fast-simplification's result fails its check (as on four characters of the
    development set), pymeshlab decimates the envelope sampled every 2 cells: about a
    quarter of the triangles to go through, and still one closed, oriented proxy that
    hugs the body."""
    from armature.mesh import proxy as P

    soup = _soup(mannequin)
    d = soup.diagonal()
    lo, hi = soup.bounding_box()
    v = (soup.vertices - (lo + hi) / 2) / d
    env = P.envelope_field(*P.clean_mesh(v, soup.faces, 1e-7), P.ENVELOPE_CELL)
    fine, coarse = P.envelope_surface(env), P.envelope_surface(env, P.COARSE_ENVELOPE_STEP)
    assert 0.15 < len(coarse[1]) / len(fine[1]) < 0.35
    for vv, ff in (fine, coarse):
        assert P._closed_manifold(ff) and P._face_components(ff) == 1 and P.signed_volume(vv, ff) > 0

    monkeypatch.setattr(P, "_fast_decimate", lambda *a, **k: None)
    pr = prepare_proxy(soup, target_vertices=1500)
    assert pr.stats["decimator"] == "pymeshlab (envelope sampled every 2 cells)"
    assert 1200 < len(pr.vertices) < 1800
    tm = __import__("trimesh").Trimesh(pr.vertices, pr.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
    np.testing.assert_allclose(pr.vertices.min(0), soup.vertices.min(0), atol=0.02 * d)
    np.testing.assert_allclose(pr.vertices.max(0), soup.vertices.max(0), atol=0.02 * d)
    # a body whose coarse envelope is already near the target: the fine one, as before
    small = prepare_proxy(soup, target_vertices=int(len(coarse[0]) / 1.1))
    assert small.stats["decimator"] == "pymeshlab"
    # a coarse decimation that is not closed (never seen): the fine envelope's, as before
    real = P._pymeshlab_decimate
    calls = []

    def first_one_open(v, f, t):
        calls.append(len(f))
        got = real(v, f, t)
        return (got[0], got[1][1:], got[2]) if len(calls) == 1 else got

    monkeypatch.setattr(P, "_pymeshlab_decimate", first_one_open)
    pr2 = prepare_proxy(soup, target_vertices=1500)
    assert pr2.stats["decimator"] == "pymeshlab" and calls == [len(coarse[1]), len(fine[1])]
    assert __import__("trimesh").Trimesh(pr2.vertices, pr2.faces, process=False).is_watertight


def test_a_second_proxy_of_a_mesh_from_its_base_is_the_same_proxy(mannequin):
    """prepare_proxy(base=...) (the skeleton's coarser retry): only the decimation runs
    again, and the proxy is the one made from scratch; a base of another mesh is refused."""
    from armature.mesh import proxy as P

    soup = _soup(mannequin)
    first = prepare_proxy(soup, target_vertices=1500)
    for target in (1500, 700):
        again = prepare_proxy(soup, target_vertices=target, base=first.base)
        fresh = prepare_proxy(soup, target_vertices=target)
        assert np.array_equal(again.vertices, fresh.vertices) and np.array_equal(again.faces, fresh.faces)
        assert "envelope_s" in again.stats and again.stats["total_s"] < fresh.stats["total_s"]
    with pytest.raises(ValueError, match="another mesh"):
        prepare_proxy(mesh_from_arrays(mannequin.vertices, mannequin.faces), base=first.base)
    with pytest.raises(ValueError, match="another mesh"):
        prepare_proxy(soup, envelope=True, base=first.base)
    assert P.proxy_base(soup).enveloped


@pytest.mark.shared
def test_shared_meshes_load(shared_data):
    mh = load_mesh(shared_data / "meshes" / "makehuman_base.obj", part="body")
    assert mh.n_vertices == 13380
    full = load_mesh(shared_data / "meshes" / "makehuman_base.obj")
    assert len(full.parts) > 100
    quat = load_mesh(shared_data / "meshes" / "Quaternius_Adventurer.gltf")
    case = load_mesh(shared_data / "cases" / "quaternius_adventurer" / "mesh.ply")
    # skinned primitives keep their raw positions: the case mesh was made that way
    np.testing.assert_allclose(quat.vertices.min(0), case.vertices.min(0), atol=1e-5)
    np.testing.assert_allclose(quat.vertices.max(0), case.vertices.max(0), atol=1e-5)
    cesium = load_mesh(shared_data / "meshes" / "CesiumMan.glb")
    ccase = load_mesh(shared_data / "cases" / "cesiumman" / "mesh.ply")
    np.testing.assert_allclose(cesium.vertices.max(0), ccase.vertices.max(0), atol=1e-5)
    fert = prepare_proxy(load_mesh(shared_data / "meshes" / "libigl_fertility.off"))
    assert fert.genus == 4 and not fert.enveloped


def test_gltf_mixed_rigid_and_skinned_share_the_scene_space(tmp_path):
    """Rigid pieces get their node transform; skinned ones are posed at rest by their joints."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4")
    idx = np.array([0, 1, 2], dtype="<u2")
    joints = np.zeros((3, 4), dtype="<u1")
    weights = np.tile(np.array([1, 0, 0, 0], dtype="<f4"), (3, 1))
    ibm = np.eye(4, dtype="<f4")
    ibm[3, 1] = -2.0  # column-major translation (0, -2, 0): the joint's bind position is y=2
    blob = pos.tobytes() + idx.tobytes() + b"\0\0" + joints.tobytes() + weights.tobytes() + ibm.tobytes()
    views = [(0, 36), (36, 6), (44, 12), (56, 48), (104, 64)]
    doc = {
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0, 1, 2]}],
        "nodes": [
            {"mesh": 0, "translation": [5, 0, 0]},  # rigid
            {"mesh": 1, "skin": 0, "translation": [100, 100, 100]},  # transform ignored
            {"translation": [0, 10, 0]},  # the joint, at y=10 in the rest pose
        ],
        "skins": [{"joints": [2], "inverseBindMatrices": 4}],
        "meshes": [
            {"name": "rigid", "primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]},
            {"name": "skinned", "primitives": [
                {"attributes": {"POSITION": 0, "JOINTS_0": 2, "WEIGHTS_0": 3}, "indices": 1}]},
        ],  # fmt: skip
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"},
            {"bufferView": 2, "componentType": 5121, "count": 3, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5126, "count": 3, "type": "VEC4"},
            {"bufferView": 4, "componentType": 5126, "count": 1, "type": "MAT4"},
        ],
        "bufferViews": [{"buffer": 0, "byteOffset": o, "byteLength": n} for o, n in views],
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                     + base64.b64encode(blob).decode()}],  # fmt: skip
    }
    p = tmp_path / "mixed.gltf"
    p.write_text(json.dumps(doc))
    m = load_mesh(p)
    rigid = m.vertices[np.unique(m.faces[m.parts["rigid"]])]
    skinned = m.vertices[np.unique(m.faces[m.parts["skinned"]])]
    np.testing.assert_allclose(rigid, pos + [5, 0, 0])
    np.testing.assert_allclose(skinned, pos + [0, 8, 0])  # joint moved from y=2 to y=10
    assert m.pieces == 2
