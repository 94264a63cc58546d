"""Retargeting: play a motion made on one skeleton on another one (issue 6).

``retarget(target, source, mapping=None, in_place=False, feet=None, fps=None)`` is the
entry point (the CLI and the HTTP service call it); see :mod:`armature.retarget.core`.
Joint names are read through :mod:`armature.retarget.names` (alias tables and the
hierarchy), paired by :mod:`armature.retarget.mapping`, bones aimed by
:mod:`armature.retarget.align`, feet placed and pinned by :mod:`armature.retarget.feet`,
hands kept clear of the hips by :mod:`armature.retarget.arms`.
"""

from armature.retarget.core import retarget
from armature.retarget.mapping import check_map, load_map, map_joints
from armature.retarget.names import joint_roles, parse_name

__all__ = ["retarget", "map_joints", "load_map", "check_map", "joint_roles", "parse_name"]
