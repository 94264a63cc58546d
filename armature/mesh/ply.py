"""PLY reader in numpy: ASCII and binary (little / big endian), any element layout.

Why our own reader: trimesh 5.2.5 refuses valid binary PLY that mixes triangles and quads
("PLY is unexpected length!") or has a second list property on faces, and loads a header
claiming 2·10⁹ vertices with one data row as a 1-point cloud without a word (NOTES.md).
This reader checks every count against the limits and against the bytes actually present
*before* allocating, so a lying header costs nothing.

What is read: the ``vertex`` element's ``x``, ``y``, ``z`` (any scalar type; other
properties — normals, colours, ... — are skipped) and the ``face`` element's
``vertex_indices`` (or ``vertex_index``) list, each polygon fan-triangulated
(``(i0, i1, i2), (i0, i2, i3), ...``, a face's triangles consecutive, file order kept).
Other elements (edges, materials, ...) and other face properties are skipped. Vertices
keep the file's order (no merging). Coordinates are returned as float64 in the file's
units; indices as int64.

Errors are :class:`~armature.errors.InputFormatError` with one line naming the file and
the header line, the data line (ASCII) or the element row (binary);
:class:`~armature.errors.LimitExceededError` above ``max_vertices`` / ``max_faces``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from armature.errors import InputFormatError
from armature.mesh.validate import check_limits

#: PLY scalar type names (both spellings of the spec) -> numpy type codes.
_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_INDEX_NAMES = ("vertex_indices", "vertex_index")


@dataclass
class _Property:
    name: str
    code: str                 # numpy type code of the value (of the items for a list)
    count_code: str | None    # numpy type code of a list's count; None for a scalar


@dataclass
class _Element:
    name: str
    count: int
    line: int                 # header line of its 'element' record
    props: list[_Property] = field(default_factory=list)

    @property
    def scalar_only(self) -> bool:
        return all(p.count_code is None for p in self.props)


def read_ply(where: str, data: bytes, *, max_vertices: int | None,
             max_faces: int | None) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, triangles (F, 3) int64) of the PLY file held in ``data``.

    ``where`` names the file in error messages. Faces with more than 3 corners are
    fan-triangulated; a face with fewer than 3 corners or a corner index outside the
    vertices is an error naming the face. A file without a face element gives (V, 3)
    vertices and a (0, 3) face array (the caller refuses point clouds).
    """
    fmt, elements, body = _parse_header(where, data)
    by_name = {e.name: e for e in elements}
    vert = by_name.get("vertex")
    if vert is None:
        raise InputFormatError(f"{where}: PLY header has no 'vertex' element")
    face = by_name.get("face")
    check_limits(vert.count, face.count if face else 0, where,
                 max_vertices=max_vertices, max_faces=max_faces)
    names = [p.name for p in vert.props]
    for axis in ("x", "y", "z"):
        if axis not in names or vert.props[names.index(axis)].count_code is not None:
            raise InputFormatError(f"{where}: header line {vert.line}: the vertex element "
                                   f"has no scalar '{axis}' property")
    index_prop = None
    if face is not None:
        lists = [i for i, p in enumerate(face.props) if p.count_code is not None]
        named = [i for i in lists if face.props[i].name in _INDEX_NAMES]
        if named:
            index_prop = named[0]
        elif len(lists) == 1:  # a lone list under another name: the corner indices
            index_prop = lists[0]
        else:
            raise InputFormatError(f"{where}: header line {face.line}: the face element has "
                                   "no 'vertex_indices' list property")
        if face.props[index_prop].code.startswith("f"):
            raise InputFormatError(f"{where}: header line {face.line}: face indices are "
                                   "declared as floating-point numbers")
    reader = _AsciiBody(where, body, data) if fmt is None else _BinaryBody(where, data, body, fmt)
    vertices = counts = flat = None
    for el in elements:
        if el is vert:
            vertices = reader.scalars(el, [names.index(a) for a in ("x", "y", "z")])
        elif el is face:
            counts, flat, rows = reader.lists(el, index_prop)
        else:
            reader.skip(el)
        if vertices is not None and (face is None or counts is not None):
            break  # nothing after these is needed
    if face is None or face.count == 0:
        return vertices, np.zeros((0, 3), dtype=np.int64)
    return vertices, _triangulate(where, counts, flat, rows, len(vertices),
                                  max_faces=max_faces)


