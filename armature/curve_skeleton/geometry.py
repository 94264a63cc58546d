"""Point-in-surface tests for closed triangle meshes."""

from __future__ import annotations

import numpy as np


def winding_number(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,) generalized winding number of a closed, outward-oriented surface at ``points``.

    ~1 inside, ~0 outside (Jacobson et al. 2013: sum of signed solid angles, van Oosterom–
    Strackee formula). Vectorised in chunks; exact for closed surfaces, no ray casting.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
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


def inside(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(N,) bool: the point lies inside the closed surface (winding number > 1/2)."""
    return winding_number(points, vertices, faces) > 0.5
