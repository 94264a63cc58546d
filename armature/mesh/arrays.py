"""Small integer-array helpers.

Why not ``np.unique``: with numpy 2.4 a plain ``np.unique`` of 600k int64 keys took
1.6 s here (its hash-based path), a sort-based one 0.02 s.
"""

from __future__ import annotations

import numpy as np


def unique_ints(x: np.ndarray) -> np.ndarray:
    """Sorted distinct values of an integer array (sort + mask)."""
    s = np.sort(np.asarray(x).reshape(-1))
    if len(s) == 0:
        return s
    keep = np.empty(len(s), dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def used_vertices(faces: np.ndarray, n: int | None = None) -> np.ndarray:
    """Sorted indices of the vertices that some face uses."""
    f = np.asarray(faces).reshape(-1)
    if len(f) == 0:
        return f.astype(np.int64)
    return np.flatnonzero(np.bincount(f, minlength=n or 0) > 0)
