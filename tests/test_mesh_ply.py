"""The PLY reader (armature.mesh.ply), OFF and STL, and the surface sampling and ray casting of
the skeleton path: same results as trimesh where it is right, hostile headers."""

import io
import time

import numpy as np
import pytest

from armature.errors import InputFormatError, LimitExceededError
from armature.mesh import load_mesh
from armature.mesh.ply import read_ply


def _read(data: bytes, **lim):
    lim = {"max_vertices": 2_000_000, "max_faces": 4_000_000, **lim}
    return read_ply("t.ply", data, **lim)


@pytest.fixture(scope="module")
def sphere():
    import trimesh

    return trimesh.creation.icosphere(subdivisions=2)


@pytest.mark.parametrize("encoding", ["ascii", "binary"])
def test_same_as_trimesh(sphere, encoding):
    import trimesh

    data = trimesh.exchange.ply.export_ply(sphere, encoding=encoding, vertex_normal=True)
    ref = trimesh.load(io.BytesIO(data), file_type="ply", process=False, force="mesh")
    v, f = _read(data)
    np.testing.assert_array_equal(v, np.asarray(ref.vertices))
    np.testing.assert_array_equal(f, np.asarray(ref.faces))
    assert v.dtype == np.float64 and f.dtype == np.int64


def test_shared_cases_same_as_trimesh(shared_data):
    import trimesh

    for p in sorted((shared_data / "cases").glob("*/mesh.ply")):
        data = p.read_bytes()
        ref = trimesh.load(io.BytesIO(data), file_type="ply", process=False, force="mesh")
        v, f = _read(data)
        np.testing.assert_array_equal(v, np.asarray(ref.vertices), err_msg=str(p))
        np.testing.assert_array_equal(f, np.asarray(ref.faces), err_msg=str(p))


_V = np.random.default_rng(0).random((10, 3))
_POLYS = [[0, 1, 2], [2, 3, 4, 5], [5, 6, 7, 8, 9], [1, 2, 3]]
_FANS = [[0, 1, 2], [2, 3, 4], [2, 4, 5], [5, 6, 7], [5, 7, 8], [5, 8, 9], [1, 2, 3]]


def _binary(order: str, polys=_POLYS, count_type="uint16", count_code="u2") -> bytes:
    o = "<" if order == "little" else ">"
    head = (f"ply\r\nformat binary_{order}_endian 1.0\r\ncomment made by a test\r\n"
            "element vertex 10\r\nproperty double x\r\nproperty uchar red\r\n"
            "property float y\r\nproperty float z\r\nelement edge 2\r\nproperty int a\r\n"
            f"property int b\r\nelement face {len(polys)}\r\nproperty uchar flags\r\n"
            f"property list {count_type} int32 vertex_indices\r\n"
            "property list uchar float texcoord\r\nend_header\r\n").encode()
    rec = np.zeros(10, dtype=[("x", o + "f8"), ("r", "u1"), ("y", o + "f4"), ("z", o + "f4")])
    rec["x"], rec["r"], rec["y"], rec["z"] = _V[:, 0], 7, _V[:, 1], _V[:, 2]
    body = rec.tobytes() + np.arange(4, dtype=o + "i4").tobytes()
    for p in polys:
        body += (bytes([1]) + np.array([len(p)], o + count_code).tobytes()
                 + np.array(p, o + "i4").tobytes() + bytes([2])
                 + np.array([0.5, 0.5], o + "f4").tobytes())
    return head + body


def _expected_vertices():
    return np.c_[_V[:, 0], _V[:, 1:].astype(np.float32).astype(np.float64)]


@pytest.mark.parametrize("order", ["little", "big"])
def test_binary_polygons_extra_properties_and_elements(order):
    v, f = _read(_binary(order))
    np.testing.assert_array_equal(v, _expected_vertices())
    assert f.tolist() == _FANS
    # all triangles: the fixed-row fast path
    v, f = _read(_binary(order, polys=[[0, 1, 2], [3, 4, 5], [9, 8, 7]]))
    assert f.tolist() == [[0, 1, 2], [3, 4, 5], [9, 8, 7]]


