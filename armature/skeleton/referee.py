"""A third opinion on one limb the two readings disagree about: the mirror image of the
limb on the other side, where both readings agree.

The curve skeleton's contraction can merge one arm into the head or the torso (a
low-poly chibi's right arm read along its head: 27-31 % of the height from the surface
reading's, while the left arms agree within 1 %), and the surface's silhouette can miss
one arm hidden against the body. The mean over all limb joints hides that (8.7-9.8 %
on those chibis, under the blend limit); limb by limb it stands out.
"""

from __future__ import annotations

import numpy as np

#: Joints of each limb, and the limb on the other side.
LIMBS = {"LeftArm": ("LeftShoulder", "LeftElbow", "LeftWrist"),
         "RightArm": ("RightShoulder", "RightElbow", "RightWrist"),
         "LeftLeg": ("LeftHip", "LeftKnee", "LeftAnkle"),
         "RightLeg": ("RightHip", "RightKnee", "RightAnkle")}
OPPOSITE = {"LeftArm": "RightArm", "RightArm": "LeftArm", "LeftLeg": "RightLeg",
            "RightLeg": "LeftLeg"}
#: A limb whose two readings are on average further apart than this (fraction of the
#: height) is disputed. Development characters (24 humans, 13 with both readings): at
#: most 5.4 % (quaternius_bunny's legs); six generated 560-vertex chibis and the dev chibi
#: decimated to 400 and 560 vertices: at most 8.7 % (legs of the decimated chibi, both
#: sides alike), except the two arms merged into the head: 27.4 and 30.6 %.
LIMB_DISPUTED = 0.15
#: The opposite limb is a referee when its two readings agree within this: the dev
#: characters' limbs agree within 5.4 %, a disputed limb's opposite on the chibis within
#: 0.8 %.
REFEREE_AGREES = 0.08
#: The reading the referee sides with must be at most this share of the other's distance
#: from the mirror image, and within MIRROR_NEAR of it (a raised arm is no mirror image
#: of a hanging one: then nobody decides).
DECISIVE = 0.5
MIRROR_NEAR = 0.1


def limb_gaps(a: dict, b: dict, height: float) -> dict[str, float]:
    """Mean distance (fraction of ``height``) between two readings' joints, limb by limb."""
    return {limb: float(np.mean([np.linalg.norm(np.asarray(a[j], float) -
                                                np.asarray(b[j], float)) for j in js])) / height
            for limb, js in LIMBS.items()}


def mirror_plane(surface: np.ndarray, left: np.ndarray) -> float:
    """Where the surface's left/right mid-plane crosses the unit vector ``left``."""
    return 0.5 * float(np.sum(np.percentile(surface @ left, [1, 99])))


def reflect(p, left: np.ndarray, c: float) -> np.ndarray:
    """The mirror image of point ``p`` across the plane ``x @ left == c``."""
    p = np.asarray(p, float)
    return p - 2.0 * (float(p @ left) - c) * left


def referee_limbs(curve: dict, surface_reading: dict, surface: np.ndarray, up: np.ndarray,
                  forward: np.ndarray) -> dict[str, str]:
    """For each limb further than LIMB_DISPUTED apart between the curve skeleton's joints
    ``curve`` and the surface reading's ``surface_reading`` (canonical name → (3,)), which
    reading the mirror image of the opposite limb sides with: ``{limb: "curve" |
    "surface" | "disputed"}`` (limbs the readings agree on are left out).

    Rule: the opposite limb is a referee when its readings agree within REFEREE_AGREES;
    its mirror image (their mean, reflected across the surface's mid-plane along
    ``up`` x ``forward``) sides with a reading within MIRROR_NEAR of it and at most DECISIVE
    of the other's distance; otherwise the limb stays ``"disputed"``."""
    height = float(np.ptp(surface @ up))
    gaps = limb_gaps(curve, surface_reading, height)
    left = np.cross(up, forward)
    c = mirror_plane(surface, left)
    out: dict[str, str] = {}
    for limb, gap in gaps.items():
        if gap <= LIMB_DISPUTED:
            continue
        other = OPPOSITE[limb]
        out[limb] = "disputed"
        if gaps[other] > REFEREE_AGREES:
            continue
        js, os_ = LIMBS[limb], LIMBS[other]
        ref = [reflect(0.5 * (np.asarray(curve[o], float) + np.asarray(surface_reading[o], float)),
                       left, c) for o in os_]
        dc = float(np.mean([np.linalg.norm(np.asarray(curve[j], float) - r)
                            for j, r in zip(js, ref, strict=True)])) / height
        ds = float(np.mean([np.linalg.norm(np.asarray(surface_reading[j], float) - r)
                            for j, r in zip(js, ref, strict=True)])) / height
        if ds <= MIRROR_NEAR and ds <= DECISIVE * dc:
            out[limb] = "surface"
        elif dc <= MIRROR_NEAR and dc <= DECISIVE * ds:
            out[limb] = "curve"
    return out
