"""One live frame -> a pose of the target skeleton, with the offline rig and retarget code.

At the first frame that shows a body, the recording's rig (:func:`armature.motion.rig.
build_rig`: T-pose rest, the body's own layout at branching joints) is built from that
frame, and the retarget plan (:func:`armature.retarget.align.build_plan`: joint mapping,
the rotation ``A`` between the two worlds, rest-pose corrections) from the rig's and the
target's rest poses — the same rest-pose alignment as offline. Then, per frame:

1. the rig's local rotations (:func:`armature.motion.solve.solve_rotations` on that one
   frame: a twist that cannot be read from a straight limb is zero rather than bridged
   from later frames, which a causal solver cannot see);
2. the target's global rotations (:func:`armature.retarget.align.solve_global_rotations`
   and :func:`~armature.retarget.align.straighten_torso`), aimed at the observed joint
   positions, so the target's bones point where the recording's segments point;
3. the root: the source hips scaled by the ratio of leg lengths (the source's from the
   running estimate, :mod:`.lengths`), lifted so the feet of the first pose stand on the
   target's rest floor;
4. with ``feet="lock"``, a causal foot lock: a source ankle low (within 6 % of a leg of
   the first frame's floor) and slow (under half a leg per second since the last frame)
   is in contact; the target ankle stays where the contact began (two-bone IK), and lets
   go at once when the contact ends.
"""

from __future__ import annotations

import numpy as np

from armature.bvh.model import Skeleton
from armature.errors import NotHumanError
from armature.motion.rig import build_rig
from armature.retarget import align, axes
from armature.retarget import feet as footlock
from armature.retarget.mapping import map_joints
from armature.retarget.names import SIDES

from .kernel import CompiledSolver, SourceSolver, TargetSolver

ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
JOINT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")


def _rest(skel: Skeleton) -> np.ndarray:
    pos = np.zeros((skel.num_joints, 3))
    for j, p in enumerate(skel.parents.tolist()):
        pos[j] = skel.offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos


def _lowest_feet(skel: Skeleton, P: np.ndarray, G: np.ndarray | None, joints: list[int],
                 up: np.ndarray) -> float:
    h = [float(P[j] @ up) for j in joints]
    for j in joints:
        if j in skel.end_sites:
            e = skel.end_sites[j] if G is None else G[j] @ skel.end_sites[j]
            h.append(float((P[j] + e) @ up))
    return min(h)


