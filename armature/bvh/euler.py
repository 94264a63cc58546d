"""Euler angles ⇄ quaternions for BVH rotation channels, with continuity across frames.

Orders are scipy *intrinsic* axis strings as they appear in a joint's CHANNELS line
(``"ZXY"`` = ``Zrotation Xrotation Yrotation`` = ``Rz · Rx · Ry``); angles are degrees;
quaternions are scalar-last ``(x, y, z, w)``.

A rotation has two Tait-Bryan decompositions per order, ``(a, b, c)`` and
``(a + 180, 180 - b, c + 180)``, each up to multiples of 360°. Converting frame by frame
with scipy gives the one with the middle angle in [-90°, 90°] and the outer ones in
(-180°, 180°], which jumps by 360° (wrap) or flips to the other decomposition (near the
middle angle ±90°) between neighbouring frames. :func:`quat_to_euler_continuous` picks,
for every frame, the decomposition closest to the previous frame's, then removes 360°
jumps (``np.unwrap``), and, on frames in gimbal lock, splits the free angle like the
previous frame did. All of it is vectorized over frames except the (rare) gimbal frames.
"""

from __future__ import annotations

import warnings

import numpy as np

from armature.bvh import _compiled
from armature.bvh.model import EulerCache, Motion, Skeleton

__all__ = [
    "normalize_order",
    "euler_to_quat",
    "quat_to_euler",
    "quat_to_euler_continuous",
    "motion_euler",
    "motion_from_euler",
    "joint_quats_cm",
]

_GIMBAL_DEG = 1e-4  # middle angle this close to ±90° counts as gimbal lock


def normalize_order(order: str) -> str:
    """Upper-case a rotation order and check it: 1 to 3 distinct axes among X, Y, Z."""
    o = str(order).strip().upper()
    if not (1 <= len(o) <= 3 and set(o) <= set("XYZ") and len(set(o)) == len(o)):
        raise ValueError(f"rotation order must be distinct axes among X, Y, Z (e.g. 'ZXY'), got {order!r}")
    return o


def euler_to_quat(angles: np.ndarray, order: str) -> np.ndarray:
    """(..., k) angles in degrees, intrinsic ``order`` of k axes → (..., 4) quaternions.

    Same rotations as ``Rotation.from_euler(order, angles, degrees=True)`` (the tests check
    all six orders against it), computed as the product of the per-axis quaternions in
    numpy: scipy 1.17 takes about 1.5 µs per rotation, 9 s for a 100k-frame × 60-joint
    file, this about 20x less.
    """
    order = normalize_order(order)
    a = np.asarray(angles, dtype=np.float64)
    k = len(order)
    if a.shape[-1:] != (k,):
        raise ValueError(f"angles for order {order} must end in an axis of {k}, got {a.shape}")
    shape = a.shape[:-1]
    cm = np.ascontiguousarray(np.moveaxis(a, -1, 0).reshape(k, -1))
    out = np.empty((4, cm.shape[1]))
    euler_to_quat_cm(cm, order, out)
    return np.moveaxis(out, 0, -1).reshape(shape + (4,))


def euler_to_quat_cm(a, order: str, out: np.ndarray) -> None:
    """Component-major :func:`euler_to_quat`: ``a`` is (k, N) degrees, or a sequence of k
    (N,) arrays, one per axis of ``order``; ``out`` a (4, N) array receiving x, y, z, w."""
    out[:3] = 0.0
    for i, ax in enumerate(order):
        h = np.radians(a[i]) * 0.5
        s, c = np.sin(h), np.cos(h)
        if i == 0:
            out["XYZ".index(ax)] = s
            out[3] = c
        else:
            _mul_axis(out, ax, s, c)


def _mul_axis(q: np.ndarray, axis: str, s: np.ndarray, c: np.ndarray) -> None:
    """In place ``q ← q ⊗ (s·e_axis, c)`` on a (4, N) component-major quaternion array:
    the Hamilton product with an elementary rotation, its zero terms dropped."""
    x, y, z, w = q[0].copy(), q[1].copy(), q[2].copy(), q[3].copy()
    if axis == "X":
        np.add(x * c, w * s, out=q[0])
        np.add(y * c, z * s, out=q[1])
        np.subtract(z * c, y * s, out=q[2])
        np.subtract(w * c, x * s, out=q[3])
    elif axis == "Y":
        np.subtract(x * c, z * s, out=q[0])
        np.add(y * c, w * s, out=q[1])
        np.add(z * c, x * s, out=q[2])
        np.subtract(w * c, y * s, out=q[3])
    else:
        np.add(x * c, y * s, out=q[0])
        np.subtract(y * c, x * s, out=q[1])
        np.add(z * c, w * s, out=q[2])
        np.subtract(w * c, z * s, out=q[3])


