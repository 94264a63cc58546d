"""Utilities on skeletons and motions: build a skeleton from joint positions, bone lengths,
rotation-order changes, resampling, renaming.

Every function returns a new object and leaves its inputs untouched. Units are the
skeleton's (file) units, angles degrees, quaternions (x, y, z, w).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from armature.bvh.euler import normalize_order
from armature.bvh.model import POSITION_CHANNELS, EulerCache, Motion, Skeleton
from armature.limits import MAX_JOINT_FRAMES, check_count

__all__ = [
    "skeleton_from_positions",
    "depth_first_order",
    "bone_lengths",
    "rest_motion",
    "set_rotation_order",
    "resample",
    "resampled_frames",
    "slerp",
    "rename_joints",
]


def depth_first_order(parents) -> np.ndarray:
    """Indices of a forest's joints in depth-first order (roots and children in index
    order), i.e. the order a BVH file lists them. ValueError on a cycle or bad parent."""
    parents = np.asarray(parents, dtype=np.int64)
    n = len(parents)
    if np.any((parents < -1) | (parents >= n)):
        raise ValueError("parents must be -1 or the index of another joint")
    children: list[list[int]] = [[] for _ in range(n)]
    roots = []
    for j, p in enumerate(parents.tolist()):
        (roots if p < 0 else children[p]).append(j)
    order: list[int] = []
    stack = list(reversed(roots))
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    if len(order) != n:
        raise ValueError("parents do not form a forest (a cycle, or a joint is its own ancestor)")
    return np.asarray(order, dtype=np.int64)


def skeleton_from_positions(
    names,
    parents,
    positions,
    end_sites: Mapping | None = None,
    rotation_order: str = "ZXY",
) -> Skeleton:
    """A Skeleton whose rest pose puts every joint at the given global position.

    names:      J joint names (unique).
    parents:    J parent indices, -1 for a root (any order; see below).
    positions:  (J, 3) global rest positions; OFFSETs become the position differences
                (a root's OFFSET is its position).
    end_sites:  optional {joint index or name: (3,) GLOBAL End Site position}; stored as the
                offset from that joint.
    rotation_order: the rotation channels of every joint (roots also get
                ``Xposition Yposition Zposition`` first).

    The joints keep the given order when it is already depth-first (``parents[j] < j`` and
    subtrees contiguous, as a BVH file lists them); otherwise they are reordered
    depth-first (children in the given order) -- look joints up by name.
    """
    names = [str(n) for n in names]
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if not (len(names) == len(parents) == len(pos)):
        raise ValueError("names, parents and positions must have one entry per joint")
    if not np.isfinite(pos).all():
        raise ValueError("joint positions must be finite")
    order = normalize_order(rotation_order)
    rot = tuple(f"{ax}rotation" for ax in order)
    perm = depth_first_order(parents)
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    new_parents = np.where(parents[perm] < 0, -1, inv[np.maximum(parents[perm], 0)])
    new_pos = pos[perm]
    offsets = new_pos - np.where(new_parents[:, None] < 0, 0.0, new_pos[np.maximum(new_parents, 0)])
    channels = [POSITION_CHANNELS + rot if p < 0 else rot for p in new_parents.tolist()]
    ends: dict[int, np.ndarray] = {}
    for key, g in (end_sites or {}).items():
        old = names.index(key) if isinstance(key, str) and key in names else key
        if isinstance(old, str) or not 0 <= int(old) < len(names):
            raise ValueError(f"end site for unknown joint {key!r}")
        old = int(old)
        g = np.asarray(g, dtype=np.float64).reshape(3)
        ends[int(inv[old])] = g - pos[old]
    return Skeleton([names[i] for i in perm], new_parents, offsets, channels, ends)


def bone_lengths(obj: Skeleton | Motion) -> np.ndarray:
    """Length of each joint's bone to its parent (0 for roots), in file units.

    For a Skeleton: (J,) norms of the OFFSETs. For a Motion: (F, J) norms of the local
    translations (which differ from the OFFSETs on joints with position channels).
    """
    if isinstance(obj, Motion):
        lengths = np.linalg.norm(obj.translations, axis=-1)
        lengths[:, obj.skeleton.parents < 0] = 0.0
        return lengths
    lengths = np.linalg.norm(obj.offsets, axis=-1)
    lengths[obj.parents < 0] = 0.0
    return lengths


def rest_motion(skeleton: Skeleton, frames: int = 1, frame_time: float = 1 / 30) -> Motion:
    """A Motion holding the rest pose (identity rotations, joints at their OFFSETs)."""
    J = skeleton.num_joints
    rot = np.zeros((frames, J, 4))
    rot[..., 3] = 1.0
    tr = np.broadcast_to(skeleton.offsets, (frames, J, 3)).copy()
    orders = tuple(skeleton.rotation_order(j) for j in range(J))
    return Motion(skeleton, frame_time, rot, tr, EulerCache(orders, np.zeros((frames, J, 3))))


def set_rotation_order(motion: Motion, order: str | Mapping) -> Motion:
    """The same motion with other rotation channels (the rotations themselves unchanged).

    order: a string such as ``"ZXY"`` for every joint that has rotation channels, or a
    mapping {joint name or index: order}; a joint named there without rotation channels
    gains them. Position channels are kept (listed first).
    """
    skel = motion.skeleton
    J = skel.num_joints
    if isinstance(order, Mapping):
        wanted: dict[int, str] = {}
        for key, o in order.items():
            j = skel.index(key) if isinstance(key, str) else int(key)
            if not 0 <= j < J:
                raise ValueError(f"no joint with index {key}")
            wanted[j] = normalize_order(o)
    else:
        o = normalize_order(order)
        wanted = {j: o for j in range(J) if skel.rotation_order(j)}
    channels = list(skel.channels)
    for j, o in wanted.items():
        if skel.rotation_order(j) == o:
            continue
        pos = tuple(c for c in skel.channels[j] if c in POSITION_CHANNELS)
        channels[j] = pos + tuple(f"{ax}rotation" for ax in o)
    new_skel = Skeleton(list(skel.names), skel.parents.copy(), skel.offsets.copy(), channels,
                        dict(skel.end_sites))
    return Motion(new_skel, motion.frame_time, motion.rotations, motion.translations,
                  motion.source_euler)


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of (..., 4) unit quaternions, ``t`` broadcast over
    the leading axes (0 → q0, 1 → q1), along the shorter arc.

    Written in numpy rather than with ``scipy.spatial.transform.Slerp`` because Slerp
    interpolates one key sequence at a time, and this runs over all joints at once."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(small, t, np.sin(t * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def resampled_frames(motion: Motion, fps: float) -> float:
    """Frames :func:`resample` makes of ``motion`` at ``fps`` (a float: it may be far
    beyond any array, or infinite, for a long take at a high rate)."""
    if motion.num_frames == 0:
        return 0.0
    return math.floor(motion.duration * float(fps) + 1e-9) + 1.0


def resample(motion: Motion, fps: float, *,
             max_joint_frames: int | None = MAX_JOINT_FRAMES) -> Motion:
    """The motion at ``fps`` frames per second over the same time span (first frame kept
    at t = 0; the last new frame is the last one not after the original end). Rotations
    are interpolated by slerp, translations linearly.

    The output's frames × joints are computed first and compared with
    ``max_joint_frames`` (:data:`armature.limits.MAX_JOINT_FRAMES`; None: no limit):
    LimitExceededError above it, before anything is allocated."""
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    F = motion.num_frames
    if F == 0:
        return Motion(motion.skeleton, 1.0 / fps, motion.rotations, motion.translations)
    frames = resampled_frames(motion, fps)
    J = max(motion.skeleton.num_joints, 1)
    check_count("frames × joints", frames * J, max_joint_frames,
                hint=f"{motion.duration:.6g} s at {fps:g} fps is {frames:,.0f} frames of {J} joints")
    n = int(frames)
    t = np.arange(n) / fps / motion.frame_time  # in source-frame units
    i0 = np.clip(np.floor(t).astype(np.int64), 0, F - 1)
    i1 = np.minimum(i0 + 1, F - 1)
    a = np.clip(t - i0, 0.0, 1.0)
    rot = slerp(motion.rotations[i0], motion.rotations[i1], a[:, None])
    tr = (1.0 - a)[:, None, None] * motion.translations[i0] + a[:, None, None] * motion.translations[i1]
    return Motion(motion.skeleton, 1.0 / fps, rot, tr)


def rename_joints(
    obj: Skeleton | Motion, mapping: Mapping[str, str] | Callable[[str], str]
) -> Skeleton | Motion:
    """The same skeleton (or motion) with joints renamed: ``mapping`` is {old: new} (names
    not in it are kept) or a function old → new. ValueError if names would collide."""
    skel = obj.skeleton if isinstance(obj, Motion) else obj
    if callable(mapping) and not isinstance(mapping, Mapping):
        new = [str(mapping(n)) for n in skel.names]
    else:
        unknown = [k for k in mapping if k not in skel]
        if unknown:
            raise KeyError(f"no joint named {unknown[0]!r}")
        new = [str(mapping.get(n, n)) for n in skel.names]
    if len(set(new)) != len(new):
        dup = next(n for n in new if new.count(n) > 1)
        raise ValueError(f"renaming would give two joints the name {dup!r}")
    new_skel = Skeleton(new, skel.parents.copy(), skel.offsets.copy(), list(skel.channels),
                        dict(skel.end_sites))
    if isinstance(obj, Motion):
        return Motion(new_skel, obj.frame_time, obj.rotations, obj.translations, obj.source_euler)
    return new_skel
