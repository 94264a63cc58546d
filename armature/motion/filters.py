"""The One Euro filter (Casiez, Roussel & Vogel, CHI 2012), defined in time, vectorized.

An adaptive low-pass: the smoothing time shrinks with speed, so slow motion is smoothed
hard (jitter goes) and fast motion lags little. Per joint, for samples ``dt`` seconds
apart:

    v_i    = (x_i - x_{i-1}) / dt                       raw velocity (m/s)
    v̂_i    = lowpass(v, velocity_time)                   smoothed velocity
    τ_i    = time_constant / (1 + |v̂_i| / speed)         smoothing time (s), |·| = 3-D speed
    x̂_i    = lowpass(x, τ_i)

where ``lowpass(x, τ)`` is the first-order low-pass with time constant ``τ``, discretized
*exactly* for samples joined by straight lines (first-order hold,
:func:`_lowpass_coefficients`): a ramp lags by ``τ`` whatever the frame rate, and a take
sampled at 15 or 30 fps is filtered as the same continuous-time filter. The paper's
``α = 1 / (1 + τ / dt)`` approximates it to first order, more coarsely the coarser the
sampling.

The paper's parameters map one to one: ``min_cutoff = 1 / (2π time_constant)`` Hz,
``beta = min_cutoff / speed`` Hz per m/s, ``d_cutoff = 1 / (2π velocity_time)`` Hz.

The speed is the norm of the joint's 3-D velocity, so the three coordinates of a joint
share one smoothing time (the filter does not depend on the axes). As in the authors'
reference code the velocity is taken from the raw samples, which makes the α sequence
known in advance; the time-varying recurrence ``x̂_i = a_i x̂_{i-1} + b_i`` is then
evaluated as a parallel prefix scan of affine maps (log₂ F vectorized steps) instead of
a Python loop over frames.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class OneEuroParams:
    """One Euro parameters, in seconds and metres per second (independent of the frame rate).

    time_constant: s, smoothing time of a still joint (higher = smoother when still).
    speed:         m/s, the speed at which the smoothing time has halved (lower = less
                   lag when moving); at speed ``k · speed`` it is ``time_constant / (1 + k)``.
    velocity_time: s, smoothing time of the velocity estimate.
    max_turn_rate: °/s, a limit on each joint's local rotation speed (applied by the
                   rotation solve, after the position filter).

    Defaults chosen on the real Kinect v1/v2/Azure/MSR/NTU/MSRC-12/KERAAL takes (15 and
    30 fps, and the 30 fps ones decimated to 15): a still joint is smoothed over 0.25 s
    (the paper's min cutoff 0.64 Hz), a hand moving at 1 m/s over 16 ms (beta 9.1 Hz per
    m/s); the mean segment-angle change against the raw recording is 0.7-1.7° on those
    takes (``score_motion.py``), and the same at 15 and 30 fps.
    """

    time_constant: float = 0.25
    speed: float = 0.07
    velocity_time: float = 0.16
    #: degrees per second: the fastest a joint's local rotation may turn in the filtered
    #: motion (45° a frame at 30 fps); a sensor glitch that throws a limb or a hand
    #: further between two frames is carried over a few frames instead
    max_turn_rate: float = 1350.0

    def __post_init__(self) -> None:
        from armature.errors import ArmatureError

        for name in ("time_constant", "speed", "velocity_time", "max_turn_rate"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0 and (np.isfinite(v) or name == "speed")):
                raise ArmatureError(f"One Euro {name} must be a positive number, got {v!r}")

    @classmethod
    def from_cutoffs(cls, min_cutoff: float, beta: float, d_cutoff: float = 1.0) -> OneEuroParams:
        """The parameters from the paper's cutoffs (Hz, Hz per m/s, Hz)."""
        return cls(1.0 / (2.0 * np.pi * min_cutoff), min_cutoff / beta if beta > 0 else np.inf,
                   1.0 / (2.0 * np.pi * d_cutoff))

    def as_dict(self) -> dict:
        return {"name": "one-euro", **asdict(self),
                "min_cutoff_hz": round(1.0 / (2.0 * np.pi * self.time_constant), 4),
                "beta_hz_per_m_s": round(1.0 / (2.0 * np.pi * self.time_constant) / self.speed, 4)
                if np.isfinite(self.speed) else 0.0}