def _complete(order: str) -> str:
    return order + "".join(ax for ax in "XYZ" if ax not in order)


def quat_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """(..., 4) quaternions → (..., k) degrees, frame by frame (scipy's principal values).

    For an order of fewer than 3 axes the rotation is decomposed in the order completed
    with the missing axes and only the listed angles are returned (exact when the rotation
    is about those axes only, as it is for motions read from such a file).
    """
    order = normalize_order(order)
    q = np.asarray(q, dtype=np.float64)
    shape = q.shape[:-1]
    if q.size == 0:
        return np.zeros(shape + (len(order),))
    from scipy.spatial.transform import Rotation  # lazy: ~0.3 s of import, not needed to read

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: handled by the caller
        e = Rotation.from_quat(q.reshape(-1, 4)).as_euler(_complete(order), degrees=True)
    if len(order) == 2:
        # of the two decompositions, the one whose unlisted third angle vanishes (scipy's
        # principal one has it at ±180° when the middle angle is beyond ±90°)
        alt = e + np.array([180.0, 0.0, 180.0])
        alt[:, 1] = 180.0 - e[:, 1]
        use_alt = np.abs(_wrap(alt[:, 2])) < np.abs(_wrap(e[:, 2]))
        e = _wrap(np.where(use_alt[:, None], alt, e))
    return e[:, : len(order)].reshape(shape + (len(order),))


def _wrap(d: np.ndarray) -> np.ndarray:
    """Angles (degrees) wrapped into [-180, 180). ``(d + 180) % 360 - 180`` with floor
    instead of numpy's float remainder, which costs ~4x as much (a long take's Euler
    conversion calls this on millions of angles); the same values but for one rounding
    step at exact multiples of 360°, where either end of the range is the same angle."""
    return d - 360.0 * np.floor((d + 180.0) / 360.0)


def quat_to_euler_continuous(q: np.ndarray, order: str, state: dict | None = None) -> np.ndarray:
    """(F, ..., 4) quaternions over frames (axis 0) → (F, ..., k) degrees without jumps.

    Frame 0 gets scipy's principal decomposition; each later frame the decomposition
    nearest the previous frame (angles may leave [-180°, 180°] to stay continuous).

    state: for a long motion converted a block of frames at a time, a dict (empty for the
    first block) that carries what the next block continues from: the last frame's two
    decompositions, which one was used, its wrapped angles and the sum of the 360°
    corrections so far. The blocks then give exactly the angles of the whole motion
    (the same operations in the same order: ``np.unwrap`` is a cumulative sum).
    """
    order = normalize_order(order)
    q = np.asarray(q, dtype=np.float64)
    k = len(order)
    if q.shape[0] == 0:
        return np.zeros(q.shape[:-1] + (k,))
    prev = state if state else None
    if k < 3:
        e = quat_to_euler(q, order)
        out = _unwrap(e, prev, state)
        if state is not None:
            state["wrapped"] = e[-1].copy()
        return out
    e0 = quat_to_euler(q, order)
    e1 = e0 + np.array([180.0, 0.0, 180.0])
    e1[..., 1] = 180.0 - e0[..., 1]
    # Distances are symmetric under swapping both frames' choices, so "switch to the other
    # decomposition at frame f" does not depend on the earlier choices: a cumulative XOR.
    p0 = e0 if prev is None else np.concatenate([prev["principal"][None], e0])
    p1 = e1 if prev is None else np.concatenate([prev["alternative"][None], e1])
    d_same = np.sum(_wrap(p0[1:] - p0[:-1]) ** 2, axis=-1)
    d_cross = np.sum(_wrap(p1[1:] - p0[:-1]) ** 2, axis=-1)
    if prev is None:
        flip = np.concatenate([np.zeros((1,) + d_same.shape[1:], dtype=np.int64),
                               np.cumsum(d_cross < d_same, axis=0)]) % 2
    else:
        flip = (prev["flip"] + np.cumsum(d_cross < d_same, axis=0)) % 2
    e = np.where(flip[..., None] == 1, e1, e0)
    e[..., 0] = _wrap(e[..., 0])
    e[..., 1] = _wrap(e[..., 1])
    e[..., 2] = _wrap(e[..., 2])
    if prev is None:
        _fix_gimbal(e, q, order)
    else:  # the previous block's last frame (fixed) goes first: frame 1 may copy from it
        ext = np.concatenate([prev["wrapped"][None], e])
        _fix_gimbal(ext, np.concatenate([q[:1], q]), order)
        e = ext[1:]
    out = _unwrap(e, prev, state)
    if state is not None:
        state.update(principal=e0[-1].copy(), alternative=e1[-1].copy(), flip=flip[-1].copy(),
                     wrapped=e[-1].copy())
    return out


