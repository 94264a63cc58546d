"""Reading meshes from files: OBJ, PLY, STL, OFF, GLB, glTF (embedded buffers only) and FBX.

The result is one :class:`~armature.mesh.model.Mesh` in the file's own coordinates and
units, whatever the number of pieces, in the file's vertex order (``vertex_node`` maps
every input vertex). Every reader first checks the declared counts against the limits
and the bytes present, before allocating. STL is read by trimesh (corners welded into
shared vertices); FBX by ufbx (:mod:`armature.mesh.fbx`). The others stay ours because
trimesh 5.2.5 reads them wrongly (measured):
- OBJ: it splits vertices at UV seams (the file's vertex order is lost) unless
  ``maintain_order``, and then it merges the ``g`` groups that ``--part`` selects;
- PLY (:mod:`armature.mesh.ply`): it refuses valid binary files that mix triangles and
  quads ("PLY is unexpected length!") or carry a second face list;
- OFF: it silently drops the faces after a vertex row with a trailing ``# comment`` and
  reads 4-D ``4OFF`` as 3-D;
- glTF (:mod:`armature.mesh.gltf`): it places a skinned primitive by its node transform,
  which glTF says to ignore (the skin's bind space is the POSITION as stored).
Archives are never unpacked (trimesh would: NOTES.md).
"""

from __future__ import annotations

import io
import os
import re
from array import array
from pathlib import Path

import numpy as np

from armature.errors import InputFormatError, LimitExceededError, UnsupportedFormatError
from armature.mesh.arrays import used_vertices
from armature.mesh.model import Mesh
from armature.mesh.validate import MAX_FACES, MAX_VERTICES, check_limits, validate_arrays

FORMATS = ("obj", "ply", "stl", "off", "glb", "gltf", "fbx")
_ARCHIVE_MAGIC = (b"PK\x03\x04", b"PK\x05\x06", b"\x1f\x8b", b"7z\xbc\xaf", b"Rar!", b"BZh")
#: A file larger than this is refused before reading (bytes).
MAX_FILE_BYTES = 512 * 1024 * 1024


def load_mesh(
    path: str | os.PathLike,
    *,
    part: str | None = None,
    max_vertices: int | None = MAX_VERTICES,
    max_faces: int | None = MAX_FACES,
    max_bytes: int | None = MAX_FILE_BYTES,
) -> Mesh:
    """Read a triangle mesh (several pieces merged into one) from ``path``.

    part: keep only the named part (OBJ ``g``/``o`` group, glTF mesh or node name),
    e.g. ``"body"`` for MakeHuman's skin; its unused vertices are dropped (the vertex
    order of the kept ones is the file's). Raises UnsupportedFormatError for other
    extensions and archives, InputFormatError (one line naming the file, and the line
    for OBJ) for malformed content, LimitExceededError above the size limits, and
    OSError (FileNotFoundError, ...) when the file cannot be read.
    """
    p = Path(path)
    where = str(path)
    ext = p.suffix.lower().lstrip(".")
    if ext not in FORMATS:
        raise UnsupportedFormatError(
            f"{where}: unsupported mesh type '.{ext}' (read: {', '.join('.' + f for f in FORMATS)})"
        )
    size = p.stat().st_size
    if max_bytes is not None and size > max_bytes:
        raise LimitExceededError(f"{where}: {size:,} bytes exceed the limit of {max_bytes:,}")
    lim = {"max_vertices": max_vertices, "max_faces": max_faces}
    frame = None
    if ext == "fbx":
        from armature.mesh.fbx import read_fbx_mesh

        v, f, parts, pieces, frame = read_fbx_mesh(where, p, max_bytes=max_bytes, **lim)
        v, f = validate_arrays(v, f, where, **lim)
        mesh = Mesh(vertices=v, faces=f, parts=parts, source=where, pieces=pieces, frame=frame)
        return select_part(mesh, part) if part is not None else mesh
    data = p.read_bytes()
    if data.startswith(_ARCHIVE_MAGIC):
        raise UnsupportedFormatError(f"{where}: archives are not read; give the mesh file itself")
    if ext == "obj":
        v, f, parts, pieces = _read_obj(where, data, **lim)
    elif ext in ("glb", "gltf"):
        from armature.mesh.gltf import read_gltf

        got = read_gltf(where, data, **lim)
        if not got:
            raise InputFormatError(f"{where}: the scene holds no triangle mesh")
        v, f, parts = _concat(where, [(g.name, g.vertices, g.faces) for g in got])
        pieces = len(got)
    elif ext == "ply":
        from armature.mesh.ply import read_ply

        v, f = read_ply(where, data, **lim)
        parts, pieces = {}, 1
    elif ext == "off":
        v, f = _read_off(where, data, **lim)
        parts, pieces = {}, 1
    else:
        v, f = _read_stl(where, data, **lim)
        parts, pieces = {}, 1
    v, f = validate_arrays(v, f, where, **lim)
    mesh = Mesh(vertices=v, faces=f, parts=parts, source=where, pieces=pieces)
    return select_part(mesh, part) if part is not None else mesh


