"""Batched rotation primitives (numpy, vectorized over frames).

Rotations are 3×3 matrices acting on column vectors (``v' = R @ v``), stacked as
``(F, 3, 3)``. These small kernels are written here rather than with scipy's
``Rotation.align_vectors`` because that solves one problem per call; these solve one per
frame in a single vectorized pass.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12
# λ of the twist smoother (steady_angle), in frames²: about one frame of smoothing where
# the reference is trusted; frames without one are bridged whatever λ.
TWIST_SMOOTHING = 1.0


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product along the last axis (written out: np.cross is slow on 3-vectors)."""
    a, b = np.broadcast_arrays(a, b)
    out = np.empty(a.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product along the last axis."""
    return np.sum(a * b, axis=-1)


def apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R @ v for stacks R (F, 3, 3) and v (F, 3) or (F, n, 3)."""
    if v.ndim == 2:
        return np.matmul(R, v[:, :, None])[:, :, 0]
    return np.matmul(v, np.swapaxes(R, -1, -2))


def apply_t(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rᵀ @ v for stacks R (F, 3, 3) and v (F, 3) or (F, n, 3)."""
    if v.ndim == 2:
        return np.matmul(v[:, None, :], R)[:, 0]
    return np.matmul(v, R)


def det3(M: np.ndarray) -> np.ndarray:
    """Determinants of (…, 3, 3) matrices."""
    return dot(M[..., 0, :], cross(M[..., 1, :], M[..., 2, :]))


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
    H = np.matmul(np.swapaxes(obs * w[..., None], 1, 2), rest)  # Σ w obs restᵀ
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(det3(U) * det3(Vt))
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
    return normalize(cross(v, helper))


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F, 3, 3) minimal rotations taking unit ``a`` ((3,) or (F, 3)) onto unit ``b`` (F, 3).

    For ``b ≈ -a`` the half turn is about a fixed perpendicular of ``a``.
    """
    b = np.asarray(b, dtype=float)
    a = np.broadcast_to(a, b.shape)
    axis = cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = dot(a, b)
    axis = np.where((s > 1e-9)[:, None], axis / np.maximum(s, 1e-300)[:, None],
                    any_perpendicular(a))
    return axis_angle(axis, np.arctan2(s, c))


def perpendicular_part(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Component of ``v`` (F, 3) perpendicular to unit ``axis`` ((3,) or (F, 3))."""
    axis = np.broadcast_to(axis, v.shape)
    return v - dot(v, axis)[:, None] * axis


def twist_angle(ref: np.ndarray, target: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed angle (F,) about unit ``axis`` (3,) from ``ref`` (3,) to ``target`` (F, 3).

    Both are taken perpendicular to the axis first.
    """
    t = perpendicular_part(np.asarray(target, dtype=float), axis)
    r = np.broadcast_to(ref, t.shape)
    return np.arctan2(dot(cross(r, t), axis), dot(r, t))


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
    """(…, 4) unit quaternions (x, y, z, w) of rotation matrices (…, 3, 3).

    Shepperd's method, vectorized (the branch is chosen per matrix for accuracy); the
    same result as scipy's ``Rotation.from_matrix(R).as_quat()`` up to sign, without its
    per-call validation cost on long takes.
    """
    shape = R.shape[:-2]
    m = R.reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    k = np.argmax(np.stack([m00, m11, m22, m00 + m11 + m22], axis=1), axis=1)
    q = np.empty((len(m), 4))
    for case in range(4):
        i = np.flatnonzero(k == case)
        if len(i) == 0:
            continue
        a = m[i]
        if case == 3:
            w = 0.5 * np.sqrt(np.maximum(1.0 + a[:, 0, 0] + a[:, 1, 1] + a[:, 2, 2], 0.0))
            f = 0.25 / w
            q[i] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) * f, (a[:, 0, 2] - a[:, 2, 0]) * f,
                             (a[:, 1, 0] - a[:, 0, 1]) * f, w], axis=1)
        elif case == 0:
            x = 0.5 * np.sqrt(np.maximum(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2], 0.0))
            f = 0.25 / x
            q[i] = np.stack([x, (a[:, 0, 1] + a[:, 1, 0]) * f, (a[:, 0, 2] + a[:, 2, 0]) * f,
                             (a[:, 2, 1] - a[:, 1, 2]) * f], axis=1)
        elif case == 1:
            y = 0.5 * np.sqrt(np.maximum(1.0 - a[:, 0, 0] + a[:, 1, 1] - a[:, 2, 2], 0.0))
            f = 0.25 / y
            q[i] = np.stack([(a[:, 0, 1] + a[:, 1, 0]) * f, y, (a[:, 1, 2] + a[:, 2, 1]) * f,
                             (a[:, 0, 2] - a[:, 2, 0]) * f], axis=1)
        else:
            z = 0.5 * np.sqrt(np.maximum(1.0 - a[:, 0, 0] - a[:, 1, 1] + a[:, 2, 2], 0.0))
            f = 0.25 / z
            q[i] = np.stack([(a[:, 0, 2] + a[:, 2, 0]) * f, (a[:, 1, 2] + a[:, 2, 1]) * f, z,
                             (a[:, 1, 0] - a[:, 0, 1]) * f], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(shape + (4,))


def make_continuous(q: np.ndarray, inplace: bool = False) -> np.ndarray:
    """Flip quaternion signs (F, …, 4) so consecutive frames are in the same hemisphere.

    inplace: flip ``q`` itself (a float64 array) and return it, instead of a new array
    (an hour of 30 joints is 100 MB a copy).
    """
    dots = np.einsum("f...i,f...i->f...", q[1:], q[:-1])
    flips = np.concatenate([np.zeros((1,) + dots.shape[1:], dtype=bool), dots < 0])
    odd = np.cumsum(flips, axis=0) % 2 == 1
    if not inplace:
        return q * np.where(odd, -1.0, 1.0)[..., None]
    np.negative(q, out=q, where=odd[..., None])
    return q


def fit_branch(rest: np.ndarray, obs: np.ndarray, weights: np.ndarray | None = None,
               primary: int | None = None) -> np.ndarray:
    """(F, 3, 3) rotation of a branching joint from its children's directions.

    Without ``primary``: the weighted least-squares (Kabsch) fit. With it: the rotation
    that maps ``rest[primary]`` exactly onto ``obs[:, primary]`` (the spine / neck
    continuation) and, about that axis, turns the other children onto their observed
    directions in the least-squares sense (closed form for the angle).
    rest: (n, 3) unit, obs: (F, n, 3) unit, weights: (n,) or (F, n).
    The fit is per frame and unsmoothed: it places the other children, so it must follow
    the data.
    """
    if primary is None:
        return kabsch(rest, obs, weights)
    F, n = obs.shape[:2]
    w = np.ones((F, n)) if weights is None else np.array(np.broadcast_to(weights, (F, n)))
    w[:, primary] = 0.0
    a = obs[:, primary]
    S = swing(rest[primary], a)
    u = np.matmul(rest, np.swapaxes(S, 1, 2))  # (F, n, 3) rest children after the swing
    au = dot(a[:, None], u)
    ad = dot(a[:, None], obs)
    num = np.sum(w * dot(cross(a[:, None], u), obs), axis=1)
    den = np.sum(w * (dot(u, obs) - au * ad), axis=1)
    return axis_angle(a, np.arctan2(num, den)) @ S


def steady_angle(raw: np.ndarray, trust: np.ndarray, t: np.ndarray,
                 smoothing: float = TWIST_SMOOTHING) -> np.ndarray:
    """A twist angle series (F,) made robust to a weak or noisy reference, unwrapped.

    trust (F,) in [0, 1] says how well each frame's reference defines the angle. The
    angle's phasor ``z = e^{iθ}`` is fitted by a weighted Whittaker smoother,
    ``min Σ w_f |z_f - e^{iθ_f}|² + λ Σ |z_{f+1} - z_f|²`` with
    ``w = trust² / (1 - trust)`` and ``λ = smoothing`` (a tridiagonal solve, O(F)):
    fully trusted frames are followed exactly, frames without a usable reference are
    bridged from their neighbours (a straight limb keeps its twist, never flips), and a
    barely trusted, noisy frame in between is smoothed instead of jumping.
    ``t`` is unused (frames are uniform) but kept for the signature's clarity.
    """
    from scipy.linalg import solve_banded

    F = len(raw)
    if F == 0:
        return raw
    trust = np.clip(trust, 0.0, 1.0)
    w = trust**2 / np.maximum(1.0 - trust, 1e-6)
    if not np.any(w > 0):
        return np.zeros(F)
    if F == 1:
        return raw.copy()
    lam = float(smoothing)
    main = w + 1e-9 * (1.0 + w.max()) + lam * np.r_[1.0, np.full(F - 2, 2.0), 1.0]
    off = np.full(F - 1, -lam)
    ab = np.zeros((3, F))
    ab[0, 1:] = off
    ab[1] = main
    ab[2, :-1] = off
    z = solve_banded((1, 1), ab.astype(complex), w * np.exp(1j * raw))
    return np.unwrap(np.angle(z))
