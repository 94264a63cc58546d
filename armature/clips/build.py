"""Build the product's clip library (``armature/clips/data``) from the CMU takes of the
shared data folder: the shipped BVH files and ``clips.json`` are this module's output, not
hand edits. Run ``python -m armature.clips.build SOURCE_DIR [-o OUT_DIR]``.

What it does to each take (all Y-up, in the file's own units and frame rate):

1. **Cut the converter's lead-in** (:func:`continuous_start`). cgspeed's conversion puts a
   zero-rotation rest pose in frame 0 and, in the Daz-friendly release, an ease-in of about
   7 frames from that pose into the capture. The rule: the pose change of a step is the mean
   over joints of how far each joint moves relative to the root, ``s(t) = mean_j
   |L[t+1, j] - L[t, j]|``; step t is *continuous* when ``s(t)`` is at most
   :data:`CUT_RATIO` (2.5) times the median of the :data:`CUT_WINDOW` (12, 0.1 s) steps
   after it (the clip's own typical change there). The clip starts at the first frame
   from which 12 steps in a row are continuous. On these takes the ease-in's steps are
   2.7-140 times the typical change and the capture's first 20 steps at most 2.0 times.
2. **Motionless joints** (fingers, thumbs, eyes: the CMU capture has no markers on them):
   a joint whose local rotation and translation stay within :data:`STILL_DEG` /
   :data:`STILL_UNITS` over the whole clip is motionless. ``motionless="drop"`` removes
   every joint whose whole subtree is motionless, and its parent gains an End Site at the
   mean rest position of the removed joints and End Sites (the direction a retargeter
   reads from a subtree); ``"keep"`` keeps them at their constant (rest) rotation.
   Motionless joints inside a chain (Daz collars and buttocks, mb2 hip joints and collars)
   are always kept: their children move. **Drop won** (:func:`compare_motionless`): onto
   the generated mannequin and development skeletons the retargeted joint positions are
   identical either way (0 % of the height apart, with or without the new End Sites),
   while the Daz takes go from 43 to 21 joints and their files from 460 to 237 kB (walk).
3. **Loops** for cyclic clips (:func:`make_loop`): the gait period from the pose distance
   against lag, then the pair of frames one or more whole periods apart whose poses and
   velocities match best; the cut cycle's last :data:`BLEND_S` seconds are cross-faded
   (smoothstep, slerp per joint) into the frames that lead into its first frame, carried
   along by the cycle's root travel, so the wrap is the capture's own step. The root's
   heading drift over the cycle is spread over it, so the loop walks straight; the
   **in-place** variant also removes the cycle's mean horizontal travel (the pelvis keeps
   its sway), as Mixamo's "In Place".
4. :func:`seam_report`: the position and velocity jump at the wrap against the clip's own
   99th-percentile frame-to-frame change (pose relative to the root in its heading frame,
   root height and horizontal speed, heading rate).

The root's rotation order (``Zrotation Yrotation Xrotation``) differs from the other
joints' ``ZXY`` in the Daz files (mb2 files are ZYX throughout); every joint keeps its own
order on write, and frames that are only cut keep their original channel values. The frame rate is
the take's (120 fps; the header's rounded ``0.00833333`` is written as 1/120 s).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from armature.bvh import EulerCache, Motion, Skeleton, global_positions, read_bvh, slerp, write_bvh
from armature.bvh.fk import rest_positions

CUT_RATIO = 2.5
CUT_WINDOW = 12
STILL_DEG = 1e-3
STILL_UNITS = 1e-4
BLEND_S = 0.2
PERIOD_RANGE_S = (0.4, 2.0)
PERIOD_TOLERANCE = 0.15
VELOCITY_TAU_S = 0.1
DECIMALS = 4
UP = 1  # every CMU take here is Y-up (checked in build_clip)


@dataclass
class Spec:
    """One shipped clip: ``file`` of the source folder, the CMU trial and index text."""

    name: str
    file: str
    title: str
    trial: str
    cmu_description: str
    description: str
    cyclic: bool = False
    tags: tuple[str, ...] = ()
    notes: dict = field(default_factory=dict)


SPECS = [
    Spec("walk", "walk.bvh", "Walk", "16_15", "walk (Subject #16: run, jump, walk)",
         "Straight walk along +Z at about 1.1 m/s, stride period 1.1-1.2 s.",
         cyclic=True, tags=("locomotion",)),
    Spec("run", "run.bvh", "Run", "16_36", "run/jog (Subject #16)",
         "Straight jog at about 2.6 m/s with flight phases, stride period 0.69 s.",
         cyclic=True, tags=("locomotion",)),
    Spec("walk_02_01", "mb2_extra/walk_02_01_mb2.bvh", "Walk (subject 2)", "02_01",
         "walk (Subject #2: various expressions and human behaviors)",
         "Straight walk at about 1.2 m/s by another subject (MotionBuilder-friendly skeleton).",
         cyclic=True, tags=("locomotion",)),
    Spec("jump_forward", "jump_forward.bvh", "Forward jump", "13_32",
         "forward jump (Subject #13: various everyday behaviors)",
         "Crouch, two-foot take-off, 0.5 s in the air, landing about 1.2 m further forward.",
         tags=("jump",)),
    Spec("jump_in_place", "jump_in_place.bvh", "Jump in place", "13_39", "jump (Subject #13)",
         "Crouch, then a vertical jump of about 0.56 s in the air, landing where it took off.",
         tags=("jump",)),
    Spec("dance", "dance.bvh", "Dance", "05_14",
         "dance - retire derriere, attitude/arabesque (Subject #5: modern dance)",
         "Modern-dance phrase travelling 4.2 m: the left leg raised to hip height or higher, "
         "arms overhead, turns up to 34 degrees.", tags=("dance",)),
    Spec("kick", "kick.bvh", "Soccer kick", "10_02", "soccer - kick ball (Subject #10: kick soccer ball)",
         "Stands about 2 s, steps in and kicks with the right foot, then turns about 80 degrees "
         "and steps away.", tags=("sport",)),
    Spec("wave", "wave.bvh", "Wave hello", "141_16",
         "Wave Hello (Subject #141: General Subject Capture)",
         "Stands and waves with the right hand raised to head height.", tags=("gesture",),
         notes={"fps": "the file says 120 fps and is kept so; the waving rate (4.7 Hz at 120, "
                       "2.35 Hz at 60) suggests it was captured at 60 fps: pass fps or play "
                       "it at half speed for a natural wave"}),
    Spec("crouch_idle", "idle.bvh", "Crouched idle", "140_07",
         "Idle (Subject #140: Getting Up From Ground)",
         "Not an upright idle: holds a half-crouched stance (knees bent about 65 degrees, "
         "trunk leaning 35-40 degrees forward) with slow weight shifts.", tags=("idle",)),
    Spec("sit", "sit.bvh", "Sit down and get up", "143_18",
         "Sit Down And Get Up (Subject #143: General Subject Capture)",
         "Two sit-down / stand-up cycles on a seat (the seat is not in the data), starting "
         "and ending upright.", tags=("everyday",),
         notes={"fps": "the file says 120 fps and is kept so; each stand-up then takes 0.25 s, "
                       "which suggests a 60 fps capture: play it at half speed for a natural "
                       "pace"}),
]

SOURCE = "CMU Graphics Lab Motion Capture Database (mocap.cs.cmu.edu), BVH conversion by Bruce Hahne (cgspeed)"
LICENCE_FILE = "LICENSE-CMU.txt"


# -- features -------------------------------------------------------------------------------

def _yaw(q_root: np.ndarray) -> np.ndarray:
    """(F,) heading of the root about +Y in radians: the angle of its local +Z axis
    projected on the floor."""
    z = Rotation.from_quat(q_root).apply([0.0, 0.0, 1.0])
    return np.unwrap(np.arctan2(z[:, 0], z[:, 2]))


def _yaw_quat(angle: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.outer(angle, [0.0, 1.0, 0.0])).as_quat()


def pose_features(motion: Motion) -> np.ndarray:
    """(F, J + 2, 3) travel-invariant per-frame quantities in the file's units: every joint
    (and End Site-free) position relative to the root, in the root's heading frame; then the
    root's height and its horizontal velocity in its heading frame times one frame time
    (a displacement, comparable with the joints'), and the heading rate times the body's
    size (also a displacement)."""
    P = global_positions(motion)
    root = motion.skeleton.roots[0]
    yaw = _yaw(motion.rotations[:, root])
    inv = Rotation.from_rotvec(np.outer(-yaw, [0.0, 1.0, 0.0]))
    F, J, _ = P.shape
    rel = P - P[:, root:root + 1]
    L = np.einsum("fij,fkj->fki", inv.as_matrix(), rel)
    vel = np.gradient(P[:, root], axis=0)
    vel[:, UP] = 0.0
    vel = np.einsum("fij,fj->fi", inv.as_matrix(), vel)
    size = float(np.ptp(rel[..., UP])) or 1.0
    extra = np.zeros((F, 2, 3))
    extra[:, 0, UP] = P[:, root, UP]
    extra[:, 0, [0, 2]] = vel[:, [0, 2]]
    extra[:, 1, 0] = np.gradient(yaw) * size
    return np.concatenate([L, extra], axis=1)


def pose_change(motion: Motion) -> np.ndarray:
    """(F-1,) mean over joints of the root-relative displacement between frames (the
    change the lead-in rule compares)."""
    P = global_positions(motion)
    root = motion.skeleton.roots[0]
    L = P - P[:, root:root + 1]
    return np.linalg.norm(np.diff(L, axis=0), axis=2).mean(axis=1)


# -- 1. the lead-in --------------------------------------------------------------------------

def continuous_start(motion: Motion, ratio: float = CUT_RATIO, window: int = CUT_WINDOW) -> int:
    """The first frame where the motion becomes continuous (see the module docstring):
    the first t from which ``window`` steps in a row each change the pose by at most
    ``ratio`` times the median of the ``window`` steps after them."""
    s = pose_change(motion)
    n = len(s) - 2 * window
    if n <= 0:
        return 0
    typical = np.array([np.median(s[t + 1:t + 1 + window]) for t in range(n + window - 1)])
    ok = s[:len(typical)] <= ratio * typical
    for t in range(n):
        if ok[t:t + window].all():
            return t
    raise ValueError("the motion never becomes continuous")


def cut(motion: Motion, start: int, stop: int | None = None) -> Motion:
    """Frames ``start:stop``; the Euler angles read from the file travel with them, so the
    kept frames are written back with their original channel values."""
    sl = slice(start, stop)
    cache = None
    if motion.source_euler is not None:
        cache = EulerCache(motion.source_euler.orders, motion.source_euler.angles[sl].copy())
    return Motion(motion.skeleton, motion.frame_time, motion.rotations[sl].copy(),
                  motion.translations[sl].copy(), cache)


# -- 2. motionless joints --------------------------------------------------------------------

def motionless_joints(motion: Motion) -> np.ndarray:
    """(J,) bool: the joint's local rotation stays within STILL_DEG and its local
    translation within STILL_UNITS of frame 0's over the whole clip."""
    q = motion.rotations
    d = Rotation.from_quat(q.reshape(-1, 4)).inv() * Rotation.from_quat(
        np.repeat(q[:1], len(q), axis=0).reshape(-1, 4))
    ang = np.degrees(d.magnitude()).reshape(q.shape[:2]).max(axis=0)
    tr = np.abs(motion.translations - motion.translations[:1]).max(axis=(0, 2))
    return (ang <= STILL_DEG) & (tr <= STILL_UNITS)


def drop_motionless(motion: Motion, end_sites: bool = True) -> tuple[Motion, list[str]]:
    """The motion without every joint whose whole subtree is motionless (the root's and
    mapped chains' joints always stay); a parent left childless gets an End Site at the
    mean rest position (relative to it) of what was removed below it."""
    S = motion.skeleton
    still = motionless_joints(motion)
    J = S.num_joints
    whole = still.copy()
    for j in range(J - 1, -1, -1):  # children come after parents
        for c in S.children(j):
            whole[j] &= whole[c]
    drop = whole.copy()
    drop[S.roots] = False
    keep = ~drop
    rest = rest_positions(S)
    new_index = -np.ones(J, dtype=np.int64)
    new_index[keep] = np.arange(int(keep.sum()))
    ends: dict[int, np.ndarray] = {}
    for j in np.flatnonzero(keep):
        if j in S.end_sites:
            ends[int(new_index[j])] = S.end_sites[j]
            continue
        if end_sites and S.children(j) and not any(keep[c] for c in S.children(j)):
            pts, stack = [], list(S.children(j))
            while stack:
                c = stack.pop()
                pts.append(rest[c])
                if c in S.end_sites:
                    pts.append(rest[c] + S.end_sites[c])  # rest rotations are identity
                stack.extend(S.children(c))
            ends[int(new_index[j])] = np.mean(pts, axis=0) - rest[j]
    parents = [int(new_index[S.parents[j]]) if S.parents[j] >= 0 else -1 for j in np.flatnonzero(keep)]
    skel = Skeleton([S.names[j] for j in np.flatnonzero(keep)], parents, S.offsets[keep],
                    [S.channels[j] for j in np.flatnonzero(keep)], ends)
    cache = None
    if motion.source_euler is not None:
        src = motion.source_euler
        cache = EulerCache([src.orders[j] for j in np.flatnonzero(keep)], src.angles[:, keep].copy())
    out = Motion(skel, motion.frame_time, motion.rotations[:, keep], motion.translations[:, keep], cache)
    return out, [S.names[j] for j in np.flatnonzero(drop)]


def compare_motionless(motion: Motion, target: Skeleton) -> dict:
    """Retarget the clip onto ``target`` with its motionless subtrees kept at rest, dropped
    (their parent given an End Site), and dropped bare; per variant the retarget's time,
    the file size, the joint count and the largest difference of the result's joint
    positions from the kept variant's, in % of the target's height (0: the retargeter reads
    the same directions)."""
    import time

    from armature.bvh import format_bvh
    from armature.retarget import retarget

    dropped, names = drop_motionless(motion)
    bare, _ = drop_motionless(motion, end_sites=False)
    out = {}
    res = {}
    for label, m in (("keep", motion), ("drop", dropped), ("drop_without_end_sites", bare)):
        t0 = time.perf_counter()
        r, rep = retarget(target, m)
        res[label] = global_positions(r)
        out[label] = {"joints": m.skeleton.num_joints, "seconds": round(time.perf_counter() - t0, 3),
                      "bytes": len(format_bvh(m, decimals=DECIMALS)),
                      "bone_error_p95_deg": round(max(v["p95"] for v in rep["bone_error_deg"].values()), 3)}
    height = float(np.ptp(rest_positions(target)[:, UP])) or 1.0
    for label in ("drop", "drop_without_end_sites"):
        diff = np.linalg.norm(res["keep"] - res[label], axis=2).max()
        out[label]["max_difference_from_keep_pct_height"] = round(float(100 * diff / height), 6)
    out["dropped"] = names
    return out


# -- 3. loops --------------------------------------------------------------------------------

def _feature_vectors(motion: Motion) -> np.ndarray:
    """(F, D) pose + velocity vector per frame for matching (positions over body size)."""
    f = pose_features(motion)
    size = float(np.ptp(f[:, :-2, UP])) or 1.0
    tau = max(1, int(round(VELOCITY_TAU_S / motion.frame_time)))
    v = np.gradient(f, axis=0) * tau
    return np.concatenate([f.reshape(len(f), -1), v.reshape(len(f), -1)], axis=1) / size


def gait_period(motion: Motion) -> int:
    """Frames per gait cycle: the first lag in PERIOD_RANGE_S at which the mean pose
    distance between frames that far apart has a clear minimum."""
    X = _feature_vectors(motion)
    lo, hi = (int(round(s / motion.frame_time)) for s in PERIOD_RANGE_S)
    hi = min(hi, len(X) - 2)
    lags = np.arange(lo, hi + 1)
    d = np.array([np.mean(np.sum((X[lag:] - X[:-lag]) ** 2, axis=1)) for lag in lags])
    # the first clear minimum: a local minimum within a quarter of the range of the
    # deepest (a half-cycle mirrors left and right, so it is not one; two cycles match as
    # well as one)
    deep = d.min() + 0.25 * (d.max() - d.min())
    local = (d <= np.roll(d, 1)) & (d <= np.roll(d, -1)) & (d <= deep)
    local[[0, -1]] = False
    return int(lags[np.flatnonzero(local)[0]] if local.any() else lags[int(np.argmin(d))])


def cycle_candidates(motion: Motion, blend: int, count: int = 12) -> list[tuple[int, int, int, float]]:
    """[(i, j, cycles, distance)], best first: for every lag within PERIOD_TOLERANCE of a
    whole number of gait periods, the frames i < j = i + lag (with ``blend`` frames before
    i to fade into) at each local minimum of the pose + velocity distance; the ``count``
    closest."""
    X = _feature_vectors(motion)
    F = len(X)
    period = gait_period(motion)
    found = []
    n = 1
    while n * period * (1 - PERIOD_TOLERANCE) < F - blend:
        lo = int(np.floor(n * period * (1 - PERIOD_TOLERANCE)))
        hi = int(np.ceil(n * period * (1 + PERIOD_TOLERANCE)))
        for lag in range(max(lo, blend + 1), hi + 1):
            if blend + lag >= F:
                break
            d = np.sum((X[blend + lag:] - X[blend:F - lag]) ** 2, axis=1)
            for k in np.flatnonzero((d <= np.roll(d, 1)) & (d <= np.roll(d, -1))):
                found.append((blend + int(k), blend + int(k) + lag, n, float(d[k])))
        n += 1
    if not found:
        raise ValueError("the clip is too short for a whole gait cycle and its blend")
    return sorted(found, key=lambda c: c[3])[:count]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def make_loop(motion: Motion, in_place: bool = False, blend_s: float = BLEND_S) -> tuple[Motion, dict]:
    """A seamless cycle of ``motion`` (see the module docstring) and what was done: the
    source frames ``[i, j)``, the cycles, the heading drift removed (degrees per cycle) and
    the travel per cycle (file units). Of the best-matching frame pairs
    (:func:`cycle_candidates`), the one whose seam is smallest against the clip's own
    change (:func:`seam_report`) is kept."""
    B = max(2, int(round(blend_s / motion.frame_time)))
    best = None
    for i, j, cycles, dist in cycle_candidates(motion, B):
        loop, info = _loop_at(motion, i, j, B, in_place)
        info.update(cycles=int(cycles), match_distance=round(dist, 6))
        seam = seam_report(loop, motion, info["travel_per_cycle"])
        worst = max(seam["position_jump"] / seam["position_p99"],
                    seam["velocity_jump"] / seam["velocity_p99"])
        if best is None or worst < best[0]:
            best = (worst, loop, info)
    return best[1], best[2]


def _loop_at(motion: Motion, i: int, j: int, B: int, in_place: bool) -> tuple[Motion, dict]:
    S = motion.skeleton
    root = S.roots[0]
    N = j - i
    rot = motion.rotations[i:j].copy()
    tr = motion.translations[i:j].copy()
    yaw = _yaw(motion.rotations[:, root])
    # the frames leading into i, carried to the end of the cycle (heading and travel)
    dpsi = yaw[j] - yaw[i]
    X = Rotation.from_rotvec([0.0, dpsi, 0.0])
    pre = slice(i - B, i)
    pre_rot = motion.rotations[pre].copy()
    pre_tr = motion.translations[pre].copy()
    pre_rot[:, root] = (X * Rotation.from_quat(pre_rot[:, root])).as_quat()
    p0, p1 = motion.translations[i, root], motion.translations[j, root]
    moved = X.apply(pre_tr[:, root] - p0) + p1
    moved[:, UP] = pre_tr[:, root, UP]
    pre_tr[:, root] = moved
    w = _smoothstep((np.arange(1, B + 1)) / (B + 1))
    end = slice(N - B, N)
    rot[end] = slerp(rot[end], pre_rot, np.broadcast_to(w[:, None], rot[end].shape[:2]))
    tr[end] = (1 - w)[:, None, None] * tr[end] + w[:, None, None] * pre_tr
    # spread the heading drift over the cycle: the loop goes straight
    k = np.arange(N) / N
    Y = Rotation.from_rotvec(np.outer(-dpsi * k, [0.0, 1.0, 0.0]))
    rot[:, root] = (Y * Rotation.from_quat(rot[:, root])).as_quat()
    rel = Y.apply(tr[:, root] - tr[0, root])  # about +Y: the height is unchanged
    # the travel of one straightened cycle: where frame N (frame 0 of the next) would be
    travel = Rotation.from_rotvec([0.0, -dpsi, 0.0]).apply(p1 - p0)
    travel[UP] = 0.0
    if in_place:
        rel = rel - np.outer(k, travel)
        rel[:, [0, 2]] -= rel[:, [0, 2]].mean(axis=0)
        travel = np.zeros(3)
    rel[:, UP] += tr[0, root, UP]
    tr[:, root] = rel
    loop = Motion(S, motion.frame_time, rot, tr)
    info = {"source_frames": [int(i), int(j)], "frames": int(N), "blend_frames": int(B),
            "heading_drift_removed_deg": round(float(np.degrees(dpsi)), 3),
            "travel_per_cycle": [float(v) for v in travel]}
    return loop, info


def looped(motion: Motion, travel: np.ndarray, repeats: int = 2) -> Motion:
    """``motion`` played ``repeats`` times in a row, each repeat moved on by ``travel``
    (the root's horizontal travel per cycle): what an engine looping it shows."""
    root = motion.skeleton.roots[0]
    rot = np.concatenate([motion.rotations] * repeats)
    tr = np.concatenate([motion.translations] * repeats).copy()
    for r in range(repeats):
        tr[r * motion.num_frames:(r + 1) * motion.num_frames, root] += r * np.asarray(travel)
    return Motion(motion.skeleton, motion.frame_time, rot, tr)


# -- 4. the seam -----------------------------------------------------------------------------

def seam_report(loop: Motion, reference: Motion, travel) -> dict:
    """Position and velocity jump at the wrap of ``loop`` (last frame → first, the next
    cycle moved on by ``travel``, the root's horizontal travel per cycle) against the 99th
    percentile of ``reference``'s own frame-to-frame change and velocity change (largest
    over joints, of :func:`pose_features`), in the files' units."""
    def steps(f):
        v = np.diff(f, axis=0)
        return np.linalg.norm(v, axis=2).max(axis=1), np.linalg.norm(np.diff(v, axis=0), axis=2).max(axis=1)

    ref_pos, ref_vel = steps(pose_features(reference)[1:-1])  # np.gradient edges left out
    f = pose_features(looped(loop, travel, 3))
    N = loop.num_frames
    around = f[N - 3:N + 3]  # ..., N-2, N-1 | N (= frame 0 again), N+1, ...
    pos, vel = steps(around)
    return {"position_jump": float(pos[2]), "position_p99": float(np.quantile(ref_pos, 0.99)),
            "velocity_jump": float(vel[1:3].max()), "velocity_p99": float(np.quantile(ref_vel, 0.99))}


# -- the build -------------------------------------------------------------------------------

def build_clip(spec: Spec, source_dir: Path, motionless: str = "drop") -> list[tuple[str, Motion, dict]]:
    """[(name, motion, manifest entry)] for ``spec``: the cleaned clip and, when cyclic,
    its loop and in-place loop."""
    raw = read_bvh(source_dir / spec.file)
    rest_h = rest_positions(raw.skeleton)
    ext = np.ptp(rest_h, axis=0)  # a T-pose is widest across (x), tall (y), thin (z)
    if not (ext[UP] > ext[2] and ext[UP] > 0.5 * ext[0]):
        raise ValueError(f"{spec.file}: not Y-up")
    start = continuous_start(raw)
    clean = cut(raw, start)
    rate = round(raw.fps)  # the converter wrote 1/120 s as 0.00833333 or .0083333
    if abs(raw.fps - rate) < 0.01:
        clean.frame_time = 1.0 / rate
    dropped: list[str] = []
    if motionless == "drop":
        clean, dropped = drop_motionless(clean)
    base = {"title": spec.title, "description": spec.description, "cmu_trial": spec.trial,
            "cmu_description": spec.cmu_description, "source": SOURCE, "licence": LICENCE_FILE,
            "tags": list(spec.tags), "source_file": Path(spec.file).name,
            "cleaning": {"source_frames": raw.num_frames, "first_frame_kept": start,
                         "rule": f"first frame from which {CUT_WINDOW} steps in a row each change "
                                 f"the root-relative pose by at most {CUT_RATIO}x the median of "
                                 f"the {CUT_WINDOW} steps after them",
                         "motionless_joints": motionless, "dropped_joints": dropped},
            **({"notes": spec.notes} if spec.notes else {})}
    out = [(spec.name, clean, {**base, "name": spec.name, "loop": False, "in_place": False})]
    if spec.cyclic:
        names = {"loop": f"{spec.name}_loop", "in_place": f"{spec.name}_loop_inplace"}
        out[0][2]["variants"] = names
        for key, in_place in (("loop", False), ("in_place", True)):
            loop, info = make_loop(clean, in_place=in_place)
            seam = seam_report(loop, clean, info["travel_per_cycle"])
            entry = {**base, "name": names[key], "title": spec.title + (" loop in place" if in_place else " loop"),
                     "description": spec.description + (" Seamless cycle, root travel removed (in place)."
                                                        if in_place else " Seamless cycle."),
                     "loop": True, "in_place": in_place, "of": spec.name, "variants": names,
                     "loop_info": {**info, "seam": {k: round(v, 5) for k, v in seam.items()}}}
            out.append((names[key], loop, entry))
    return out


def build(source_dir: Path, out_dir: Path, motionless: str = "drop", specs=SPECS) -> list[dict]:
    """Write every clip of ``specs`` and ``clips.json`` into ``out_dir``; returns the entries."""
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = []
    for spec in specs:
        for name, motion, entry in build_clip(spec, source_dir, motionless):
            write_bvh(motion, out_dir / f"{name}.bvh", decimals=DECIMALS)
            entries.append({"name": name, "file": f"{name}.bvh", **{k: v for k, v in entry.items() if k != "name"},
                            "frames": motion.num_frames, "fps": round(motion.fps, 4),
                            "duration_s": round(motion.num_frames * motion.frame_time, 4)})
    shutil.copyfile(source_dir / LICENCE_FILE, out_dir / LICENCE_FILE)
    (out_dir / "clips.json").write_text(json.dumps({"clips": entries}, indent=1) + "\n")
    return entries


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("source", type=Path, help="the CMU clips folder (../shared/data/clips)")
    p.add_argument("-o", "--out", type=Path, default=Path(__file__).resolve().parent / "data")
    p.add_argument("--motionless", choices=("drop", "keep"), default="drop")
    args = p.parse_args(argv)
    for e in build(args.source, args.out, args.motionless):
        print(e["name"], e["frames"], e["cleaning"]["first_frame_kept"],
              e.get("loop_info", {}).get("seam", ""), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
