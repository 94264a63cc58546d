"""retarget(): play a source motion on a target skeleton.

Pipeline (each step in its own module): map joints by name and hierarchy (``mapping``),
find each body's up and facing (``axes``) and the rotation ``A`` between the two worlds,
aim every target bone along its source counterpart frame by frame (``align``), place the
root (below), optionally pin the feet (``feet``), and return local rotations on the
target skeleton with a report.

Root placement: the target's hips follow the source's hips scaled by the ratio of leg
lengths (hip → knee → ankle; torso length when a body has no legs), turned into the
target's world by ``A``; the target's feet rest on its own rest-pose floor where the
source's feet stand flat (:mod:`armature.retarget.feet`: foot contacts are read on the
source per contact point — heel, ball, toe tip —, the target's feet are made flat where the
source's are, and the floor goes under the flat planted feet, not under the toe tip dipping
at toe-off; a motion without foot contacts falls back to the 5th percentile of the lowest
foot point). The arms turn outward where a wide-hipped target would swing its hands through
its hips (:mod:`armature.retarget.arms`).
The horizontal path keeps the source's world placement (scaled), so several characters
retargeted from one scene keep their relative places. When the target skeleton is the
source's own skeleton nothing is moved: the motion is returned as it was.
"""

from __future__ import annotations

import numpy as np

from armature.bvh.model import POSITION_CHANNELS, Motion, Skeleton
from armature.errors import InputFormatError, NotHumanError
from armature.limits import MAX_JOINT_FRAMES, check_count

from . import align, arms, axes
from . import feet as footlock
from .mapping import map_joints
from .names import SIDES
from .rotations import matrix_to_quat, quat_to_matrix

DEGENERATE_FRACTION = 1e-3


def _rest_of_motion(motion: Motion) -> np.ndarray:
    """(J, 3) source rest positions: rotations zero, first-frame translations."""
    skel = motion.skeleton
    t = motion.translations[0]
    pos = np.zeros((skel.num_joints, 3))
    for j, p in enumerate(skel.parents.tolist()):
        pos[j] = t[j] + (pos[p] if p >= 0 else 0.0)
    return pos


def _rest_of(skel: Skeleton) -> np.ndarray:
    pos = np.zeros((skel.num_joints, 3))
    for j, p in enumerate(skel.parents.tolist()):
        pos[j] = skel.offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos


def _positions_from_globals(skel: Skeleton, G: np.ndarray, root_pos: np.ndarray
                            ) -> np.ndarray:
    """(F, J, 3) positions of a skeleton posed by global rotations G (F, J, 3, 3), its
    first root at ``root_pos`` (F, 3), other roots at their OFFSET."""
    F, J = G.shape[:2]
    P = np.empty((J, F, 3)).transpose(1, 0, 2)  # joint-major memory: P[:, j] contiguous
    for j, p in enumerate(skel.parents.tolist()):
        if p < 0:
            P[:, j] = root_pos if j == skel.roots[0] else skel.offsets[j]
        else:
            P[:, j] = P[:, p] + G[:, p] @ skel.offsets[j]
    return P


def _shifted(skel: Skeleton, G: np.ndarray, P0: np.ndarray, root_pos: np.ndarray) -> np.ndarray:
    """Positions with the first root moved to ``root_pos``, from those with it at the
    origin (positions are linear in it when the skeleton has a single root)."""
    if len(skel.roots) == 1:
        return P0 + root_pos[:, None]
    return _positions_from_globals(skel, G, root_pos)


def _leg_length(pos: np.ndarray, roles: dict[str, int]) -> float | None:
    """Hip → knee → ankle length (mean of the sides present); pos is (J, 3) or (F, J, 3)
    (median over frames)."""
    out = []
    for s in SIDES:
        chain = [roles.get(s + r) for r in ("UpperLeg", "LowerLeg", "Ankle")]
        if None in chain:
            continue
        seg = np.linalg.norm(np.diff(pos[..., chain, :], axis=-2), axis=-1).sum(axis=-1)
        out.append(float(np.median(seg)))
    return float(np.mean(out)) if out else None


