"""Which source joint drives which target joint.

Three layers, later ones overriding earlier ones:

1. **Roles** (:func:`armature.retarget.names.joint_roles`): a target joint takes the source
   joint that holds the same body role (Hips, Chest, LeftUpperArm, …). Several target joints
   may share one source joint (a Kinect v1 ``ShoulderCenter`` is both chest and neck).
2. **Same name**: a target joint with no role takes an unused source joint of the same
   name (namespace prefix and case ignored) when it sits in the matching part of the tree
   (its nearest mapped ancestor's source is an ancestor of that source joint). This maps
   fingers, toes, eyes and spine joints between rigs of one family and makes a retarget
   onto the source's own skeleton the identity.
3. **User pairs** (``--map MAP.json``): ``{"target joint": "source joint" | null}``.
"""

from __future__ import annotations

import json
import os

from armature.bvh.model import Skeleton
from armature.errors import InputFormatError

from .names import ROLES, is_ancestor, joint_roles, strip_namespace


def _nearest_mapped_ancestor(skel: Skeleton, j: int, mapping: dict[int, int]) -> int | None:
    p = int(skel.parents[j])
    while p >= 0:
        if p in mapping:
            return p
        p = int(skel.parents[p])
    return None


def map_joints(target: Skeleton, source: Skeleton,
               overrides: dict[str, str | None] | None = None) -> tuple[dict[int, int], dict]:
    """Map target joints to source joints.

    Returns ``(mapping, info)``: mapping target index → source index; info has the roles
    found in each skeleton (role → joint name) and how each pair was made
    (``"role:<Role>"``, ``"name"`` or ``"user"``).
    """
    roles_t = joint_roles(target.names, target.parents)
    roles_s = joint_roles(source.names, source.parents)
    mapping: dict[int, int] = {}
    how: dict[int, str] = {}
    by_joint: dict[int, list[str]] = {}
    for role in ROLES:
        if role in roles_t:
            by_joint.setdefault(roles_t[role], []).append(role)
    for j in range(target.num_joints):
        for role in by_joint.get(j, []):
            if role in roles_s:
                mapping[j], how[j] = roles_s[role], f"role:{role}"
                break

    used = set(mapping.values())
    src_by_name: dict[str, int] = {}
    for i, n in enumerate(source.names):
        src_by_name.setdefault(strip_namespace(n).lower(), i)
    for j in range(target.num_joints):
        if j in mapping:
            continue
        i = src_by_name.get(strip_namespace(target.names[j]).lower())
        if i is None or i in used:
            continue
        a = _nearest_mapped_ancestor(target, j, mapping)
        if a is not None and not is_ancestor(source.parents, mapping[a], i):
            continue
        if a is None and target.parents[j] >= 0:
            continue
        mapping[j], how[j] = i, "name"
        used.add(i)

    for tname, sname in (overrides or {}).items():
        if tname not in target:
            raise InputFormatError(f"--map: the target skeleton has no joint named {tname!r}")
        j = target.index(tname)
        if sname is None:
            mapping.pop(j, None)
            how.pop(j, None)
            continue
        if sname not in source:
            raise InputFormatError(f"--map: the source motion has no joint named {sname!r}")
        mapping[j], how[j] = source.index(sname), "user"

    info = {
        "target_roles": {r: target.names[j] for r, j in roles_t.items()},
        "source_roles": {r: source.names[j] for r, j in roles_s.items()},
        "how": {target.names[j]: how[j] for j in sorted(mapping)},
    }
    return dict(sorted(mapping.items())), info


def load_map(path: str | os.PathLike) -> dict[str, str | None]:
    """Read a ``--map`` JSON file: an object of target joint name → source joint name (or
    null to leave a target joint unmapped). Raises InputFormatError naming the file."""
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except json.JSONDecodeError as e:
        raise InputFormatError(f"{path}: line {e.lineno}: not valid JSON ({e.msg})") from None
    return check_map(data, str(path))


def check_map(data, where: str = "map") -> dict[str, str | None]:
    """``data`` (parsed JSON) as a joint map: an object of target joint name → source joint
    name or null, or a retarget report whose ``"mapping"`` is one. InputFormatError names
    ``where`` otherwise."""
    if isinstance(data, dict) and isinstance(data.get("mapping"), dict):
        data = data["mapping"]  # a --report file's "mapping" can be fed back
    if not isinstance(data, dict) or not all(
            isinstance(k, str) and (v is None or isinstance(v, str)) for k, v in data.items()):
        raise InputFormatError(
            f"{where}: expected a JSON object of target joint name -> source joint name or null")
    return data