def _unwrap(e: np.ndarray, prev: dict | None, state: dict | None = None) -> np.ndarray:
    """``np.unwrap(e, axis=0, period=360)``, continuing the previous block's (``prev``:
    its last wrapped angles and summed corrections) when given; the corrections summed up
    to the last frame go to ``state["correction"]``. The same arithmetic as numpy's
    (whose source this follows): the corrections' running sum is added to the angles."""
    p = e if prev is None else np.concatenate([prev["wrapped"][None], e])
    dd = np.diff(p, axis=0)
    ddmod = np.mod(dd + 180.0, 360.0) - 180.0
    np.copyto(ddmod, 180.0, where=(ddmod == -180.0) & (dd > 0))
    corr = ddmod - dd
    np.copyto(corr, 0, where=np.abs(dd) < 180.0)
    if prev is None:
        out = e.copy()
        cum = np.cumsum(corr, axis=0)
        out[1:] = e[1:] + cum
        last = cum[-1] if len(cum) else np.zeros(e.shape[1:])
    else:
        cum = np.cumsum(np.concatenate([prev["correction"][None], corr]), axis=0)[1:]
        out = e + cum
        last = cum[-1]
    if state is not None:
        state["correction"] = last.copy()
    return out


def _fix_gimbal(e: np.ndarray, q: np.ndarray, order: str) -> None:
    """In gimbal lock only a combination of the outer angles is defined and scipy puts it
    all in the first one; keep the previous frame's third angle instead (in place)."""
    locked = np.abs(np.abs(_wrap(e[..., 1])) - 90.0) < _GIMBAL_DEG
    locked[0] = False
    if not locked.any():
        return
    from scipy.spatial.transform import Rotation

    F = e.shape[0]
    ef = e.reshape(F, -1, 3)
    qf = q.reshape(F, -1, 4)
    lk = locked.reshape(F, -1)
    _, ax1, ax2 = order
    for f, m in zip(*np.nonzero(lk), strict=True):  # frames ascending: uses fixed previous
        c = ef[f - 1, m, 2]
        b = ef[f, m, 1]
        rest = (
            Rotation.from_quat(qf[f, m])
            * Rotation.from_euler(ax2, -c, degrees=True)
            * Rotation.from_euler(ax1, -b, degrees=True)
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            a = rest.as_euler(order, degrees=True)[0]
        ef[f, m, 0] = a
        ef[f, m, 2] = c


# Joint-frames converted quaternion → continuous Euler per pass in motion_euler.
_JOINT_FRAMES_PER_PASS = 1 << 17

# From this many joint-frames on, Euler → quaternion runs in the compiled kernel.
_COMPILED_MIN_JOINT_FRAMES = 200_000


def joint_quats_cm(angles: np.ndarray, orders) -> np.ndarray:
    """(J, 4, F) quaternions (x, y, z, w rows) of (F, J, 3) angles in degrees, joint j in
    ``orders[j]`` (its first ``len(order)`` angles; identity where the order is None)."""
    a = np.asarray(angles, dtype=np.float64)
    F, J = a.shape[:2]
    out = np.empty((J, 4, F))
    cols = np.ascontiguousarray(a.transpose(1, 2, 0)).reshape(J * 3, F)
    if F * J >= _COMPILED_MIN_JOINT_FRAMES and _compiled.available():
        rot_cols = np.full((J, 3), -1, dtype=np.int64)
        axes = np.zeros((J, 3), dtype=np.int64)
        for j, o in enumerate(orders):
            if o:
                rot_cols[j, : len(o)] = 3 * j + np.arange(len(o))
                axes[j, : len(o)] = ["XYZ".index(ax) for ax in o]
        _compiled.euler_columns_to_quat(cols, rot_cols, axes, out)
        return out
    for j, o in enumerate(orders):
        if o:
            euler_to_quat_cm(cols[3 * j : 3 * j + len(o)], o, out[j])
        else:
            out[j] = np.array([0.0, 0.0, 0.0, 1.0])[:, None]
    return out


def motion_euler(motion: Motion, state: dict | None = None) -> np.ndarray:
    """(F, J, 3) degrees: each joint's rotation in its own channel order (see
    ``Skeleton.rotation_order``), continuous over frames; zeros where a joint has no
    rotation channel (or beyond its 1 or 2 axes). Reuses the angles read from the file
    (``motion.source_euler``) for every joint where they still reproduce the rotations
    (to 1e-12 in every quaternion component).

    state: for a long motion given a block of frames at a time (an empty dict for the
    first block, then the same dict), continues each joint's angles from the previous
    block (:func:`quat_to_euler_continuous`); the angles read from a file are not used.
    """
    skel = motion.skeleton
    F, J = motion.num_frames, skel.num_joints
    out = np.zeros((F, J, 3))
    orders = [skel.rotation_order(j) for j in range(J)]
    valid = np.zeros(J, dtype=bool)
    cache = motion.source_euler
    if state is None and cache is not None and cache.num_frames == F and len(cache.orders) == J \
            and F:
        cand = np.array([j for j in range(J) if orders[j] and cache.orders[j] == orders[j]], dtype=np.int64)
        if len(cand):
            angles = cache.angles
            if F * J >= _COMPILED_MIN_JOINT_FRAMES and _compiled.available():
                # one fused pass, stopping at a joint's first mismatching frame
                axes = np.zeros((J, 3), dtype=np.int64)
                nax = np.zeros(J, dtype=np.int64)
                for j in cand:
                    nax[j] = len(orders[j])
                    axes[j, : nax[j]] = ["XYZ".index(ax) for ax in orders[j]]
                valid = _compiled.angles_match(angles, motion.rotations, axes, nax)
            else:
                qc = joint_quats_cm(angles[:, cand], [orders[j] for j in cand])
                qs = motion.rotations[:, cand].transpose(1, 2, 0)
                err = np.minimum(np.abs(qc - qs).max(axis=1), np.abs(qc + qs).max(axis=1))
                valid[cand[(err <= 1e-12).all(axis=1)]] = True
            if valid.all():
                out[...] = angles
            elif valid.any():
                out[:, valid] = angles[:, valid]
    groups: dict[str, list[int]] = {}
    for j in range(J):
        if orders[j] and not valid[j]:
            groups.setdefault(orders[j], []).append(j)
    # Joints are independent (continuity runs along frames): a few at a time bounds the
    # ~15 (F, joints, 3) temporaries of the conversion (an hour at 30 fps: 80 MB each
    # for 30 joints at once), with the same values.
    step = max(1, _JOINT_FRAMES_PER_PASS // max(F, 1))
    for order, group in groups.items():
        if state is not None:  # one pass per order, so the state is the same group's
            step = len(group)
        for s in range(0, len(group), step):
            joints = group[s : s + step]
            q = motion.rotations[:, joints]
            e = quat_to_euler_continuous(q, order, None if state is None else
                                         state.setdefault((order, tuple(joints)), {}))
            if len(order) < 3:  # fewer channels than a general rotation needs: check they suffice
                back = euler_to_quat(e, order)
                err = np.minimum(np.abs(back - q).max(axis=-1), np.abs(back + q).max(axis=-1))
                bad = np.flatnonzero((err > 1e-9).any(axis=0))
                if len(bad):
                    j = joints[int(bad[0])]
                    raise ValueError(
                        f"joint {skel.names[j]!r} rotates about more axes than its channels "
                        f"({order}) hold; give it three with set_rotation_order"
                    )
            out[:, joints, : len(order)] = e
    return out


def motion_from_euler(
    skeleton: Skeleton,
    frame_time: float,
    angles: np.ndarray,
    root_translation: np.ndarray | None = None,
    translations: np.ndarray | None = None,
) -> Motion:
    """Build a Motion from per-joint Euler angles.

    angles:           (F, J, 3) degrees, each joint's angles in its own channel order
                      (entries beyond a joint's rotation channels are ignored).
    root_translation: optional (F, 3) translation of every root (file units);
    translations:     or a full (F, J, 3) local translation array. Without either, joints
                      sit at their OFFSETs.
    The angles are kept (``source_euler``), so writing the motion prints them as given.
    """
    a = np.asarray(angles, dtype=np.float64)
    J = skeleton.num_joints
    if a.ndim != 3 or a.shape[1:] != (J, 3):
        raise ValueError(f"angles must be (F, {J}, 3), got {a.shape}")
    F = a.shape[0]
    orders = [skeleton.rotation_order(j) for j in range(J)]
    clean = a.copy()
    for j, o in enumerate(orders):
        clean[:, j, len(o or "") :] = 0.0
    rot = joint_quats_cm(clean, orders).transpose(2, 0, 1)
    if translations is not None:
        tr = np.asarray(translations, dtype=np.float64)
    else:
        tr = np.broadcast_to(skeleton.offsets, (F, J, 3)).copy()
        if root_translation is not None:
            rt = np.asarray(root_translation, dtype=np.float64).reshape(F, 3)
            tr[:, skeleton.roots] = rt[:, None, :]
    return Motion(skeleton, frame_time, rot, tr, EulerCache(tuple(orders), clean))
