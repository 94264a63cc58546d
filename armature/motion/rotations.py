"""Batched rotation primitives (numpy, vectorized over frames).

Rotations are 3×3 matrices acting on column vectors (``v' = R @ v``), stacked as
``(F, 3, 3)``. These small kernels are written here rather than with scipy's
``Rotation.align_vectors`` because that solves one problem per call; these solve one per
frame in a single vectorized pass.
"""

from __future__ import annotations

import numpy as np

_EPS = 1e-12
# The twist smoother (steady_angle): its time constant (s; one frame at 30 fps), the
# residual (radians) at which a frame's reference counts half in the filtered motion (an
# outlier beyond it), and the fastest twist (rad/s; 720°/s is a quick forearm roll, 24°
# a frame at 30 fps).
TWIST_TIME_CONSTANT = 1.0 / 30.0
TWIST_OUTLIER = np.radians(30.0)
TWIST_OUTLIER_WINDOW = 0.2  # s, the neighbourhood that tells an outlier
TWIST_MAX_RATE = np.radians(720.0)
# Time (s) over which a twist no frame tells drifts back to the minimal swing's.
TWIST_PRIOR_TIME = 0.5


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
    return np.einsum("...i,...i->...", a, b)


def mat_mul(A: np.ndarray, B: np.ndarray, transpose_a: bool = False) -> np.ndarray:
    """``A @ B`` (or ``Aᵀ @ B``) for stacks of 3×3 matrices (F, 3, 3); either may be a
    single (3, 3)."""
    return np.matmul(np.swapaxes(A, -1, -2) if transpose_a else A, B)


def apply(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R @ v for stacks R (F, 3, 3) and v (F, 3) or (F, n, 3)."""
    if v.ndim == 2:
        return (R[:, :, 0] * v[:, 0, None] + R[:, :, 1] * v[:, 1, None]
                + R[:, :, 2] * v[:, 2, None])
    return np.matmul(v, np.swapaxes(R, -1, -2))


def apply_t(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rᵀ @ v for stacks R (F, 3, 3) and v (F, 3) or (F, n, 3)."""
    if v.ndim == 2:
        return (R[:, 0, :] * v[:, 0, None] + R[:, 1, :] * v[:, 1, None]
                + R[:, 2, :] * v[:, 2, None])
    return np.matmul(v, R)


def det3(M: np.ndarray) -> np.ndarray:
    """Determinants of (…, 3, 3) matrices."""
    return dot(M[..., 0, :], cross(M[..., 1, :], M[..., 2, :]))


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis (zero vectors stay zero)."""
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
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
    return mat_mul(U, Vt)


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
    s = np.sqrt(dot(axis, axis))
    c = dot(a, b)
    axis = np.where((s > 1e-9)[:, None], axis / np.maximum(s, 1e-300)[:, None],
                    any_perpendicular(a))
    return axis_angle(axis, np.arctan2(s, c))


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of (…, 4) quaternions (x, y, z, w): apply b, then a."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def quat_rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``q⁻¹`` applied to vectors ``v`` (F, 3), for unit quaternions ``q`` (F, 4)."""
    x, y, z, w = -q[:, 0, None], -q[:, 1, None], -q[:, 2, None], q[:, 3, None]
    u = np.concatenate([x, y, z], axis=1)
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def quat_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F, 4) quaternions of ``angle`` radians (F,) about the unit ``axis`` (3,)."""
    h = 0.5 * np.asarray(angle, dtype=float)
    return np.concatenate([np.sin(h)[:, None] * axis, np.cos(h)[:, None]], axis=1)


def quat_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(…, 4) minimal rotations (x, y, z, w) taking unit ``a`` onto unit ``b``; for
    ``b = -a`` the half turn about a fixed perpendicular of ``a``."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    q = np.concatenate([cross(a, b), 1.0 + dot(a, b)[..., None]], axis=-1)
    n = np.sqrt(dot(q, q))[..., None]
    flat = n[..., 0] < 1e-9
    if np.any(flat):
        q[flat] = np.concatenate([any_perpendicular(a[flat]), np.zeros((int(flat.sum()), 1))],
                                 axis=-1)
        n = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / n


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotation matrices of unit quaternions (…, 4) (x, y, z, w)."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def transported_swing(r: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The minimal swings (F, 4) (quaternions) taking the rest bone ``r`` (3,) onto the directions
    ``d`` (F, 3), and the twist ``φ`` (F,) that makes them continuous in time:
    ``minimal · twist(-φ)`` (twist about ``r``) turns the bone with no twist of its own
    from frame to frame.

    The minimal swing from ``r`` is singular where ``d`` passes near ``-r`` (an upper arm
    reaching across the chest): its axis turns half a turn between two frames, and so
    would everything hung from it. The continuous frame is the parallel transport of the
    bone's frame along its path: frame 0 is the minimal swing, each next frame adds the
    minimal rotation from the previous direction to the new one. Its difference to the
    minimal swing is a twist about ``r``, whose increments ``δ_f`` (the twist of
    ``M_f⁻¹ · arc(d_{f-1}, d_f) · M_{f-1}``, which fixes ``r``) are computed for all frames
    at once, so ``φ = cumsum(δ)``: no sequential product of rotations.
    """
    F = len(d)
    rb = np.broadcast_to(r, d.shape)
    M = quat_arc(rb, d)  # (F, 4)
    phi = np.zeros(F)
    if F > 1:
        arc = quat_arc(d[:-1], d[1:])
        conj = M[1:] * np.array([-1.0, -1.0, -1.0, 1.0])
        rel = quat_mul(conj, quat_mul(arc, M[:-1]))  # a twist about r: T(-δ)
        delta = -2.0 * np.arctan2(rel[:, :3] @ r, rel[:, 3])
        delta = (delta + np.pi) % (2.0 * np.pi) - np.pi  # the same twist, in [-π, π)
        phi[1:] = np.cumsum(delta)
    return M, phi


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
    q /= np.sqrt(dot(q, q))[:, None]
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
    return mat_mul(axis_angle(a, np.arctan2(num, den)), S)