def _parse_header(where: str, data: bytes) -> tuple[str | None, list[_Element], int]:
    """(byte order or None for ASCII, elements in file order, offset of the body)."""
    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise InputFormatError(f"{where}: not a PLY file (it does not start with 'ply')")
    end = data.find(b"\nend_header", 0, 1 << 20)
    if end < 0:
        raise InputFormatError(f"{where}: not a PLY file (no 'end_header' line)")
    stop = end + len(b"\nend_header")
    if data[stop:stop + 2] == b"\r\n":
        body = stop + 2
    elif data[stop:stop + 1] in (b"\n", b""):
        body = stop + 1
    else:
        raise InputFormatError(f"{where}: not a PLY file (malformed 'end_header' line)")
    try:
        text = data[:end].decode("ascii")
    except UnicodeDecodeError:
        raise InputFormatError(f"{where}: not a PLY file (the header is not ASCII text)") from None
    fmt = "?"
    elements: list[_Element] = []
    for lineno, raw in enumerate(text.split("\n"), 1):
        tok = raw.split()
        if lineno == 1 or not tok or tok[0] in ("comment", "obj_info"):
            continue
        key = tok[0]
        if key == "format":
            if len(tok) != 3 or tok[1] not in _FORMATS:
                raise InputFormatError(f"{where}: header line {lineno}: unknown PLY format "
                                       f"{raw.strip()[:60]!r}")
            fmt = _FORMATS[tok[1]]
        elif key == "element":
            if len(tok) != 3 or not tok[2].isdigit():
                raise InputFormatError(f"{where}: header line {lineno}: bad element record "
                                       f"{raw.strip()[:60]!r}")
            if any(e.name == tok[1] for e in elements):
                raise InputFormatError(f"{where}: header line {lineno}: element {tok[1]!r} "
                                       "declared twice")
            elements.append(_Element(tok[1], int(tok[2]), lineno))
        elif key == "property":
            if not elements:
                raise InputFormatError(f"{where}: header line {lineno}: property before any "
                                       "element")
            if len(tok) == 5 and tok[1] == "list" and tok[2] in _TYPES and tok[3] in _TYPES \
                    and not _TYPES[tok[2]].startswith("f"):
                elements[-1].props.append(_Property(tok[4], _TYPES[tok[3]], _TYPES[tok[2]]))
            elif len(tok) == 3 and tok[1] in _TYPES:
                elements[-1].props.append(_Property(tok[2], _TYPES[tok[1]], None))
            else:
                raise InputFormatError(f"{where}: header line {lineno}: bad property record "
                                       f"{raw.strip()[:60]!r}")
        else:
            raise InputFormatError(f"{where}: header line {lineno}: unknown PLY keyword "
                                   f"{key[:30]!r}")
    if fmt == "?":
        raise InputFormatError(f"{where}: not a PLY file (no 'format' line)")
    return fmt, elements, body


def _truncated(where: str, el: _Element, got: int) -> InputFormatError:
    return InputFormatError(f"{where}: header announces {el.count} {el.name} rows but the "
                            f"file holds only {got} (truncated?)")


