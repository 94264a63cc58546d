"""From distances to weights: each vertex belongs to its nearest joint, blended only with
that joint's neighbours in the skeleton, across the joint between them.

For a vertex whose nearest joint is ``i`` (distance ``d_i``) and a joint ``j`` next to it in
the skeleton (its parent or a child; ``c`` the child of the two, the joint where their
bones meet), ``x = sqrt(d_j² − d_i²)`` is how far the vertex lies past the boundary between
the two regions (for a straight limb exactly its distance from the plane through the joint
bisecting the bones); its weight for ``j`` against 1 for ``i`` is

    φ(x / (BLEND · R_c)),   φ(s) = 1 − 3s² + 2s³ for s < 1, else 0

(50/50 on the boundary, smooth, nothing beyond the blend), with ``R_c`` the thickness of the
body at the joint (the distance from the joint to the solid's surface): a wide blend where
the body is thick (hips, shoulders), a narrow one at a wrist or where the neck meets a big
head. Joints that are not neighbours never blend — no weight from a leg on the other leg,
from an arm on the torso beyond the shoulder.

Measured on the development characters (``score_skin.py``): a blend of one joint radius
(BLEND = 1) against 0.5 / 0.7 / 1.3 / 1.5 / 2: 0.74 / 0.74 / — / 0.77 / 0.82 % with
straight-line-distance pieces; the choice barely matters within 0.7-1.3. A blend width
proportional to the vertex's own distance from its bone (not the joint's) put a big head's
face on the neck (head region 1.06 % against 0.30 % rigid on CesiumMan); smoothing the
weights over the surface afterwards (2-8 rounds) cost 0.03-0.1 %.
"""

from __future__ import annotations

import numpy as np

#: Half-width of the blend across a joint, in units of the body's thickness there.
BLEND = 1.0


def joint_blend(D: np.ndarray, parents, radius: np.ndarray, blend: float | None = None
                ) -> np.ndarray:
    """Dense (V, J) normalized weights from (V, J) distances ``D`` (inf: unreachable),
    ``parents`` (J,) and (J,) ``radius`` (the body's thickness at each joint); ``blend``
    defaults to :data:`BLEND`."""
    blend = BLEND if blend is None else float(blend)
    D = np.where(np.isfinite(D), D, np.inf)
    n, J = D.shape
    nearest = np.argmin(np.where(np.isfinite(D), D, np.finfo(float).max), axis=1)
    W = np.zeros((n, J))
    W[np.arange(n), nearest] = 1.0
    d_near = D[np.arange(n), nearest]
    parents = np.asarray(parents)
    for c in range(J):
        p = int(parents[c])
        if p < 0:
            continue
        width = max(blend * float(radius[c]), 1e-300)
        for i, j in ((c, p), (p, c)):
            sel = np.flatnonzero(nearest == i)
            if not len(sel):
                continue
            dj = D[sel, j]
            ok = np.isfinite(dj)
            sel, dj = sel[ok], dj[ok]
            x = np.sqrt(np.maximum(dj * dj - d_near[sel] ** 2, 0.0))
            s = x / width
            W[sel, j] = np.where(s < 1.0, 1.0 - 3.0 * s * s + 2.0 * s ** 3, 0.0)
    return W / W.sum(axis=1, keepdims=True)
