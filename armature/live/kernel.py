"""One frame of the rotation solve and of the retarget alignment, vectorized over joints.

The offline functions (:func:`armature.motion.solve.solve_rotations`,
:func:`armature.retarget.align.solve_global_rotations`) are vectorized over *frames* and
loop over joints; called on a single frame they spend ~10 ms in per-call overhead, far
above a live budget of a few milliseconds per frame for several streams on two cores. So
the same computations are arranged here the other way round: the rules are read from the
offline code once per take (the rig, its twist references via
:func:`armature.motion.solve._twist_reference`, the retarget plans of
:func:`armature.retarget.align.build_plan`) and applied per frame to all joints of a tree
level at once, with the offline primitives (``swing``, ``twist_angle``, ``fit_branch``,
``min_rotation``, ``_best_rotation``). ``tests/test_live_core.py`` checks both against
the offline functions.

The one deliberate difference is causal: where the offline solve bridges a twist that a
straight limb cannot show from the frames around it (future ones included), the live one
holds the last twist it could read and follows a weakly defined one in proportion to
how well it is defined.
"""

from __future__ import annotations

import numpy as np

from armature.motion import solve as offline_solve
from armature.motion.rig import Rig, primary_child
from armature.motion.rotations import (
    apply_t,
    axis_angle,
    fit_branch,
    normalize,
    perpendicular_part,
    swing,
    twist_angle,
)
from armature.retarget import align
from armature.retarget.rotations import min_rotation

_EYE = np.eye(3)


def _probe_pair(rig: Rig, j: int, c: int, r: np.ndarray):
    """(rest reference, (a, b)) of the twist reference of single-child joint j: the offline
    rule (``_twist_reference``) evaluated on a probe track whose frame f has joint f at
    +X and every other joint at 0, so the observed reference ``track[a] - track[b]``
    names a and b."""
    J = len(rig.names)
    probe = np.zeros((J, J, 3))
    probe[np.arange(J), np.arange(J), 0] = 1.0
    ref, s_obs = offline_solve._twist_reference(rig, j, c, probe, r)
    if ref is None:
        return None, None
    col = s_obs[:, 0]
    a, b = int(np.argmax(col)), int(np.argmin(col))
    return np.asarray(ref, dtype=float), (a, b)


