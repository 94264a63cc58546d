"""Placing a converted take for use: root above the origin, feet on the floor, facing +Z.

A Kinect take lives in the sensor's camera space (the body two or three metres in front of
the lens, the floor a metre below it, facing the sensor, i.e. -Z). By default the motion is
moved by one rigid transform, a turn about the vertical (Y) axis and a translation, so
that at frame 0 the root stands above the origin, the floor is at y = 0 and the body
faces +Z (the rest pose's facing). The whole trajectory moves with it, so walking and
turning are kept relative to that start. ``origin="keep"`` leaves the sensor's placement.
"""

from __future__ import annotations

import numpy as np

from armature.bvh.fk import quat_multiply

ORIGINS = ("floor", "keep")
#: Seconds at the start of the take whose lowest joints give the floor (the median of
#: each frame's lowest joint: robust to a foot glitching through the ground, and taken at
#: the start because a tilted sensor's floor is not level over a walk).
FLOOR_WINDOW_S = 0.5


def facing_yaw(root_rotation: np.ndarray) -> float:
    """Heading (radians about +Y, from +Z toward +X) of a root whose rest pose faces +Z and
    has its left along +X; ``root_rotation`` is one (x, y, z, w) quaternion.

    The facing is the rotated +Z projected on the floor, or (when the body lies face up or
    down) the horizontal direction across the rotated left (+X) axis.
    """
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(root_rotation).as_matrix()
    fwd = R[:, 2]
    across = np.cross(R[:, 0], [0.0, 1.0, 0.0])  # left × up = forward
    f = fwd if np.hypot(fwd[0], fwd[2]) >= np.hypot(across[0], across[2]) else across
    return float(np.arctan2(f[0], f[2]))


def floor_height(track: np.ndarray, fps: float) -> float:
    """Floor height (metres) at the start of a take, from joint positions (F, J, 3), Y up:
    the median over the first :data:`FLOOR_WINDOW_S` seconds of each frame's lowest joint
    (the feet when tracked, the lowest joint otherwise)."""
    n = max(1, int(round(FLOOR_WINDOW_S * fps)))
    low = np.nanmin(track[:n, :, 1], axis=1)
    low = low[np.isfinite(low)]
    return float(np.median(low)) if len(low) else 0.0


def place_on_floor(root_rot: np.ndarray, root_pos: np.ndarray, track: np.ndarray, fps: float
                   ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Turn and move a take so frame 0's root is above the origin and faces +Z.

    root_rot: (F, 4) root rotations (x, y, z, w), global; root_pos: (F, 3) root positions,
    metres; track: (F, J, 3) joint positions (for the floor), sampled at ``fps``. Returns the new
    (root_rot, root_pos) and a report ``{"origin": "floor", "turn_deg", "offset_m"}``:
    new = Ry(turn) · old + offset, so the sensor's placement can be restored.
    """
    place = FloorPlacement(root_rot, root_pos, track, fps)
    new_rot, new_pos = place.apply(root_rot, root_pos)
    return new_rot, new_pos, place.report


class FloorPlacement:
    """The rigid transform of :func:`place_on_floor`, from the start of a take (its first
    frames suffice: frame 0 and :data:`FLOOR_WINDOW_S` seconds), applied by :meth:`apply`
    to the whole take or to one block of its frames after another (frame by frame: the
    same values)."""

    def __init__(self, root_rot: np.ndarray, root_pos: np.ndarray, track: np.ndarray,
                 fps: float):
        yaw = facing_yaw(root_rot[0])
        half = -0.5 * yaw  # a turn by -yaw brings the facing onto +Z
        self.qy = np.array([0.0, np.sin(half), 0.0, np.cos(half)])
        c, s = np.cos(-yaw), np.sin(-yaw)
        self.Ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        turned = root_pos @ self.Ry.T
        self.offset = np.array([-turned[0, 0], -floor_height(track, fps), -turned[0, 2]])
        self.report = {"origin": "floor", "turn_deg": float(np.degrees(-yaw)),
                       "offset_m": [float(v) for v in self.offset]}

    def apply(self, root_rot: np.ndarray, root_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(root rotations, root positions) of frames of the take, placed."""
        new_rot = quat_multiply(np.broadcast_to(self.qy, root_rot.shape), root_rot)
        return new_rot, root_pos @ self.Ry.T + self.offset