class _BinaryBody:
    """Sequential reader of a binary body; ``pos`` is the offset of the next element."""

    def __init__(self, where: str, data: bytes, pos: int, order: str):
        self.where, self.data, self.pos, self.order = where, data, pos, order

    def _dtype(self, el: _Element, list_lengths: list[int] | None = None) -> np.dtype:
        fields, k = [], 0
        for i, p in enumerate(el.props):
            if p.count_code is None:
                fields.append((f"p{i}", self.order + p.code))
            else:
                n = list_lengths[k]
                k += 1
                fields.append((f"n{i}", self.order + p.count_code))
                fields.append((f"p{i}", self.order + p.code, (n,)))
        return np.dtype(fields)

    def _records(self, el: _Element, dt: np.dtype) -> np.ndarray | None:
        if dt.itemsize * el.count > len(self.data) - self.pos:
            return None
        return np.frombuffer(self.data, dtype=dt, count=el.count, offset=self.pos)

    def scalars(self, el: _Element, columns: list[int]) -> np.ndarray:
        if not el.scalar_only:
            raise InputFormatError(f"{self.where}: header line {el.line}: the vertex element "
                                   "has list properties (not supported)")
        dt = self._dtype(el)
        rec = self._records(el, dt)
        if rec is None:
            raise _truncated(self.where, el, (len(self.data) - self.pos) // max(dt.itemsize, 1))
        self.pos += dt.itemsize * el.count
        with np.errstate(invalid="ignore"):  # NaN/inf are refused by validate_arrays
            return np.stack([rec[f"p{c}"].astype(np.float64) for c in columns], axis=1)

    def skip(self, el: _Element) -> None:
        if el.scalar_only:
            size = self._dtype(el).itemsize * el.count
            if size > len(self.data) - self.pos:
                raise _truncated(self.where, el, (len(self.data) - self.pos)
                                 // max(self._dtype(el).itemsize, 1))
            self.pos += size
        else:
            self.lists(el, None)

    def lists(self, el: _Element, prop: int | None):
        """(counts (N,), items (sum counts,), None) of list property ``prop`` of every row
        (None: just move past the element)."""
        if el.count == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), None
        # Fast path: every row's lists as long as the first row's (all-triangle meshes).
        first = self._walk(el, 1, None)
        if first is not None:
            dt = self._dtype(el, first)
            rec = self._records(el, dt)
            if rec is not None:
                li = [i for i, p in enumerate(el.props) if p.count_code is not None]
                if all(np.all(rec[f"n{i}"] == n) for i, n in zip(li, first, strict=True)):
                    self.pos += dt.itemsize * el.count
                    if prop is None:
                        return None, None, None
                    items = rec[f"p{prop}"].astype(np.int64).reshape(-1)
                    counts = np.full(el.count, first[li.index(prop)], dtype=np.int64)
                    return counts, items, None
        # Rows of different lengths (mixed polygons): walk the rows, then gather the items.
        got = self._walk(el, el.count, prop)
        if got is None:  # _walk raised on truncation; this is unreachable
            raise _truncated(self.where, el, 0)
        return got

    def _walk(self, el: _Element, rows: int, prop: int | None):
        """Walk ``rows`` rows from ``pos``. rows == 1 (probe, pos unchanged): the list
        lengths of the first row, or None when it is cut off. Otherwise: (counts, items,
        None) of ``prop`` and ``pos`` moved past the element; raises on truncation."""
        data, order, n_data = self.data, self.order, len(self.data)
        steps = []  # per property: (scalar size) or (count format, count size, item size)
        for p in el.props:
            isz = np.dtype(p.code).itemsize
            if p.count_code is None:
                steps.append((None, 0, isz))
            else:
                steps.append((order + _struct_code(p.count_code),
                              np.dtype(p.count_code).itemsize, isz))
        pos = self.pos
        counts = np.zeros(rows, dtype=np.int64)
        starts = np.zeros(rows, dtype=np.int64)
        probe = []
        for r in range(rows):
            for j, (cfmt, csz, isz) in enumerate(steps):
                if cfmt is None:
                    pos += isz
                    continue
                if pos + csz > n_data:
                    if rows == 1:
                        return None
                    raise _truncated(self.where, el, r)
                (n,) = struct.unpack_from(cfmt, data, pos)
                if n < 0:
                    raise InputFormatError(f"{self.where}: {el.name} row {r}: negative list "
                                           f"length {n}")
                pos += csz
                if j == prop:
                    counts[r], starts[r] = n, pos
                if rows == 1:
                    probe.append(n)
                pos += n * isz
            if pos > n_data:
                if rows == 1:
                    return None
                raise _truncated(self.where, el, r)
        if rows == 1:
            return probe
        self.pos = pos
        if prop is None:
            return None, None, None
        code = self.order + el.props[prop].code
        isz = np.dtype(code).itemsize
        total = int(counts.sum())
        first_item = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]) * isz,
                               counts)
        byte_at = first_item + np.arange(total, dtype=np.int64) * isz
        raw = np.frombuffer(data, dtype=np.uint8)[byte_at[:, None] + np.arange(isz)]
        items = raw.reshape(-1).view(code).astype(np.int64)
        return counts, items, None


