"""Joint naming schemes for the written skeleton.

``biovision``: the canonical names of CONVENTIONS.md (``LeftShoulder`` is the upper-arm
joint, no collar). ``mixamo``: Mixamo-style names for tools that expect them
(``mixamorig:LeftArm`` is the upper arm, ``mixamorig:LeftUpLeg`` the thigh); the chest,
where the neck and arms hang, is ``mixamorig:Spine2`` as in a Mixamo rig.
"""

from __future__ import annotations

from armature.errors import ArmatureError

MIXAMO = {
    "Hips": "mixamorig:Hips", "Spine": "mixamorig:Spine", "Chest": "mixamorig:Spine2",
    "Neck": "mixamorig:Neck", "Head": "mixamorig:Head",
    "LeftShoulder": "mixamorig:LeftArm", "LeftElbow": "mixamorig:LeftForeArm",
    "LeftWrist": "mixamorig:LeftHand",
    "RightShoulder": "mixamorig:RightArm", "RightElbow": "mixamorig:RightForeArm",
    "RightWrist": "mixamorig:RightHand",
    "LeftHip": "mixamorig:LeftUpLeg", "LeftKnee": "mixamorig:LeftLeg",
    "LeftAnkle": "mixamorig:LeftFoot",
    "RightHip": "mixamorig:RightUpLeg", "RightKnee": "mixamorig:RightLeg",
    "RightAnkle": "mixamorig:RightFoot",
}
SCHEMES = ("biovision", "mixamo")


def joint_name(canonical: str, naming: str) -> str:
    """The written name of a canonical joint under ``naming`` (ArmatureError if unknown)."""
    if naming == "biovision":
        return canonical
    if naming == "mixamo":
        return MIXAMO[canonical]
    raise ArmatureError(f"naming must be one of {', '.join(SCHEMES)}, got {naming!r}")
