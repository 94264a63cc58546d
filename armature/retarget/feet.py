"""Foot contacts, the floor and foot locking: the contact point that is actually down.

Each foot has up to three *contact points*, rigid on the foot (:func:`foot_points`): the
**heel** (the rest-pose ankle dropped onto the foot's rest-pose sole, i.e. the height of its
lowest point), the **ball** (a toe joint, when the skeleton has one) and the **tip** (the
End Site furthest from the ankle: the canonical skeleton's toe tip). As the foot rolls the
weight passes heel → ball → tip; each point has its own contact flags.

Contacts are read on the **source** (:func:`detect_contacts`): a point is down on frames
where it is slow (smoothed speed under POINT_SLOW_LEGS_PER_S leg lengths per second) and low
(within LOW_LEGS leg lengths of its own low level near that frame; within FOOT_LEGS of its
foot's lowest point, so a raised heel is not down while the toe carries the weight; and
within HIGH_LEGS of the floor near that frame, so a leg held still in the air is not down).
The levels are :func:`local_floor`: a low percentile within ±FLOOR_WINDOW_S, of the point's
own height and of the lowest point of both feet. The point's own level is what makes the
contact read right whatever the point's height above the sole (a heel point is estimated
from the rest pose, a captured foot does not stand as its rest pose does, and the two feet
of a capture can stand centimetres apart in height).
Flickers shorter than MAX_GAP_S are closed and contacts shorter than MIN_CONTACT_S dropped.

The **floor** (:func:`floor_height`) is put under the *flat* planted foot: the median, over
frames where a foot's heel and toe are both down, of the lower of the two — not under the
lowest few per cent of foot heights, which is the toe tip dipping at toe-off. Before that
the feet are made flat where the source's are (:func:`flatten_feet`): one constant pitch
correction per foot, the mean over those frames, since the two skeletons' feet do not slope
alike at rest (the CMU foot bone points ~30° down in stance, a game character's ~15°).

**Locking** (:func:`lock_targets`): during a contact the point that is down is pinned. A
contact starts on the first point down, pinned at its mean horizontal position over its
own contact; when it lifts, the next point still down takes over, pinned where the locked
foot puts it at that frame (so the hand-over is continuous: heel strike → flat foot →
toe-off). The foot keeps the source's orientation, except that a flat planted foot keeps
its heading (:func:`planted_yaw`: a captured flat foot turns a few degrees in place, which
would drag the toe round the pinned heel) and a toe that would dig into the floor is turned
up (:func:`toe_clearance`: a foot longer than the source's rolls less, rather than the knee
bending far from the source's pose to lift it; unlocked feet get this too). Vertically the
lowest foot point is put on the floor. Outside contacts the correction is interpolated
between the neighbouring contacts and faded with a smoothstep over FADE_S (no pops), and a
foot never goes through the floor. When a pinned ankle is out of the leg's reach the hips are lowered just enough
(:func:`hip_drop`), smoothly. The hip–knee–ankle chain reaches its goal with analytic
two-bone IK (:func:`two_bone_ik`) that keeps the knee in the source's plane of bending and
never bends it past straight.

Heights are along the world up axis; speeds in skeleton units per second; rotations are
(…, 3, 3) matrices acting on column vectors.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .rotations import min_rotation, normalize

POINT_SLOW_LEGS_PER_S = 0.4
# The live poser's one-frame ankle test (armature.live.poser: no window to look at)
LOW_FRACTION, SLOW_LEGS_PER_S = 0.06, 0.5
LOW_LEGS = 0.035
FOOT_LEGS = 0.09
HIGH_LEGS = 0.25
FLOOR_WINDOW_S = 1.0
FLOOR_PERCENTILE = 10
SMOOTH_S = 0.02
MIN_CONTACT_S, MAX_GAP_S, FADE_S = 0.05, 0.03, 0.1
MAX_PITCH_DEG = 60.0
MAX_YAW_DEG = 25.0
MAX_TOE_UP_DEG = 45.0
REACH = 0.999  # of the full leg length: the most a pinned leg is stretched
DROP_SMOOTH_S = 0.06
TOE_SMOOTH_S = 0.03
KINDS = ("heel", "ball", "tip")


# -- contact points -----------------------------------------------------------------------

def foot_points(children: list[list[int]], end_sites: dict, rest: np.ndarray, ankle: int,
                up: np.ndarray) -> dict[str, tuple[int, np.ndarray]]:
    """{kind: (joint, offset)} of one foot: ``heel``, ``ball`` (when the ankle has a child
    joint), ``tip`` (when there is an End Site below the ankle); offsets in the joint's rest
    frame (BVH rest rotations are the identity, so rest offsets are world vectors).

    rest: (J, 3) rest positions; up: unit world up of the rest pose."""
    below, stack = [], [ankle]
    while stack:
        j = stack.pop()
        below.append(j)
        stack.extend(children[j])
    pts = [rest[j] for j in below] + [rest[j] + np.asarray(end_sites[j], float)
                                      for j in below if j in end_sites]
    sole = min(float(p @ up) for p in pts)
    out = {"heel": (ankle, -(float(rest[ankle] @ up) - sole) * up)}
    if len(below) > 1:
        out["ball"] = (below[1], np.zeros(3))
    tips = [(float(np.linalg.norm(rest[j] + end_sites[j] - rest[ankle])), j)
            for j in below if j in end_sites]
    if tips:
        j = max(tips)[1]
        out["tip"] = (j, np.asarray(end_sites[j], float))
    return out


def point_tracks(P: np.ndarray, G: np.ndarray, pts: dict[str, tuple[int, np.ndarray]]
                 ) -> dict[str, np.ndarray]:
    """{kind: (F, 3) world track} from positions P (F, J, 3) and global rotations G."""
    return {k: P[:, j] + G[:, j] @ off for k, (j, off) in pts.items()}


# -- contacts -----------------------------------------------------------------------------

def _clean(c: np.ndarray, frame_time: float) -> np.ndarray:
    gap = max(1, int(round(MAX_GAP_S / frame_time)))
    short = max(2, int(round(MIN_CONTACT_S / frame_time)))
    c = ndimage.binary_closing(np.pad(c, gap), structure=np.ones(2 * gap + 1))[gap:-gap]
    return ndimage.binary_opening(np.pad(c, short), structure=np.ones(short))[short:-short]


def local_floor(lowest: np.ndarray, frame_time: float) -> np.ndarray:
    """(F,) the floor's height near each frame: the FLOOR_PERCENTILE-th percentile, within
    ±FLOOR_WINDOW_S, of ``lowest`` (F,), the lowest foot point of both feet per frame. A
    toe dipping through the floor for a moment, a flight phase or a raised leg do not move
    it; a capture floor that is not level (CMU's drifts by ~2 % of a leg along a walk) is
    followed."""
    window = min(2 * int(round(FLOOR_WINDOW_S / frame_time)) + 1, 2 * len(lowest) + 1)
    return ndimage.percentile_filter(lowest, FLOOR_PERCENTILE, size=window, mode="nearest")


def detect_contacts(tracks: dict[str, np.ndarray], up: np.ndarray, leg: float,
                    frame_time: float, floor: np.ndarray | None = None
                    ) -> dict[str, np.ndarray]:
    """{kind: (F,) bool} contact flags of one source foot's points (see the module
    docstring); ``floor``: (F,) :func:`local_floor` (default: from these points alone)."""
    out = {}
    F = len(next(iter(tracks.values()))) if tracks else 0
    if F < 3 or leg <= 0:
        return {k: np.zeros(F, bool) for k in tracks}
    if floor is None:
        floor = local_floor(np.min([x @ up for x in tracks.values()], axis=0), frame_time)
    sigma = max(SMOOTH_S / frame_time, 0.5)
    foot = np.min([x @ up for x in tracks.values()], axis=0)
    for k, x in tracks.items():
        h = x @ up
        xs = ndimage.gaussian_filter1d(x, sigma, axis=0, mode="nearest")
        speed = np.linalg.norm(np.gradient(xs, axis=0), axis=1) / frame_time
        own = local_floor(h, frame_time)
        c = (speed < POINT_SLOW_LEGS_PER_S * leg) & (h - own < LOW_LEGS * leg) & \
            (h - foot < FOOT_LEGS * leg) & (h - floor < HIGH_LEGS * leg)
        out[k] = _clean(c, frame_time)
    return out


def any_contact(c: dict[str, np.ndarray]) -> np.ndarray:
    return np.logical_or.reduce(list(c.values()))


def flat_frames(c: dict[str, np.ndarray]) -> np.ndarray:
    """(F,) frames where the heel and a toe point (ball or tip) are both down."""
    toe = [c[k] for k in ("ball", "tip") if k in c]
    if "heel" not in c or not toe:
        return np.zeros(len(next(iter(c.values()))), bool)
    return c["heel"] & np.logical_or.reduce(toe)


# -- floor and flat feet ------------------------------------------------------------------

def floor_height(tracks: dict[str, dict[str, np.ndarray]],
                 contacts: dict[str, dict[str, np.ndarray]], up: np.ndarray
                 ) -> tuple[float, str] | None:
    """(height, how) of the floor the motion stands on: under the flat planted feet; else
    the median height of the points while down; None without contacts.

    tracks / contacts: {side: {kind: ...}} of the target feet and the source contacts."""
    flat, down = [], []
    for s, c in contacts.items():
        tr = tracks[s]
        f = flat_frames(c)
        if f.any():
            toe = [k for k in ("ball", "tip") if k in tr]
            low = np.minimum(tr["heel"][f] @ up, np.min([tr[k][f] @ up for k in toe], axis=0))
            flat.append(low)
        for k, flags in c.items():
            if flags.any():
                down.append(tr[k][flags] @ up)
    if flat and sum(len(v) for v in flat) >= 3:
        return float(np.median(np.concatenate(flat))), "flat feet"
    if down:
        return float(np.median(np.concatenate(down))), "contact points"
    return None


def sole_vector(pts: dict[str, tuple[int, np.ndarray]], rest: np.ndarray, ankle: int
                ) -> np.ndarray | None:
    """Heel → toe vector of one foot in the ankle's frame (rest pose): to the tip when its
    End Site hangs on the ankle itself, else to the ball (a toe joint bends on its own)."""
    if "heel" not in pts:
        return None
    if "tip" in pts and pts["tip"][0] == ankle:
        toe = pts["tip"][1]
    elif "ball" in pts:
        toe = rest[pts["ball"][0]] - rest[ankle]
    else:
        return None
    v = toe - pts["heel"][1]
    return v if np.linalg.norm(v) > 1e-12 else None


def flatten_feet(G: np.ndarray, ankle: int, below: list[int], sole: np.ndarray,
                 flat: np.ndarray, up: np.ndarray) -> float:
    """Turn one target foot (the ankle and the joints ``below`` it, in place in G (F, J, 3,
    3)) by one constant local rotation so that its heel → toe line ``sole`` (ankle frame)
    is level, on average, on the ``flat`` frames. Returns the correction in degrees (0 when
    none applies; none above MAX_PITCH_DEG)."""
    if flat.sum() < 3:
        return 0.0
    Ga = G[flat, ankle]
    w = Ga @ sole
    level = w - np.outer(w @ up, up)
    ok = np.linalg.norm(level, axis=1) > 1e-6 * np.linalg.norm(sole)
    if not ok.any():
        return 0.0
    want = np.einsum("fji,fj->fi", Ga[ok], normalize(level[ok]))  # Gᵀ · level: ankle frame
    R = min_rotation(normalize(sole), normalize(want.mean(axis=0)))
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    if angle < 0.05 or angle > MAX_PITCH_DEG:
        return 0.0
    world = G[:, ankle] @ R @ np.swapaxes(G[:, ankle], -1, -2)
    for j in below:
        G[:, j] = world @ G[:, j]
    return angle


# -- locking ------------------------------------------------------------------------------

def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    labels, n = ndimage.label(flags)
    return [(int(s.start), int(s.stop)) for (s,) in ndimage.find_objects(labels)] if n else []


def settled(elevation: np.ndarray) -> np.ndarray:
    """(F,) how far (0..1) a planted foot is put down on the floor, from the source foot's
    ``elevation`` (F,) above the source's local floor, in leg lengths: fully up to
    2 × LOW_LEGS, not at all from 4 × LOW_LEGS (a foot the actor rests on a step, or a capture
    whose two feet stand centimetres apart: pulling it down would bend the other leg's
    knee or drop the hips far from the source's pose)."""
    return np.clip(2.0 - elevation / (2.0 * LOW_LEGS), 0.0, 1.0)


def lock_targets(ankle: np.ndarray, tracks: dict[str, np.ndarray],
                 contacts: dict[str, np.ndarray], floor: float, up: np.ndarray,
                 lowest: np.ndarray, settle: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(locked (F, 3), inside (F,)): where the ankle must be on contact frames so that the
    point that is down stays put and the foot's lowest point is on the floor.

    ankle: (F, 3) free ankle track; tracks: {kind: (F, 3)} its contact points (rigid with
    the ankle); contacts: {kind: (F,)} flags; lowest: (F,) the foot's lowest height;
    settle: (F,) :func:`settled` (default: all the way down)."""
    kinds = [k for k in KINDS if k in tracks and k in contacts]
    F = len(ankle)
    locked = ankle.copy()
    if not kinds:
        return locked, np.zeros(F, bool)
    flags = np.stack([contacts[k] for k in kinds])
    inside = flags.any(axis=0)
    rel = {k: tracks[k] - ankle for k in kinds}
    flat_rel = {k: r - np.outer(r @ up, up) for k, r in rel.items()}
    horiz = ankle - np.outer(ankle @ up, up)
    # run end (exclusive) of each kind's contact starting at or containing each frame
    run_end = np.zeros((len(kinds), F), int)
    for i in range(len(kinds)):
        for a, b in _runs(flags[i]):
            run_end[i, a:b] = b
    for a, b in _runs(inside):
        pivot, pin = -1, None
        for f in range(a, b):
            if pivot < 0 or not flags[pivot, f]:
                down = np.nonzero(flags[:, f])[0]
                new = int(down[np.argmax(run_end[down, f])])
                k = kinds[new]
                if pivot < 0:  # first point down: its mean free position over its contact
                    e = run_end[new, f]
                    pin = (horiz[f:e] + flat_rel[k][f:e]).mean(axis=0)
                else:  # hand-over: where the locked foot has it now
                    pin = locked[f - 1] - np.outer(locked[f - 1] @ up, up)[0] + flat_rel[k][f - 1]
                pivot = new
            locked[f] = pin - flat_rel[kinds[pivot]][f]
    locked = locked - np.outer(locked @ up, up)  # horizontal part only, then the height:
    down = floor - lowest if settle is None else (floor - lowest) * settle
    locked += np.outer(ankle @ up + down, up)
    locked[~inside] = ankle[~inside]
    return locked, inside


def faded(values: np.ndarray, inside: np.ndarray, frame_time: float
          ) -> tuple[np.ndarray, np.ndarray]:
    """(values (F, ...), weight (F,)): ``values`` on the ``inside`` frames; outside, linearly
    interpolated between the neighbouring inside frames' values and faded to zero with a
    smoothstep over FADE_S, so the result is continuous with a continuous slope."""
    F = len(values)
    if not inside.any():
        return np.zeros_like(values), np.zeros(F)
    t = np.arange(F)
    idx = np.nonzero(inside)[0]
    flat = values.reshape(F, -1)
    full = np.stack([np.interp(t, idx, flat[idx, c]) for c in range(flat.shape[1])], axis=1)
    full = full.reshape(values.shape)
    full[inside] = values[inside]
    dist = ndimage.distance_transform_edt(~inside)
    fade = max(1, int(round(FADE_S / frame_time)))
    s = np.clip(1.0 - dist / (fade + 1), 0.0, 1.0)
    weight = s * s * (3 - 2 * s)
    return full * weight.reshape((F,) + (1,) * (values.ndim - 1)), weight


def blend_goal(ankle: np.ndarray, locked: np.ndarray, inside: np.ndarray, frame_time: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """(goal (F, 3), weight (F,)): the locked position inside contacts; outside, the
    correction interpolated between the neighbouring contacts' and faded out (:func:`faded`)."""
    off, weight = faded(locked - ankle, inside, frame_time)
    return ankle + off, weight


def _heading(v: np.ndarray, up: np.ndarray) -> np.ndarray:
    e1 = np.eye(3)[int(np.argmin(np.abs(up)))]
    e1 = normalize(e1 - (e1 @ up) * up)
    e2 = np.cross(up, e1)
    return np.arctan2(v @ e2, v @ e1)


def planted_yaw(G_ankle: np.ndarray, sole: np.ndarray, flat: np.ndarray, up: np.ndarray,
                frame_time: float, planted: np.ndarray | None = None) -> np.ndarray:
    """(F,) turn (radians, about up) that holds a flat planted foot's heading still: on each
    run of ``flat`` frames the foot keeps its mean heading over the run (so the heel and the
    toe both stay put), faded in and out around it; at most MAX_YAW_DEG (softly). With
    ``planted`` (F,) (any point of the foot down), flat runs within one contact are held as
    one, the frames between them included (a flat foot whose heel or toe reads as lifted
    for a moment does not turn)."""
    F = len(G_ankle)
    psi = np.zeros(F)
    if not flat.any():
        return psi
    if planted is not None:  # one hold from the first to the last flat frame of a contact
        labels, _ = ndimage.label(planted)
        held = np.zeros(F, bool)
        for (sl,) in ndimage.find_objects(labels):
            idx = np.nonzero(flat[sl])[0]
            if len(idx):
                held[sl.start + idx[0]:sl.start + idx[-1] + 1] = True
        flat = held
    w = G_ankle @ sole
    theta = _heading(w - np.outer(w @ up, up), up)
    labels, n = ndimage.label(flat)
    for (sl,) in ndimage.find_objects(labels):
        mean = np.arctan2(np.sin(theta[sl]).mean(), np.cos(theta[sl]).mean())
        psi[sl] = np.angle(np.exp(1j * (mean - theta[sl])))
    limit = np.radians(MAX_YAW_DEG)
    psi = limit * np.tanh(psi / limit)
    out, _ = faded(psi, flat, frame_time)
    return out


def toe_clearance(ankle: np.ndarray, G_ankle: np.ndarray, toe: np.ndarray, floor: float,
                  up: np.ndarray, frame_time: float, heel: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(angle (F,), axis (F, 3)): the least turn of the foot about its lateral axis at the
    ankle (+ = toe up) that keeps its toe point (``toe``: offset in the ankle's frame) out of
    the floor — but no higher than its ``heel`` point (offset; a foot sunk as a whole is not
    tilted) —, at most MAX_TOE_UP_DEG, smoothed like :func:`hip_drop` (over TOE_SMOOTH_S).

    A foot much longer than the source's (a cartoon character's) rolled as far as the
    source's would dig its toe into the floor; turning the foot keeps the legs as the source
    moves them, where lifting the ankle would bend the knee far from the source's pose."""
    F = len(ankle)
    v = G_ankle @ toe
    level = v - np.outer(v @ up, up)
    fwd = normalize(level)
    axis = normalize(np.cross(fwd, up))
    x = np.einsum("fi,fi->f", v, fwd)
    y = v @ up
    c = floor - ankle @ up  # the height the toe must keep, relative to the ankle
    if heel is not None:
        c = np.minimum(c, (G_ankle @ heel) @ up)
    r = np.hypot(x, y)
    # turning by b towards up: y' = x sin b + y cos b = r sin(b + theta)
    theta = np.arctan2(y, x)
    b = np.arcsin(np.clip(c / np.maximum(r, 1e-12), -1.0, 1.0)) - theta
    b = np.where((y < c) & (x > 0) & (np.linalg.norm(level, axis=1) > 1e-9 * r),
                 np.clip(b, 0.0, np.radians(MAX_TOE_UP_DEG)), 0.0)
    if not b.any():
        return np.zeros(F), axis
    k = max(1, int(round(TOE_SMOOTH_S / frame_time)))
    b = ndimage.maximum_filter1d(b, 2 * k + 1, mode="nearest")
    return ndimage.gaussian_filter1d(b, k / 2.0, mode="nearest"), axis


def above_floor(goal: np.ndarray, ankle: np.ndarray, lowest: np.ndarray, floor: float,
                up: np.ndarray) -> np.ndarray:
    """The goal raised where it would put the foot's lowest point under the floor."""
    low = lowest + (goal - ankle) @ up
    return goal + np.outer(np.maximum(floor - low, 0.0), up)


def hip_drop(hips: list[np.ndarray], goals: list[np.ndarray], lengths: list[float],
             free: list[np.ndarray], weights: list[np.ndarray], up: np.ndarray,
             frame_time: float) -> np.ndarray:
    """(F,) how far to lower the hips (along -up) so that each leg reaches its goal: a leg is
    stretched at most to REACH of its length, or as far as the free pose had it; smoothed
    (a running maximum, then a Gaussian) so the hips move without a jerk."""
    F = len(hips[0])
    need = np.zeros(F)
    for hip, goal, L, ank, w in zip(hips, goals, lengths, free, weights, strict=True):
        v = goal - hip
        d_free = np.linalg.norm(ank - hip, axis=1)
        r = np.minimum(np.maximum(d_free, REACH * L), L)
        b = v @ up
        disc = b * b - (v * v).sum(axis=1) + r * r
        far = (v * v).sum(axis=1) > r * r
        drop = np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0.0)), -b)
        need = np.maximum(need, np.where(far & (w > 0), np.maximum(drop, 0.0) * w, 0.0))
    if not need.any():
        return need
    k = max(1, int(round(DROP_SMOOTH_S / frame_time)))
    need = ndimage.maximum_filter1d(need, 2 * k + 1, mode="nearest")
    return ndimage.gaussian_filter1d(need, k / 2.0, mode="nearest")


