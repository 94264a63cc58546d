"""Rest-pose alignment: global rotations of the target joints, frame by frame.

Every target bone is made to point where the matching part of the source points, in the
target's world (source world directions are carried over by one fixed rotation ``A``,
see :mod:`armature.retarget.axes`):

- a target joint on a chain between two mapped joints (``LeftShoulder → LeftElbow``, or
  an unmapped ``Spine`` between ``Hips`` and ``Chest``) aims its bone along the source
  chain between the same two mapped joints, sampled at the same fraction of the chain's
  length. Intermediate source joints the target lacks (CMU ``Spine1``, ``Neck1``,
  ``LHipJoint``) are thereby folded into the chain, and zero-length source bones never
  define a direction (a chain of zero length borrows the direction of the next one);
- a joint where the body branches (hips, chest) matches its left→right line (thighs,
  shoulders) exactly and turns about it to fit the spine/neck direction and its branches
  best (weighted); without such a line, the weighted best rotation (Kabsch);
- after that the lower spine is turned so that the whole hips → neck line leans exactly
  like the source's (:func:`straighten_torso`);
- a mapped joint with nothing mapped below it (head, wrist, ankle) copies the source
  joint's rotation, corrected by the rest-pose difference of the bones below them;
- an unmapped joint with nothing mapped below it keeps its rest pose relative to its parent.

Twist is carried over: the first guess of each rotation is the source joint's global
rotation conjugated into the target world and corrected by the rest-pose difference
(``A · Q_src · Aᵀ · C``); only the swing needed to aim the bone exactly is added on top.

All rotations here are (…, 3, 3) matrices acting on column vectors; positions are in each
skeleton's own units (directions only are compared).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armature.bvh.model import Skeleton

from .names import TORSO_ROLES
from .rotations import kabsch, min_rotation, normalize

# Point on a source chain: (joint i, joint k, w) → (1 - w) P[i] + w P[k].
SourcePoint = tuple[int, int, float]

W_AXIAL, W_LIMB, W_LATERAL = 1.0, 0.25, 1.5


@dataclass
class KeyVector:
    """One target rest vector (between two target joints) and the source points whose
    difference it must follow."""

    target: np.ndarray  # (3,) rest vector, target units
    src_from: SourcePoint
    src_to: SourcePoint
    weight: float = 1.0
    bone: tuple[int, int] | None = None  # (target joint, target child) when it is a bone
    lateral: bool = False  # a left→right line: matched exactly, the others best-effort


@dataclass
class JointPlan:
    kind: str  # "free" | "leaf" | "chain" | "branch"
    driver: int = -1  # source joint whose twist is carried over
    keys: list[KeyVector] = field(default_factory=list)
    leaf: tuple[np.ndarray, np.ndarray] | None = None  # (target dir, source dir) at rest
    correction: np.ndarray = field(default_factory=lambda: np.eye(3))


def _children(parents: np.ndarray) -> list[list[int]]:
    ch: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents.tolist()):
        if p >= 0:
            ch[p].append(j)
    return ch


def _frontier(j: int, children: list[list[int]], mapping: dict[int, int]) -> list[int]:
    """Mapped descendants of j with no mapped joint between j and them."""
    out, stack = [], list(children[j])
    while stack:
        c = stack.pop()
        if c in mapping:
            out.append(c)
        else:
            stack.extend(children[c])
    return sorted(out)


def _path_down(parents: np.ndarray, top: int, bottom: int) -> list[int]:
    """Joints from ``top`` down to ``bottom`` (inclusive); [top, bottom] if not related."""
    path = [bottom]
    p = bottom
    while p != top:
        p = int(parents[p])
        if p < 0:
            return [top, bottom] if top != bottom else [top]
        path.append(p)
    return path[::-1]


def _arc_points(rest: np.ndarray, chain: list[int], fractions: np.ndarray) -> list[SourcePoint]:
    """Points at the given fractions of a chain's rest length (zero-length bones skipped)."""
    seg = np.linalg.norm(np.diff(rest[chain], axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]
    out = []
    for f in fractions:
        if len(chain) == 1:
            out.append((chain[0], chain[0], 0.0))
            continue
        s = float(np.clip(f, 0.0, 1.0)) * total
        m = int(np.searchsorted(cum, s, side="right") - 1)
        m = min(max(m, 0), len(seg) - 1)
        while m < len(seg) - 1 and seg[m] <= 0 and cum[m + 1] <= s:
            m += 1
        w = 0.0 if seg[m] <= 0 else (s - cum[m]) / seg[m]
        out.append((chain[m], chain[m + 1], float(np.clip(w, 0.0, 1.0))))
    return out


def _point(pos: np.ndarray, p: SourcePoint) -> np.ndarray:
    i, k, w = p
    if w == 0.0:
        return pos[..., i, :]
    return (1.0 - w) * pos[..., i, :] + w * pos[..., k, :]


def _leaf_direction(skel: Skeleton, rest: np.ndarray, children: list[list[int]], j: int,
                    tol: float) -> np.ndarray | None:
    """Rest direction of what hangs below joint j: its End Site, else the mean of its
    subtree's joints; None when that is (near) zero."""
    if j in skel.end_sites and np.linalg.norm(skel.end_sites[j]) > tol:
        return normalize(skel.end_sites[j])
    sub, stack = [], list(children[j])
    while stack:
        c = stack.pop()
        sub.append(rest[c])
        if c in skel.end_sites:
            sub.append(rest[c] + skel.end_sites[c])
        stack.extend(children[c])
    if not sub:
        return None
    d = np.mean(sub, axis=0) - rest[j]
    return normalize(d) if np.linalg.norm(d) > tol else None


def build_plan(target: Skeleton, rest_t: np.ndarray, source: Skeleton, rest_s: np.ndarray,
               mapping: dict[int, int], target_roles: dict[str, int], A: np.ndarray
               ) -> list[JointPlan]:
    """Per target joint, how its global rotation is found (see the module docstring).

    rest_t: (Jt, 3) target rest positions; rest_s: (Js, 3) source rest positions (rotations
    zero, the motion's first-frame translations); A: source world → target world.
    """
    ch_t, ch_s = _children(target.parents), _children(source.parents)
    size_s = max(float(np.ptp(rest_s, axis=0).max()), 1e-12)
    tol_s = 1e-4 * size_s
    tol_t = 1e-4 * max(float(np.ptp(rest_t, axis=0).max()), 1e-12)
    role_of = {j: r for r, j in target_roles.items()}
    plans: list[JointPlan] = []

    def anchor_above(j):
        a = j
        while a >= 0 and a not in mapping:
            a = int(target.parents[a])
        return a if a >= 0 else None

    def src_vec(p, q):
        return _point(rest_s, q) - _point(rest_s, p)

    def continuation(k):
        """(from, to) source points along the bone after mapped joint k, or None."""
        fk = _frontier(k, ch_t, mapping)
        if len(fk) != 1:
            return None
        p, q = (mapping[k], mapping[k], 0.0), (mapping[fk[0]], mapping[fk[0]], 0.0)
        return (p, q) if np.linalg.norm(src_vec(p, q)) > tol_s else None

    for j in range(target.num_joints):
        a = anchor_above(j)
        front = _frontier(j, ch_t, mapping)
        if a is None:
            plans.append(JointPlan("free"))
            continue
        if not front:
            if j in mapping:
                plan = JointPlan("leaf", driver=mapping[j])
                dt = _leaf_direction(target, rest_t, ch_t, j, tol_t)
                ds = _leaf_direction(source, rest_s, ch_s, mapping[j], tol_s)
                if dt is not None and ds is not None:
                    plan.leaf = (dt, A @ ds)
                plans.append(plan)
            else:
                plans.append(JointPlan("free"))
            continue
        if len(front) == 1:
            k = front[0]
            path_t = _path_down(target.parents, a, k)
            i = path_t.index(j)
            seg_t = np.linalg.norm(np.diff(rest_t[path_t], axis=0), axis=1)
            cum_t = np.concatenate([[0.0], np.cumsum(seg_t)])
            frac = cum_t / cum_t[-1] if cum_t[-1] > tol_t else np.linspace(0, 1, len(path_t))
            sa, sk = mapping[a], mapping[k]
            chain_s = _path_down(source.parents, sa, sk) if sa != sk else [sa]
            pts = _arc_points(rest_s, chain_s, frac[[i, i + 1]])
            vt = rest_t[path_t[i + 1]] - rest_t[j]
            if np.linalg.norm(vt) <= tol_t:  # zero-length target bone: nothing to aim
                plans.append(JointPlan("leaf", driver=mapping[j] if j in mapping else pts[0][0]))
                continue
            if np.linalg.norm(src_vec(pts[0], pts[1])) <= tol_s:
                cont = continuation(k)
                if cont is None:
                    plans.append(JointPlan("leaf", driver=mapping[a]))
                    continue
                pts = list(cont)
            driver = mapping[j] if j in mapping else pts[0][0]
            plans.append(JointPlan("chain", driver=driver, keys=[
                KeyVector(vt, pts[0], pts[1], 1.0, (j, path_t[i + 1]))]))
            continue
        # branching joint
        here = (mapping[a], mapping[a], 0.0)
        keys = []
        for m in front:
            vt = rest_t[m] - rest_t[j]
            role = role_of.get(m)
            axial = role is None or role in TORSO_ROLES
            p, q = here, (mapping[m], mapping[m], 0.0)
            if np.linalg.norm(src_vec(p, q)) <= tol_s:
                cont = continuation(m) if axial else None
                if cont is None:
                    continue
                p, q = cont
            if np.linalg.norm(vt) > tol_t:
                keys.append(KeyVector(vt, p, q, W_AXIAL if axial else W_LIMB))
        for m1 in front:
            r1 = role_of.get(m1, "")
            if not r1.startswith("Left"):
                continue
            m2 = target_roles.get("Right" + r1[4:])
            if m2 in front:
                vt = rest_t[m2] - rest_t[m1]
                p, q = (mapping[m1], mapping[m1], 0.0), (mapping[m2], mapping[m2], 0.0)
                if np.linalg.norm(vt) > tol_t and np.linalg.norm(src_vec(p, q)) > tol_s:
                    keys.append(KeyVector(vt, p, q, W_LATERAL, lateral=True))
        plans.append(JointPlan("branch", driver=mapping[a], keys=keys))

    # rest-pose corrections C: target rest vectors -> A · source rest vectors
    for j, plan in enumerate(plans):
        if plan.kind == "leaf":
            if plan.leaf is not None:
                plan.correction = min_rotation(plan.leaf[0], plan.leaf[1])
            else:  # nothing below to compare: keep the parent's rest relation
                p = int(target.parents[j])
                plan.correction = plans[p].correction if p >= 0 else A.copy()
        elif plan.keys:
            plan.correction = _best_rotation(
                [normalize(k.target) for k in plan.keys],
                [normalize(A @ src_vec(k.src_from, k.src_to)) for k in plan.keys],
                [k.weight for k in plan.keys], _primary(plan.keys))
    return plans


def _primary(keys: list[KeyVector]) -> int | None:
    for i, k in enumerate(keys):
        if k.lateral:
            return i
    return None


def _axis_angle(n: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations by ``theta`` (radians) about unit axes ``n``."""
    c, s = np.cos(theta)[..., None, None], np.sin(theta)[..., None, None]
    k = np.zeros(n.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -n[..., 2], n[..., 1], -n[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = n[..., 2], -n[..., 1], n[..., 0]
    return c * np.eye(3) + s * k + (1 - c) * (n[..., :, None] * n[..., None, :])


def _best_rotation(a: list[np.ndarray], b: list[np.ndarray], w: list[float],
                   primary: int | None = None) -> np.ndarray:
    """Rotation taking unit vectors a_k onto b_k, batched over leading axes.

    With ``primary`` (the index of a left→right line), that pair is matched exactly (the
    scored, most visible line of hips and shoulders) and the rotation about it is the
    weighted best fit of the other pairs; else a single pair gives the minimal rotation
    and several the weighted Kabsch rotation."""
    a0, b0 = np.broadcast_arrays(a[0], b[0])
    if len(a) == 1:
        return min_rotation(a0, b0)
    if primary is not None:
        ap, n = np.broadcast_arrays(a[primary], b[primary])
        r1 = min_rotation(ap, n)
        num = np.zeros(n.shape[:-1])
        den = np.zeros(n.shape[:-1])
        for i, (ak, bk, wk) in enumerate(zip(a, b, w, strict=True)):
            if i == primary:
                continue
            c = np.einsum("...ij,...j->...i", r1, ak)
            c = c - (c * n).sum(-1, keepdims=True) * n
            d = bk - (bk * n).sum(-1, keepdims=True) * n
            num += wk * (np.cross(c, d) * n).sum(-1)
            den += wk * (c * d).sum(-1)
        return _axis_angle(n, np.arctan2(num, den)) @ r1
    h = sum(wk * np.einsum("...i,...j->...ij", bk, ak) for ak, bk, wk in zip(a, b, w, strict=True))
    r, sv = kabsch(h)
    # fall back to the minimal rotation of the heaviest pair where the set is degenerate
    # (all vectors parallel: the rotation about them is undefined)
    bad = sv[..., 1] < 1e-6 * np.maximum(sv[..., 0], 1e-300)
    if np.any(bad):
        k = int(np.argmax(w))
        ak, bk = np.broadcast_arrays(a[k], b[k])
        r = np.where(bad[..., None, None], min_rotation(ak, bk), r)
    return r


def straighten_torso(G: np.ndarray, target: Skeleton, hips: int, neck: int,
                     pos_s: np.ndarray, src_hips: int, src_neck: int, A: np.ndarray) -> None:
    """Turn the target's lower spine so that the whole hips → neck line points where the
    source's does (in place on G, (F, J, 3, 3)).

    The bones of the spine follow the source spine piece by piece, but with other
    proportions and curvature the sum of the pieces leans differently; the lean of the
    whole torso is what the eye (and the scorer) reads first. The correction is the
    minimal rotation of the spine bones below the chest, about the first spine joint,
    that puts the neck on the source's hips → neck line; the chest (and its shoulders'
    line), neck, head and arm directions are global and stay as they were."""
    path = [neck]
    while path[-1] != hips:
        p = int(target.parents[path[-1]])
        if p < 0:
            return
        path.append(p)
    path = path[::-1]  # hips, spine..., neck
    if len(path) < 3:
        return
    # turn the spine joints below the last one (the chest keeps its shoulders' line);
    # with no spine joint below the chest, turn the chest itself
    turn = path[1:-2] if len(path) >= 4 else path[1:-1]
    off = target.offsets
    bone = {j: G[:, j] @ off[c] for j, c in zip(path[:-1], path[1:], strict=True)}
    s = bone[hips]
    v = sum(bone[j] for j in turn)
    w = sum((bone[j] for j in path[1:-1] if j not in turn), np.zeros_like(s))
    r2 = (v * v).sum(-1)
    if not np.all(r2 > 0):
        return
    u = normalize((pos_s[:, src_neck] - pos_s[:, src_hips]) @ A.T)
    q = s + w  # the neck is at t·u: the turned part must span from s to t·u - w
    uq = (u * q).sum(-1)
    t = uq + np.sqrt(np.maximum(uq**2 - (q * q).sum(-1) + r2, 0.0))
    rc = min_rotation(normalize(v), normalize(t[:, None] * u - q))
    for j in turn:
        G[:, j] = rc @ G[:, j]


def solve_global_rotations(plans: list[JointPlan], target: Skeleton, pos_s: np.ndarray,
                           rot_s: np.ndarray, A: np.ndarray) -> np.ndarray:
    """(F, Jt, 3, 3) target global rotations from source global positions (F, Js, 3) and
    rotations (F, Js, 3, 3)."""
    F = pos_s.shape[0]
    J = target.num_joints
    G = np.empty((J, F, 3, 3)).transpose(1, 0, 2, 3)  # joint-major memory
    At = A.T
    for j, plan in enumerate(plans):
        p = int(target.parents[j])
        if plan.kind == "free":
            G[:, j] = G[:, p] if p >= 0 else np.eye(3)
            continue
        g0 = A @ rot_s[:, plan.driver] @ (At @ plan.correction)
        if plan.kind == "leaf" or not plan.keys:
            G[:, j] = g0
            continue
        cur = [normalize(g0 @ k.target) for k in plan.keys]
        want = [normalize((_point(pos_s, k.src_to) - _point(pos_s, k.src_from)) @ At)
                for k in plan.keys]
        delta = _best_rotation(cur, want, [k.weight for k in plan.keys], _primary(plan.keys))
        G[:, j] = delta @ g0
    return G


def bone_direction_errors(plans: list[JointPlan], target: Skeleton, pos_t: np.ndarray,
                          pos_s: np.ndarray, A: np.ndarray) -> dict[str, np.ndarray]:
    """Per target bone that follows a source direction: (F,) angle in degrees between the
    target bone and the direction it was asked to follow."""
    out = {}
    for plan in plans:
        for k in plan.keys:
            if k.bone is None:
                continue
            j, c = k.bone
            got = normalize(pos_t[:, c] - pos_t[:, j])
            want = normalize((_point(pos_s, k.src_to) - _point(pos_s, k.src_from)) @ A.T)
            cos = np.clip(np.einsum("fi,fi->f", got, want), -1.0, 1.0)
            out[f"{target.names[j]}->{target.names[c]}"] = np.degrees(np.arccos(cos))
    return out