def _torso_length(pos: np.ndarray, roles: dict[str, int]) -> float | None:
    top = roles.get("Neck", roles.get("Head", roles.get("Chest")))
    if top is None or "Hips" not in roles:
        return None
    return float(np.median(np.linalg.norm(pos[..., top, :] - pos[..., roles["Hips"], :], axis=-1)))


def _foot_points(skel: Skeleton, roles: dict[str, int]) -> list[int]:
    """Ankle joints and everything below them."""
    out = []
    for s in SIDES:
        a = roles.get(s + "Ankle")
        if a is None:
            continue
        stack = [a]
        while stack:
            j = stack.pop()
            out.append(j)
            stack.extend(skel.children(j))
    return out


def _lowest(skel: Skeleton, P: np.ndarray, G: np.ndarray | None, joints: list[int],
            up: np.ndarray) -> np.ndarray:
    """(F,) lowest height along ``up`` of the given joints and their End Sites."""
    h = P[:, joints] @ up
    ends = [j for j in joints if j in skel.end_sites]
    if ends:
        off = np.stack([skel.end_sites[j] for j in ends])
        if G is None:
            e = P[:, ends] + off
        else:
            e = P[:, ends] + np.einsum("fjab,jb->fja", G[:, ends], off)
        h = np.concatenate([h, e @ up], axis=1)
    return h.min(axis=1)


def _same_skeleton(a: Skeleton, b: Skeleton) -> bool:
    """Same names, hierarchy and offsets (to the 6 decimals a BVH file keeps)."""
    if a.names != b.names or not np.array_equal(a.parents, b.parents):
        return False
    size = max(float(np.abs(a.offsets).max(initial=0.0)), 1.0)
    return bool(np.allclose(a.offsets, b.offsets, rtol=0, atol=1e-6 * size))


def _check_degenerate(source: Skeleton, pos_s: np.ndarray, roles_s: dict[str, int],
                      used: set[int], who: str = "motion") -> None:
    """InputFormatError when mapped limb bones (hips→neck, upper arm, forearm, thigh,
    shin) have zero length: pos_s is (F, J, 3) (or (1, J, 3) for a rest pose)."""
    pairs = [("Hips", "Neck")]
    for s in SIDES:
        pairs += [(s + "UpperArm", s + "LowerArm"), (s + "LowerArm", s + "Wrist"),
                  (s + "UpperLeg", s + "LowerLeg"), (s + "LowerLeg", s + "Ankle")]
    size = float(np.median(np.ptp(pos_s, axis=1).max(axis=-1)))
    checked, bad = 0, []
    for a, b in pairs:
        ja, jb = roles_s.get(a), roles_s.get(b)
        if ja is None or jb is None or ja not in used or jb not in used:
            continue
        checked += 1
        length = float(np.median(np.linalg.norm(pos_s[:, jb] - pos_s[:, ja], axis=-1)))
        if not length > DEGENERATE_FRACTION * size:
            bad.append(f"{source.names[ja]}->{source.names[jb]}")
    if bad:
        what = f"all {checked}" if len(bad) == checked else f"{len(bad)} of the {checked}"
        raise InputFormatError(
            f"{what} mapped limb bones of the {who} have zero length "
            f"({', '.join(bad[:2])}{', ...' if len(bad) > 2 else ''}): a pose file or a "
            "broken skeleton, not a motion to retarget")


def _continuous_quats(q: np.ndarray) -> np.ndarray:
    """Flip quaternion signs along frames (axis 0) so consecutive ones have q·q' ≥ 0."""
    if len(q) < 2:
        return q
    dots = np.einsum("fjc,fjc->fj", q[1:], q[:-1])
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    out = q.copy()
    out[1:] *= flips[..., None]
    return out


