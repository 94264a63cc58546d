"""Batched rotation helpers on (..., 3, 3) matrices.

scipy's ``Rotation`` is used for conversions; the two operations here are written out
because scipy has no batched form of them: ``Rotation.align_vectors`` solves one problem
per call, and we need one per frame (10,000 frames must retarget in well under a second).
"""

from __future__ import annotations

import numpy as np

EPS = 1e-12


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis (zero vectors stay zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, EPS)


def any_perpendicular(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each unit vector of ``v`` (..., 3)."""
    a = np.where(np.abs(v[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    return normalize(np.cross(v, a))


def min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) smallest rotation taking unit vectors ``a`` onto unit vectors ``b``.

    Rodrigues' formula on the axis a × b; opposite vectors turn by 180° about a
    perpendicular axis.
    """
    a, b = np.broadcast_arrays(a, b)
    c = np.einsum("...i,...i->...", a, b)
    v = np.cross(a, b)
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    opposite = c < -1 + 1e-9
    scale = np.where(opposite, 0.0, 1.0 / np.maximum(1.0 + c, 1e-9))
    r = np.eye(3) + k + np.einsum("...ij,...jk->...ik", k, k) * scale[..., None, None]
    if np.any(opposite):
        p = any_perpendicular(a[opposite])
        r[opposite] = 2.0 * np.einsum("ni,nj->nij", p, p) - np.eye(3)
    return r


def kabsch(h: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation R maximising trace(R^T H) for H = sum_k w_k b_k a_k^T,
    i.e. the weighted best rotation taking the vectors a_k onto b_k (proper, det +1)."""
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def frame_from_axes(right: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(3, 3) orthonormal frame with columns (right, up, forward = up × right); ``up`` is
    kept exactly, ``right`` is made perpendicular to it."""
    up = normalize(np.asarray(up, float))
    right = normalize(np.asarray(right, float) - np.dot(right, up) * up)
    if np.linalg.norm(right) < 0.5:
        right = any_perpendicular(up)
    return np.stack([right, up, np.cross(up, right)], axis=1)
