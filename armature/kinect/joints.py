"""Joint layouts of the Kinect family and the names Armature gives their joints.

Every reader renames the sensor's joints to the canonical names of CONVENTIONS.md where
one applies (``Hips``, ``Spine``, ``Chest``, ``Neck``, ``Head``, ``LeftShoulder`` = upper
arm, ``LeftElbow``, ``LeftWrist``, ``LeftHip``, ``LeftKnee``, ``LeftAnkle`` and the Right
ones) and to readable names for the others (``LeftHand``, ``LeftHandTip``, ``LeftThumb``,
``LeftFoot``, ``LeftCollar``, ``Nose``, ``LeftEye``, ``LeftEar``). ``Left`` is the
subject's own left. The sensor's own names are kept in ``Recording.source_joint_names``.
"""

from __future__ import annotations

import re

import numpy as np

# Kinect v2 JointType 0..24 (also NTU RGB+D).
KINECT_V2 = [
    "SpineBase", "SpineMid", "Neck", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft",
    "HandLeft", "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft",
    "AnkleLeft", "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight", "SpineShoulder",
    "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight",
]
# The Kinect v2 SDK's bone hierarchy (child -> parent).
KINECT_V2_PARENT = {
    "SpineMid": "SpineBase", "SpineShoulder": "SpineMid", "Neck": "SpineShoulder",
    "Head": "Neck", "HipLeft": "SpineBase", "HipRight": "SpineBase",
}
for _s in ("Left", "Right"):
    KINECT_V2_PARENT.update({
        f"Shoulder{_s}": "SpineShoulder", f"Elbow{_s}": f"Shoulder{_s}",
        f"Wrist{_s}": f"Elbow{_s}", f"Hand{_s}": f"Wrist{_s}", f"HandTip{_s}": f"Hand{_s}",
        f"Thumb{_s}": f"Wrist{_s}", f"Knee{_s}": f"Hip{_s}", f"Ankle{_s}": f"Knee{_s}",
        f"Foot{_s}": f"Ankle{_s}",
    })

# Kinect v1 NUI_SKELETON_POSITION_INDEX order (also UTKinect).
KINECT_V1 = [
    "HipCenter", "Spine", "ShoulderCenter", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft",
    "HandLeft", "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft",
    "AnkleLeft", "FootLeft", "HipRight", "KneeRight", "AnkleRight", "FootRight",
]
KINECT_V1_PARENT = {
    "Spine": "HipCenter", "ShoulderCenter": "Spine", "Head": "ShoulderCenter",
    "HipLeft": "HipCenter", "HipRight": "HipCenter",
}
for _s in ("Left", "Right"):
    KINECT_V1_PARENT.update({
        f"Shoulder{_s}": "ShoulderCenter", f"Elbow{_s}": f"Shoulder{_s}",
        f"Wrist{_s}": f"Elbow{_s}", f"Hand{_s}": f"Wrist{_s}", f"Knee{_s}": f"Hip{_s}",
        f"Ankle{_s}": f"Knee{_s}", f"Foot{_s}": f"Ankle{_s}",
    })

# MSR Action3D joint order (1-based in the dataset's viewer). The pairs' left/right labels
# are ambiguous in the literature; the reader resolves them from the body's geometry.
MSR_ACTION3D = [
    "ShoulderA", "ShoulderB", "ShoulderCenter", "Spine", "HipA", "HipB", "HipCenter",
    "ElbowA", "ElbowB", "WristA", "WristB", "HandA", "HandB", "KneeA", "KneeB", "AnkleA",
    "AnkleB", "FootA", "FootB", "Head",
]

# Kinect-family name -> Armature name.
_NAMES = {
    "SpineBase": "Hips", "SpineMid": "Spine", "SpineShoulder": "Chest", "Neck": "Neck",
    "Head": "Head", "HipCenter": "Hips", "Spine": "Spine", "ShoulderCenter": "Neck",
    "PELVIS": "Hips", "SPINE_NAVEL": "Spine", "SPINE_CHEST": "Chest", "NECK": "Neck",
    "HEAD": "Head", "NOSE": "Nose",
}
for _s, _S in (("Left", "LEFT"), ("Right", "RIGHT")):
    for _k, _c in (("Shoulder", "Shoulder"), ("Elbow", "Elbow"), ("Wrist", "Wrist"),
                   ("Hand", "Hand"), ("HandTip", "HandTip"), ("Thumb", "Thumb"),
                   ("Hip", "Hip"), ("Knee", "Knee"), ("Ankle", "Ankle"), ("Foot", "Foot")):
        _NAMES[f"{_k}{_s}"] = f"{_s}{_c}"
        _NAMES[f"{_k.upper()}_{_S}"] = f"{_s}{_c}"
    _NAMES[f"CLAVICLE_{_S}"] = f"{_s}Collar"
    _NAMES[f"EYE_{_S}"] = f"{_s}Eye"
    _NAMES[f"EAR_{_S}"] = f"{_s}Ear"