def steady_angle(raw: np.ndarray, trust: np.ndarray, fps: float,
                 prior: np.ndarray | None = None, prior_strength: np.ndarray | float = 1.0,
                 smooth: bool = False, max_rate: float = TWIST_MAX_RATE) -> np.ndarray:
    """A twist angle series (F,) made robust to a weak or noisy reference, unwrapped.

    raw: (F,) angles (radians) read from a reference direction; trust (F,) in [0, 1]: how
    well each frame's reference defines the angle (0 = not at all, a straight limb).
    The angle's phasor ``z = e^{iθ}`` is fitted by a weighted Whittaker smoother,
    ``min Σ w_f |z_f - e^{iθ_f}|² + λ Σ |z_{f+1} - z_f|² + Σ p_f |z_f - e^{iφ_f}|²``:

    * ``w = trust² / (1 - trust + ε)``: fully trusted frames are followed exactly
      (``ε = 1e-6``), or, with ``smooth`` (the filtered motion), with a weight of 1
      times ``1 / (1 + (r / 30°)²)`` of their residual ``r`` against their neighbours
      within 0.1 s (:func:`_residual_to_neighbours`): a reference that jumps for a few frames (a Kinect hand or foot) is an
      outlier, not a twist;
    * ``λ = (TWIST_TIME_CONSTANT · fps)²``: the smoothing is a time, so 15 and 30 fps
      agree; frames without a usable reference are bridged from their neighbours (a
      straight limb keeps its twist, never flips);
    * when ``prior`` is given, a weak pull toward it (the minimal swing's twist, so a
      twist nothing tells returns there over about ``TWIST_PRIOR_TIME`` instead of keeping
      what an old frame said), ``p = prior_strength · λ / (TWIST_PRIOR_TIME · fps)²``;

    then the angle changes by at most ``max_rate`` radians per second (a forward and a
    backward pass of a rate limiter, averaged): where the two sides of a long bridge
    disagree by half a turn, the twist is carried across at that rate, never in one frame.
    A tridiagonal solve per pass, O(F).
    """
    from scipy.linalg import solve_banded

    F = len(raw)
    if F == 0:
        return raw
    trust = np.clip(trust, 0.0, 1.0)
    w0 = trust**2 / (1.0 - trust + (1.0 if smooth else 1e-6))
    lam = float(TWIST_TIME_CONSTANT * fps) ** 2
    if prior is None:
        wp = np.zeros(F)
    else:
        wp = np.broadcast_to(np.asarray(prior_strength, dtype=float), (F,)) \
            * lam / (TWIST_PRIOR_TIME * fps) ** 2
    if not np.any(w0 > 0) and not np.any(wp > 0):
        return np.zeros(F)
    if F == 1:
        return np.array([raw[0] if w0[0] >= wp[0] else prior[0]])
    off = np.full(F - 1, -lam)
    ab = np.zeros((3, F))
    ab[0, 1:] = off
    ab[2, :-1] = off
    smooth_diag = lam * np.r_[1.0, np.full(F - 2, 2.0), 1.0]
    w = w0
    if smooth and np.any(w0 > 0):
        w = w0 / (1.0 + (_residual_to_neighbours(raw, trust, fps) / TWIST_OUTLIER) ** 2)
    ab[1] = w + wp + 1e-9 * (1.0 + w0.max()) + smooth_diag
    # the phasor's real and imaginary parts: one real system, two right-hand sides
    rhs = np.stack([w * np.cos(raw), w * np.sin(raw)], axis=1)
    if prior is not None:
        rhs[:, 0] += wp * np.cos(prior)
        rhs[:, 1] += wp * np.sin(prior)
    z = solve_banded((1, 1), ab, rhs)
    theta = np.unwrap(np.arctan2(z[:, 1], z[:, 0]))
    return rate_limited(theta, max_rate / fps)