def _lowpass_coefficients(tau: np.ndarray | float, fps: float):
    """(a, b0, b1) of the first-order low-pass with time constant ``tau`` (s), discretized
    exactly for samples ``1 / fps`` apart joined by straight lines (first-order hold):
    ``y_i = a · y_{i-1} + b0 · x_i + b1 · x_{i-1}``, ``a = e^{-h}``, ``h = dt / τ``,
    ``b0 = 1 - (1 - a) / h``, ``b1 = (1 - a) / h - a``. Its lag behind a ramp is ``τ`` and
    its response does not depend on the sampling, unlike the paper's ``α = 1 / (1 + τ/dt)``
    or the zero-order-hold ``α = 1 - e^{-h}`` (half a sample less lag)."""
    h = 1.0 / (np.asarray(tau, dtype=float) * fps)
    a = np.exp(-h)
    g = -np.expm1(-h) / h  # (1 - a) / h, exact for small h
    return a, 1.0 - g, g - a


def _lowpass(x: np.ndarray, a, b0, b1) -> np.ndarray:
    """The recurrence of :func:`_lowpass_coefficients` along axis 0, started on x[0]."""
    b = b0 * x
    b[1:] += b1[1:] * x[:-1] if np.ndim(b1) else b1 * x[:-1]
    b[0] = x[0]
    return affine_scan(a, b)