def test_ascii_polygons_blank_lines_and_errors():
    head = ("ply\nformat ascii 1.0\ncomment c\nelement vertex 4\nproperty float x\n"
            "property float y\nproperty float z\nproperty uchar red\nelement face 2\n"
            "property list uchar int vertex_indices\nproperty uchar flag\nend_header\n")
    body = "0 0 0 1\n1 0 0 1\n\n1 1 0 1\n0 1 0 1\n4 0 1 2 3 9\n3 3 2 1 9\n"
    v, f = _read((head + body).encode())
    assert v.tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    assert f.tolist() == [[0, 1, 2], [0, 2, 3], [3, 2, 1]]
    # line numbers count the header and the blank line: the faces are lines 18 and 19
    with pytest.raises(InputFormatError, match=r"t\.ply: line 19: face refers to vertex 7"):
        _read((head + body.replace("3 3 2 1 9", "3 3 2 7 9")).encode())
    with pytest.raises(InputFormatError, match=r"line 18: face has 2 corners"):
        _read((head + body.replace("4 0 1 2 3 9", "2 0 1 9")).encode())
    with pytest.raises(InputFormatError, match=r"line 18: bad face row"):
        _read((head + body.replace("4 0 1 2 3 9", "4 0 1 x 3 9")).encode())
    with pytest.raises(InputFormatError, match=r"line 13: expected 4 values, got 3"):
        _read((head + body.replace("0 0 0 1\n", "0 0 0\n", 1)).encode())
    with pytest.raises(InputFormatError, match=r"line 14: bad vertex row"):
        _read((head + body.replace("1 0 0 1", "1 zero 0 1")).encode())
    # CRLF line endings read the same
    v2, f2 = _read((head + body).replace("\n", "\r\n").encode())
    np.testing.assert_array_equal(v2, v)
    np.testing.assert_array_equal(f2, f)


def test_ascii_uniform_quads_fast_path():
    head = ("ply\nformat ascii 1.0\nelement vertex 6\nproperty float x\nproperty float y\n"
            "property float z\nelement face 2\nproperty list uchar uint vertex_index\n"
            "end_header\n")
    body = "".join(f"{i} {i % 2} 0\n" for i in range(6)) + "4 0 1 3 2\n4 2 3 5 4\n"
    _, f = _read((head + body).encode())
    assert f.tolist() == [[0, 1, 3], [0, 3, 2], [2, 3, 5], [2, 5, 4]]


def test_hostile_headers_do_not_allocate():
    tri = ("element face 1\nproperty list uchar int vertex_indices\nend_header\n")
    for fmt, rest in (("ascii", "0 0 0\n"), ("binary_little_endian", "\0" * 12)):
        head = (f"ply\nformat {fmt} 1.0\nelement vertex 2000000000\nproperty float x\n"
                "property float y\nproperty float z\n" + tri)
        t0 = time.perf_counter()
        with pytest.raises(LimitExceededError, match="2,000,000,000 vertices"):
            _read((head + rest).encode())
        assert time.perf_counter() - t0 < 0.5
    # within the limits, but more rows announced than bytes present: truncated, at once
    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
            b"property float y\nproperty float z\nelement face 3000000\n"
            b"property list uchar int vertex_indices\nend_header\n")
    body = np.eye(3, dtype="<f4").tobytes() + bytes([3]) + np.arange(3, dtype="<i4").tobytes()
    t0 = time.perf_counter()
    with pytest.raises(InputFormatError, match="announces 3000000 face rows.*truncated"):
        _read(head + body)
    assert time.perf_counter() - t0 < 1.0
    # a list length far past the end of the file
    big = head.replace(b"3000000", b"1").replace(b"list uchar", b"list uint")
    with pytest.raises(InputFormatError, match="truncated"):
        _read(big + np.eye(3, dtype="<f4").tobytes() + np.array([4_000_000_000], "<u4").tobytes())
    # a skipped element claiming more rows than the file holds
    skip = head.replace(b"element face 3000000", b"element edge 1000000\nproperty int a\n"
                        b"element face 1")
    with pytest.raises(InputFormatError, match="edge rows.*truncated"):
        _read(skip + body)
    # polygons whose triangles pass the face limit
    quads = head.replace(b"3000000", b"2").replace(b"vertex 3", b"vertex 4")
    data = quads + np.zeros((4, 3), "<f4").tobytes() + (bytes([4]) + np.arange(4, dtype="<i4").tobytes()) * 2
    assert _read(data)[1].shape == (4, 3)
    with pytest.raises(LimitExceededError, match="faces exceed the limit of 3"):
        _read(data, max_faces=3)


