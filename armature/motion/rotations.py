"""Batched rotation primitives (numpy, vectorized over frames).

Rotations are 3×3 matrices acting on column vectors (``v' = R @ v``), stacked as
``(F, 3, 3)``. These small kernels are written here rather than with scipy's
``Rotation.align_vectors`` because that solves one problem per call; these solve one per
frame in a single vectorized pass.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis (zero vectors stay zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > _EPS, n, 1.0)


def kabsch(rest: np.ndarray, obs: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Rotations R (det +1) minimising ``Σ_i w_i |R rest_i - obs_i|²`` for every frame.

    rest:    (n, 3) or (F, n, 3) directions in the rest pose.
    obs:     (F, n, 3) observed directions.
    weights: (n,) or (F, n), non-negative.
    Returns (F, 3, 3). With fewer than two independent directions the rotation about
    the one direction is whatever the SVD gives (callers avoid that case).
    """
    obs = np.asarray(obs, dtype=float)
    rest = np.broadcast_to(rest, obs.shape)
    w = np.ones(obs.shape[:2]) if weights is None else np.broadcast_to(weights, obs.shape[:2])
    H = np.einsum("fn,fni,fnj->fij", w, obs, rest)  # Σ w obs restᵀ
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    U[:, :, 2] *= d[:, None]
    return U @ Vt


def axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations of ``angle`` radians (F,) about unit ``axis`` ((3,) or (F, 3))."""
    angle = np.asarray(angle, dtype=float)
    axis = np.broadcast_to(axis, angle.shape + (3,))
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    R = np.empty(angle.shape + (3, 3))
    R[..., 0, 0] = c + x * x * C
    R[..., 0, 1] = x * y * C - z * s
    R[..., 0, 2] = x * z * C + y * s
    R[..., 1, 0] = y * x * C + z * s
    R[..., 1, 1] = c + y * y * C
    R[..., 1, 2] = y * z * C - x * s
    R[..., 2, 0] = z * x * C - y * s
    R[..., 2, 1] = z * y * C + x * s
    R[..., 2, 2] = c + z * z * C
    return R


def any_perpendicular(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each unit vector ``v`` (…, 3)."""
    v = np.asarray(v, dtype=float)
    helper = np.where(np.abs(v[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    return normalize(np.cross(v, helper))


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F, 3, 3) minimal rotations taking unit ``a`` ((3,) or (F, 3)) onto unit ``b`` (F, 3).

    For ``b ≈ -a`` the half turn is about a fixed perpendicular of ``a``.
    """
    b = np.asarray(b, dtype=float)
    a = np.broadcast_to(a, b.shape)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.einsum("fi,fi->f", a, b)
    axis = np.where((s > 1e-9)[:, None], axis / np.maximum(s, 1e-300)[:, None],
                    any_perpendicular(a))
    return axis_angle(axis, np.arctan2(s, c))


def perpendicular_part(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Component of ``v`` (F, 3) perpendicular to unit ``axis`` ((3,) or (F, 3))."""
    axis = np.broadcast_to(axis, v.shape)
    return v - np.einsum("fi,fi->f", v, axis)[:, None] * axis


def twist_angle(ref: np.ndarray, target: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed angle (F,) about unit ``axis`` (3,) from ``ref`` (3,) to ``target`` (F, 3).

    Both are taken perpendicular to the axis first.
    """
    t = perpendicular_part(np.asarray(target, dtype=float), axis)
    r = np.broadcast_to(ref, t.shape)
    return np.arctan2(np.einsum("fi,fi->f", np.cross(r, t), np.broadcast_to(axis, t.shape)),
                      np.einsum("fi,fi->f", r, t))


def fill_unreliable_angles(theta: np.ndarray, reliable: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Angles (F,) where ``reliable`` is False replaced by interpolation over time.

    The reliable angles are unwrapped first, so a straight limb keeps the twist it had
    on either side instead of flipping; with no reliable frame at all the twist is 0.
    """
    idx = np.flatnonzero(reliable)
    if len(idx) == 0:
        return np.zeros_like(theta)
    if len(idx) == len(theta):
        return np.unwrap(theta)
    return np.interp(t, t[idx], np.unwrap(theta[idx]))


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(…, 4) unit quaternions (x, y, z, w) of rotation matrices (…, 3, 3)."""
    from scipy.spatial.transform import Rotation

    shape = R.shape[:-2]
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    return q.reshape(shape + (4,))


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs (F, …, 4) so consecutive frames are in the same hemisphere."""
    dots = np.einsum("f...i,f...i->f...", q[1:], q[:-1])
    flips = np.concatenate([np.zeros((1,) + dots.shape[1:], dtype=bool), dots < 0])
    sign = np.where(np.cumsum(flips, axis=0) % 2 == 1, -1.0, 1.0)
    return q * sign[..., None]


def fit_branch(rest: np.ndarray, obs: np.ndarray, weights: np.ndarray | None = None,
               primary: int | None = None) -> np.ndarray:
    """(F, 3, 3) rotation of a branching joint from its children's directions.

    Without ``primary``: the weighted least-squares (Kabsch) fit. With it: the rotation
    that maps ``rest[primary]`` exactly onto ``obs[:, primary]`` (the spine / neck
    continuation) and, about that axis, turns the other children onto their observed
    directions in the least-squares sense (closed form for the angle).
    rest: (n, 3) unit, obs: (F, n, 3) unit, weights: (n,) or (F, n).
    """
    if primary is None:
        return kabsch(rest, obs, weights)
    F, n = obs.shape[:2]
    w = np.ones((F, n)) if weights is None else np.array(np.broadcast_to(weights, (F, n)))
    w[:, primary] = 0.0
    a = obs[:, primary]
    S = swing(rest[primary], a)
    u = np.einsum("fij,nj->fni", S, rest)  # rest children after the swing
    au = np.einsum("fi,fni->fn", a, u)
    ad = np.einsum("fi,fni->fn", a, obs)
    num = np.sum(w * np.einsum("fni,fni->fn", np.cross(a[:, None], u), obs), axis=1)
    den = np.sum(w * (np.einsum("fni,fni->fn", u, obs) - au * ad), axis=1)
    return axis_angle(a, np.arctan2(num, den)) @ S
