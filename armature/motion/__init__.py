"""Kinect-family recordings -> BVH motion with fixed bone lengths (issue 3).

>>> motion, report = convert_file("take.csv")            # armature.bvh.Motion, dict
>>> write_bvh(motion, "take.bvh")

See :mod:`.convert` for the pipeline, :mod:`.rig` for the rest pose, :mod:`.solve` for
the rotation solve and :mod:`.filters` for the One Euro filter.
"""

from .convert import convert_file, convert_file_to_bvh, convert_recording
from .filters import OneEuroParams, one_euro

__all__ = ["OneEuroParams", "convert_file", "convert_file_to_bvh", "convert_recording",
           "one_euro"]