CANONICAL = [
    "Hips", "Spine", "Chest", "Neck", "Head",
    "LeftShoulder", "LeftElbow", "LeftWrist", "RightShoulder", "RightElbow", "RightWrist",
    "LeftHip", "LeftKnee", "LeftAnkle", "RightHip", "RightKnee", "RightAnkle",
]


def armature_name(name: str) -> str:
    """The Armature name of a sensor joint: canonical, readable, or the name made BVH-safe."""
    if name in _NAMES:
        return _NAMES[name]
    safe = re.sub(r"[^0-9A-Za-z_:.-]+", "_", name.strip())
    return safe or "Joint"


def parents_from_map(names: list[str], parent_of: dict[str, str]) -> np.ndarray:
    """(J,) parent indices (-1 for roots) from a child -> parent name map."""
    index = {n: i for i, n in enumerate(names)}
    return np.array([index.get(parent_of.get(n, ""), -1) for n in names], dtype=np.int64)


def tree_error(names: list[str], parents) -> str | None:
    """What makes ``parents`` (J,) not a forest of the joints ``names`` — a parent index
    out of range, or a joint that is its own ancestor (a cycle: then no joint of it is a
    root) — as one phrase naming the joints, or None when it is a forest with a root."""
    par = [int(p) for p in np.asarray(parents).reshape(-1)]
    J = len(par)
    for j, p in enumerate(par):
        if not -1 <= p < J:
            return f"joint {names[j]!r} has no parent with index {p}"
    state = [0] * J  # 0 unvisited, 1 on the current path, 2 done (reaches a root)
    for j in range(J):
        path = []
        k = j
        while k >= 0 and state[k] == 0:
            state[k] = 1
            path.append(k)
            k = par[k]
        if k >= 0 and state[k] == 1:  # back on the current path: a cycle
            ring = path[path.index(k):] + [k]
            shown = " -> ".join(names[i] for i in ring[:8]) + (" -> ..." if len(ring) > 8 else "")
            what = "is its own parent" if len(ring) == 2 else f"is its own ancestor ({shown})"
            return (f"joint {names[k]!r} {what}: the joints must form a tree hanging from a "
                    "root joint without a parent")
        for i in path:
            state[i] = 2
    if J and not any(p < 0 for p in par):
        return "no joint is a root (every joint has a parent)"
    return None


def parents_from_edges(names: list[str], edges: list[tuple[str, str]], root: str) -> np.ndarray:
    """Parent indices from undirected bone pairs, the tree hanging from ``root``.

    The Azure Kinect ``bone_list`` lists drawing pairs, not always (parent, child), so the
    tree is rebuilt by a breadth-first walk from the root. Joints no bone reaches become
    roots of their own (the motion builder then hangs them from the main root).
    """
    index = {n: i for i, n in enumerate(names)}
    adj: dict[int, list[int]] = {i: [] for i in range(len(names))}
    for a, b in edges:
        if a in index and b in index:
            adj[index[a]].append(index[b])
            adj[index[b]].append(index[a])
    parents = np.full(len(names), -1, dtype=np.int64)
    seen = {index.get(root, 0)}
    queue = [index.get(root, 0)]
    while queue:
        j = queue.pop(0)
        for c in adj[j]:
            if c not in seen:
                seen.add(c)
                parents[c] = j
                queue.append(c)
    return parents

# Azure Kinect Body Tracking joints (k4abt_joint_id_t order) and the SDK's bone pairs.
AZURE_KINECT = [
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK", "CLAVICLE_LEFT", "SHOULDER_LEFT",
    "ELBOW_LEFT", "WRIST_LEFT", "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "CLAVICLE_RIGHT",
    "SHOULDER_RIGHT", "ELBOW_RIGHT", "WRIST_RIGHT", "HAND_RIGHT", "HANDTIP_RIGHT",
    "THUMB_RIGHT", "HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT", "HIP_RIGHT",
    "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT", "HEAD", "NOSE", "EYE_LEFT", "EAR_LEFT",
    "EYE_RIGHT", "EAR_RIGHT",
]
AZURE_BONES = [("SPINE_CHEST", "SPINE_NAVEL"), ("SPINE_NAVEL", "PELVIS"), ("SPINE_CHEST", "NECK"),
               ("NECK", "HEAD"), ("HEAD", "NOSE")]
for _S in ("LEFT", "RIGHT"):
    AZURE_BONES += [("SPINE_CHEST", f"CLAVICLE_{_S}"), (f"CLAVICLE_{_S}", f"SHOULDER_{_S}"),
                    (f"SHOULDER_{_S}", f"ELBOW_{_S}"), (f"ELBOW_{_S}", f"WRIST_{_S}"),
                    (f"WRIST_{_S}", f"HAND_{_S}"), (f"HAND_{_S}", f"HANDTIP_{_S}"),
                    (f"WRIST_{_S}", f"THUMB_{_S}"), ("PELVIS", f"HIP_{_S}"),
                    (f"HIP_{_S}", f"KNEE_{_S}"), (f"KNEE_{_S}", f"ANKLE_{_S}"),
                    (f"ANKLE_{_S}", f"FOOT_{_S}"), ("NOSE", f"EYE_{_S}"),
                    (f"EYE_{_S}", f"EAR_{_S}")]
