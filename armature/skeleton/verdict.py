"""The verdict on a skeleton: ``good``, ``check`` (written, but look at what the reason
names) or ``unusable`` (the readings contradict each other beyond repair), from what the
pipeline measured: how far the curve skeleton's and the surface's readings are apart,
limb by limb and on average, how the facing was decided, and whether the joints of a
mirror-symmetric body are mirror images.

The thresholds were measured on the development set (24 humans and the elephant, the
artists' rigs as truth; limb error = mean distance of the twelve limb joints, % of the
height) and on eight generated low-poly chibis (six synthetic mannequins with heads 2-2.6
times the nominal size at 560 vertices, the dev chibi decimated to 400 and 560 vertices).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armature.skeleton.referee import LIMBS, mirror_plane, reflect

#: Readings further apart than this (mean of the limb joints the referee did not decide,
#: fraction of the height) make the skeleton ``check``. Development set, both readings:
#: 1.2-3.9 % apart on the 11 characters with limb errors 0.8-3.0 %; 4.66 % on
#: quaternius_bunny (error 4.42 %) and 4.90 % on quaternius_mech_mike (3.46 %); the
#: decimated chibis 5.3 and 5.7 % (errors 4.3 and 4.5 %); the elephant 19 % (its trunk and
#: ears misread by the surface reading).
CHECK_APART = 0.045
#: Readings further apart than this after every repair (the mirror referee, the curve
#: skeleton again at another resolution) contradict each other: ``unusable``. It is the
#: limit past which the pipeline stops trusting the curve skeleton at all
#: (armature.skeleton.stages.DISAGREE): nothing on the development set comes near it (the
#: elephant, the furthest, 19 %); the 560-vertex chibi of issue 24 was 31 % apart with its
#: hips at its knees.
UNUSABLE_APART = 0.25
#: A body whose surface is mirror-symmetric (lateral asymmetry under 1.5 %, every
#: development character 0.2-0.6 %) should have mirror-image limbs: arms (or legs) whose
#: joints are on average further than this (fraction of the height) from the mirror
#: images of the other side's are ``check``. Development set, arms: 0.1-1.3 % on 20
#: characters, 1.5 % vrm1_constraint_boxes (limb error 1.86 %); 2.6 % quaternius_bunny
#: (4.42 %), 3.2 % kenney_mini_female (2.95 %) and godot_platformer_robot (4.50 %, both
#: the surface reading alone); legs at most 0.9 % everywhere.
ASYMMETRIC_JOINTS = 0.02
#: A facing whose cue agreement is under this (armature.skeleton.stages.LOW_CONFIDENCE) and
#: that no body cue favours (only the file's convention does: feet without toes or
#: heels) is ``check``: quaternius_bunny and quaternius_mech_mike (agreement 0.05 and
#: 0.07, their faces voting against); the other five under 0.5 have toes, heels or a head
#: branch that agree with the chosen facing, and every development facing was right.
FACING_DOUBT = 0.5
#: Markers that settle a doubt about each limb, and about the facing.
LIMB_MARKERS = {"LeftArm": ["left_elbow", "left_wrist"],
                "RightArm": ["right_elbow", "right_wrist"],
                "LeftLeg": ["groin", "left_knee"], "RightLeg": ["groin", "right_knee"]}
FACING_MARKERS = ["left_wrist", "right_wrist"]
#: The joint each marker pins (armature.skeleton.markers.ALIASES).
MARKER_JOINT = {"chin": "Neck", "groin": "Hips", "left_wrist": "LeftWrist",
                "right_wrist": "RightWrist", "left_elbow": "LeftElbow",
                "right_elbow": "RightElbow", "left_knee": "LeftKnee", "right_knee": "RightKnee"}
ALL_MARKERS = ["chin", "groin", "left_wrist", "right_wrist", "left_elbow", "right_elbow",
               "left_knee", "right_knee"]
VERDICTS = ("good", "check", "unusable")


@dataclass
class Quality:
    """``verdict``: one of VERDICTS; ``reason``: one line (what to look at, and the
    markers that would settle it); ``markers``: those marker names
    (armature.skeleton.markers); ``signals``: the measured numbers it was decided on."""

    verdict: str
    reason: str
    markers: list[str] = field(default_factory=list)
    signals: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"verdict": self.verdict, "reason": self.reason, "markers": list(self.markers),
                "signals": dict(self.signals)}


def marker_phrase(markers: list[str]) -> str:
    """``["left_wrist", "groin"]`` → ``"place left_wrist, groin markers"`` (the names of
    armature.skeleton.markers: the CLI's --markers file, the API's markers field)."""
    return f"place {', '.join(markers)} markers"


def joint_asymmetry(joints: dict, surface: np.ndarray, up: np.ndarray,
                    forward: np.ndarray) -> dict[str, float]:
    """Per left limb, the mean distance (fraction of the height) of its joints from the
    mirror images of the right limb's, across the surface's mid-plane."""
    height = float(np.ptp(surface @ up))
    left = np.cross(up, forward)
    c = mirror_plane(surface, left)
    out = {}
    for limb in ("LeftArm", "LeftLeg"):
        other = "Right" + limb[4:]
        out[limb[4:]] = float(np.mean([
            np.linalg.norm(np.asarray(joints[a], float) - reflect(joints[b], left, c))
            for a, b in zip(LIMBS[limb], LIMBS[other], strict=True)])) / height
    return out


def _unique(xs):
    return list(dict.fromkeys(xs))


def _pinned(limb: str, pinned: set[str]) -> bool:
    """Every marker that settles ``limb`` was placed (``pinned``: joint names)."""
    return all(MARKER_JOINT[m] in pinned for m in LIMB_MARKERS[limb])


def assess(*, method: str, apart: float | None, limbs: dict, limb_gaps: dict,
           asymmetry: dict | None, facing_confidence: float | None,
           facing_body_support: float | None, marked: list[str]) -> Quality:
    """The verdict from the measured signals (see the module's constants for how each
    threshold was chosen):

    - ``unusable``: both readings exist and are further than UNUSABLE_APART apart
      (``apart``: mean over the limb joints the referee did not decide, fraction of the
      height) — the reason names the markers not yet placed (all of them placed: ``check``);
    - ``check``: readings further than CHECK_APART apart (the reason names the two limbs
      that differ most, from ``limb_gaps``), a limb the mirror referee could not decide
      (``limbs`` value ``"disputed"``), joints of a mirror-symmetric body further than
      ASYMMETRIC_JOINTS from mirror images (``asymmetry``: per ``"Arm"`` / ``"Leg"``, None
      when the body is not symmetric), or a facing under FACING_DOUBT that no body cue
      favours (``facing_body_support`` <= 0; None when forced or set by markers);
    - ``good`` otherwise. A doubt about a limb is settled when the user's markers pin it
      (``marked``: the joints the markers moved)."""
    signals = {"readings_apart_pct": None if apart is None else round(100 * apart, 2),
               "method": method,
               "facing_confidence": None if facing_confidence is None
               else round(facing_confidence, 3)}
    if asymmetry is not None:
        signals["joint_asymmetry_pct"] = {k: round(100 * v, 2) for k, v in asymmetry.items()}
    if limbs:
        signals["limbs_refereed"] = dict(limbs)
    pinned = set(marked)
    missing = [m for m in ALL_MARKERS if MARKER_JOINT[m] not in pinned]
    if apart is not None and apart > UNUSABLE_APART:
        if missing:
            return Quality("unusable", f"the curve skeleton's and the surface's readings are "
                           f"{100 * apart:.0f} % of the height apart and no third reading "
                           f"settled it: {marker_phrase(missing)}", missing, signals)
        return Quality("check", f"the two readings are {100 * apart:.0f} % of the height "
                       "apart: the marked joints follow the markers; check the shoulders, "
                       "hips and ankles", [], signals)
    reasons, markers = [], []
    disputed = [limb for limb, who in limbs.items()
                if who == "disputed" and not _pinned(limb, pinned)]
    if disputed:
        words = " and ".join(_words(limb) for limb in disputed)
        reasons.append(f"the two readings disagree on the {words} "
                       f"({max(100 * limb_gaps.get(limb, 0.0) for limb in disputed):.0f} % of "
                       "the height)")
        markers += [m for limb in disputed for m in LIMB_MARKERS[limb]]
    open_limbs = [limb for limb in LIMBS if limbs.get(limb) not in ("curve", "surface")
                  and not _pinned(limb, pinned)]
    if apart is not None and apart > CHECK_APART and open_limbs:
        worst = sorted(open_limbs, key=lambda limb: limb_gaps.get(limb, 0.0))[-2:][::-1]
        reasons.append(f"the two readings are {100 * apart:.1f} % of the height apart, most "
                       f"on the {_pair_words(worst)}")
        markers += [m for limb in worst for m in LIMB_MARKERS[limb]]
    for part, a in (asymmetry or {}).items():
        sides = ["Left" + part, "Right" + part]
        if a > ASYMMETRIC_JOINTS and not all(_pinned(x, pinned) for x in sides):
            reasons.append(f"the {part.lower()}s are {100 * a:.1f} % of the height from mirror "
                           "images on a symmetric body")
            markers += LIMB_MARKERS[sides[0]] + LIMB_MARKERS[sides[1]]
    if (facing_confidence is not None and facing_confidence < FACING_DOUBT
            and facing_body_support is not None and facing_body_support <= 0):
        reasons.append(f"the facing rests on the file's convention alone (cue agreement "
                       f"{facing_confidence:.2f}): left and right may be swapped")
        markers += FACING_MARKERS
    if not reasons:
        return Quality("good", "the readings agree", [], signals)
    markers = _unique(markers)
    return Quality("check", f"{'; '.join(reasons)}: check them or {marker_phrase(markers)}",
                   markers, signals)


def _words(limb: str) -> str:
    side = "left" if limb.startswith("Left") else "right"
    return f"{side} {limb.removeprefix('Left').removeprefix('Right').lower()}"


def _pair_words(limbs: list[str]) -> str:
    """``["LeftLeg", "RightLeg"]`` → ``"legs"``; else each limb's words joined by and."""
    kinds = {limb.removeprefix("Left").removeprefix("Right") for limb in limbs}
    if len(limbs) == 2 and len(kinds) == 1:
        return f"{kinds.pop().lower()}s"
    return " and ".join(_words(limb) for limb in limbs)


def facing_body_support(cues: list[dict], forward_vote_sign: float = 1.0) -> float:
    """Weighted vote of the facing cues other than the file's convention (and forced or
    marker cues) for the chosen facing: positive when the body itself favours it."""
    s = 0.0
    for c in cues:
        if c.get("cue") in ("convention", "forced", "markers"):
            continue
        w = float(c.get("weight", 0.0))
        if np.isfinite(w):
            s += forward_vote_sign * float(c.get("vote", 0.0)) * w
    return s
