"""The One Euro filter one frame at a time (causal: a frame's output uses no later frame).

The same recurrences as :func:`armature.motion.filters.one_euro` (whose parallel scan
also reads only the past), so a live stream filtered here gives the values the offline
converter gives on the same uniformly timed take; ``tests/test_live_core.py`` checks it.
Frames the sensor dropped (a gap of k grid steps) are bridged as the offline grid does:
the k - 1 missing samples are interpolated linearly between the last frame and this one
and filtered in turn.
"""

from __future__ import annotations

import math

import numpy as np

from armature.motion.filters import OneEuroParams, _lowpass_coefficients


class OnlineOneEuro:
    """Filter state for (J, 3) positions sampled on a grid of ``fps`` frames per second."""

    def __init__(self, fps: float, params: OneEuroParams | None = None):
        self.fps = float(fps)
        self.params = params or OneEuroParams()
        # the velocity's low-pass: zero-order hold, as offline (_one_euro_block)
        self.ad = math.exp(-1.0 / (self.params.velocity_time * self.fps))
        self.x_prev: np.ndarray | None = None
        self.x_hat: np.ndarray | None = None
        self.v_hat: np.ndarray | None = None

    def _step(self, x: np.ndarray) -> np.ndarray:
        if self.x_hat is None:
            self.x_prev, self.x_hat, self.v_hat = x.copy(), x.copy(), np.zeros_like(x)
            return self.x_hat
        vel = (x - self.x_prev) * self.fps
        self.v_hat = self.ad * self.v_hat + (1.0 - self.ad) * vel
        speed = np.linalg.norm(self.v_hat, axis=-1)
        tau = self.params.time_constant / (1.0 + speed / self.params.speed)
        a, b0, b1 = (c[..., None] for c in _lowpass_coefficients(tau, self.fps))
        self.x_hat = a * self.x_hat + b0 * x + b1 * self.x_prev
        self.x_prev = x.copy()
        return self.x_hat

    def __call__(self, x: np.ndarray, steps: int = 1) -> np.ndarray:
        """Filtered ``x`` (J, 3), ``steps`` grid frames after the previous call."""
        x = np.asarray(x, dtype=float)
        if self.x_prev is not None and steps > 1:
            for k in range(1, steps):
                w = k / steps
                self._step((1.0 - w) * self.x_prev + w * x)
        return self._step(x).copy()


class Passthrough:
    """``filter=none``: the positions as they are."""

    def __call__(self, x: np.ndarray, steps: int = 1) -> np.ndarray:
        return np.array(x, dtype=float)
