"""Up and facing of a skeleton, found from its geometry, and the rotation between worlds.

Up is the direction from the hips to the neck (head, chest), averaged over the frames of a
motion (see :func:`motion_up` for motions that are not upright) or taken from a skeleton's
rest pose; right is the line from the left to the right
thigh (or shoulder). A direction within 25° of a coordinate axis is snapped onto it, since
files are written with axis-aligned worlds and a 5° lean of an A-pose spine must not tilt
the floor. Forward is ``up × right`` (right-handed; a Y-up character facing +Z has its
left at +X).
"""

from __future__ import annotations

import numpy as np

from .rotations import frame_from_axes, normalize

SNAP_DEG = 25.0
_AXES = np.vstack([np.eye(3), -np.eye(3)])
_LABELS = ["+x", "+y", "+z", "-x", "-y", "-z"]


def snap(v: np.ndarray, max_deg: float = SNAP_DEG) -> np.ndarray:
    """The coordinate axis nearest to unit vector v when within ``max_deg``, else v."""
    v = normalize(np.asarray(v, float))
    cos = _AXES @ v
    i = int(np.argmax(cos))
    return _AXES[i].copy() if cos[i] >= np.cos(np.radians(max_deg)) else v


def axis_label(v: np.ndarray) -> str:
    """"+y" for a coordinate axis, else the rounded vector as text."""
    cos = _AXES @ normalize(np.asarray(v, float))
    i = int(np.argmax(cos))
    return _LABELS[i] if cos[i] > 1 - 1e-9 else "[" + ", ".join(f"{x:.3f}" for x in v) + "]"


def _first(roles: dict[str, int], names) -> int | None:
    for n in names:
        if n in roles:
            return roles[n]
    return None


def body_axes(positions: np.ndarray, roles: dict[str, int]) -> tuple[np.ndarray, np.ndarray]:
    """(up, right) unit vectors of a body from joint positions (J, 3) or (F, J, 3) (averaged
    over frames), before snapping. Raises ValueError when the roles do not define them."""
    pos = positions if positions.ndim == 3 else positions[None]
    hips = roles.get("Hips")
    top = _first(roles, ("Neck", "Head", "Chest"))
    if hips is None or top is None or hips == top:
        raise ValueError("the hips and the neck or head are needed to find up")
    up = normalize(np.mean(normalize(pos[:, top] - pos[:, hips]), axis=0))
    right = None
    for part in ("UpperLeg", "UpperArm"):
        left_j, right_j = roles.get("Left" + part), roles.get("Right" + part)
        if left_j is not None and right_j is not None:
            d = np.mean(normalize(pos[:, right_j] - pos[:, left_j]), axis=0)
            d = d - np.dot(d, up) * up
            if np.linalg.norm(d) > 1e-3:
                right = normalize(d)
                break
    if right is None:
        raise ValueError("a left/right pair of thighs or shoulders is needed to find facing")
    return up, right


def motion_up(pos: np.ndarray, rest: np.ndarray, roles: dict[str, int]) -> np.ndarray:
    """World up of a motion (F, J, 3) whose rest pose is ``rest`` (J, 3): the body's mean
    up over the frames, snapped to an axis; when that disagrees with the rest pose's up,
    the one along which the body's lowest point stays the more level (a floor) wins, so a
    crawl or a lie-down is not stood up, and a file whose rest pose lies in another axis
    convention than its motion is still read right."""
    up_motion = snap(body_axes(pos, roles)[0])
    up_rest = snap(body_axes(rest, roles)[0])
    if np.allclose(up_motion, up_rest) or len(pos) < 2:
        return up_motion

    def unevenness(up):
        low = (pos @ up).min(axis=1)
        return float(np.std(low))

    return up_rest if unevenness(up_rest) < 0.5 * unevenness(up_motion) else up_motion


def world_frame(up: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(3, 3) columns (right, up, forward), up and right snapped to axes when close."""
    up = snap(up)
    right = normalize(right - np.dot(right, up) * up)
    return frame_from_axes(snap(right), up)


def source_to_target(frame_s: np.ndarray, frame_t: np.ndarray) -> np.ndarray:
    """Rotation A taking source world directions to target world directions, mapping the
    source body frame onto the target one."""
    return frame_t @ frame_s.T