ORDERS = ("ZXY", "XYZ", "YZX", "ZYX", "XZY", "YXZ")
GIMBAL_MARGIN_DEG = 15.0


def _rotation_orders(target: Skeleton, local: np.ndarray) -> list[str]:
    """Each joint's rotation order for the output: the target's own, unless its middle
    angle comes within GIMBAL_MARGIN_DEG of ±90° during the motion (where Euler angles
    flip by up to 180° between frames); then the order that stays furthest from it.

    local: (J, F, 3, 3) local rotation matrices. For intrinsic axes (a, b, c) the sine of
    the middle angle is ±R[a, c]."""
    limit = np.sin(np.radians(90.0 - GIMBAL_MARGIN_DEG))
    out = []
    for j in range(target.num_joints):
        own = target.rotation_order(j)
        own = own if own and len(own) == 3 else "ZXY"

        def worst(order, j=j):
            a, c = "XYZ".index(order[0]), "XYZ".index(order[2])
            return float(np.abs(local[j, :, a, c]).max(initial=0.0))

        if worst(own) <= limit:
            out.append(own)
        else:
            out.append(min(ORDERS, key=lambda o: (worst(o), o != own)))
    return out


def _output_skeleton(target: Skeleton, orders: list[str]) -> Skeleton:
    channels = []
    for j, order in enumerate(orders):
        rot = tuple(f"{ax}rotation" for ax in order)
        channels.append(POSITION_CHANNELS + rot if target.parents[j] < 0 else rot)
    return Skeleton(list(target.names), target.parents.copy(), target.offsets.copy(),
                    channels, dict(target.end_sites))