class SourceSolver:
    """Global rotations (J, 3, 3) of a recording's rig for one frame (rig order)."""

    def __init__(self, rig: Rig):
        self.rig = rig
        J = len(rig.names)
        self.parents = rig.parents.astype(np.int64)
        depth = np.zeros(J, dtype=np.int64)
        for j in range(1, J):
            depth[j] = depth[self.parents[j]] + 1
        self.levels = []
        for d in range(int(depth.max()) + 1 if J else 0):
            single, other = [], []
            for j in np.flatnonzero(depth == d).tolist():
                kids = rig.children(j)
                if len(kids) == 1 and j not in rig.girdles:
                    single.append(j)
                else:
                    other.append(j)
            self.levels.append((self._single_block(single) if single else None,
                                [self._other(j) for j in other]))

    def _single_block(self, joints: list[int]) -> dict:
        rig = self.rig
        child = [rig.children(j)[0] for j in joints]
        r = normalize(rig.offsets[child])
        refs, pa, pb, has = [], [], [], []
        for j, c, rj in zip(joints, child, r, strict=True):
            ref, ab = (None, None) if j in rig.branch_joints else _probe_pair(rig, j, c, rj)
            has.append(ref is not None)
            refs.append(ref if ref is not None else np.array([1.0, 0.0, 0.0]))
            pa.append(ab[0] if ab else c)
            pb.append(ab[1] if ab else j)
        return {"j": np.array(joints), "c": np.array(child), "p": self.parents[joints],
                "r": r, "ref": np.array(refs), "a": np.array(pa), "b": np.array(pb),
                "twist": np.array(has), "theta": np.zeros(len(joints))}

    def _other(self, j: int) -> tuple:
        rig = self.rig
        kids = rig.children(j)
        if j in rig.girdles:
            c = kids[0] if rig.names[kids[0]].startswith("Left") else kids[1]
            return ("girdle", j, c, normalize(rig.offsets[c]))
        if len(kids) >= 2:
            ends, first = [], []
            for k in kids:
                first.append(len(ends))
                ends += rig.ends(k)
            prim = primary_child(rig.names, kids)
            return ("branch", j, np.array([e for e, _ in ends]),
                    normalize(np.array([v for _, v in ends])),
                    None if prim is None else first[prim])
        return ("leaf", j)

    def solve(self, track: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """track (J, 3) metres, weight (J,) in rig order -> global rotations (J, 3, 3)."""
        J = len(self.parents)
        G = np.empty((J, 3, 3))
        for block, others in self.levels:
            for o in others:
                j = o[1]
                p = self.parents[j]
                P = G[p] if p >= 0 else _EYE
                if o[0] == "girdle":
                    d = normalize(P.T @ (track[o[2]] - track[j]))
                    G[j] = P @ swing(o[3], d[None])[0]
                elif o[0] == "branch":
                    idx = o[2]
                    obs = normalize(track[idx] - track[j])[None]
                    w = np.minimum(weight[idx], weight[j])[None]
                    G[j] = fit_branch(o[3], obs, w, o[4])[0]
                else:
                    G[j] = P
            if block is None:
                continue
            js, p = block["j"], block["p"]
            P = np.where((p >= 0)[:, None, None], G[np.maximum(p, 0)], _EYE)
            bone = track[block["c"]] - track[js]
            ok = np.linalg.norm(bone, axis=-1) > 1e-9
            d_local = np.einsum("nji,nj->ni", P, bone)  # Pᵀ d
            d_local = np.where(ok[:, None], normalize(d_local), block["r"])
            G0 = P @ swing(block["r"], d_local)
            tw = block["twist"]
            if tw.any():
                r = block["r"]
                s_obs = track[block["a"]] - track[block["b"]]
                s_local = apply_t(G0, s_obs)
                n_obs = np.maximum(np.linalg.norm(s_obs, axis=-1), 1e-12)
                sine = np.linalg.norm(perpendicular_part(s_local, r), axis=-1) / n_obs
                trust = np.clip((sine - offline_solve.MIN_BEND_SINE) /
                                (offline_solve.FULL_BEND_SINE - offline_solve.MIN_BEND_SINE),
                                0.0, 1.0) * tw
                raw = twist_angle(block["ref"], s_local, r)
                prev = block["theta"]
                step = np.angle(np.exp(1j * (raw - prev)))  # wrapped to (-π, π]
                theta = prev + trust * step
                block["theta"] = theta
                G0 = G0 @ axis_angle(r, theta)
            G[js] = G0
        return G


def _points(pts: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (np.array([p[0] for p in pts], dtype=np.int64),
            np.array([p[1] for p in pts], dtype=np.int64),
            np.array([p[2] for p in pts], dtype=float))


class TargetSolver:
    """:func:`armature.retarget.align.solve_global_rotations` for one frame, the chain and
    leaf joints of the plans all at once."""

    def __init__(self, plans: list, target, A: np.ndarray):
        self.plans, self.target, self.A = plans, target, A
        At = A.T
        self.parents = target.parents.tolist()
        J = target.num_joints
        self.kind = ["leaf" if (p.kind == "leaf" or (p.kind != "free" and not p.keys))
                     else p.kind for p in plans]
        act = [j for j in range(J) if self.kind[j] != "free"]
        self.active = np.array(act, dtype=np.int64)
        self.driver = np.array([plans[j].driver for j in act], dtype=np.int64)
        self.post = np.array([At @ plans[j].correction for j in act]).reshape(-1, 3, 3)
        pos = {j: i for i, j in enumerate(act)}
        chain = [j for j in act if self.kind[j] == "chain"]
        self.chain = np.array(chain, dtype=np.int64)
        self.chain_row = np.array([pos[j] for j in chain], dtype=np.int64)
        keys = [plans[j].keys[0] for j in chain]
        self.chain_rest = np.array([k.target for k in keys]).reshape(-1, 3)
        self.src_from = _points([k.src_from for k in keys])
        self.src_to = _points([k.src_to for k in keys])
        self.branch = [(j, pos[j]) for j in act if self.kind[j] == "branch"]
        self.free = [j for j in range(J) if self.kind[j] == "free"]

    @staticmethod
    def _at(pos: np.ndarray, pts) -> np.ndarray:
        i, k, w = pts
        return (1.0 - w)[:, None] * pos[i] + w[:, None] * pos[k]

    def solve(self, pos_s: np.ndarray, rot_s: np.ndarray) -> np.ndarray:
        """pos_s (Js, 3), rot_s (Js, 3, 3) source globals -> target globals (Jt, 3, 3)."""
        A, At = self.A, self.A.T
        G = np.empty((self.target.num_joints, 3, 3))
        g0 = A @ rot_s[self.driver] @ self.post
        G[self.active] = g0
        if len(self.chain):
            g = g0[self.chain_row]
            cur = normalize(np.einsum("nij,nj->ni", g, self.chain_rest))
            want = normalize((self._at(pos_s, self.src_to) - self._at(pos_s, self.src_from)) @ At)
            G[self.chain] = min_rotation(cur, want) @ g
        for j, row in self.branch:
            keys = self.plans[j].keys
            g = g0[row]
            cur = [normalize(g @ k.target) for k in keys]
            want = [normalize((align._point(pos_s, k.src_to) - align._point(pos_s, k.src_from))
                              @ At) for k in keys]
            G[j] = align._best_rotation(cur, want, [k.weight for k in keys],
                                        align._primary(keys)) @ g
        for j in self.free:  # in depth-first order: the parent is set
            p = self.parents[j]
            G[j] = G[p] if p >= 0 else _EYE
        return G


class CompiledSolver:
    """:class:`SourceSolver` + :class:`TargetSolver` evaluated by :mod:`.compiled` (the same
    tables, scalar compiled code): ``solve(track, weight) -> (source globals, target
    globals)``."""

    def __init__(self, source: SourceSolver, target: TargetSolver):
        rig = source.rig
        J = len(rig.names)
        kind = np.zeros(J, dtype=np.int64)
        child = np.zeros(J, dtype=np.int64)
        rest = np.zeros((J, 3))
        twist = np.zeros(J, dtype=np.bool_)
        ref = np.zeros((J, 3))
        pa = np.zeros(J, dtype=np.int64)
        pb = np.zeros(J, dtype=np.int64)
        bprim = np.full(J, -1, dtype=np.int64)
        branches: dict[int, tuple] = {}
        for block, others in source.levels:
            if block is not None:
                for i, j in enumerate(block["j"].tolist()):
                    kind[j], child[j], rest[j] = 1, block["c"][i], block["r"][i]
                    twist[j], ref[j] = block["twist"][i], block["ref"][i]
                    pa[j], pb[j] = block["a"][i], block["b"][i]
            for o in others:
                j = o[1]
                if o[0] == "girdle":
                    kind[j], child[j], rest[j] = 3, o[2], o[3]
                elif o[0] == "branch":
                    kind[j] = 2
                    branches[j] = (o[2], o[3])
                    bprim[j] = -1 if o[4] is None else o[4]
        bptr = np.zeros(J + 1, dtype=np.int64)
        bidx, brest = [], []
        for j in range(J):
            idx, rv = branches.get(j, ((), np.zeros((0, 3))))
            bidx += list(idx)
            brest += list(rv)
            bptr[j + 1] = len(bidx)
        self.src = (kind, source.parents, child, rest, twist, ref, pa, pb, bptr,
                    np.array(bidx, dtype=np.int64), np.array(brest).reshape(-1, 3), bprim)
        self.theta = np.zeros(J)
        plans = target.plans
        Jt = len(plans)
        tkind = np.array([{"free": 0, "leaf": 1, "chain": 2, "branch": 3}[k]
                          for k in target.kind], dtype=np.int64)
        driver = np.array([max(p.driver, 0) for p in plans], dtype=np.int64)
        post = np.array([target.A.T @ p.correction for p in plans])
        kptr = np.zeros(Jt + 1, dtype=np.int64)
        krest, kfrom, kto, kw, kprim = [], [], [], [], np.full(Jt, -1, dtype=np.int64)
        for j, plan in enumerate(plans):
            if tkind[j] >= 2:
                prim = align._primary(plan.keys)
                kprim[j] = -1 if prim is None else prim
                for k in plan.keys:
                    krest.append(k.target)
                    kfrom.append(k.src_from)
                    kto.append(k.src_to)
                    kw.append(k.weight)
            kptr[j + 1] = len(krest)
        self.tgt = (tkind, np.asarray(target.target.parents, dtype=np.int64), driver, post, kptr,
                    np.array(krest, dtype=float).reshape(-1, 3),
                    np.array(kfrom, dtype=float).reshape(-1, 3),
                    np.array(kto, dtype=float).reshape(-1, 3), np.array(kw, dtype=float), kprim)
        self.A = np.ascontiguousarray(target.A, dtype=float)

    def solve(self, track: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from . import compiled

        track = np.ascontiguousarray(track, dtype=float)
        Gs = compiled.solve_source(track, np.ascontiguousarray(weight, dtype=float), *self.src,
                                   self.theta, offline_solve.MIN_BEND_SINE,
                                   offline_solve.FULL_BEND_SINE)
        return Gs, compiled.solve_target(track, Gs, self.A, *self.tgt)
