"""1D curve skeletons by mesh contraction: surgery, refinement, clean-up, outputs.

``compute_curve_skeleton(mesh, *, target_vertices=5000, progress=None) -> CurveSkeleton``
is the entry point the CLI, the HTTP service and the skeleton builder use.
"""

from armature.curve_skeleton.model import (
    CurveSkeleton,
    write_contracted_ply,
    write_json,
    write_obj,
)
from armature.curve_skeleton.pipeline import STAGES, compute_curve_skeleton

__all__ = [
    "STAGES",
    "CurveSkeleton",
    "compute_curve_skeleton",
    "write_contracted_ply",
    "write_json",
    "write_obj",
]