def retarget(target: Skeleton, source: Motion, *, mapping=None, in_place: bool = False,
             feet: str | None = None, fps: float | None = None,
             max_joint_frames: int | None = MAX_JOINT_FRAMES) -> tuple[Motion, dict]:
    """Play ``source`` on the ``target`` skeleton.

    target:   the skeleton to animate (its rest pose, units and axes are kept).
    source:   any humanoid motion (other names, proportions, rest pose, up axis).
    mapping:  optional {target joint name: source joint name or None} overriding or adding
              to the automatic mapping.
    in_place: no horizontal root travel (the height still moves); feet are pinned before
              the travel is removed, so an engine moving the character along the path
              sees no skating.
    feet:     "lock" pins, during the source's foot contacts, the contact point that is
              down (heel, ball or toe tip as the foot rolls) with two-bone leg IK, puts the
              planted foot on the floor, keeps every foot above it and lowers the hips where
              a pinned leg is out of reach; None/"none" leaves the legs as aimed.
    fps:      resample the output to this frame rate (default: the source's frame time).
    max_joint_frames: the output's frames × (source + target joints) are checked against
              it before any work (LimitExceededError; None: no limit), see
              :data:`armature.limits.MAX_JOINT_FRAMES`.

    Returns ``(motion, report)``: the motion has the target's hierarchy, names and offsets,
    position channels on the root and 3 rotation channels per joint (the target's order,
    ZXY where it has none, another order where that one would pass near gimbal lock:
    listed in the report); the report is JSON-ready (mapping used, unmapped joints, axes,
    scale, per-bone direction error in degrees, floor placement, foot contacts per
    contact point, foot pitch corrections, hip drop, arm abductions).
    Raises NotHumanError when either skeleton lacks a body (hips plus legs or arms) and
    InputFormatError when the source's mapped bones have zero length.
    """
    from armature.bvh import forward_kinematics, resample
    from armature.bvh.ops import resampled_frames

    if feet not in (None, "none", "lock"):
        raise ValueError(f"feet must be None, 'none' or 'lock', got {feet!r}")
    if source.num_frames == 0:
        raise InputFormatError("the motion has no frames")
    resampling = fps is not None and abs(float(fps) - source.fps) > 1e-9
    frames = resampled_frames(source, float(fps)) if resampling else source.num_frames
    joints = source.skeleton.num_joints + target.num_joints
    check_count("frames × joints", frames * joints, max_joint_frames,
                hint=f"{frames:,.0f} frames of the {source.skeleton.num_joints}-joint motion "
                     f"and the {target.num_joints}-joint skeleton")
    if resampling:
        source = resample(source, float(fps), max_joint_frames=None)
    S = source.skeleton
    pair, info = map_joints(target, S, mapping)
    roles_t = {r: target.index(n) for r, n in info["target_roles"].items()}
    roles_s = {r: S.index(n) for r, n in info["source_roles"].items()}
    for who, roles, skel in (("target skeleton", roles_t, target), ("motion", roles_s, S)):
        has_legs = all(s + "UpperLeg" in roles for s in SIDES)
        has_arms = all(s + "UpperArm" in roles for s in SIDES)
        if "Hips" not in roles or not (has_legs or has_arms):
            raise NotHumanError(
                f"the {who} has no recognisable body: hips and a pair of legs or arms are "
                f"needed (joints: {', '.join(skel.names[:8])}{', ...' if skel.num_joints > 8 else ''});"
                " name them or pass --map")
    if roles_t["Hips"] not in pair:
        raise NotHumanError("the target's hips could not be matched to the motion; pass --map")

    pos_s, quat_s = forward_kinematics(source)
    F = source.num_frames
    _check_degenerate(S, pos_s, roles_s, set(pair.values()))
    _check_degenerate(target, _rest_of(target)[None], roles_t, set(pair), "target skeleton")
    # joint-major memory (rot_s[:, j] contiguous), like forward_kinematics' outputs
    rot_s = quat_to_matrix(np.ascontiguousarray(quat_s.transpose(1, 0, 2))).transpose(1, 0, 2, 3)
    rest_t = _rest_of(target)
    rest_s = _rest_of_motion(source)
    same = _same_skeleton(target, S)

    try:
        up_t, right_t = axes.body_axes(rest_t, roles_t)
        up_s = axes.motion_up(pos_s, rest_s, roles_s)
        rest_up_s, right_s = axes.body_axes(rest_s, roles_s)
    except ValueError as e:
        raise NotHumanError(f"cannot find up and facing: {e}") from None
    frame_t = axes.world_frame(up_t, right_t)
    frame_s = axes.world_frame(up_s, right_s)
    up_t, up_s = frame_t[:, 1], frame_s[:, 1]
    A = np.eye(3) if same else axes.source_to_target(frame_s, frame_t)

    plans = align.build_plan(target, rest_t, S, rest_s, pair, roles_t, A)
    G = align.solve_global_rotations(plans, target, pos_s, rot_s, A)
    neck_t = roles_t.get("Neck")
    if neck_t is not None and neck_t in pair and not same:
        align.straighten_torso(G, target, roles_t["Hips"], neck_t, pos_s,
                               pair[roles_t["Hips"]], pair[neck_t], A)

    # -- root ---------------------------------------------------------------------------
    leg_t, leg_s = _leg_length(rest_t, roles_t), _leg_length(pos_s, roles_s)
    if leg_t and leg_s:
        scale, scale_by = leg_t / leg_s, "legs"
    else:
        tt, ts = _torso_length(rest_t, roles_t), _torso_length(pos_s, roles_s)
        scale, scale_by = (tt / ts, "torso") if tt and ts else (1.0, "none")
    if same:
        scale = 1.0
    hips_t, hips_s = roles_t["Hips"], pair[roles_t["Hips"]]
    want_hips = scale * (pos_s[:, hips_s] @ A.T)
    root = target.roots[0]
    P0 = _positions_from_globals(target, G, np.zeros((F, 3)))
    root_pos = want_hips - (P0[:, hips_t] - P0[:, root])
    feet_t, feet_s = _foot_points(target, roles_t), _foot_points(S, roles_s)
    floor_t = float(_lowest(target, rest_t[None], None, feet_t, up_t)[0]) if feet_t else None

    # -- foot contacts (read on the source), flat feet, floor ------------------------------
    pts_t, contacts, pitch, elevation = _contacts(target, S, rest_t, rest_s, roles_t, pair, pos_s, rot_s,
                                       up_t, axes.snap(rest_up_s), up_s, leg_s,
                                       source.frame_time)
    floor_info = None
    if not same:
        for s, c in contacts.items():
            an = roles_t[s + "Ankle"]
            sole = footlock.sole_vector(pts_t[s], rest_t, an)
            if sole is not None:
                pitch[s] = footlock.flatten_feet(G, an, target.subtree(an), sole,
                                                 footlock.flat_frames(c), up_t)
        if any(pitch.values()):
            P0 = _positions_from_globals(target, G, np.zeros((F, 3)))
        if feet_t and feet_s:
            P1 = _shifted(target, G, P0, root_pos)
            found = footlock.floor_height(
                {s: footlock.point_tracks(P1, G, pts_t[s]) for s in contacts}, contacts, up_t)
            if found is None:  # no contacts (a body lying, swimming): its lowest 5 %
                now, how = float(np.percentile(_lowest(target, P1, G, feet_t, up_t), 5)), \
                    "lowest 5 %"
            else:
                now, how = found
            root_pos = root_pos + up_t * (floor_t - now)
            floor_info = {"target": floor_t, "placed_by": how}
        else:  # no feet: start at the target's rest height
            root_pos = root_pos + up_t * float((rest_t[hips_t] - want_hips[0] -
                                                (P0[0, hips_t] - P0[0, root])) @ up_t)
    P = _shifted(target, G, P0, root_pos)

    # -- hands clear of the hips ----------------------------------------------------------
    abducted = {}
    if not same:
        for s in SIDES:
            alpha = arms.abduction(P, G, target.end_sites, roles_t, s, up_t, source.frame_time,
                                   arms.source_clearance(pos_s, rot_s, S.end_sites, roles_s,
                                                         s, up_s))
            if alpha.any():
                R = arms.rotation_about(arms.abduction_axis(P, roles_t, s, up_t), alpha)
                for j in target.subtree(roles_t[s + "UpperArm"]):
                    G[:, j] = R @ G[:, j]
                abducted[s] = round(float(np.degrees(alpha.max())), 3)
        if abducted:
            P = _positions_from_globals(target, G, root_pos)

    # -- foot lock ------------------------------------------------------------------------
    skate_before = _skate(P, G, pts_t, contacts, up_t) if contacts else None
    skate_after, drop_max, toe_up = None, 0.0, {}
    if feet != "lock" and contacts and not same and floor_t is not None:
        # unlocked legs stay as aimed, but a toe does not dig into the floor
        P, toe_up = _toes_up(target, G, P, root_pos, roles_t, pts_t, list(contacts), floor_t,
                             up_t, source.frame_time)
    if feet == "lock" and contacts:
        floor = floor_t
        if same or floor is None:
            found = footlock.floor_height(
                {s: footlock.point_tracks(P, G, pts_t[s]) for s in contacts}, contacts, up_t)
            floor = found[0] if found else float(np.percentile(
                _lowest(target, P, G, feet_t, up_t), 5))
        root_pos, P, drop_max, toe_up = _lock_feet(target, G, P, root_pos, roles_t, pts_t,
                                                   contacts, floor, up_t, source.frame_time,
                                                   elevation)
        skate_after = _skate(P, G, pts_t, contacts, up_t)

    # In place: the horizontal travel is removed after the feet are pinned, so the motion
    # plays without skating when an engine moves the character along the source's path.
    if in_place:
        h = root_pos @ up_t
        shift = (root_pos[0] - np.outer(h[:1], up_t)[0]) - (root_pos - np.outer(h, up_t))
        root_pos = root_pos + shift
        P = P + shift[:, None]

    # -- output -------------------------------------------------------------------------
    par = target.parents
    local = np.empty((target.num_joints, F, 3, 3))
    for j, p in enumerate(par.tolist()):
        local[j] = G[:, j] if p < 0 else np.swapaxes(G[:, p], -1, -2) @ G[:, j]
    orders = _rotation_orders(target, local)
    out_skel = _output_skeleton(target, orders)
    quats = _continuous_quats(np.ascontiguousarray(matrix_to_quat(local).transpose(1, 0, 2)))
    trans = np.broadcast_to(target.offsets, (F, target.num_joints, 3)).copy()
    trans[:, root] = root_pos
    if same:  # the motion already lives on this skeleton: keep its own translations
        for j in range(S.num_joints):
            if S.has_position(j) and par[j] >= 0:
                trans[:, j] = source.translations[:, j]
    motion = Motion(out_skel, source.frame_time, quats, trans)

    errors = align.bone_direction_errors(plans, target, P, pos_s, A)
    used = set(pair.values())
    report = {
        "mapping": {target.names[t]: S.names[s] for t, s in pair.items()},
        "how": info["how"],
        "unmapped_target": [n for j, n in enumerate(target.names) if j not in pair],
        "unmapped_source": [n for j, n in enumerate(S.names) if j not in used],
        "target_roles": info["target_roles"],
        "source_roles": info["source_roles"],
        "target_up": axes.axis_label(up_t),
        "source_up": axes.axis_label(up_s),
        "target_forward": axes.axis_label(frame_t[:, 2]),
        "source_forward": axes.axis_label(frame_s[:, 2]),
        "source_to_target": A.round(9).tolist(),
        "scale": float(scale),
        "scale_by": scale_by,
        "floor": floor_info,
        "frames": F,
        "frame_time": source.frame_time,
        "in_place": bool(in_place),
        "feet": feet or "none",
        "rotation_orders_changed": {
            target.names[j]: o for j, o in enumerate(orders)
            if o != (target.rotation_order(j) if target.rotation_order(j)
                     and len(target.rotation_order(j)) == 3 else "ZXY")},
        "bone_error_deg": {b: {"mean": float(e.mean()), "p95": float(np.percentile(e, 95)),
                               "max": float(e.max())} for b, e in errors.items()},
        "mean_bone_error_deg": float(np.mean([e.mean() for e in errors.values()]))
        if errors else 0.0,
        "contacts": {s: {"frames": int(footlock.any_contact(c).sum()),
                         "segments": _segments(footlock.any_contact(c)),
                         **{k + "_frames": int(v.sum()) for k, v in c.items()}}
                     for s, c in contacts.items()},
        "foot_pitch_deg": {s: round(v, 3) for s, v in pitch.items()},
        "hip_drop_max": float(drop_max),
        "toe_up_max_deg": {s: round(v, 3) for s, v in toe_up.items()},
        "arm_abduction_max_deg": abducted,
        "foot_skate": {"before": skate_before, "after": skate_after,
                       "units": "target units per frame (mean horizontal speed of each heel, "
                                "ball and toe tip while it is down)"},
    }
    return motion, report


