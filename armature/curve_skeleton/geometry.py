"""Point-in-surface tests for closed triangle meshes."""

from __future__ import annotations

import numpy as np

#: From this many point-triangle pairs on, :func:`winding_number` runs compiled
#: (:func:`armature.mesh.winding.exact_winding_numbers`): numpy's chunks go through
#: (chunk, F, 3) temporaries, ~400 ns a pair here (the Wizard's 10k-face proxy: 0.3-0.6 s
#: of its skeleton job), against ~30 ns compiled; below it numba's import (~0.3 s, once
#: per process) would cost more than it saves.
COMPILED_PAIRS = 1_000_000


def _compiled() -> bool:
    """numba is there (an optional speed-up here)."""
    import importlib.util

    return importlib.util.find_spec("numba") is not None


def winding_number(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,) generalized winding number of a closed, outward-oriented surface at ``points``.

    ~1 inside, ~0 outside (Jacobson et al. 2013: sum of signed solid angles, van Oosterom–
    Strackee formula). Vectorised in chunks, or compiled for many point-triangle pairs
    (the same formula; the sums agree to ~1e-13); exact for closed surfaces, no ray
    casting. Not :mod:`armature.mesh.winding`'s fast winding numbers: their far-field
    approximation (~1 %) would move the inside test's answers near the surface.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) * len(faces) >= COMPILED_PAIRS and _compiled():
        from armature.mesh.winding import exact_winding_numbers

        return exact_winding_numbers(vertices, faces, points)
    out = np.zeros(len(points))
    tri = vertices[faces]  # (F, 3, 3)
    step = max(1, 2_000_000 // max(len(faces), 1))
    for s in range(0, len(points), step):
        p = points[s : s + step]
        a = tri[None, :, 0, :] - p[:, None, :]
        b = tri[None, :, 1, :] - p[:, None, :]
        c = tri[None, :, 2, :] - p[:, None, :]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ijk,ijk->ij", a, b) * lc
            + np.einsum("ijk,ijk->ij", b, c) * la
            + np.einsum("ijk,ijk->ij", c, a) * lb
        )
        out[s : s + step] = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals (outward for an outward-oriented mesh)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)  # length = 2 x area: area weighting for free
    n = np.stack(
        [np.bincount(faces.reshape(-1), weights=np.repeat(fn[:, k], 3), minlength=len(vertices)) for k in range(3)],
        axis=1,
    )
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def inside(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, tree=None) -> np.ndarray:
    """(N,) bool: the point lies inside the closed, outward-oriented surface.

    Points clearly behind the surface at their nearest vertex (offset against its
    normal by more than half their distance) are inside; the exact winding number
    decides the others (near the surface or in concave places). tree: an optional
    scipy cKDTree of ``vertices``.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tree = tree if tree is not None else cKDTree(vertices)
    d, i = tree.query(points)
    normals = vertex_normals(vertices, faces)
    s = np.einsum("ij,ij->i", points - vertices[i], normals[i])
    out = s < -0.5 * d
    unsure = ~out
    if unsure.any():
        out[unsure] = winding_number(points[unsure], vertices, faces) > 0.5
    return out