def _residual_to_neighbours(raw: np.ndarray, trust: np.ndarray, fps: float) -> np.ndarray:
    """|angle − direction of its neighbours' mean phasor| (radians, (F,)), the neighbours
    being the trusted frames (trust ≥ 0.5) within ``TWIST_OUTLIER_WINDOW / 2`` seconds on
    either side, the frame itself left out. A phasor mean keeps its direction while less
    than half of the neighbours disagree, so a reference that jumps for a few frames
    stands out (no unwrapping involved, which a half-turn jump would confuse)."""
    half = max(1, int(round(0.5 * TWIST_OUTLIER_WINDOW * fps)))
    z = np.where(trust >= 0.5, np.exp(1j * raw), 0.0)
    kernel = np.ones(2 * half + 1)
    kernel[half] = 0.0
    # the centred part of the full convolution: mode="same" returns the kernel's length
    # when the take is shorter than the window (a few frames, a live session's start)
    ref = np.convolve(z, kernel)[half: half + len(z)]
    resid = np.abs(np.angle(np.exp(1j * raw) * np.conj(ref)))
    return np.where(np.abs(ref) > 1e-9, resid, 0.0)


def rate_limited(theta: np.ndarray, step: float) -> np.ndarray:
    """``theta`` (F,) with consecutive changes clipped to ``step``: the mean of a forward
    and a backward pass (each a running clamp), so neither end is privileged.

    Python loops only over the stretches that follow a too large step, until the clamped
    series has caught up with ``theta`` (elsewhere both passes are ``theta`` itself)."""
    d = np.diff(theta)
    if len(d) == 0 or np.abs(d).max() <= step:
        return theta

    def one_pass(x: np.ndarray) -> np.ndarray:
        out = x.copy()
        caught = 0
        for i in (np.flatnonzero(np.abs(np.diff(x)) > step) + 1).tolist():
            if i < caught:
                continue
            f = i
            while f < len(x):
                gap = x[f] - out[f - 1]
                if abs(gap) <= step:
                    break
                out[f] = out[f - 1] + (step if gap > 0 else -step)
                f += 1
            caught = f
        return out

    return 0.5 * (one_pass(theta) + one_pass(theta[::-1])[::-1])


def _toward(a: np.ndarray, b: np.ndarray, step: float) -> tuple[np.ndarray, bool]:
    """(unit quaternion ``a`` turned toward ``b`` by at most ``step`` radians (slerp),
    whether it reached ``b``)."""
    c = float(a @ b)
    if c < 0.0:
        b, c = -b, -c
    ang = 2.0 * np.arccos(min(c, 1.0))
    if ang <= step:
        return b, True
    t = step / ang
    half = 0.5 * ang
    out = (np.sin((1.0 - t) * half) * a + np.sin(t * half) * b) / np.sin(half)
    return out / np.linalg.norm(out), False


def _limited_pass(q: np.ndarray, step: float, start: np.ndarray) -> np.ndarray:
    """One direction of :func:`limit_rotation_rate`: from each frame in ``start`` (whose
    step from the previous one is too large) the output turns toward the input at
    ``step`` a frame until it has caught up; elsewhere it is the input."""
    out = q.copy()
    F = len(q)
    caught = 0
    for i in start.tolist():
        if i < caught:
            continue
        f = i
        while f < F:
            out[f], reached = _toward(out[f - 1], q[f], step)
            if reached:
                break
            f += 1
        caught = f + 1
    return out


def limit_rotation_rate(q: np.ndarray, step: float) -> tuple[np.ndarray, int]:
    """Rotations (F, 4) (x, y, z, w) that change by at most ``step`` radians a frame, and
    the number of frames changed.

    Where the input turns faster (a sensor glitch that throws a limb or a hand half a
    turn between two frames, more than a body can move), the output is carried toward it
    at ``step`` a frame: the mean (normalized sum) of a forward and a backward pass, so
    the transition is centred on the jump instead of lagging behind it. Frames where the
    input turns slower are returned unchanged. Python loops only over those stretches.
    """
    out, changed = limited_rotations(q, step)
    return out, int(np.count_nonzero(changed))


def limited_rotations(q: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`limit_rotation_rate` with the mask (F,) of the frames it changed."""
    F = len(q)
    if F < 2:
        return q, np.zeros(F, dtype=bool)
    c = np.abs(np.einsum("fi,fi->f", q[1:], q[:-1]))
    bad = np.flatnonzero(c < np.cos(0.5 * step)) + 1  # turn = 2 acos |q_f · q_{f-1}|
    if len(bad) == 0:
        return q, np.zeros(F, dtype=bool)
    q = make_continuous(q)
    fwd = _limited_pass(q, step, bad)
    rev = q[::-1].copy()
    bwd = _limited_pass(rev, step, np.sort(F - bad))[::-1]
    s = np.where((np.einsum("fi,fi->f", fwd, bwd) < 0)[:, None], -bwd, bwd)
    out = fwd + s
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out, np.abs(np.einsum("fi,fi->f", out, q)) < 1.0 - 1e-12