class LivePoser:
    """Poses of ``target`` from frames of one body (layout order, metres, Y up).

    names/parents: the stream's joints; first/conf0: the first frame showing the body
    (positions (J, 3) with NaN where unknown, confidence levels (J,)); fps: the grid rate.
    Raises NotHumanError when the body or the target cannot be mapped.
    """

    def __init__(self, target: Skeleton, names: list[str], parents: np.ndarray,
                 track: np.ndarray, conf: np.ndarray, fps: float, feet: str = "none",
                 samples: np.ndarray | None = None):
        self.target, self.fps, self.feet = target, float(fps), feet
        track = np.asarray(track, dtype=float)
        if track.ndim == 2:  # one frame
            track, conf = track[None], np.asarray(conf)[None]
        # track: positions with untracked joints held (NaN before a joint is first seen:
        # build_rig leaves out a joint not known in every frame); samples: the raw ones
        weight = np.where(conf == 2, 1.0, np.where(conf == 1, 0.5, 0.1))
        samples = track if samples is None else samples
        rig, _, _ = build_rig(list(names), np.asarray(parents), samples, conf, track, weight)
        self.rig = rig
        J = len(rig.names)
        src = Skeleton(rig.names, rig.parents, rig.offsets,
                       [ROOT_CHANNELS] + [JOINT_CHANNELS] * (J - 1), dict(rig.end_sites))
        self.source = src
        pair, info = map_joints(target, src)
        roles_t = {r: target.index(n) for r, n in info["target_roles"].items()}
        roles_s = {r: src.index(n) for r, n in info["source_roles"].items()}
        for who, roles in (("target skeleton", roles_t), ("stream", roles_s)):
            legs = all(s + "UpperLeg" in roles for s in SIDES)
            arms = all(s + "UpperArm" in roles for s in SIDES)
            if "Hips" not in roles or not (legs or arms):
                raise NotHumanError(f"the {who} has no recognisable body: hips and a pair "
                                    "of legs or arms are needed")
        if roles_t["Hips"] not in pair:
            raise NotHumanError("the target's hips could not be matched to the stream")
        self.pair, self.roles_t, self.roles_s = pair, roles_t, roles_s
        self.rest_t = _rest(target)
        rest_s = _rest(src)
        # joints the rig inserted: a girdle sits midway between its left/right pair, a
        # zero-length joint on its parent (build_rig's own track columns for them)
        self.girdle_kids = [(g, *rig.children(g)[:2]) for g in sorted(rig.girdles)]
        tr0 = np.stack([self.rig_track(f) for f in track[-300:]])
        try:
            up_t, right_t = axes.body_axes(self.rest_t, roles_t)
            up_s = axes.motion_up(tr0, rest_s, roles_s)
            _, right_s = axes.body_axes(rest_s, roles_s)
        except ValueError as e:
            raise NotHumanError(f"cannot find up and facing: {e}") from None
        frame_t, frame_s = axes.world_frame(up_t, right_t), axes.world_frame(up_s, right_s)
        self.up_t, self.up_s = frame_t[:, 1], frame_s[:, 1]
        self.A = axes.source_to_target(frame_s, frame_t)
        self.plans = align.build_plan(target, self.rest_t, src, rest_s, pair, roles_t, self.A)
        self.source_solver = SourceSolver(rig)
        self.target_solver = TargetSolver(self.plans, target, self.A)
        self.solver = CompiledSolver(self.source_solver, self.target_solver)
        self.hips_t, self.hips_s = roles_t["Hips"], pair[roles_t["Hips"]]
        self.neck_t = roles_t.get("Neck") if roles_t.get("Neck") in pair else None
        self.parents_t = target.parents.tolist()
        self.root = target.roots[0]
        # leg chains: target rest length; source bones as (layout child, layout parent)
        self.leg_t = self._leg(self.rest_t, roles_t)
        self.leg_bones: list[tuple[int, int]] = []
        for s in SIDES:
            chain = [roles_s.get(s + r) for r in ("UpperLeg", "LowerLeg", "Ankle")]
            if None not in chain:
                self.leg_bones += [(int(rig.source[chain[1]]), int(rig.source[chain[0]])),
                                   (int(rig.source[chain[2]]), int(rig.source[chain[1]]))]
        self.n_legs = max(1, len(self.leg_bones) // 2)
        self.feet_t = [j for s in SIDES if (a := roles_t.get(s + "Ankle")) is not None
                       for j in target.subtree(a)]
        self.prev_q: np.ndarray | None = None
        self.parents_arr = np.asarray(target.parents, dtype=np.int64)
        self.offsets_t = np.ascontiguousarray(target.offsets, dtype=float)
        self.torso = self._torso_path()
        self.lift = None
        self.contacts: dict[str, dict] = {}
        self.prev_ankle: dict[str, np.ndarray] = {}
        self.floor_s = None

    def rig_track(self, track: np.ndarray) -> np.ndarray:
        """Positions (J_rig, 3) of the rig's joints from the stream's (J, 3)."""
        tr = track[self.rig.source]
        for g, a, b in self.girdle_kids:
            tr[g] = 0.5 * (tr[a] + tr[b])
        return tr

    def _torso_path(self):
        """(path hips…neck, joints turned, source neck) for the torso straightening, the
        joints :func:`armature.retarget.align.straighten_torso` picks; None when it would
        do nothing."""
        if self.neck_t is None:
            return None
        path = [self.neck_t]
        while path[-1] != self.hips_t:
            p = int(self.target.parents[path[-1]])
            if p < 0:
                return None
            path.append(p)
        path = path[::-1]
        if len(path) < 3:
            return None
        turn = path[1:-2] if len(path) >= 4 else path[1:-1]
        return (np.array(path, dtype=np.int64), np.array(turn, dtype=np.int64),
                self.pair[self.neck_t])

    @staticmethod
    def _leg(pos: np.ndarray, roles: dict[str, int]) -> float | None:
        out = []
        for s in SIDES:
            chain = [roles.get(s + r) for r in ("UpperLeg", "LowerLeg", "Ankle")]
            if None not in chain:
                out.append(float(np.linalg.norm(np.diff(pos[chain], axis=0), axis=1).sum()))
        return float(np.mean(out)) if out else None

    def scale(self, lengths: np.ndarray) -> float:
        """Target / source leg length, the source's from the running bone lengths (J,)
        (layout order); 1 until both are known."""
        if not self.leg_t or not self.leg_bones:
            return 1.0
        leg_s = sum(float(lengths[c]) for c, _ in self.leg_bones) / self.n_legs
        return self.leg_t / leg_s if leg_s > 0 else 1.0

    def _fk(self, G: np.ndarray) -> np.ndarray:
        off = self.target.offsets
        P = np.zeros((len(self.parents_t), 3))
        for j, p in enumerate(self.parents_t):
            P[j] = P[p] + G[p] @ off[j] if p >= 0 else (0.0 if j == self.root else off[j])
        return P

    def pose(self, track: np.ndarray, weight: np.ndarray, lengths: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(root position (3,), local rotations (Jt, 4) x y z w, global positions (Jt, 3))
        of the target for one frame: track (J, 3) metres and weight (J,) in layout order,
        every joint of the rig known (held when untracked)."""
        from . import compiled

        tr = self.rig_track(track)
        w = weight[self.rig.source]
        for g, a, b in self.girdle_kids:
            w[g] = min(w[a], w[b])
        Gs, G = self.solver.solve(tr, w)
        if self.torso is not None:
            path, turn, neck_s = self.torso
            u = self.A @ (tr[neck_s] - tr[self.hips_s])
            n = np.linalg.norm(u)
            if n > 1e-12:
                compiled.straighten(G, self.offsets_t, path, turn, u / n)
        P0, q = compiled.fk_and_locals(G, self.parents_arr, self.offsets_t, self.root)
        scale = self.scale(lengths)
        want = scale * (self.A @ tr[self.hips_s])
        root_pos = want - (P0[self.hips_t] - P0[self.root])
        if self.lift is None:  # first pose: stand its feet on the target's rest floor
            self.lift = 0.0
            if self.feet_t:
                floor_t = _lowest_feet(self.target, self.rest_t, None, self.feet_t, self.up_t)
                now = _lowest_feet(self.target, P0 + root_pos, G, self.feet_t, self.up_t)
                self.lift = floor_t - now
        root_pos = root_pos + self.up_t * self.lift
        P = P0 + root_pos
        if self.feet == "lock":
            G, P, changed = self._lock_feet(G, P, root_pos, tr, lengths, scale)
            if changed:
                q = compiled.fk_and_locals(G, self.parents_arr, self.offsets_t, self.root)[1]
        if self.prev_q is not None:  # same hemisphere as the previous pose
            q = np.where((np.sum(q * self.prev_q, axis=-1) < 0)[:, None], -q, q)
        self.prev_q = q
        return root_pos, q, P

    def _lock_feet(self, G, P, root_pos, tr, lengths, scale):
        leg_s = self.leg_t / scale if self.leg_t else None
        if not leg_s:
            return G, P, False
        changed = False
        for s in SIDES:
            chain = [self.roles_t.get(s + r) for r in ("UpperLeg", "LowerLeg", "Ankle")]
            a_s = self.pair.get(chain[2]) if chain[2] is not None else None
            if None in chain or a_s is None:
                continue
            ankle = tr[a_s]
            h = float(ankle @ self.up_s)
            if self.floor_s is None:
                self.floor_s = {}
            floor = self.floor_s.setdefault(s, h)
            prev = self.prev_ankle.get(s)
            self.prev_ankle[s] = ankle
            speed = np.inf
            if prev is not None:
                d = ankle - prev
                speed = float(np.linalg.norm(d - (d @ self.up_s) * self.up_s)) * self.fps
            contact = (h - floor < footlock.LOW_FRACTION * leg_s
                       and speed < footlock.SLOW_LEGS_PER_S * leg_s)
            th, kn, an = chain
            if not contact:
                self.contacts.pop(s, None)
                continue
            pin = self.contacts.setdefault(s, P[an].copy())
            hgt = P[an] @ self.up_t
            goal = pin - (pin @ self.up_t) * self.up_t + hgt * self.up_t
            r1, r2 = footlock.two_bone_ik(P[th][None], P[kn][None], P[an][None], goal[None])
            below_knee, below_ankle = set(self.target.subtree(kn)), set(self.target.subtree(an))
            for j in self.target.subtree(th):
                if j not in below_ankle:
                    G[j] = (r2[0] if j in below_knee else r1[0]) @ G[j]
            changed = True
        if changed:
            P = self._fk(G) + root_pos
        return G, P, changed

    def rest_pose(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return rest_pose(self.target)


def rest_pose(target: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(root, rotations, positions) of the target's rest pose (before a body is seen)."""
    q = np.zeros((target.num_joints, 4))
    q[:, 3] = 1.0
    rest = _rest(target)
    return rest[target.roots[0]].copy(), q, rest