def two_bone_ik(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, goal: np.ndarray,
                forward: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (R_thigh, R_shin_total), each (F, 3, 3), that move the ankle to ``goal``
    (clamped to the reachable range: never past a straight knee) with bone lengths kept:
    the thigh and everything below it turns by R_thigh about the hip; the shin ends up
    turned by R_shin_total.

    The knee stays in its plane of bending: it bends towards where it points in the pose
    given, or — for a (nearly) straight leg, where that plane is undefined — towards
    ``forward`` (F, 3) (the foot's forward direction), blended continuously."""
    l1 = np.linalg.norm(knee - hip, axis=1)
    l2 = np.linalg.norm(ankle - knee, axis=1)
    to_goal = goal - hip
    d = np.linalg.norm(to_goal, axis=1)
    e = normalize(to_goal)
    lo, hi = np.abs(l1 - l2) * (1 + 1e-6) + 1e-9, (l1 + l2) * (1 - 1e-6)
    d = np.clip(d, lo, hi)
    bend = knee - hip
    if forward is not None:  # a small pull towards the toes decides only a straight leg
        bend = bend + 0.02 * l1[:, None] * normalize(forward)
    pole = bend - np.einsum("fi,fi->f", bend, e)[:, None] * e
    pole_ok = np.linalg.norm(pole, axis=1) > 1e-9 * np.maximum(l1, 1e-12)
    fallback = normalize(ankle - hip)
    fb_pole = knee - hip - np.einsum("fi,fi->f", knee - hip, fallback)[:, None] * fallback
    pole = np.where(pole_ok[:, None], pole, fb_pole)
    pole = normalize(pole)
    cos_a = np.clip((l1**2 + d**2 - l2**2) / (2 * np.maximum(l1 * d, 1e-12)), -1, 1)
    sin_a = np.sqrt(1 - cos_a**2)
    new_knee = hip + l1[:, None] * (cos_a[:, None] * e + sin_a[:, None] * pole)
    new_ankle = hip + d[:, None] * e
    r1 = min_rotation(normalize(knee - hip), normalize(new_knee - hip))
    shin = np.einsum("fij,fj->fi", r1, ankle - knee)
    r2 = min_rotation(normalize(shin), normalize(new_ankle - new_knee)) @ r1
    return r1, r2


def horizontal_speed(track: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(F,) horizontal distance moved since the previous frame (0 for frame 0)."""
    horiz = track - np.outer(track @ up, up)
    out = np.zeros(len(track))
    out[1:] = np.linalg.norm(np.diff(horiz, axis=0), axis=1)
    return out
