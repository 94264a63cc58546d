"""Foot contacts in the source and two-bone IK that pins the target's feet during them.

A source ankle is *in contact* on frames where it is both low (within 6 % of the leg length
of its own lowest level, the 5th percentile of its height) and slow (horizontal speed under
half a leg length per second). Contacts shorter than 0.1 s are dropped and gaps shorter than
0.05 s closed. During a contact the target's ankle is held at the mean horizontal position
it had over that contact (its height is left to the motion); the pin fades in and out over
0.1 s around the contact, and the hip–knee–ankle chain reaches the pinned point with
analytic two-bone IK that keeps the knee in its plane of bending. The foot keeps its world
orientation. Heights are along the world up axis; speeds in skeleton units per second.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .rotations import min_rotation, normalize

LOW_FRACTION = 0.06
SLOW_LEGS_PER_S = 0.5
MIN_CONTACT_S, MAX_GAP_S, FADE_S = 0.1, 0.05, 0.1


def detect_contacts(ankle: np.ndarray, up: np.ndarray, leg: float, frame_time: float
                    ) -> np.ndarray:
    """(F,) bool contact flags of one source ankle trajectory (F, 3)."""
    F = len(ankle)
    if F < 3 or leg <= 0:
        return np.zeros(F, bool)
    h = ankle @ up
    low = h - np.percentile(h, 5) < LOW_FRACTION * leg
    horiz = ankle - np.outer(h, up)
    speed = np.linalg.norm(np.gradient(horiz, axis=0), axis=1) / frame_time
    c = low & (speed < SLOW_LEGS_PER_S * leg)
    gap = max(1, int(round(MAX_GAP_S / frame_time)))
    short = max(1, int(round(MIN_CONTACT_S / frame_time)))
    c = ndimage.binary_closing(np.pad(c, gap), structure=np.ones(2 * gap + 1))[gap:-gap]
    c = ndimage.binary_opening(np.pad(c, short), structure=np.ones(short))[short:-short]
    return c


def pinned_goal(ankle: np.ndarray, contact: np.ndarray, up: np.ndarray, frame_time: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """(goal (F, 3), weight (F,)): where the target ankle should be and how strongly.

    In each contact the goal is the contact's mean horizontal position at the frame's own
    height; outside, the nearest contact's offset fades out linearly over FADE_S."""
    F = len(ankle)
    goal = ankle.copy()
    if not contact.any():
        return goal, np.zeros(F)
    labels, n = ndimage.label(contact)
    h = ankle @ up
    horiz = ankle - np.outer(h, up)
    sums = np.zeros((n + 1, 3))
    np.add.at(sums, labels, horiz)
    counts = np.bincount(labels, minlength=n + 1)[:, None]
    means = sums[1:] / counts[1:]
    offset = np.zeros_like(ankle)
    offset[contact] = means[labels[contact] - 1] - horiz[contact]
    dist, (idx,) = ndimage.distance_transform_edt(~contact, return_indices=True)
    fade = max(1, int(round(FADE_S / frame_time)))
    weight = np.clip(1.0 - dist / (fade + 1), 0.0, 1.0)
    full = offset[idx]
    goal = ankle + full * weight[:, None]
    return goal, weight


def two_bone_ik(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, goal: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (R_thigh, R_shin_total), each (F, 3, 3), that move the ankle to ``goal``
    (clamped to the reachable range) with bone lengths kept: the thigh and everything
    below it turns by R_thigh about the hip; the shin ends up turned by R_shin_total."""
    l1 = np.linalg.norm(knee - hip, axis=1)
    l2 = np.linalg.norm(ankle - knee, axis=1)
    to_goal = goal - hip
    d = np.linalg.norm(to_goal, axis=1)
    e = normalize(to_goal)
    lo, hi = np.abs(l1 - l2) * (1 + 1e-6) + 1e-9, (l1 + l2) * (1 - 1e-6)
    d = np.clip(d, lo, hi)
    bend = knee - hip
    pole = bend - np.einsum("fi,fi->f", bend, e)[:, None] * e
    pole_ok = np.linalg.norm(pole, axis=1) > 1e-9 * np.maximum(l1, 1e-12)
    fallback = normalize(ankle - hip)
    fb_pole = knee - hip - np.einsum("fi,fi->f", knee - hip, fallback)[:, None] * fallback
    pole = np.where(pole_ok[:, None], pole, fb_pole)
    pole = normalize(pole)
    cos_a = np.clip((l1**2 + d**2 - l2**2) / (2 * np.maximum(l1 * d, 1e-12)), -1, 1)
    sin_a = np.sqrt(1 - cos_a**2)
    new_knee = hip + l1[:, None] * (cos_a[:, None] * e + sin_a[:, None] * pole)
    new_ankle = hip + d[:, None] * e
    r1 = min_rotation(normalize(knee - hip), normalize(new_knee - hip))
    shin = np.einsum("fij,fj->fi", r1, ankle - knee)
    r2 = min_rotation(normalize(shin), normalize(new_ankle - new_knee)) @ r1
    return r1, r2


def horizontal_speed(track: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(F,) horizontal distance moved since the previous frame (0 for frame 0)."""
    horiz = track - np.outer(track @ up, up)
    out = np.zeros(len(track))
    out[1:] = np.linalg.norm(np.diff(horiz, axis=0), axis=1)
    return out
