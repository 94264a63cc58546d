"""Validation at the boundary: arrays are checked once, before any heavy geometry library.

pymeshlab segfaults on face indices far out of range and silently accepts slightly
out-of-range ones (NOTES.md), so nothing reaches it without passing :func:`validate_arrays`.
"""

from __future__ import annotations

import numpy as np

from armature.errors import InputFormatError, LimitExceededError

#: Default limits on input size, checked before heavy work (configurable per call).
MAX_VERTICES = 2_000_000
MAX_FACES = 4_000_000


def check_limits(
    n_vertices: int,
    n_faces: int,
    where: str,
    *,
    max_vertices: int | None = MAX_VERTICES,
    max_faces: int | None = MAX_FACES,
) -> None:
    """Raise LimitExceededError when a count (possibly only announced by a header) is too big."""
    if max_vertices is not None and n_vertices > max_vertices:
        raise LimitExceededError(
            f"{where}: {n_vertices:,} vertices exceed the limit of {max_vertices:,}"
        )
    if max_faces is not None and n_faces > max_faces:
        raise LimitExceededError(f"{where}: {n_faces:,} faces exceed the limit of {max_faces:,}")


def validate_arrays(
    vertices,
    faces,
    where: str = "mesh",
    *,
    max_vertices: int | None = MAX_VERTICES,
    max_faces: int | None = MAX_FACES,
) -> tuple[np.ndarray, np.ndarray]:
    """Check and normalise (V, 3) vertices and (F, 3) triangle indices.

    Returns contiguous float64 vertices and int64 faces. Raises InputFormatError (one
    line naming ``where``) for empty input, wrong shapes, non-finite coordinates, indices
    out of range or non-integer, and LimitExceededError above the limits.
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise InputFormatError(f"{where}: no vertices (expected a (V, 3) array, got {v.shape})")
    if f.size == 0:
        raise InputFormatError(f"{where}: no faces (a point cloud or an empty mesh)")
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputFormatError(f"{where}: faces must be triangles, got an array of {f.shape}")
    check_limits(len(v), len(f), where, max_vertices=max_vertices, max_faces=max_faces)
    if not np.issubdtype(v.dtype, np.number):
        raise InputFormatError(f"{where}: vertex coordinates are not numbers")
    v = np.ascontiguousarray(v, dtype=np.float64)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputFormatError(f"{where}: vertex {i} has a non-finite coordinate {v[i].tolist()}")
    if np.issubdtype(f.dtype, np.floating):
        if not np.all(np.isfinite(f)) or np.any(f != np.round(f)):
            raise InputFormatError(f"{where}: face indices are not integers")
    elif not np.issubdtype(f.dtype, np.integer):
        raise InputFormatError(f"{where}: face indices are not integers")
    f = np.ascontiguousarray(f, dtype=np.int64)
    out = (f < 0) | (f >= len(v))
    if out.any():
        i = int(np.flatnonzero(out.any(axis=1))[0])
        raise InputFormatError(
            f"{where}: face {i} refers to vertex {f[i].tolist()} but there are only "
            f"{len(v)} vertices"
        )
    return v, f
