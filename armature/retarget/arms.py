"""Hands clear of the hips: a character whose hips are wide for its shoulders (a dress, a
cartoon body) would otherwise swing its hands through its pelvis when it plays a motion
captured on a narrow-hipped actor — the arm directions are the source's, the body is not.

The pelvis is read from the skeleton alone (the retargeter has no mesh): around the line
between the two hip joints, in the body's own frame (right: hip → hip, level; forward:
up × right), at the hips' height (from a tenth of the thigh below the hip joints to a
tenth above the hips' root), and no deeper front to back than the hip spacing. A hand
point (the wrist and its End Site) inside that slab must stay CLEARANCE × the half hip
spacing out from the body's centre line (or as far as the source's own hand is out from its
hips, in its own hip spacings, when that is less; a hand the source itself holds inside its
hip line — in front of the belly, across the body — is left alone); where it would not, the whole arm turns outward
(abduction about the body's forward axis at the shoulder) by the least angle that clears
it, at most MAX_ABDUCTION_DEG, smoothed in time (a running maximum, then a Gaussian over
SMOOTH_S) so the arm eases out and back. Rotations are (…, 3, 3) matrices on column
vectors; positions in the skeleton's units.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.spatial.transform import Rotation

from .rotations import normalize

CLEARANCE = 1.25
MAX_ABDUCTION_DEG = 40.0
SMOOTH_S = 0.1
BAND = 0.1  # of the thigh length, above and below the pelvis' height range


def pelvis_frame(P: np.ndarray, hips: int, left_hip: int, right_hip: int, up: np.ndarray):
    """(centre (F, 3), right (F, 3), forward (F, 3), half spacing (F,)) of the pelvis."""
    lh, rh = P[:, left_hip], P[:, right_hip]
    right = rh - lh
    right = right - np.outer(right @ up, up)
    half = 0.5 * np.linalg.norm(right, axis=1)
    right = normalize(right)
    return 0.5 * (lh + rh), right, np.cross(up, right), half


def source_clearance(pos: np.ndarray, rot: np.ndarray, end_sites: dict,
                     roles: dict[str, int], side: str, up: np.ndarray
                     ) -> list[np.ndarray] | None:
    """[wrist, hand tip] (each (F,)): how far out from the centre line the source's wrist
    and hand tip (its HandTip or Hand joint, else the wrist's End Site, else the wrist) are,
    in its own half hip spacings; None when the source lacks the joints. pos (F, J, 3) and
    rot (F, J, 3, 3) are the source's global positions and rotations."""
    need = ["LeftUpperLeg", "RightUpperLeg", "Hips", side + "Wrist"]
    if any(r not in roles for r in need):
        return None
    mid, right, _, half = pelvis_frame(pos, roles["Hips"], roles["LeftUpperLeg"],
                                       roles["RightUpperLeg"], up)
    out = right if side == "Right" else -right
    w = roles[side + "Wrist"]
    tip = next((pos[:, roles[side + r]] for r in ("HandTip", "Hand") if side + r in roles), None)
    if tip is None:
        tip = pos[:, w] + rot[:, w] @ np.asarray(end_sites[w], float) if w in end_sites \
            else pos[:, w]
    return [np.einsum("fi,fi->f", p - mid, out) / np.maximum(half, 1e-12)
            for p in (pos[:, w], tip)]


def abduction(P: np.ndarray, G: np.ndarray, end_sites: dict, roles: dict[str, int],
              side: str, up: np.ndarray, frame_time: float,
              source: list[np.ndarray] | None = None) -> np.ndarray:
    """(F,) outward turn (radians) of one arm about the body's forward axis at its shoulder
    that keeps its hand out of the pelvis (0 where it is clear). ``source`` (F,)
    (:func:`source_clearance`) lowers the clearance asked for to what the source's own hand
    keeps: a hand the actor holds against or in front of the hips stays there."""
    need = ["Hips", "LeftUpperLeg", "RightUpperLeg", "LeftLowerLeg",
            side + "UpperArm", side + "Wrist"]
    if any(r not in roles for r in need):
        return np.zeros(len(P))
    mid, right, fwd, half = pelvis_frame(P, roles["Hips"], roles["LeftUpperLeg"],
                                         roles["RightUpperLeg"], up)
    out = right if side == "Right" else -right
    thigh = np.linalg.norm(P[:, roles["LeftLowerLeg"]] - P[:, roles["LeftUpperLeg"]], axis=1)
    hips_h = P[:, roles["Hips"]] @ up
    lo = np.minimum(mid @ up, hips_h) - BAND * thigh
    hi = np.maximum(mid @ up, hips_h) + BAND * thigh
    sh, w = P[:, roles[side + "UpperArm"]], roles[side + "Wrist"]
    points = [P[:, w]]
    if w in end_sites:
        points.append(P[:, w] + G[:, w] @ np.asarray(end_sites[w], float))
    alpha = np.zeros(len(P))
    for i, p in enumerate(points):
        want = CLEARANCE * half
        if source is not None:  # only a hand the source keeps clear of its own hips
            want = np.where(source[i] >= 1.0, np.minimum(CLEARANCE, source[i]), -np.inf) * half
        h = p @ up
        inside = (h > lo) & (h < hi) & (np.abs(np.einsum("fi,fi->f", p - mid, fwd)) < 2 * half)
        lateral = np.einsum("fi,fi->f", p - mid, out)
        short = inside & (lateral < want)
        if not short.any():
            continue
        # in the plane across the axis: x outward, y up, about the shoulder
        v = p - sh
        x = np.einsum("fi,fi->f", v, out)
        y = v @ up
        c = want - np.einsum("fi,fi->f", sh - mid, out)  # the x the point must reach
        # turning by a about abduction_axis takes (x, y) to (x cos a - y sin a, x sin a + y cos a):
        # x' = r cos(a + theta); a hanging arm (theta near -90°) reaches x' = c at
        # a + theta = -acos(c / r) (straight out sideways at most)
        r = np.hypot(x, y)
        theta = np.arctan2(y, x)
        a = -theta - np.arccos(np.clip(c / np.maximum(r, 1e-12), -1.0, 1.0))
        a = np.where(short, np.clip(a, 0.0, np.radians(MAX_ABDUCTION_DEG)), 0.0)
        alpha = np.maximum(alpha, a)
    if not alpha.any():
        return alpha
    k = max(1, int(round(SMOOTH_S / frame_time)))
    alpha = ndimage.maximum_filter1d(alpha, 2 * k + 1, mode="nearest")
    return ndimage.gaussian_filter1d(alpha, k / 2.0, mode="nearest")


def abduction_axis(P: np.ndarray, roles: dict[str, int], side: str, up: np.ndarray
                   ) -> np.ndarray:
    """(F, 3) the axis about which a positive turn takes the arm's downward direction
    outward (the body's forward axis, signed per side)."""
    _, right, _, _ = pelvis_frame(P, roles["Hips"], roles["LeftUpperLeg"],
                                  roles["RightUpperLeg"], up)
    out = right if side == "Right" else -right
    return normalize(np.cross(-up, out))


def rotation_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations by ``angle`` (F,) radians about unit axes (F, 3)."""
    return Rotation.from_rotvec(axis * angle[:, None]).as_matrix()
