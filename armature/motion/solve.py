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

from .rig import Rig, flex_direction, primary_child, side_of
from .rotations import (
    apply_t,
    fit_branch,
    limited_rotations,
    mat_mul,
    matrix_to_quat,
    normalize,
    perpendicular_part,
    quat_about,
    quat_mul,
    quat_rotate_inv,
    quat_to_matrix,
    steady_angle,
    swing,
    transported_swing,
    twist_angle,
)

# The next bone's plane sets the twist fully when the bend's sine exceeds FULL_BEND_SINE
# (about 24°), not at all below MIN_BEND_SINE (about 11.5°), and proportionally between;
# what it does not set is interpolated in time from the frames around.
MIN_BEND_SINE = 0.2
FULL_BEND_SINE = 0.4
# The minimal swing from the rest bone is followed where the bone is less than 150° from
# its rest direction (cosine above WELL_DEFINED_COS), bridged beyond 170° (SINGULAR_COS).
WELL_DEFINED_COS = np.cos(np.radians(150.0))
SINGULAR_COS = np.cos(np.radians(170.0))


def _next_bone(rig: Rig, c: int, r: np.ndarray, track: np.ndarray, g: int, rest: np.ndarray):
    """Twist reference from the bone c -> g (rest vector ``rest``)."""
    nxt = normalize(rest)
    perp = nxt - (nxt @ r) * r
    ref = normalize(perp) if np.linalg.norm(perp) > 0.3 else flex_direction(rig.names[c], r)
    return ref, track[:, g] - track[:, c]


def _widest_lr_pair(rig: Rig, ends: list, r: np.ndarray):
    """(perpendicular width, (a, va), (b, vb)) of the Left/Right pair among ``ends``
    (joint, rest vector) farthest apart across the axis ``r``, or None."""
    best = None
    for ia, (a, va) in enumerate(ends):
        for b, vb in ends[ia + 1:]:
            na, nb = rig.names[a], rig.names[b]
            if not (na.startswith("Left") and nb == "Right" + na[4:]
                    or nb.startswith("Left") and na == "Right" + nb[4:]):
                continue
            v = va - vb
            n = float(np.linalg.norm(v - (v @ r) * r))
            if n > 0 and (best is None or n > best[0]):
                best = (n, (a, va), (b, vb))
    return best


def _twist_reference(rig: Rig, j: int, c: int, track: np.ndarray, r: np.ndarray):
    """(rest reference ⊥ r (3,), observed reference (F, 3)) for single-child joint j.

    The child branches: its left/right pair's line when it has one (the shoulder line
    turns the spine, the eyes the head), else its main child's bone (the hand, not the
    thumb, turns the forearm). The child has one child: that next bone. A leaf: None.
    """
    kids = rig.children(c)
    if not kids:
        return None, None
    if len(kids) == 1:
        return _next_bone(rig, c, r, track, kids[0], rig.offsets[kids[0]])
    ends = [e for k in kids for e in rig.ends(k)]
    pair = _widest_lr_pair(rig, ends, r)
    if pair is not None:
        _, (a, va), (b, vb) = pair
        v = va - vb
        return normalize(v - (v @ r) * r), track[:, a] - track[:, b]
    prim = primary_child(rig.names, kids)
    g, rest = ends[0] if prim is None else rig.ends(kids[prim])[0]
    return _next_bone(rig, c, r, track, g, rest)


def _twist(s_m: np.ndarray | None, r: np.ndarray, ref: np.ndarray | None,
           phi: np.ndarray, d_local: np.ndarray, fps: float, smooth: bool) -> np.ndarray:
    """Twist angles (F,) about the rest bone ``r``, applied after the minimal swing ``M``
    (``local = M · twist``), turning ``ref`` toward the observed reference.

    s_m: the observed reference vector in the minimal swing's frame (``Mᵀ Pᵀ s``), None for
    no reference; phi: the twist that makes the minimal swing continuous
    (:func:`transported_swing`). Where the reference is weak (a nearly straight limb,
    whose bend direction is mostly sensor noise) or missing (the child is a leaf), the
    angle is bridged from the frames around and pulled gently toward the minimal swing's
    own (0), except near its singularity (``d_local`` opposite ``r``), where the transported
    frame carries it; :func:`steady_angle` works on angles relative to the transported
    frame (continuous), limits the twist's rate and, with ``smooth``, rejects references
    that jump, so no joint flips.
    """
    cos = d_local @ r
    if s_m is None:  # the minimal swing's twist, bridged across its singularity
        trust = np.clip((cos - SINGULAR_COS) / (WELL_DEFINED_COS - SINGULAR_COS), 0.0, 1.0)
        return steady_angle(phi, trust, fps, smooth=smooth) - phi
    near = np.clip(0.5 * (1.0 + cos), 0.0, 1.0) ** 2  # 0 at the antipode
    n_obs = np.maximum(np.sqrt(np.einsum("fi,fi->f", s_m, s_m)), 1e-12)
    perp = perpendicular_part(s_m, r)
    sine = np.sqrt(np.einsum("fi,fi->f", perp, perp)) / n_obs
    trust = np.clip((sine - MIN_BEND_SINE) / (FULL_BEND_SINE - MIN_BEND_SINE), 0.0, 1.0)
    # angles relative to the transported frame: minimal · twist(a) = transported · twist(a + φ)
    raw = twist_angle(ref, s_m, r) + phi
    return steady_angle(raw, trust, fps, prior=phi, prior_strength=near, smooth=smooth) - phi


