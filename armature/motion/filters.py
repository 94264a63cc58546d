"""The One Euro filter (Casiez, Roussel & Vogel, CHI 2012), vectorized over time.

An adaptive low-pass: the cutoff rises with speed, so slow motion is smoothed hard
(jitter goes) and fast motion lags little. Per joint, per frame ``i`` at rate ``fps``:

    dx_i   = (x_i - x_{i-1}) · fps                      raw velocity (m/s)
    dx̂_i   = lowpass(dx, d_cutoff)                       smoothed velocity
    fc_i   = min_cutoff + beta · |dx̂_i|                  cutoff (Hz), |·| = 3-D speed
    α(fc)  = 1 / (1 + fps / (2π fc))
    x̂_i    = α(fc_i) · x_i + (1 - α(fc_i)) · x̂_{i-1}

The speed is the norm of the joint's 3-D velocity, so the three coordinates of a joint
share one cutoff (the filter does not depend on the axes). As in the authors' reference
code the velocity is taken from the raw samples, which makes the cutoff sequence known
in advance; the time-varying recurrence ``x̂_i = a_i x̂_{i-1} + b_i`` is then evaluated as
a parallel prefix scan of affine maps (log₂ F vectorized steps) instead of a Python loop
over frames.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class OneEuroParams:
    """One Euro parameters for joint positions in metres.

    min_cutoff: Hz, cutoff at rest (lower = smoother when still).
    beta:       Hz per (m/s), how fast the cutoff rises with speed (higher = less lag).
    d_cutoff:   Hz, cutoff of the velocity estimate.

    The defaults were chosen on real Kinect v1/v2/Azure/MSR takes: still poses are
    smoothed below 0.5 Hz while a hand moving at 1 m/s passes at about 5.5 Hz; the
    mean segment-angle change against the raw recording stays under 2.5°
    (``score_motion.py``), against under 3.7° for min_cutoff 1 / beta 1.
    """

    min_cutoff: float = 0.5
    beta: float = 5.0
    d_cutoff: float = 1.0

    def as_dict(self) -> dict:
        return {"name": "one-euro", **asdict(self)}


def _alpha(cutoff: np.ndarray | float, fps: float) -> np.ndarray:
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff, dtype=float))
    return 1.0 / (1.0 + tau * fps)


def affine_scan(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """y with ``y_0 = b_0`` and ``y_i = a_i · y_{i-1} + b_i`` along axis 0.

    ``a`` broadcasts against ``b`` over the trailing axes. Hillis–Steele doubling:
    composing affine maps is associative, so ``ceil(log2 F)`` whole-array steps suffice.
    Products of ``a`` that underflow to 0 only mean the distant past is forgotten.
    """
    A = np.array(np.broadcast_to(a, b.shape[:1] + np.shape(a)[1:]), dtype=float)
    B = np.array(b, dtype=float)
    A[0] = 0.0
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
    ad = float(_alpha(params.d_cutoff, fps))
    vel = np.zeros_like(x)
    vel[1:] = np.diff(x, axis=0) * fps
    vel_hat = affine_scan(np.full(len(x), 1.0 - ad)[:, None, None], ad * vel)
    cutoff = params.min_cutoff + params.beta * np.linalg.norm(vel_hat, axis=-1)
    a = _alpha(cutoff, fps)[..., None]  # (F, J, 1)
    b = a * x
    b[0] = x[0]  # the filter starts on the first sample
    return affine_scan(1.0 - a, b)
