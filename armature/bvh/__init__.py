"""BVH (Biovision Hierarchy) motion files: model, reader, writer, forward kinematics and
the utilities the rest of Armature builds on.

Conventions (see ``model.py``): joints in depth-first file order; a joint's local transform
is ``T(translation) · R`` with R the product of its rotation channels in the listed order
(scipy intrinsic Euler, degrees); quaternions are scalar-last ``(x, y, z, w)``; lengths are
in the file's own units.

Modules: ``model`` (Skeleton, Motion), ``parse`` (read_bvh, parse_bvh), ``write``
(write_bvh, format_bvh), ``fk`` (forward kinematics, rest and End Site positions),
``euler`` (Euler ⇄ quaternion with continuity across frames), ``ops`` (skeleton from
positions, bone lengths, rotation order, resampling, renaming). Large inputs (from ~200k
joint-frames / 4 MB of MOTION text) go through compiled kernels in ``_compiled`` (numba,
imported lazily) that give the same results as the numpy code.
"""

from armature.bvh.euler import (
    euler_to_quat,
    motion_euler,
    motion_from_euler,
    quat_to_euler,
    quat_to_euler_continuous,
)
from armature.bvh.fk import (
    end_site_positions,
    forward_kinematics,
    global_positions,
    quat_multiply,
    quat_rotate,
    rest_positions,
)
from armature.bvh.model import EulerCache, Motion, Skeleton
from armature.bvh.ops import (
    bone_lengths,
    depth_first_order,
    rename_joints,
    resample,
    rest_motion,
    set_rotation_order,
    skeleton_from_positions,
    slerp,
)
from armature.bvh.parse import BVHParseError, BVHWarning, parse_bvh, read_bvh
from armature.bvh.write import channel_values, format_bvh, write_bvh

__all__ = [
    "Skeleton",
    "Motion",
    "EulerCache",
    "read_bvh",
    "parse_bvh",
    "write_bvh",
    "format_bvh",
    "channel_values",
    "forward_kinematics",
    "global_positions",
    "end_site_positions",
    "rest_positions",
    "rest_motion",
    "bone_lengths",
    "skeleton_from_positions",
    "depth_first_order",
    "set_rotation_order",
    "resample",
    "slerp",
    "rename_joints",
    "motion_euler",
    "motion_from_euler",
    "euler_to_quat",
    "quat_to_euler",
    "quat_to_euler_continuous",
    "quat_multiply",
    "quat_rotate",
    "BVHParseError",
    "BVHWarning",
]
