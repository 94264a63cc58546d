"""Forward kinematics of a :class:`~armature.bvh.model.Motion`, vectorized over frames.

Conventions: quaternions are scalar-last ``(x, y, z, w)`` (scipy's), a joint's local
transform is ``T(translation) · R(rotation)``, and its global transform is the parent's
global transform times its local one. Positions come out in the file's units.

The quaternion product and rotation are written out in numpy rather than going through
``scipy.spatial.transform.Rotation``: FK composes one ``(F,)`` stack per joint, and building
a ``Rotation`` per joint would re-normalize and copy every stack (about 3x slower on
100k frames), while the arithmetic below is exact for unit quaternions.
"""

from __future__ import annotations

import numpy as np

from armature.bvh import _compiled
from armature.bvh.model import Motion, Skeleton

# From this many joint-frames on, FK runs in the compiled kernel (same results).
_COMPILED_MIN_JOINT_FRAMES = 200_000

__all__ = [
    "forward_kinematics",
    "global_positions",
    "end_site_positions",
    "rest_positions",
    "quat_multiply",
    "quat_rotate",
]


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of (..., 4) scalar-last quaternions (apply b, then a)."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.float64)
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (..., 3) vectors ``v`` by (..., 4) unit quaternions ``q`` (x, y, z, w):
    ``v + w·t + u × t`` with ``u`` the vector part and ``t = 2 u × v``."""
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(np.broadcast_shapes(q.shape[:-1], v.shape[:-1]) + (3,), dtype=np.float64)
    out[..., 0] = vx + w * tx + (y * tz - z * ty)
    out[..., 1] = vy + w * ty + (z * tx - x * tz)
    out[..., 2] = vz + w * tz + (x * ty - y * tx)
    return out


def _qmul_cm(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """``out = a ⊗ b`` on (4, F) component-major quaternion arrays."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    out[0] = aw * bx + ax * bw + ay * bz - az * by
    out[1] = aw * by - ax * bz + ay * bw + az * bx
    out[2] = aw * bz + ax * by - ay * bx + az * bw
    out[3] = aw * bw - ax * bx - ay * by - az * bz


def _qrot_add_cm(q: np.ndarray, v: np.ndarray, base: np.ndarray, out: np.ndarray) -> None:
    """``out = base + q·v`` on (4, F) quaternions and (3, F) vectors, component-major."""
    x, y, z, w = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out[0] = base[0] + vx + w * tx + (y * tz - z * ty)
    out[1] = base[1] + vy + w * ty + (z * tx - x * tz)
    out[2] = base[2] + vz + w * tz + (x * ty - y * tx)


def forward_kinematics(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions and rotations for every frame.

    Returns ``(positions, rotations)``: (F, J, 3) float64 global positions in the file's
    units and (F, J, 4) float64 global rotations as quaternions (x, y, z, w). The loop runs
    over joints only (parents come before children); every step is vectorized over frames.
    The results are transposed views of joint- and component-major arrays.
    """
    skel = motion.skeleton
    F, J = motion.num_frames, skel.num_joints
    glob_r = np.empty((J, 4, F))
    glob_p = np.empty((J, 3, F))
    if F * J >= _COMPILED_MIN_JOINT_FRAMES and _compiled.available():
        # same arithmetic, fused (see _compiled); takes any memory layout without a copy
        _compiled.forward_kinematics(motion.rotations.transpose(1, 2, 0),
                                     motion.translations.transpose(1, 2, 0),
                                     skel.parents, glob_r, glob_p)
        return glob_p.transpose(2, 0, 1), glob_r.transpose(2, 0, 1)
    # (J, 4, F) / (J, 3, F): free for motions from read_bvh, one transpose otherwise.
    local_r = np.ascontiguousarray(motion.rotations.transpose(1, 2, 0))
    local_t = np.ascontiguousarray(motion.translations.transpose(1, 2, 0))
    for j, p in enumerate(skel.parents.tolist()):
        if p < 0:
            glob_r[j] = local_r[j]
            glob_p[j] = local_t[j]
        else:
            _qmul_cm(glob_r[p], local_r[j], glob_r[j])
            _qrot_add_cm(glob_r[p], local_t[j], glob_p[p], glob_p[j])
    return glob_p.transpose(2, 0, 1), glob_r.transpose(2, 0, 1)


def global_positions(motion: Motion) -> np.ndarray:
    """(F, J, 3) global joint positions (the first output of :func:`forward_kinematics`)."""
    return forward_kinematics(motion)[0]


def end_site_positions(
    motion: Motion, fk: tuple[np.ndarray, np.ndarray] | None = None
) -> dict[int, np.ndarray]:
    """Global End Site positions: joint index → (F, 3), in the file's units.

    ``fk`` may pass an already computed ``forward_kinematics(motion)`` result.
    """
    pos, rot = fk if fk is not None else forward_kinematics(motion)
    out = {}
    for j, off in motion.skeleton.end_sites.items():
        out[j] = pos[:, j] + quat_rotate(rot[:, j], np.broadcast_to(off, pos[:, j].shape))
    return out


def rest_positions(skeleton: Skeleton) -> np.ndarray:
    """(J, 3) global joint positions of the rest pose: every rotation zero, every joint at
    its OFFSET (position channels ignored), roots at their OFFSET from the origin."""
    pos = np.zeros((skeleton.num_joints, 3))
    for j, p in enumerate(skeleton.parents.tolist()):
        pos[j] = skeleton.offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos
