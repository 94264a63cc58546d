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
    c = (a * b).sum(-1)
    v = np.cross(a, b)
    opposite = c < -1 + 1e-9
    scale = np.where(opposite, 0.0, 1.0 / np.maximum(1.0 + c, 1e-9))
    # R = c I + [v]x + v v^T / (1 + c)
    r = v[..., :, None] * (v * scale[..., None])[..., None, :]
    r[..., 0, 0] += c
    r[..., 1, 1] += c
    r[..., 2, 2] += c
    r[..., 0, 1] -= v[..., 2]
    r[..., 0, 2] += v[..., 1]
    r[..., 1, 2] -= v[..., 0]
    r[..., 1, 0] += v[..., 2]
    r[..., 2, 0] -= v[..., 1]
    r[..., 2, 1] += v[..., 0]
    if np.any(opposite):
        p = any_perpendicular(a[opposite])
        r[opposite] = 2.0 * np.einsum("ni,nj->nij", p, p) - np.eye(3)
    return r


def kabsch(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3, 3) rotation R maximising trace(R^T H) for H = sum_k w_k b_k a_k^T,
    i.e. the weighted best rotation taking the vectors a_k onto b_k (proper, det +1);
    also returns H's singular values (..., 3), largest first."""
    u, sv, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    d = np.where(d == 0, 1.0, d)
    u[..., :, 2] *= d[..., None]
    return u @ vt, sv


def frame_from_axes(right: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(3, 3) orthonormal frame with columns (right, up, forward = up × right); ``up`` is
    kept exactly, ``right`` is made perpendicular to it."""
    up = normalize(np.asarray(up, float))
    right = normalize(np.asarray(right, float) - np.dot(right, up) * up)
    if np.linalg.norm(right) < 0.5:
        right = any_perpendicular(up)
    return np.stack([right, up, np.cross(up, right)], axis=1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (x, y, z, w) → (..., 3, 3) rotation matrices.

    Same result as ``Rotation.from_quat(q).as_matrix()``, without flattening to one stack
    (the caller's joint-major memory layout is kept)."""
    x, y, z, w = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (yy + zz)
    m[..., 0, 1] = 2 * (xy - wz)
    m[..., 0, 2] = 2 * (xz + wy)
    m[..., 1, 0] = 2 * (xy + wz)
    m[..., 1, 1] = 1 - 2 * (xx + zz)
    m[..., 1, 2] = 2 * (yz - wx)
    m[..., 2, 0] = 2 * (xz - wy)
    m[..., 2, 1] = 2 * (yz + wx)
    m[..., 2, 2] = 1 - 2 * (xx + yy)
    return m


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices → (..., 4) unit quaternions (x, y, z, w), w ≥ 0 where
    the largest component allows (Shepperd's method, branch-free per element).

    Written out because ``Rotation.from_matrix`` first re-orthogonalizes every matrix,
    which costs ten times more here and is not needed: ours are products of rotations."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    m21, m12 = m[..., 2, 1], m[..., 1, 2]
    m02, m20 = m[..., 0, 2], m[..., 2, 0]
    m10, m01 = m[..., 1, 0], m[..., 0, 1]
    # 4 q_i^2 for i = x, y, z, w; the largest one is computed by a square root and the
    # others from the off-diagonal sums/differences divided by it (no cancellation).
    sq = np.stack([1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22,
                   1 + m00 + m11 + m22])
    k = np.argmax(sq, axis=0)
    big = 0.5 * np.sqrt(np.maximum(np.take_along_axis(sq, k[None], 0)[0], 1e-300))
    inv = 0.25 / big
    sx, sy, sz = (m21 - m12) * inv, (m02 - m20) * inv, (m10 - m01) * inv  # x w, y w, z w
    pxy, pxz, pyz = (m01 + m10) * inv, (m02 + m20) * inv, (m12 + m21) * inv  # x y, x z, y z
    q = np.empty(m.shape[:-2] + (4,))
    # rows: value of (x, y, z, w) when the largest is x / y / z / w
    table = [(big, pxy, pxz, sx), (pxy, big, pyz, sy), (pxz, pyz, big, sz), (sx, sy, sz, big)]
    for c in range(4):
        q[..., c] = np.choose(k, [table[i][c] for i in range(4)])
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)
