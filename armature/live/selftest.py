"""A generated standing body for any layout, and :func:`warm` (compile the live kernels).

``standing_frame`` puts every joint of a layout at its parent plus its T-pose direction
(:func:`armature.motion.rig.rule_direction`) times a plausible bone length, metres,
Y up, facing +Z: a body every part of the live path accepts, without any data file.
"""

from __future__ import annotations

import numpy as np

from armature.motion.rig import rule_direction

_LENGTH = {"Spine": 0.12, "Chest": 0.15, "Neck": 0.2, "Head": 0.12, "Shoulder": 0.18,
           "Elbow": 0.28, "Wrist": 0.25, "Hand": 0.08, "HandTip": 0.08, "Thumb": 0.05,
           "Hip": 0.1, "Knee": 0.42, "Ankle": 0.42, "Foot": 0.12}


def standing_frame(names: list[str], parents: np.ndarray, hips_height: float = 0.95
                   ) -> np.ndarray:
    """(J, 3) positions of a T-pose for joints ``names`` (Armature names) and ``parents``."""
    J = len(names)
    pos = np.zeros((J, 3))
    order = sorted(range(J), key=lambda j: _depth(parents, j))
    for j in order:
        p = int(parents[j])
        if p < 0:
            pos[j] = [0.0, hips_height, 0.0]
            continue
        base = names[j].removeprefix("Left").removeprefix("Right")
        d = rule_direction(names[j])
        if d is None:
            d = np.array([0.0, 1.0, 0.0])
        pos[j] = pos[p] + d * _LENGTH.get(base, 0.1)
    return pos


def _depth(parents: np.ndarray, j: int) -> int:
    d = 0
    while parents[j] >= 0:
        j = int(parents[j])
        d += 1
    return d


def warm() -> None:
    """Run the compiled live solve once on a generated body (numba compiles it on a cold
    cache, ~20 s; later processes load it from the on-disk cache)."""
    from armature.bvh.model import Skeleton

    from .layouts import layout_for
    from .poser import JOINT_CHANNELS, ROOT_CHANNELS, LivePoser

    lay = layout_for("kinect-v1-text")  # depth-first already: usable as the target too
    pos = standing_frame(lay.names, lay.parents)
    J = lay.num_joints
    target = Skeleton(lay.names, lay.parents, pos - pos[np.maximum(lay.parents, 0)] *
                      (lay.parents >= 0)[:, None], [ROOT_CHANNELS] + [JOINT_CHANNELS] * (J - 1))
    poser = LivePoser(target, lay.names, lay.parents, pos, np.full(J, 2, np.uint8), 30.0)
    poser.pose(pos, np.ones(J), np.zeros(J))