def _segments(c: np.ndarray) -> int:
    return int(np.count_nonzero(np.diff(np.concatenate([[0], c.astype(int)])) == 1))


def _contacts(target: Skeleton, S: Skeleton, rest_t: np.ndarray, rest_s: np.ndarray,
              roles_t: dict[str, int], pair: dict[int, int], pos_s: np.ndarray,
              rot_s: np.ndarray, rest_up_t: np.ndarray, rest_up_s: np.ndarray,
              up_s: np.ndarray, leg_s: float | None, frame_time: float):
    """(target contact points {side: {kind: (joint, offset)}}, contact flags {side: {kind:
    (F,)}} read on the source's matching points, {side: 0.0}, {side: (F,) the source foot's
    lowest point above the source's local floor, in leg lengths}) for the sides whose ankle
    maps to the source's."""
    ch_t = [target.children(j) for j in range(target.num_joints)]
    ch_s = [S.children(j) for j in range(S.num_joints)]
    tracks_s, pts_t = {}, {}
    for s in SIDES:
        chain = [roles_t.get(s + r) for r in ("UpperLeg", "LowerLeg", "Ankle")]
        if None in chain or chain[2] not in pair or not leg_s:
            continue
        a_s = pair[chain[2]]
        pts_t[s] = footlock.foot_points(ch_t, target.end_sites, rest_t, chain[2], rest_up_t)
        tracks_s[s] = footlock.point_tracks(pos_s, rot_s, footlock.foot_points(
            ch_s, S.end_sites, rest_s, a_s, rest_up_s))
    if not tracks_s:
        return {}, {}, {}, {}
    floor = footlock.local_floor(np.min([x @ up_s for tr in tracks_s.values()
                                         for x in tr.values()], axis=0), frame_time)
    contacts, elevation = {}, {}
    for s, tr in tracks_s.items():
        c_s = footlock.detect_contacts(tr, up_s, leg_s, frame_time, floor)
        elevation[s] = (np.min([x @ up_s for x in tr.values()], axis=0) - floor) / leg_s
        c_t = {}
        toe_s = [c_s[k] for k in ("ball", "tip") if k in c_s]
        for k in pts_t[s]:
            if k == "heel" or ("ball" in pts_t[s] and k in c_s):
                c_t[k] = c_s[k]
            elif toe_s:  # the target's one toe point stands for the source's forefoot
                c_t[k] = np.logical_or.reduce(toe_s)
        if c_t and footlock.any_contact(c_t).any():
            contacts[s] = c_t
    pts_t = {s: p for s, p in pts_t.items() if s in contacts}
    return pts_t, contacts, {s: 0.0 for s in contacts}, {s: elevation[s] for s in contacts}