def _hand_twist_reference(rig: Rig, j: int, kids: list[int], prim: int, r: np.ndarray,
                          track: np.ndarray):
    """(rest reference ⊥ r, observed (F, 3)) of a wrist from its other child (the thumb)."""
    for k in kids:
        if k == kids[prim]:
            continue
        for e, v in rig.ends(k):
            perp = v - (v @ r) * r
            if np.linalg.norm(perp) > 0.3 * np.linalg.norm(v):
                return normalize(perp), track[:, e] - track[:, j]
    return None, None


def _bone_directions(P: np.ndarray, bone: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Unit bone directions in the parent's frame (Pᵀ d); a zero-length bone keeps the
    previous frame's direction (the rest one before any)."""
    ok = np.linalg.norm(bone, axis=-1) > 1e-9
    d = normalize(apply_t(P, bone))
    if not ok.all():
        idx = np.where(ok, np.arange(len(ok)), -1)
        idx = np.maximum.accumulate(idx)
        d = np.where((idx >= 0)[:, None], d[np.maximum(idx, 0)], r)
    return d


def _single_child(rig: Rig, j: int, c: int, P: np.ndarray, track: np.ndarray, fps: float,
                  smooth: bool, twist_ref=None) -> np.ndarray:
    """Local rotation (F, 4) (x, y, z, w) of joint ``j`` whose bone to ``c`` is
    reproduced exactly (relative to its parent's global rotation ``P``)."""
    r = normalize(rig.offsets[c])
    d_local = _bone_directions(P, track[:, c] - track[:, j], r)
    M, phi = transported_swing(r, d_local)
    if twist_ref is not None:
        ref, s_obs = twist_ref
    elif j in rig.branch_joints:
        ref, s_obs = None, None
    else:
        ref, s_obs = _twist_reference(rig, j, c, track, r)
    s_m = None if ref is None else quat_rotate_inv(M, apply_t(P, s_obs))
    theta = _twist(s_m, r, ref, phi, d_local, fps, smooth)
    return quat_mul(M, quat_about(r, theta))


def solve_rotations(rig: Rig, track: np.ndarray, weight: np.ndarray, fps: float,
                    max_turn_rate: float | None = None, limited: dict | None = None,
                    count: slice = slice(None)) -> np.ndarray:
    """(F, J, 4) local rotations (x, y, z, w) of every rig joint.

    track: (F, J, 3) positions in rig order (metres); weight: (F, J) sample trust.
    max_turn_rate: radians per second; when given (the filtered motion), twists are
    also smoothed in time (:func:`steady_angle` ``smooth``) and no joint's local rotation turns
    faster (:func:`~.rotations.limit_rotation_rate`, applied joint by joint down the tree, so each
    child is solved against its parent as written and still follows its own data);
    ``limited`` (a dict) then receives joint name -> number of frames it changed among
    the frames ``count`` (all by default).
    """
    F, J = track.shape[:2]
    smooth = max_turn_rate is not None
    glob: dict[int, np.ndarray] = {}
    local = np.empty((F, J, 4))
    eye = np.broadcast_to(np.eye(3), (F, 3, 3))
    pending = [len(rig.children(j)) for j in range(J)]
    for j in range(J):
        p = int(rig.parents[j])
        P = glob[p] if p >= 0 else eye
        kids = rig.children(j)
        prim = primary_child(rig.names, kids) if len(kids) >= 2 else None
        q = None  # the local rotation, when solved as a quaternion
        if j in rig.girdles:  # left side exactly, right side opposite; no twist
            c = kids[0] if rig.names[kids[0]].startswith("Left") else kids[1]
            r = normalize(rig.offsets[c])
            d_local = normalize(apply_t(P, track[:, c] - track[:, j]))
            G = mat_mul(P, swing(r, d_local))
        elif prim is not None and side_of(rig.names[kids[prim]])[1] == "Hand" and p >= 0:
            # a wrist: the hand bone exactly, the twist from the thumb (steadied: the
            # Kinect's thumb and hand jump from frame to frame), the thumb's own zero-length
            # joint carries the rest
            c = kids[prim]
            r = normalize(rig.offsets[c])
            q = _single_child(rig, j, c, P, track, fps, smooth,
                              twist_ref=_hand_twist_reference(rig, j, kids, prim, r, track))
        elif len(kids) >= 2:
            ends, first = [], []
            for k in kids:
                first.append(len(ends))
                ends += rig.ends(k)
            idx = [e for e, _ in ends]
            rest = normalize(np.array([v for _, v in ends]))
            obs = normalize(track[:, idx] - track[:, j, None])
            w = np.minimum(weight[:, idx], weight[:, j, None])
            G = fit_branch(rest, obs, w, None if prim is None else first[prim])
        elif len(kids) == 1:
            q = _single_child(rig, j, kids[0], P, track, fps, smooth)
        else:  # a leaf: no rotation of its own
            local[:, j] = (0.0, 0.0, 0.0, 1.0)
            if p >= 0:
                pending[p] -= 1
                if pending[p] == 0:
                    glob.pop(p, None)
            continue
        if q is None:
            local[:, j] = matrix_to_quat(G if p < 0 else mat_mul(P, G, transpose_a=True))
        else:
            local[:, j] = q
        n = 0
        if max_turn_rate is not None:
            local[:, j], changed = limited_rotations(local[:, j], max_turn_rate / fps)
            n = int(np.count_nonzero(changed))
            kept = n if count == slice(None) else int(np.count_nonzero(changed[count]))
            if kept and limited is not None:
                limited[rig.names[j]] = kept
        if kids and (q is not None or n):
            G = quat_to_matrix(local[:, j])
            if p >= 0:
                G = mat_mul(P, G)
        if kids:
            glob[j] = G
        if p >= 0:
            pending[p] -= 1
            if pending[p] == 0:
                glob.pop(p, None)
    return local