def affine_scan(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """y with ``y_0 = b_0`` and ``y_i = a_i · y_{i-1} + b_i`` along axis 0.

    ``a`` broadcasts against ``b`` over the trailing axes. Composing affine maps is
    associative, so the scan is whole-array steps (why not scipy.signal.lfilter: ``a``
    varies per sample here, which lfilter's fixed coefficients cannot express, and
    importing scipy.signal alone takes ~0.7 s of a command). Two levels: Hillis–Steele
    doubling inside runs of :data:`_SCAN_RUN` samples (2 passes), the runs' own maps
    scanned the same way, then one pass carrying each run's incoming value in — about
    half the array passes of doubling over the whole length (log2 F). Products of ``a``
    that underflow to 0 only mean the distant past is forgotten.
    """
    A = np.array(np.broadcast_to(a, b.shape[:1] + np.shape(a)[1:]), dtype=float)
    B = np.array(b, dtype=float)
    n = B.shape[0]
    if n == 0:
        return B
    A[0] = 0.0
    if n <= 2 * _SCAN_RUN:
        return _doubling(A, B)
    c = _SCAN_RUN
    m = -(-n // c)
    if m * c != n:  # identity maps (a = 1, b = 0) pad the last run
        A = np.concatenate([A, np.ones((m * c - n,) + A.shape[1:])])
        B = np.concatenate([B, np.zeros((m * c - n,) + B.shape[1:])])
    A = A.reshape((m, c) + A.shape[1:])
    B = B.reshape((m, c) + B.shape[1:])
    k = 1
    while k < c:  # inside each run, as if it started from 0
        B[:, k:] += A[:, k:] * B[:, :-k]
        A[:, k:] *= A[:, :-k].copy()
        k *= 2
    ends = affine_scan(A[:, -1], B[:, -1])  # each run's last value
    B[1:] += A[1:] * ends[:-1, None]
    return B.reshape((m * c,) + B.shape[2:])[:n]


#: Samples per run of :func:`affine_scan`'s first level.
_SCAN_RUN = 4


def _doubling(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    k = 1
    n = B.shape[0]
    while k < n:
        B[k:] += A[k:] * B[:-k]
        A[k:] *= A[:-k].copy()
        k *= 2
    return B


# Joint-frames filtered per pass: the scans need ~6 temporaries of the block's size, so
# an hour at 30 fps (25 joints, 65 MB per array) is filtered a few joints at a time.
_JOINT_FRAMES_PER_PASS = 1 << 17


def one_euro(x: np.ndarray, fps: float, params: OneEuroParams = OneEuroParams()) -> np.ndarray:
    """Filter positions ``x`` (F, J, 3) sampled at ``fps``; returns a new (F, J, 3) array.

    Joints are filtered independently (each by its own speed), a block of joints per pass
    to bound the memory of the scans; the values do not depend on the block size.
    """
    x = np.asarray(x, dtype=float)
    if x.shape[0] < 2:
        return x.copy()
    if x.ndim < 3:
        return _one_euro_block(x, fps, params)
    step = max(1, _JOINT_FRAMES_PER_PASS // x.shape[0])
    if step >= x.shape[1]:
        return _one_euro_block(x, fps, params)
    out = np.empty_like(x)
    for s in range(0, x.shape[1], step):
        out[:, s : s + step] = _one_euro_block(x[:, s : s + step], fps, params)
    return out


def _one_euro_block(x: np.ndarray, fps: float, params: OneEuroParams) -> np.ndarray:
    # The velocity of straight lines between samples is constant over each interval: a
    # piecewise-constant signal, whose exact low-pass step is the zero-order-hold one.
    ad = float(np.exp(-1.0 / (params.velocity_time * fps)))
    vel = np.zeros_like(x)
    vel[1:] = np.diff(x, axis=0) * fps
    vel_hat = affine_scan(np.full(len(x), ad)[:, None, None], (1.0 - ad) * vel)
    speed = np.sqrt(np.einsum("...i,...i->...", vel_hat, vel_hat))
    tau = params.time_constant / (1.0 + speed / params.speed)
    a, b0, b1 = (c[..., None] for c in _lowpass_coefficients(tau, fps))  # (F, J, 1)
    return _lowpass(x, a, b0, b1)


class OneEuroStream:
    """:func:`one_euro` a block of frames at a time, carrying the filter's state (the
    last raw sample, its smoothed velocity and the last output) from block to block.

    The recurrences are those of the whole-take filter, so the values agree with it to
    rounding (the parallel scan adds in another order: a few units in the last place).
    """

    def __init__(self, fps: float, params: OneEuroParams = OneEuroParams()):
        self.fps, self.params = float(fps), params
        self.ad = float(np.exp(-1.0 / (params.velocity_time * fps)))
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    #: frames per scan: fewer calls, while 1,024 frames of 32 joints (0.8 MB an array)
    #: stay in the CPU's caches (18,000 frames of 32 joints: 512 -> 1,024 and the
    #: two-level scan, 0.13 -> 0.09 s)
    frames_per_scan = 1024

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The filtered (B, J, 3) block that follows the previous one."""
        x = np.asarray(x, dtype=float)
        if len(x) > self.frames_per_scan:
            return np.concatenate([self(x[s:s + self.frames_per_scan])
                                   for s in range(0, len(x), self.frames_per_scan)])
        if len(x) == 0:
            return x.copy()
        step = max(1, _JOINT_FRAMES_PER_PASS // len(x))
        out = np.empty_like(x)
        last = self._last
        new = [np.empty_like(x[0]) for _ in range(3)]
        for s in range(0, x.shape[1], step):
            js = slice(s, s + step)
            prev = None if last is None else tuple(v[js] for v in last)
            out[:, js], (new[0][js], new[1][js], new[2][js]) = self._block(x[:, js], prev)
        self._last = tuple(new)
        return out

    def _block(self, x: np.ndarray, prev: tuple | None):
        """:func:`_one_euro_block` of ``x`` (B, j, 3) continuing from ``prev`` (the last
        raw sample, smoothed velocity and output), and the state after it."""
        fps, params, ad = self.fps, self.params, self.ad
        vel = np.zeros_like(x)
        vel[1:] = np.diff(x, axis=0) * fps
        b = (1.0 - ad) * vel
        if prev is not None:
            x_prev, v_prev, y_prev = prev
            vel[0] = (x[0] - x_prev) * fps
            b[0] = ad * v_prev + (1.0 - ad) * vel[0]
        vel_hat = affine_scan(np.full(len(x), ad)[:, None, None], b)
        speed = np.sqrt(np.einsum("...i,...i->...", vel_hat, vel_hat))
        tau = params.time_constant / (1.0 + speed / params.speed)
        a, b0, b1 = (c[..., None] for c in _lowpass_coefficients(tau, fps))
        bb = b0 * x
        bb[1:] += b1[1:] * x[:-1]
        if prev is None:
            bb[0] = x[0]
        else:  # the whole take's y_f = a_f y_{f-1} + (b0_f x_f + b1_f x_{f-1}), at f = 0
            bb[0] = a[0] * y_prev + (bb[0] + b1[0] * x_prev)
        y = affine_scan(a, bb)
        return y, (x[-1].copy(), vel_hat[-1].copy(), y[-1].copy())
