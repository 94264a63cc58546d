"""Cotangent Laplacians for contraction.

:func:`cotangent_laplacian` keeps the mesh's own connectivity, so the sparsity pattern of
the contraction system never changes between iterations and a factorisation's symbolic
analysis can be reused (qdldl ``update``). Degenerate triangles — which contraction
produces on purpose — are handled by clamping each cotangent to ``[CLAMP_MIN,
CLAMP_MAX]``: negative weights (obtuse angles) would make the operator indefinite and
can fold the mesh, huge ones (needle triangles) would dominate the solve. The lower
clamp is a small positive number, not zero, so no structural entry ever vanishes.

:func:`robust_laplacian` (the intrinsic-Delaunay operator of Sharp & Crane 2020) is the
alternative; its flips change the pattern, so every iteration needs a full factorisation.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

CLAMP_MIN = 1e-4
CLAMP_MAX = 1e3


def cotangent_weights(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) clamped cotangent of the angle at each corner (corner k faces edge k+1, k+2)."""
    out = np.empty(faces.shape, dtype=np.float64)
    for k in range(3):
        o = vertices[faces[:, k]]
        u = vertices[faces[:, (k + 1) % 3]] - o
        w = vertices[faces[:, (k + 2) % 3]] - o
        dot = np.einsum("ij,ij->i", u, w)
        cross = np.linalg.norm(np.cross(u, w), axis=1)
        scale = np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1)
        cross = np.maximum(cross, 1e-12 * np.maximum(scale, 1e-300))
        out[:, k] = dot / cross
    return np.clip(out, CLAMP_MIN, CLAMP_MAX)


def cotangent_laplacian(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """(V, V) positive semi-definite cotangent Laplacian ``L = D - W``, w_ij = (cot a + cot b)/2.

    Dimensionless (scale-invariant); the pattern depends only on ``faces``.
    """
    n = len(vertices)
    c = 0.5 * cotangent_weights(vertices, faces)
    i = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    j = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    w = np.concatenate([c[:, 0], c[:, 1], c[:, 2]])
    rows = np.concatenate([i, j, i, j])
    cols = np.concatenate([j, i, i, j])
    vals = np.concatenate([-w, -w, w, w])
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))


def robust_laplacian(vertices: np.ndarray, faces: np.ndarray) -> sp.csc_matrix:
    """The intrinsic-Delaunay (mollified) Laplacian of the ``robust-laplacian`` package.

    Symmetric positive semi-definite, (V, V) CSC as the bindings return it (no format
    conversion: it cost ~20 % of the call on a 5k-vertex mesh).
    """
    import robust_laplacian as rl

    L, _ = rl.mesh_laplacian(np.ascontiguousarray(vertices, dtype=np.float64),
                             np.ascontiguousarray(faces))
    return L if sp.isspmatrix_csc(L) else sp.csc_matrix(L)


def vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V,) one-ring area of each vertex (sum of its incident triangle areas), units²."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return np.bincount(faces.reshape(-1), weights=np.repeat(area, 3), minlength=len(vertices))