@pytest.mark.parametrize("text, match", [
    ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "end_header"),
    ("plyx\nend_header\n", "does not start with 'ply'"),
    ("ply\nformat ebcdic 1.0\nend_header\n", "header line 2: unknown PLY format"),
    ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
     "end_header\n0 0\n", "no scalar 'z' property"),
    ("ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n",
     "header line 4: bad property record"),
    ("ply\nformat ascii 1.0\nelement vertex -1\nend_header\n", "header line 3: bad element"),
    ("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
     "property float z\nelement face 1\nproperty list uchar float vertex_indices\n"
     "end_header\n0 0 0\n3 0 0 0\n", "floating-point"),
    ("ply\nelement vertex 1\nend_header\n", "no 'format' line"),
    ("ply\nformat ascii 1.0\nbogus\nend_header\n", "header line 3: unknown PLY keyword"),
])
def test_bad_headers(text, match):
    with pytest.raises(InputFormatError, match=match) as e:
        _read(text.encode())
    assert "\n" not in str(e.value) and "t.ply" in str(e.value)


def test_load_mesh_uses_it_and_refuses_point_clouds(tmp_path, sphere):
    p = tmp_path / "cloud.ply"
    p.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                 "property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(InputFormatError, match="cloud.ply: no faces"):
        load_mesh(p)
    q = tmp_path / "s.ply"
    sphere.export(q)
    m = load_mesh(q)
    assert m.n_faces == len(sphere.faces) and m.pieces == 1


# -- surface sampling and ray casting on the skeleton path (trimesh + embreex) ---------------

def test_sample_surface_is_deterministic_on_the_surface_and_area_uniform(sphere):
    from armature.skeleton.placement import sample_surface

    V = np.asarray(sphere.vertices) * [1.0, 2.0, 0.5]
    F = np.asarray(sphere.faces)
    a = sample_surface(V, F, 20000, seed=0)
    np.testing.assert_array_equal(a, sample_surface(V, F, 20000, seed=0))
    other = sample_surface(V, F, 5000, seed=1)
    assert not np.allclose(other, a[:5000])
    # on the surface: the scaled unit sphere's faces are flat, so |p / scale| is <= 1
    r = np.linalg.norm(other / [1.0, 2.0, 0.5], axis=1)
    assert r.max() <= 1 + 1e-9 and r.min() > 0.95
    # area-uniform: the share of points on the faces with y > 0 is their share of the area
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    top = tri[:, :, 1].mean(axis=1) > 0.5
    share = area[top].sum() / area.sum()
    assert abs(np.mean(a[:, 1] > 0.5) - share) < 0.02


def test_ray_hits_enter_and_leave_a_sphere(sphere):
    from armature.skeleton.placement import ray_hits

    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    rng = np.random.default_rng(3)
    up = np.array([0.0, 0.0, 1.0])
    origins = np.c_[rng.uniform(-0.5, 0.5, (7, 2)), np.full(7, -2.0)]
    got = ray_hits(V, F, origins, up)
    for r in range(7):
        h = np.sort(got[r] @ up)
        assert len(h) == 2  # in and out of the (faceted) unit sphere
        z = np.sqrt(1 - (origins[r, :2] ** 2).sum())
        np.testing.assert_allclose(h, [-z, z], atol=0.05)
        np.testing.assert_allclose(got[r][:, :2], np.tile(origins[r, :2], (2, 1)), atol=1e-6)
    # from the centre: only the hit in front; from above: none; a ray beside: none
    h = ray_hits(V, F, [[0.01, 0.02, 0.0], [0.0, 0.0, 2.0], [3.0, 0.0, -2.0]], up)
    assert len(h[0]) == 1 and h[0][0, 2] > 0.9 and len(h[1]) == 0 and len(h[2]) == 0


# -- OFF and STL (also read without trimesh) ---------------------------------------------------

