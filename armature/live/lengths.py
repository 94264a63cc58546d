"""Bone lengths estimated as frames arrive: a weighted median per bone, from histograms.

The offline converter fixes each bone at the weighted median of its lengths over the take
(weight 1 when both ends are tracked, 0.2 with an inferred end; :func:`armature.motion.rig.
bone_lengths`). Live, each bone keeps a histogram of its lengths (bins of ``resolution``
metres up to ``max_length``), so the same estimate is available after every frame at a
fixed cost and memory, whatever the take's length; it agrees with the exact one to half a
bin.
"""

from __future__ import annotations

import numpy as np


class RunningBoneLengths:
    """Running weighted-median length of the bones (child, parent) of a hierarchy."""

    def __init__(self, parents: np.ndarray, resolution: float = 0.001, max_length: float = 2.5):
        self.parents = np.asarray(parents)
        self.child = np.flatnonzero(self.parents >= 0)
        self.parent = self.parents[self.child]
        self.res = float(resolution)
        self.bins = int(np.ceil(max_length / resolution)) + 1
        self.hist = np.zeros((len(self.child), self.bins))
        self.rows = np.arange(len(self.child))
        self.row_of = {int(c): i for i, c in enumerate(self.child)}

    def add(self, pos: np.ndarray, conf: np.ndarray) -> None:
        """One frame: positions (J, 3) metres, confidence levels (J,)."""
        ca, cb = conf[self.child], conf[self.parent]
        ok = (ca > 0) & (cb > 0)
        if not ok.any():
            return
        d = np.linalg.norm(pos[self.child[ok]] - pos[self.parent[ok]], axis=-1)
        w = np.where((ca[ok] == 2) & (cb[ok] == 2), 1.0, 0.2)
        b = np.clip(np.rint(d / self.res).astype(np.int64), 0, self.bins - 1)
        self.hist[self.rows[ok], b] += w

    def lengths(self, joints=None) -> np.ndarray:
        """(J,) current estimate in metres of the bone ending at each joint (0 for the root
        and for bones not seen yet); with ``joints``, only those are computed (others 0)."""
        out = np.zeros(len(self.parents))
        rows = (np.arange(len(self.child)) if joints is None else
                np.array([self.row_of[j] for j in joints if j in self.row_of], dtype=np.int64))
        if len(rows) == 0:
            return out
        c = np.cumsum(self.hist[rows], axis=1)
        total = c[:, -1]
        seen = total > 0
        idx = np.argmax(c >= 0.5 * total[:, None], axis=1)
        out[self.child[rows][seen]] = idx[seen] * self.res
        return out
