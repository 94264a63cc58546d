"""User markers: 3D points in mesh coordinates that pin joints (what Mixamo's auto-rigger
asks of every user, here optional).

A markers document is a JSON object ``{name: [x, y, z], …}`` in the mesh's own
coordinates and units. Names (case-insensitive, ``-``/``_``/spaces ignored):

- ``chin`` → ``Neck`` (the neck joint sits under the chin: it takes the chin's height,
  keeping the placed neck's position across the body), ``groin`` → ``Hips`` (the pelvis
  joint at the groin; both hip joints move up or down with it);
- ``left_wrist`` / ``right_wrist``, ``left_elbow`` / ``right_elbow``, ``left_knee`` /
  ``right_knee`` (the character's own left);
- any canonical joint name (``LeftShoulder``, ``RightAnkle``, ``Head`` …).

Marked joints snap to their markers, the others keep their placement. Left/right
markers also settle the facing: when they sit on the other side of the body than the
detected left, the facing was mirrored and is turned round before anything is placed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from armature.errors import InputFormatError
from armature.skeleton.placement import JOINTS

ALIASES = {
    "chin": "Neck", "groin": "Hips",
    "leftwrist": "LeftWrist", "rightwrist": "RightWrist",
    "leftelbow": "LeftElbow", "rightelbow": "RightElbow",
    "leftknee": "LeftKnee", "rightknee": "RightKnee",
}
_CANONICAL = {j.lower(): j for j in JOINTS}
#: Markers that take only the height of the point (the rest of the placement is kept).
HEIGHT_ONLY = {"chin"}


def _key(name: str) -> str:
    return "".join(ch for ch in str(name).lower() if ch.isalnum())


def parse_markers(data, source: str = "markers") -> dict[str, tuple[str, np.ndarray]]:
    """Validate a markers object (already decoded JSON). Returns
    ``{canonical joint: (marker name as given, (3,) point)}``; InputFormatError (one line,
    naming ``source`` and the marker) when a name is unknown, a point is not three finite
    numbers, or two markers name the same joint."""
    if not isinstance(data, dict):
        raise InputFormatError(f"{source}: markers must be a JSON object "
                               "{name: [x, y, z]}")
    if len(data) > len(JOINTS) + len(ALIASES):
        raise InputFormatError(f"{source}: too many markers ({len(data)})")
    out: dict[str, tuple[str, np.ndarray]] = {}
    for name, point in data.items():
        k = _key(name)
        joint = ALIASES.get(k) or _CANONICAL.get(k)
        if joint is None:
            known = ", ".join(sorted(["chin", "groin", "left_wrist", "right_wrist",
                                      "left_elbow", "right_elbow", "left_knee",
                                      "right_knee"]))
            raise InputFormatError(f"{source}: unknown marker {name!r} (use {known} or a "
                                   "canonical joint name)")
        if (not isinstance(point, (list, tuple)) or len(point) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                           and math.isfinite(x) for x in point)):
            raise InputFormatError(f"{source}: marker {name!r} must be [x, y, z] (three "
                                   "finite numbers)")
        if joint in out:
            raise InputFormatError(f"{source}: markers {out[joint][0]!r} and {name!r} both "
                                   f"place {joint}")
        out[joint] = (k, np.asarray(point, dtype=np.float64))
    return out


def load_markers(path) -> dict[str, tuple[str, np.ndarray]]:
    """Read and validate a markers JSON file (see :func:`parse_markers`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise InputFormatError(f"{path}: cannot read markers ({e.strerror})") from None
    if len(text) > 1 << 20:
        raise InputFormatError(f"{path}: markers file over 1 MiB")
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        line = getattr(e, "lineno", "?")
        raise InputFormatError(f"{path}: line {line}: not valid JSON") from None
    return parse_markers(data, str(path))


def sides_flipped(markers: dict, center: np.ndarray, left: np.ndarray) -> bool | None:
    """True when the Left*/Right* markers sit on the other side of ``center`` than the
    unit vector ``left`` says (the facing is mirrored), False when they agree, None when
    no marker names a side."""
    s = 0.0
    for joint, (_, p) in markers.items():
        side = 1.0 if joint.startswith("Left") else -1.0 if joint.startswith("Right") else 0.0
        s += side * float(np.dot(p - center, left))
    return None if s == 0.0 else s < 0


def apply_markers(joints: dict[str, np.ndarray], markers: dict, up: np.ndarray) -> list[str]:
    """Snap the marked joints of ``joints`` (canonical name → (3,), changed in place) to
    their markers; returns the joints moved. ``up``: unit vector (for the height-only
    chin and the hip joints following the groin)."""
    moved = []
    for joint, (name, p) in markers.items():
        if name in HEIGHT_ONLY:
            q = joints[joint]
            joints[joint] = q + float(np.dot(p - q, up)) * up
        else:
            if joint == "Hips":
                dh = float(np.dot(p - joints["Hips"], up))
                for hip in ("LeftHip", "RightHip"):
                    if hip not in markers:
                        joints[hip] = joints[hip] + dh * up
            joints[joint] = p.copy()
        moved.append(joint)
    return moved