def _struct_code(code: str) -> str:
    return {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I"}[code]


class _AsciiBody:
    """Line-by-line reader of an ASCII body (one element row per non-blank line)."""

    def __init__(self, where: str, body: int, data: bytes):
        self.where = where
        self.first_line = data.count(b"\n", 0, body) + 1  # file line of the body's first line
        lines = data[body:].split(b"\n")
        keep = [i for i, s in enumerate(lines) if s.strip()]
        self.lines = [lines[i] for i in keep]
        self.lineno = keep  # file line = first_line + lineno[k]
        self.cursor = 0

    def _rows(self, el: _Element) -> list[bytes]:
        rows = self.lines[self.cursor:self.cursor + el.count]
        if len(rows) < el.count:
            raise _truncated(self.where, el, len(rows))
        self.cursor += el.count
        return rows

    def _line(self, el_start: int, k: int) -> int:
        return self.first_line + self.lineno[el_start + k]

    def scalars(self, el: _Element, columns: list[int]) -> np.ndarray:
        start = self.cursor
        if not el.scalar_only:
            raise InputFormatError(f"{self.where}: header line {el.line}: the vertex element "
                                   "has list properties (not supported)")
        rows = self._rows(el)
        width = len(el.props)
        toks = b" ".join(rows).split()
        if len(toks) != width * el.count:
            k = next(k for k, r in enumerate(rows) if len(r.split()) != width)
            raise InputFormatError(f"{self.where}: line {self._line(start, k)}: expected "
                                   f"{width} values, got {len(rows[k].split())}")
        try:
            vals = np.array(toks).astype(np.float64).reshape(el.count, width)
        except ValueError:
            for k, r in enumerate(rows):
                try:
                    [float(t) for t in r.split()]
                except ValueError:
                    raise InputFormatError(f"{self.where}: line {self._line(start, k)}: bad "
                                           f"{el.name} row {r.strip()[:60]!r}") from None
            raise
        out = np.ascontiguousarray(vals[:, columns])
        for k, c in enumerate(columns):  # a 'float' property holds a float32 (as binary does)
            if el.props[c].code == "f4":
                out[:, k] = out[:, k].astype(np.float32)
        return out

    def skip(self, el: _Element) -> None:
        self._rows(el)

    def lists(self, el: _Element, prop: int | None):
        """(counts (N,), items (sum counts,), file line of every row) of list ``prop``."""
        start = self.cursor
        rows = self._rows(el)
        if prop is None:
            return None, None, None
        line_of = np.array([self._line(start, k) for k in range(el.count)], dtype=np.int64)
        if el.count == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), line_of
        split = [r.split() for r in rows]
        widths = np.fromiter((len(t) for t in split), dtype=np.int64, count=el.count)
        try:
            if el.scalar_only is False and len(el.props) == 1 and np.all(widths == widths[0]):
                # one list per row, all of one length: a single vectorized parse
                arr = np.array(split).astype(np.int64)
                if np.all(arr[:, 0] == widths[0] - 1):
                    return (np.full(el.count, widths[0] - 1, dtype=np.int64),
                            arr[:, 1:].reshape(-1), line_of)
            counts = np.zeros(el.count, dtype=np.int64)
            items: list[int] = []
            for k, t in enumerate(split):
                pos = 0
                for j, p in enumerate(el.props):
                    if p.count_code is None:
                        pos += 1
                        continue
                    n = int(t[pos])
                    if n < 0 or pos + 1 + n > len(t):
                        raise ValueError
                    if j == prop:
                        counts[k] = n
                        items.extend(int(x) for x in t[pos + 1:pos + 1 + n])
                    pos += 1 + n
                if pos != len(t):
                    raise ValueError
        except (ValueError, OverflowError, IndexError):
            k = _first_bad_row(split, el)
            raise InputFormatError(f"{self.where}: line {line_of[k]}: bad {el.name} row "
                                   f"{rows[k].strip()[:60]!r}") from None
        return counts, np.array(items, dtype=np.int64), line_of


def _first_bad_row(split: list[list[bytes]], el: _Element) -> int:
    for k, t in enumerate(split):
        try:
            pos = 0
            for p in el.props:
                if p.count_code is None:
                    float(t[pos])
                    pos += 1
                else:
                    n = int(t[pos])
                    if n < 0:
                        raise ValueError
                    [int(x) for x in t[pos + 1:pos + 1 + n]]
                    if pos + 1 + n > len(t):
                        raise ValueError
                    pos += 1 + n
            if pos != len(t):
                raise ValueError
        except (ValueError, OverflowError, IndexError):
            return k
    return 0


def _triangulate(where: str, counts: np.ndarray, flat: np.ndarray, rows, n_vertices: int,
                 *, max_faces: int | None) -> np.ndarray:
    """Fan triangles (T, 3) int64 of polygons given as corner counts and concatenated
    corner indices; ``rows``: file line of each face (ASCII) or None (binary)."""
    def name(k: int) -> str:
        return f"line {rows[k]}: face" if rows is not None else f"face {k}"

    small = counts < 3
    if small.any():
        k = int(np.flatnonzero(small)[0])
        raise InputFormatError(f"{where}: {name(k)} has {int(counts[k])} corners; a face "
                               "needs at least 3")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    bad = (flat < 0) | (flat >= n_vertices)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        k = int(np.searchsorted(starts, i, side="right") - 1)
        raise InputFormatError(f"{where}: {name(k)} refers to vertex {int(flat[i])} but the "
                               f"file has {n_vertices} vertices")
    per_face = counts - 2
    total = int(per_face.sum())
    check_limits(0, total, where, max_vertices=None, max_faces=max_faces)
    if np.all(counts == 3):
        return flat.reshape(-1, 3)
    face = np.repeat(np.arange(len(counts)), per_face)
    k = np.arange(total) - np.repeat(np.concatenate([[0], np.cumsum(per_face)[:-1]]), per_face)
    s = starts[face]
    return np.stack([flat[s], flat[s + k + 1], flat[s + k + 2]], axis=1)
