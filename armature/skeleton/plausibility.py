"""Is this a standing human? Plausibility checks of a finished reading against the surface:
the feet on the floor, the legs long enough, the sides mirror images of each other.
"""

from __future__ import annotations

import numpy as np

from armature.skeleton.placement import JOINTS

#: Limits of :func:`standing_human_problem` (fractions of the height; the measured
#: ranges are in its docstring).
FEET_OFF_FLOOR = 0.2
LEG_MIN = 0.09
LEGS_MISMATCH = 0.25  # a stride in a relaxed stance stays well under this
#: A curve skeleton's reading further than BLEND_MAX from the surface's, whose limb joints
#: are on average further than this (fraction of the height) from the mirror images of
#: the other side's while the surface reading's are within half as far, misread a side:
#: the surface reading is used. Development characters' curve readings: 0.2-1.4 % (4.4 %
#: turned 10 degrees about up, the surface's as much); a chibi turned 10 degrees 19.6 %
#: (its surface reading 1.2 %), limb error 13.6 -> 3.0 %.
MIRROR_MISREAD = 0.1
LIMB_JOINTS = [j for j in JOINTS if j.startswith(("Left", "Right"))]
def standing_human_problem(joints, surface, up, forward, *, mirrored: bool) -> str | None:
    """Why a reading (canonical joint → (3,) in mesh coordinates) is no standing human,
    or None. ``surface``: (N, 3) samples; ``up`` / ``forward``: unit vectors; ``mirrored``:
    the character has a left/right mirror plane (armature.skeleton.frame). The tests and
    the ranges measured on the development characters' rigs:

    - legs: hip → knee → ankle, each at least LEG_MIN of the height (rigs: 0.14-0.56; ears or
      a tail read as legs are shorter);
    - what the body stands on (the lowest 3 % of the surface) lies under its ankles:
      median distance at most FEET_OFF_FLOOR (rigs: 0.02-0.11);
    - with a mirror plane, the ankles are mirror images within LEGS_MISMATCH (rigs:
      under 0.002; a quadruped's tail and hind leg are not).
    """
    h = surface @ up
    height = float(np.ptp(h))
    legs = [np.linalg.norm(joints[f"{s}Hip"] - joints[f"{s}Knee"]) +
            np.linalg.norm(joints[f"{s}Knee"] - joints[f"{s}Ankle"]) for s in ("Left", "Right")]
    leg = float(np.min(legs)) / height
    if leg < LEG_MIN:
        return f"a leg is {leg:.2f} of its height (humans: 0.14-0.56)"
    low = surface[h < h.min() + 0.03 * height]
    d = np.minimum(np.linalg.norm(low - joints["LeftAnkle"], axis=1),
                   np.linalg.norm(low - joints["RightAnkle"], axis=1))
    off = float(np.median(d) / height)
    if off > FEET_OFF_FLOOR:
        return (f"what it stands on is not under its feet ({100 * off:.0f} % of its height "
                "away: an animal on all fours, a tail or a stand?)")
    if mirrored:
        left = np.cross(up, forward)
        c = _mid_plane(surface, left)
        la, ra = joints["LeftAnkle"], joints["RightAnkle"]
        mism = float(np.linalg.norm(_reflect(la, left, c) - ra) / height)
        if mism > LEGS_MISMATCH:
            return (f"its legs are not a mirrored pair ({100 * mism:.0f} % of its height "
                    "apart from mirror images: an animal on all fours, a tail read as a leg?)")
    return None


def _mid_plane(surface, left) -> float:
    """Where the surface's left/right mid-plane crosses the unit vector ``left``."""
    return 0.5 * float(np.sum(np.percentile(surface @ left, [1, 99])))


def _reflect(p, left, c):
    """The mirror image of point ``p`` across the plane ``x @ left == c``."""
    return p - 2.0 * (float(p @ left) - c) * left


def mirror_mismatch(joints, surface, up, forward) -> float:
    """Mean distance (fraction of the height) of the left limb joints from the mirror
    images of the right ones, across the surface's mid-plane along ``up`` x ``forward``."""
    left = np.cross(up, forward)
    c = _mid_plane(surface, left)
    d = [np.linalg.norm(joints[j] - _reflect(joints["Right" + j[4:]], left, c))
         for j in LIMB_JOINTS if j.startswith("Left")]
    return float(np.mean(d)) / float(np.ptp(surface @ up))


def misread_sides(curve_joints, surface_joints, surface, up, forward) -> bool:
    """The curve skeleton misread one side (an arm merged into the head by one
    contraction: a turned chibi's right wrist 55 % of its height off): its limb joints
    are further than MIRROR_MISREAD from mirror images while the surface reading's are
    within half as far."""
    c = mirror_mismatch(curve_joints, surface, up, forward)
    return c > MIRROR_MISREAD and mirror_mismatch(surface_joints, surface, up, forward) < 0.5 * c