def test_off_and_stl_same_as_trimesh(sphere):
    import trimesh

    from armature.mesh.io import _read_off, _read_stl

    lim = {"max_vertices": None, "max_faces": None}
    off = sphere.export(file_type="off")
    off = off.encode() if isinstance(off, str) else off
    v, f = _read_off("t.off", off, **lim)
    np.testing.assert_allclose(v, sphere.vertices, atol=1e-9)  # the text has 10 digits
    np.testing.assert_array_equal(f, sphere.faces)
    for data in (sphere.export(file_type="stl"),
                 trimesh.exchange.stl.export_stl_ascii(sphere).encode()):
        v, f = _read_stl("t.stl", data, **lim)
        assert len(v) == len(sphere.vertices)  # corners welded back into shared vertices
        np.testing.assert_allclose(np.sort(v[f].reshape(-1, 9), axis=0),
                                   np.sort(sphere.triangles.reshape(-1, 9), axis=0), atol=1e-6)


def test_off_variants_and_errors():
    from armature.mesh.io import _read_off

    lim = {"max_vertices": 100, "max_faces": 100}
    quads = (b"COFF\n# comment\n5 2 0\n0 0 0 9 9 9 1\n1 0 0 9 9 9 1\n1 1 0 9 9 9 1\n"
             b"0 1 0 9 9 9 1\n2 2 2 9 9 9 1\n4 0 1 2 3\n3 1 2 4 255 0 0\n")
    v, f = _read_off("q.off", quads, **lim)
    assert v.shape == (5, 3) and v[4].tolist() == [2, 2, 2]
    assert f.tolist() == [[0, 1, 2], [0, 2, 3], [1, 2, 4]]
    tri = b"0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
    for data in (b"OFF 3 1 0\n" + tri, b"3 1 0\n" + tri, b"OFF\r\n3 1 0\r\n" + tri):
        assert _read_off("t.off", data, **lim)[1].tolist() == [[0, 1, 2]]
    for data, match in (
        (b"OFF\n3 1 0\n0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n", r"t\.off: line 4: bad vertex"),
        (b"OFF\n3 1 0\n" + tri.replace(b"3 0 1 2", b"3 0 1 5"), r"line 6: face refers to vertex 5"),
        (b"OFF\n3 1 0\n" + tri.replace(b"3 0 1 2", b"2 0 1"), r"line 6: face has 2 corners"),
        (b"OFF\n3 1 0\n" + tri.replace(b"3 0 1 2", b"3 0 1"), r"line 6: bad face"),
        (b"OFF\n4 2 0\n0 0 0\n1 0 0\n", "announces 4 vertices.*truncated"),
        (b"4OFF\n3 1 0\n" + tri, "not read"),
        (b"OFF\nhello world\n", "no vertex/face counts"),
    ):
        with pytest.raises(InputFormatError, match=match):
            _read_off("t.off", data, **lim)
    with pytest.raises(LimitExceededError, match="2,000,000,000 vertices"):
        _read_off("t.off", b"OFF\n2000000000 1 0\n0 0 0\n", **lim)


def test_stl_binary_named_solid_and_errors():
    import struct

    from armature.mesh.io import _read_stl

    lim = {"max_vertices": 100, "max_faces": 100}
    tri = np.array([[0, 0, 1], [0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4").tobytes()
    data = b"solid but binary".ljust(80, b" ") + struct.pack("<I", 2) + (tri + b"\0\0") * 2
    v, f = _read_stl("t.stl", data, **lim)
    assert v.shape == (3, 3) and f.tolist() == [[0, 2, 1], [0, 2, 1]]
    with pytest.raises(InputFormatError, match="1000 triangles"):
        _read_stl("t.stl", b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 50, **lim)
    with pytest.raises(InputFormatError, match="multiple of 3"):
        _read_stl("t.stl", b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n"
                  b"vertex 1 0 0\nendloop\nendfacet\nendsolid\n", **lim)
    with pytest.raises(InputFormatError, match="not an STL file"):
        _read_stl("t.stl", b"", **lim)


def test_stl_with_several_solids():
    # trimesh returns {"geometry": {...}} for an ASCII STL of several solids (found by the fuzzer)
    from armature.mesh.io import _read_stl

    facet = "facet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex {}\nendloop\nendfacet\n"
    data = (f"solid a\n{facet.format('0 1 0')}endsolid a\nsolid b\n{facet.format('0 0 1')}"
            "endsolid b\n").encode()
    v, f = _read_stl("t.stl", data, max_vertices=None, max_faces=None)
    assert len(v) == 4 and len(f) == 2
    assert sorted(map(tuple, v[f].reshape(-1, 3).tolist())) == sorted(
        [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 0), (1, 0, 0), (0, 0, 1)])
