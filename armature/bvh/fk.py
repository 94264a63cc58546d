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

from armature.bvh.model import Motion, Skeleton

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
    """Rotate (..., 3) vectors ``v`` by (..., 4) unit quaternions ``q`` (x, y, z, w)."""
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def forward_kinematics(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions and rotations for every frame.

    Returns ``(positions, rotations)``: (F, J, 3) float64 global positions in the file's
    units and (F, J, 4) float64 global rotations as quaternions (x, y, z, w). The loop runs
    over joints only (parents come before children); every step is vectorized over frames.
    """
    skel = motion.skeleton
    F, J = motion.num_frames, skel.num_joints
    # Joint-major, component-last copies: each joint's (F, 4) stack is contiguous.
    local_r = np.ascontiguousarray(motion.rotations.transpose(1, 0, 2))
    local_t = np.ascontiguousarray(motion.translations.transpose(1, 0, 2))
    glob_r = np.empty((J, F, 4))
    glob_p = np.empty((J, F, 3))
    for j, p in enumerate(skel.parents.tolist()):
        if p < 0:
            glob_r[j] = local_r[j]
            glob_p[j] = local_t[j]
        else:
            glob_r[j] = quat_multiply(glob_r[p], local_r[j])
            glob_p[j] = glob_p[p] + quat_rotate(glob_r[p], local_t[j])
    return glob_p.transpose(1, 0, 2), glob_r.transpose(1, 0, 2)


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