def _lock_feet(target: Skeleton, G: np.ndarray, P: np.ndarray, root_pos: np.ndarray,
               roles_t: dict[str, int], pts_t: dict, contacts: dict, floor: float,
               up: np.ndarray, frame_time: float, elevation: dict):
    """Pin each foot's contact point that is down (see :mod:`armature.retarget.feet`); G is
    changed in place. Returns (root_pos, positions, largest hip drop, {side: largest turn
    of the toe up, degrees})."""
    from scipy.spatial.transform import Rotation

    sides = list(contacts)
    legs = {s: [roles_t[s + r] for r in ("UpperLeg", "LowerLeg", "Ankle")] for s in sides}
    turned = False
    for s in sides:  # a flat planted foot keeps its heading: heel and toe both stay put
        an = legs[s][2]
        sole = footlock.sole_vector(pts_t[s], _rest_of(target), an)
        if sole is None:
            continue
        psi = footlock.planted_yaw(G[:, an], sole, footlock.flat_frames(contacts[s]), up,
                                   frame_time, footlock.any_contact(contacts[s]))
        if np.any(psi):
            R = Rotation.from_rotvec(psi[:, None] * up).as_matrix()
            for j in target.subtree(an):
                G[:, j] = R @ G[:, j]
            turned = True
    if turned:
        P = _positions_from_globals(target, G, root_pos)
    P, toe_up = _toes_up(target, G, P, root_pos, roles_t, pts_t, sides, floor, up, frame_time)

    def state(P):
        out = {}
        for s in sides:
            th, kn, an = legs[s]
            tr = footlock.point_tracks(P, G, pts_t[s])
            low = np.minimum(_lowest(target, P, G, target.subtree(an), up),
                             np.min([x @ up for x in tr.values()], axis=0))
            out[s] = (tr, low)
        return out

    st = state(P)
    locked = {}
    for s in sides:
        tr, low = st[s]
        locked[s] = footlock.lock_targets(P[:, legs[s][2]], tr, contacts[s], floor, up, low,
                                          footlock.settled(elevation[s]))

    def goals(P, st):
        out = {}
        for s in sides:
            an = legs[s][2]
            g, w = footlock.blend_goal(P[:, an], *locked[s], frame_time)
            out[s] = (footlock.above_floor(g, P[:, an], st[s][1], floor, up), w)
        return out

    gw = goals(P, st)
    lengths = [float(sum(np.linalg.norm(target.offsets[j]) for j in legs[s][1:])) for s in sides]
    drop = footlock.hip_drop([P[:, legs[s][0]] for s in sides], [gw[s][0] for s in sides],
                             lengths, [P[:, legs[s][2]] for s in sides],
                             [gw[s][1] for s in sides], up, frame_time)
    if drop.any():
        root_pos = root_pos - np.outer(drop, up)
        P = _positions_from_globals(target, G, root_pos)
        st = state(P)
        gw = goals(P, st)
    for s in sides:
        th, kn, an = legs[s]
        goal, _ = gw[s]
        act = np.linalg.norm(goal - P[:, an], axis=1) > 1e-9 * max(lengths)
        if not act.any():
            continue
        tr = st[s][0]
        fwd = tr["tip"] - tr["heel"] if "tip" in tr and "heel" in tr else None
        r1, r2 = footlock.two_bone_ik(P[act, th], P[act, kn], P[act, an], goal[act],
                                      None if fwd is None else fwd[act])
        below_knee = set(target.subtree(kn))
        below_ankle = set(target.subtree(an))
        for j in target.subtree(th):
            if j in below_ankle:
                continue
            G[act, j] = (r2 if j in below_knee else r1) @ G[act, j]
    P = _positions_from_globals(target, G, root_pos)
    return root_pos, P, float(drop.max(initial=0.0)), toe_up


