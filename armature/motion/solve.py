"""Per-frame local joint rotations that map the rest bones onto the observed ones.

For a joint with two or more children the global rotation is the weighted least-squares
(Kabsch) fit of its rest child directions to the observed ones. For a joint with one
child it is the minimal swing of the rest bone onto the observed bone (relative to the
parent, so the bone direction is reproduced exactly) followed by a twist about the bone
taken from the next bone's plane: the upper arm's twist from the elbow bend, the thigh's
from the knee bend, the spine's from the shoulder line. When that plane is undefined
(straight limb) the twist is interpolated in time from the frames around it, unwrapped,
so it never flips. Leaves get no rotation.
"""

from __future__ import annotations

import numpy as np

from .rig import Rig, flex_direction, primary_child
from .rotations import (
    axis_angle,
    fill_unreliable_angles,
    fit_branch,
    matrix_to_quat,
    normalize,
    perpendicular_part,
    swing,
    twist_angle,
)

# A bend is trusted for the twist when the next bone leaves the bone's line by more than
# this (sine of the bend angle, about 11°).
MIN_BEND_SINE = 0.2


def _twist_reference(rig: Rig, j: int, c: int, track: np.ndarray, r: np.ndarray):
    """(rest reference ⊥ r (3,), observed reference (F, 3)) for single-child joint j."""
    kids = rig.children(c)
    if len(kids) >= 2:  # the child branches: use its widest pair (shoulder/hip line)
        ends = [e for k in kids for e in rig.ends(k)]
        best, pair = -1.0, (ends[0], ends[1])
        for ia, ea in enumerate(ends):
            for eb in ends[ia + 1:]:
                v = ea[1] - eb[1]
                n = np.linalg.norm(v - (v @ r) * r)
                if n > best:
                    best, pair = n, (ea, eb)
        (a, va), (b, vb) = pair
        v = va - vb
        return normalize(v - (v @ r) * r), track[:, a] - track[:, b]
    if not kids:  # the child is a leaf: nothing tells the twist
        return None, None
    g = kids[0]
    nxt = normalize(rig.offsets[g])
    perp = nxt - (nxt @ r) * r
    if np.linalg.norm(perp) > 0.3:
        ref = normalize(perp)
    else:
        ref = flex_direction(rig.names[c], r)
    return ref, track[:, g] - track[:, c]


def _twist(G0: np.ndarray, r: np.ndarray, ref: np.ndarray, s_obs: np.ndarray,
           t: np.ndarray) -> np.ndarray:
    """Twist angles (F,) about the rest bone ``r`` turning ``ref`` toward ``s_obs``."""
    s_local = np.einsum("fji,fj->fi", G0, s_obs)  # (P S)ᵀ s
    n_obs = np.linalg.norm(s_obs, axis=-1)
    n_perp = np.linalg.norm(perpendicular_part(s_local, r), axis=-1)
    reliable = n_perp > MIN_BEND_SINE * np.maximum(n_obs, 1e-12)
    return fill_unreliable_angles(twist_angle(ref, s_local, r), reliable, t)


def solve_rotations(rig: Rig, track: np.ndarray, weight: np.ndarray, fps: float) -> np.ndarray:
    """(F, J, 4) local rotations (x, y, z, w) of every rig joint.

    track: (F, J, 3) positions in rig order (metres); weight: (F, J) sample trust.
    """
    F, J = track.shape[:2]
    t = np.arange(F) / fps
    glob: dict[int, np.ndarray] = {}
    local = np.empty((F, J, 4))
    eye = np.broadcast_to(np.eye(3), (F, 3, 3))
    pending = [len(rig.children(j)) for j in range(J)]
    for j in range(J):
        p = int(rig.parents[j])
        P = glob[p] if p >= 0 else eye
        kids = rig.children(j)
        if j in rig.girdles:  # left side exactly, right side opposite; no twist
            c = kids[0] if rig.names[kids[0]].startswith("Left") else kids[1]
            r = normalize(rig.offsets[c])
            d_local = normalize(np.einsum("fji,fj->fi", P, track[:, c] - track[:, j]))
            G = P @ swing(r, d_local)
        elif len(kids) >= 2:
            ends, first = [], []
            for k in kids:
                first.append(len(ends))
                ends += rig.ends(k)
            idx = [e for e, _ in ends]
            rest = normalize(np.array([v for _, v in ends]))
            obs = normalize(track[:, idx] - track[:, j, None])
            w = np.minimum(weight[:, idx], weight[:, j, None])
            prim = primary_child(rig.names, kids)
            G = fit_branch(rest, obs, w, None if prim is None else first[prim])
        elif len(kids) == 1:
            c = kids[0]
            r = normalize(rig.offsets[c])
            bone = track[:, c] - track[:, j]
            ok = np.linalg.norm(bone, axis=-1) > 1e-9
            d_local = np.einsum("fji,fj->fi", P, bone)  # Pᵀ d
            d_local = np.where(ok[:, None], normalize(d_local), r)
            S = swing(r, d_local)
            G0 = P @ S
            ref, s_obs = (None, None) if j in rig.branch_joints else \
                _twist_reference(rig, j, c, track, r)
            if ref is None:
                G = G0
            else:
                G = G0 @ axis_angle(r, _twist(G0, r, ref, s_obs, t))
        else:
            G = P
        local_R = G if p < 0 else np.einsum("fji,fjk->fik", P, G)  # Pᵀ G
        local[:, j] = matrix_to_quat(local_R)
        if kids:
            glob[j] = G
        if p >= 0:
            pending[p] -= 1
            if pending[p] == 0:
                glob.pop(p, None)
    return local
