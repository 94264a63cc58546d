"""Body recognition and 17-joint placement on a curve skeleton (seed paper §V).

Entry points:

- :func:`build_skeleton` (path → :class:`SkeletonResult`): load the mesh, compute its
  curve skeleton, recognize the body, place the joints, assemble the BVH rest pose. This is
  what ``armature skeleton`` and the HTTP service call.
- :func:`skeleton_from_curve` (mesh + curve skeleton in memory → :class:`SkeletonResult`).

Every result carries a verdict (``result.quality``, ``report["quality"]``: ``good``,
``check`` or ``unusable``, armature.skeleton.verdict); :func:`raise_if_unusable` turns an
unusable one into :class:`armature.errors.UnusableSkeletonError` for the shells.

Joint positions are in the input mesh's own coordinates and units; up and forward are
detected (or forced) and reported, never applied.
"""

from armature.skeleton.api import (
    SkeletonResult,
    build_skeleton,
    raise_if_unusable,
    skeleton_from_curve,
)
from armature.skeleton.placement import END_SITES, JOINTS, PARENTS

__all__ = ["SkeletonResult", "build_skeleton", "raise_if_unusable", "skeleton_from_curve",
           "JOINTS", "PARENTS", "END_SITES"]