def _toes_up(target: Skeleton, G: np.ndarray, P: np.ndarray, root_pos: np.ndarray,
             roles_t: dict[str, int], pts_t: dict, sides, floor: float, up: np.ndarray,
             frame_time: float):
    """A long foot rolls less rather than digging its toe into the floor
    (:func:`armature.retarget.feet.toe_clearance`); G is changed in place. Returns
    (positions, {side: largest turn of the toe up, degrees})."""
    from scipy.spatial.transform import Rotation

    toe_up = {}
    for s in sides:
        an = roles_t[s + "Ankle"]
        toe = pts_t[s].get("tip", pts_t[s].get("ball"))
        if toe is None or toe[0] != an:
            continue
        heel = pts_t[s]["heel"][1] if "heel" in pts_t[s] else None
        beta, axis = footlock.toe_clearance(P[:, an], G[:, an], toe[1], floor, up, frame_time,
                                            heel)
        if beta.any():
            R = Rotation.from_rotvec(axis * beta[:, None]).as_matrix()
            for j in target.subtree(an):
                G[:, j] = R @ G[:, j]
            toe_up[s] = float(np.degrees(beta.max()))
    if toe_up:
        P = _positions_from_globals(target, G, root_pos)
    return P, toe_up


def _skate(P: np.ndarray, G: np.ndarray, pts: dict, contacts: dict, up: np.ndarray
           ) -> float | None:
    """Mean horizontal speed of each contact point over its contact frames (units/frame)."""
    speeds = []
    for s, c in contacts.items():
        tr = footlock.point_tracks(P, G, pts[s])
        for k, flags in c.items():
            v = footlock.horizontal_speed(tr[k], up)
            inside = flags.copy()
            inside[0] = False
            inside[1:] &= flags[:-1]  # frame-to-frame moves within a contact
            speeds.append(v[inside])
    v = np.concatenate(speeds) if speeds else np.zeros(0)
    return float(v.mean()) if len(v) else None