def select_part(mesh: Mesh, name: str) -> Mesh:
    """The sub-mesh of one named part, unused vertices dropped (file order kept)."""
    if name not in mesh.parts:
        known = sorted(mesh.parts)
        shown = ", ".join(known[:12]) + (", ..." if len(known) > 12 else "")
        raise InputFormatError(
            f"{mesh.source or 'mesh'}: no part named {name!r}"
            + (f" (parts: {shown})" if known else " (the file has no named parts)")
        )
    faces = mesh.faces[mesh.parts[name]]
    used = used_vertices(faces)
    remap = np.full(len(mesh.vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return Mesh(
        vertices=mesh.vertices[used],
        faces=remap[faces],
        parts={name: np.arange(len(faces))},
        source=mesh.source,
        pieces=1,
        frame=mesh.frame,
    )


def _concat(where: str, pieces: list[tuple[str, np.ndarray, np.ndarray]]):
    vs, fs, parts = [], [], {}
    nv = nf = 0
    for name, v, f in pieces:
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            bad = int(f.max()) if f.max() >= len(v) else int(f.min())
            raise InputFormatError(
                f"{where}: mesh {name!r} has a face index {bad} but only {len(v)} vertices"
            )
        vs.append(v)
        fs.append(f + nv)
        key = name
        if key in parts:  # the same name twice: keep both under one part
            parts[key] = np.concatenate([parts[key], np.arange(nf, nf + len(f))])
        else:
            parts[key] = np.arange(nf, nf + len(f))
        nv += len(v)
        nf += len(f)
    v = np.concatenate(vs) if vs else np.zeros((0, 3))
    f = np.concatenate(fs) if fs else np.zeros((0, 3), dtype=np.int64)
    return v, f, parts


_OBJ_V = re.compile(rb"(?m)^[ \t]*v[ \t]")
_OBJ_F = re.compile(rb"(?m)^[ \t]*f[ \t]([^\n]*)")


def _read_obj(where: str, data: bytes, *, max_vertices, max_faces):
    """OBJ: ``v`` and ``f`` records (polygons fan-triangulated), ``g``/``o`` groups as parts."""
    # ours: trimesh splits vertices at UV seams, or with maintain_order merges the g groups
    if b"\n" not in data and b"\r" in data:
        data = data.replace(b"\r", b"\n")  # classic Mac line ends
    # Counted before anything is built: vertices, and the triangles the polygons make (a
    # face of k corners is k - 2 of them: 20,000 'f' lines of 999 corners are 20 M).
    n_v = sum(1 for _ in _OBJ_V.finditer(data))
    n_tri = 0
    for m in _OBJ_F.finditer(data):
        n_tri += max(len(m.group(1).split()) - 2, 0)
    check_limits(n_v, n_tri, where, max_vertices=max_vertices, max_faces=max_faces)
    # flat int64/float64 arrays, not lists of tuples: 24 bytes a triangle instead of ~100
    verts = array("d")
    tris, tri_line, tri_group = array("q"), array("q"), array("q")
    groups: dict[str, int] = {}
    current = groups.setdefault("default", 0)
    # line by line from the bytes (no list of every line, no decoded copy of the file);
    # float() and int() read ASCII bytes directly
    for lineno, raw in enumerate(io.BytesIO(data), 1):
        line = raw.strip()
        if not line or line[:1] == b"#":
            continue
        tag, _, rest = line.partition(b" ")
        if tag == b"v":
            parts = rest.split()
            try:
                verts.extend((float(parts[0]), float(parts[1]), float(parts[2])))
            except (ValueError, IndexError):
                raise InputFormatError(f"{where}: line {lineno}: bad vertex {_shown(line)!r}") from None
        elif tag == b"f":
            try:
                idx = [int(t.split(b"/", 1)[0]) for t in rest.split()]
            except ValueError:
                raise InputFormatError(f"{where}: line {lineno}: bad face {_shown(line)!r}") from None
            if len(idx) < 3:
                raise InputFormatError(f"{where}: line {lineno}: a face needs at least 3 vertices")
            # a polygon of k corners is k - 2 triangles: counted before they are made (20,000
            # faces of 999 corners are 20 M triangles, though only 20,000 'f' lines)
            if max_faces is not None and len(tri_line) + len(idx) - 2 > max_faces:
                raise LimitExceededError(
                    f"{where}: line {lineno}: the polygons up to here make "
                    f"{len(tri_line) + len(idx) - 2:,} triangles, more than the limit of "
                    f"{max_faces:,} faces")
            n = len(verts) // 3
            for k, i in enumerate(idx):
                if i == 0:
                    raise InputFormatError(f"{where}: line {lineno}: vertex index 0 (OBJ counts from 1)")
                if abs(i) > max(n, max_vertices or 0, 2**31):  # beyond any vertex (and int64)
                    raise InputFormatError(f"{where}: line {lineno}: face refers to vertex {i}, "
                                           "beyond any vertex the file can have")
                idx[k] = i - 1 if i > 0 else n + i
            if len(idx) == 3:
                tris.extend(idx)
            else:
                for k in range(1, len(idx) - 1):
                    tris.extend((idx[0], idx[k], idx[k + 1]))
            tri_line.extend([lineno] * (len(idx) - 2))
            tri_group.extend([current] * (len(idx) - 2))
        elif tag in (b"g", b"o"):
            name = rest.strip().decode("utf-8", errors="replace") or "default"
            current = groups.setdefault(name, len(groups))
    if not verts:
        raise InputFormatError(f"{where}: no vertices ('v' lines)")
    if not tris:
        raise InputFormatError(f"{where}: no faces ('f' lines)")
    v = np.frombuffer(verts, dtype=np.float64).reshape(-1, 3).copy()
    f = np.frombuffer(tris, dtype=np.int64).reshape(-1, 3).copy()
    del verts, tris
    bad = (f < 0) | (f >= len(v))
    if bad.any():
        k = int(np.flatnonzero(bad.any(axis=1))[0])
        raise InputFormatError(
            f"{where}: line {tri_line[k]}: face refers to vertex {int(f[k][bad[k]][0]) + 1} "
            f"but the file has {len(v)} vertices"
        )
    g = np.frombuffer(tri_group, dtype=np.int64)
    names = {i: n for n, i in groups.items()}
    parts = {names[i]: np.flatnonzero(g == i) for i in np.unique(g)}
    return v, f, parts, len(parts)


def _shown(line: bytes) -> str:
    """The start of an input line, as an error message quotes it."""
    return line[:60].decode("utf-8", errors="replace")


def _read_off(where: str, data: bytes, *, max_vertices, max_faces):
    """OFF (text): optional ``OFF``/``COFF``/``NOFF``/``STOFF`` keyword, counts, vertex rows
    (the first three values are x y z; colours, normals or texture coordinates after them
    are skipped), face rows ``n i0 ... i(n-1) [colour]`` fan-triangulated; ``#`` comments.

    Read a line at a time into flat arrays (no list of every line or token: ~60 bytes a
    quad instead of ~460), the counts checked against the limits before the rows."""
    # ours: trimesh drops every face after a vertex row with a trailing "# comment"
    from armature.mesh.ply import _triangulate

    lines = _off_rows(data)
    got = next(lines, None)
    if got is None:
        raise InputFormatError(f"{where}: not an OFF file (empty)")
    first_no, first = got
    head = first.split()
    if head[0].upper().endswith(b"OFF"):
        # "4OFF" (4D) and "nOFF" (n-D, lower-case n; "NOFF" means normals) are not meshes
        if head[0].startswith((b"4", b"n")) or b"BINARY" in first.upper():
            raise InputFormatError(f"{where}: line {first_no}: OFF variant "
                                   f"{first[:30].decode('ascii', 'replace')!r} is not read "
                                   "(3D text OFF only)")
        head = head[1:]
        if not head:
            nxt = next(lines, None)
            head = nxt[1].split() if nxt is not None else []
    try:
        nv, nf = int(head[0]), int(head[1])
        if nv < 0 or nf < 0:
            raise ValueError
    except (IndexError, ValueError):
        raise InputFormatError(f"{where}: not an OFF file (no vertex/face counts)") from None
    check_limits(nv, nf, where, max_vertices=max_vertices, max_faces=max_faces)
    verts = array("d")
    counts, flat, face_line = array("q"), array("q"), array("q")
    for lineno, row in lines:
        if len(verts) < 3 * nv:
            t = row.split()
            try:
                verts.extend((float(t[0]), float(t[1]), float(t[2])))
            except (ValueError, IndexError):
                raise InputFormatError(f"{where}: line {lineno}: bad vertex "
                                       f"{row[:60].decode('ascii', 'replace')!r}") from None
        elif len(counts) < nf:
            t = row.split()
            try:
                n = int(t[0])
                if n < 0 or len(t) < n + 1:
                    raise ValueError
                flat.extend(map(int, t[1:n + 1]))
            except (ValueError, OverflowError):
                raise InputFormatError(f"{where}: line {lineno}: bad face "
                                       f"{row[:60].decode('ascii', 'replace')!r}") from None
            counts.append(n)
            face_line.append(lineno)
        else:
            break
    if len(verts) < 3 * nv or len(counts) < nf:
        got, what = (len(verts) // 3, "vertices") if len(verts) < 3 * nv else (len(counts), "faces")
        raise InputFormatError(f"{where}: header announces {nv} vertices and {nf} faces but "
                               f"the file holds only {got} {what} rows (truncated?)")
    v = np.frombuffer(verts, dtype=np.float64).reshape(nv, 3).copy()
    if nf == 0:
        return v, np.zeros((0, 3), dtype=np.int64)
    return v, _triangulate(where, np.frombuffer(counts, dtype=np.int64),
                           np.frombuffer(flat, dtype=np.int64), face_line, nv,
                           max_faces=max_faces)


def _off_rows(data: bytes):
    """(line number, content) of the non-empty lines of an OFF file, ``#`` comments cut."""
    for lineno, raw in enumerate(io.BytesIO(data), 1):
        line = raw.split(b"#", 1)[0].strip() if b"#" in raw else raw.strip()
        if line:
            yield lineno, line


def _read_stl(where: str, data: bytes, *, max_vertices, max_faces):
    """STL, binary (80-byte header, uint32 count, 50-byte records) or ASCII (``solid`` ...
    ``vertex x y z`` ...), read by trimesh after the counts are checked against the bytes
    present and the limits; the triangle soup is welded (exactly equal corners) into shared
    vertices. A binary file whose header happens to start with ``solid`` is binary when its
    size matches the count."""
    import io

    from trimesh.exchange.stl import load_stl

    n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0]) if len(data) >= 84 else -1
    if n >= 0 and 84 + 50 * n == len(data):
        check_limits(3 * n, n, where, max_vertices=max_vertices, max_faces=max_faces)
    elif data[:5].lower() == b"solid":
        m = data.count(b"vertex")
        check_limits(m, m // 3, where, max_vertices=max_vertices, max_faces=max_faces)
        if m == 0 or m % 3:
            raise InputFormatError(f"{where}: not a readable ASCII STL file ({m} 'vertex x y z' "
                                   "records, expected a multiple of 3)")
    elif n >= 0:
        raise InputFormatError(
            f"{where}: binary STL header says {n} triangles but the file size does not match"
        )
    else:
        raise InputFormatError(f"{where}: not an STL file ({len(data)} bytes: neither "
                               "'solid' text nor a binary header)")
    try:
        got = load_stl(io.BytesIO(data))
    except Exception as e:  # trimesh raises ValueError/HeaderError/IndexError on bad text
        raise InputFormatError(f"{where}: not a readable STL file ({str(e)[:80] or type(e).__name__})") from None
    solids = list(got["geometry"].values()) if "geometry" in got else [got]  # several 'solid's
    vs = [np.asarray(g["vertices"], dtype=np.float64).reshape(-1, 3) for g in solids]
    base = np.cumsum([0] + [len(x) for x in vs])
    v = np.concatenate(vs) if vs else np.zeros((0, 3))
    f = (np.concatenate([np.asarray(g["faces"], dtype=np.int64).reshape(-1, 3) + base[k]
                         for k, g in enumerate(solids)]) if solids
         else np.zeros((0, 3), dtype=np.int64))
    if not len(v):
        return v, np.zeros((0, 3), dtype=np.int64)
    # a triangle soup: weld exactly equal corners (lossless) into shared vertices
    v, inv = np.unique(v, axis=0, return_inverse=True)
    return v, inv.reshape(-1)[f].astype(np.int64)
