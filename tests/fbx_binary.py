"""A tiny binary FBX 7.4 writer for tests: node records with scalar, string and array
properties (the layout :mod:`armature.fbx.arrays` reads), so hostile array headers can be
made without a modelling tool."""

from __future__ import annotations

import struct
import zlib

import numpy as np

HEADER = b"Kaydara FBX Binary  \x00\x1a\x00" + struct.pack("<I", 7400)
_NULL = b"\x00" * 13


def prop(value) -> bytes:
    """One property: int -> 'L', float -> 'D', str/bytes -> 'S', a numpy array -> its
    array code (deflated), or a ready ``bytes`` record given as ``("raw", bytes)``."""
    if isinstance(value, tuple) and value[0] == "raw":
        return value[1]
    if isinstance(value, bool):
        return b"C" + struct.pack("<?", value)
    if isinstance(value, int):
        return b"L" + struct.pack("<q", value)
    if isinstance(value, float):
        return b"D" + struct.pack("<d", value)
    if isinstance(value, (str, bytes)):
        b = value.encode() if isinstance(value, str) else value
        return b"S" + struct.pack("<I", len(b)) + b
    a = np.asarray(value)
    code = {np.dtype("float64"): b"d", np.dtype("float32"): b"f", np.dtype("int32"): b"i",
            np.dtype("int64"): b"l"}[a.dtype]
    raw = zlib.compress(a.astype(a.dtype.newbyteorder("<")).tobytes())
    return code + struct.pack("<III", a.size, 1, len(raw)) + raw


def lying_array(code: bytes, length: int, payload: bytes = b"") -> tuple:
    """An array property that declares ``length`` elements but stores ``payload`` (the
    deflate of a few zeros by default): the inflation bomb's header."""
    raw = payload or zlib.compress(b"\0" * 1024)
    return ("raw", code + struct.pack("<III", length, 1, len(raw)) + raw)


def _node(name: str, props: list, children: list, at: int) -> bytes:
    pb = b"".join(prop(p) for p in props)
    head = 13 + len(name)
    body, pos = [], at + head + len(pb)
    for c in children:
        rec = _node(*c, pos)
        body.append(rec)
        pos += len(rec)
    kids = b"".join(body) + (_NULL if children else b"")
    end = at + head + len(pb) + len(kids)
    return struct.pack("<IIIB", end, len(props), len(pb), len(name)) + name.encode() + pb + kids


def fbx_binary(nodes: list) -> bytes:
    """The file of top-level ``nodes``: (name, [properties], [child nodes]) each."""
    out, pos = [HEADER], len(HEADER)
    for n in nodes:
        rec = _node(*n, pos)
        out.append(rec)
        pos += len(rec)
    return b"".join(out) + _NULL + b"\x00" * 160  # the footer readers skip


def triangle_fbx(vertices=None) -> list:
    """Nodes of one triangle mesh under a model (``vertices`` replaces the Vertices
    property, e.g. with :func:`lying_array`)."""
    verts = vertices if vertices is not None else np.array([0, 0, 0, 1, 0, 0, 0, 1, 0], float)
    geom = ("Geometry", [100, "Geometry::tri\x00\x01Geometry", "Mesh"],
            [("Vertices", [verts], []),
             ("PolygonVertexIndex", [np.array([0, 1, -3], np.int32)], [])])
    model = ("Model", [200, "Model::tri\x00\x01Model", "Mesh"], [])
    return [("FBXHeaderExtension", [], [("FBXVersion", [7400], [])]),
            ("Objects", [], [geom, model]),
            ("Connections", [], [("C", ["OO", 100, 200], []), ("C", ["OO", 200, 0], [])])]
