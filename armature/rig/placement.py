"""Where a rigged character goes in a glTF file: Y-up, metres, feet on the ground, hips
above the origin, facing +Z (the glTF 2.0 spec's frame, which Blender, Unity, Unreal and
three.js all import as "upright, front view").

The skeleton and the mesh of :mod:`armature.rig` live in the mesh's own axes and units
(CONVENTIONS.md); :func:`gltf_placement` finds the similarity transform
``x' = scale · R · x + translation`` that takes them to the glTF frame, and
:func:`place` applies it to the mesh, the skeleton and a motion, so the file's rest pose
is still its bind pose and the animation plays the same motion:

- R (a proper rotation) maps the character's up to +Y and its facing to +Z. Up/forward
  come from the caller (the axes the skeleton builder detected, or ``--up``/``--forward``),
  else from the skeleton's own joints (hips → neck, left → right thigh).
- scale: ``height`` (metres) / the mesh's extent along up when a height is asked for;
  otherwise the unit among m, dm, cm, mm and inch that makes the character's extent
  closest to a typical adult's 1.7 m (on a log scale), reported with its scale factor
  (times the file's own scale, when a skinned glTF's scene scales its stored vertices).
- translation: the lowest vertex on y = 0 and the rest pose's root joint at x = z = 0.

Joint rotations transform by conjugation (``q' = R q R⁻¹``), joint offsets by ``scale · R``,
root positions by the whole map.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from armature.errors import ArmatureError

#: Units a character file may have been authored in → metres per unit.
UNITS = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
#: The height the unit inference aims at (metres): a typical adult.
TYPICAL_HEIGHT_M = 1.7
#: Heights a character may be asked to have (metres).
MIN_HEIGHT_M, MAX_HEIGHT_M = 0.05, 100.0
#: A file's own scale (FBX units and bind matrices, a glTF scene's scaled node) is kept when
#: it gives a character between these heights (metres); the unit inference can only scale
#: down, so a file claiming centimetres for a 1-unit figure would make it 1 cm tall.
FILE_SCALE_PLAUSIBLE = (0.2, 5.0)

#: glTF's body frame as columns (right, up, forward): a Y-up character facing +Z has its
#: left at +X, so its right at -X.
GLTF_FRAME = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).T


@dataclass
class Placement:
    """``x_gltf = scale · rotation @ x_mesh + translation``; ``report`` says what was chosen
    (JSON-ready: up, forward, unit, scale, height_m, source)."""

    rotation: np.ndarray
    scale: float
    translation: np.ndarray
    report: dict = field(default_factory=dict)

    def points(self, x: np.ndarray) -> np.ndarray:
        return self.scale * (np.asarray(x, dtype=np.float64) @ self.rotation.T) + self.translation

    def vectors(self, x: np.ndarray) -> np.ndarray:
        return self.scale * (np.asarray(x, dtype=np.float64) @ self.rotation.T)


def infer_unit(extent: float) -> tuple[str, float]:
    """(unit, metres per unit) that makes ``extent`` closest to a typical adult's height."""
    if not extent > 0 or not np.isfinite(extent):
        raise ArmatureError("the character has no height along its up axis")
    unit = min(UNITS, key=lambda u: abs(np.log(extent * UNITS[u] / TYPICAL_HEIGHT_M)))
    return unit, UNITS[unit]


def _unit_vector(v, what: str) -> np.ndarray | None:
    if v is None:
        return None
    if isinstance(v, str):
        from armature.skeleton.recognize import parse_axis

        try:
            return parse_axis(v)
        except ValueError as e:
            raise ArmatureError(f"{what}: {e}") from None
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if not n > 1e-9 or not np.isfinite(n):
        raise ArmatureError(f"{what} must be a non-zero 3-vector, got {v!r}")
    return a / n


def skeleton_axes(skeleton) -> tuple[np.ndarray, np.ndarray]:
    """(up, forward) of a humanoid skeleton's rest pose, found from its joints (snapped to a
    coordinate axis within 25°; see :mod:`armature.retarget.axes`)."""
    from armature.retarget.axes import body_axes, world_frame
    from armature.retarget.names import joint_roles
    from armature.rig.weights import rest_joint_positions

    roles = joint_roles(list(skeleton.names), np.asarray(skeleton.parents))
    try:
        up, right = body_axes(rest_joint_positions(skeleton), roles)
    except ValueError as e:
        raise ArmatureError(f"cannot tell the skeleton's up and facing ({e}); give --up and "
                            "--forward") from None
    frame = world_frame(up, right)
    return frame[:, 1], frame[:, 2]


def _axis_text(v: np.ndarray) -> str:
    from armature.retarget.axes import axis_label

    return axis_label(v)


def gltf_placement(vertices, skeleton, *, up=None, forward=None, height: float | None = None,
                   up_source: str = "given", file_scale: float | None = None) -> Placement:
    """The transform from the mesh's space to glTF's (see the module docstring).

    vertices (V, 3): the mesh in the skeleton's space (its rest / bind pose).
    up, forward: the character's up and facing in mesh coordinates ("+z", a 3-vector, or
    None to find them from the skeleton). height: the character's height in metres along
    up (None: infer the unit). file_scale: the scale the input file itself applies to these
    vertices (a skinned glTF's scaled armature node: :mod:`armature.mesh.gltf_scale`); the
    unit is then inferred from the scaled size, and both factors multiply.
    """
    from armature.retarget.axes import snap
    from armature.retarget.rotations import frame_from_axes
    from armature.rig.weights import rest_joint_positions

    V = np.asarray(vertices, dtype=np.float64)
    up_v, fw_v = _unit_vector(up, "up"), _unit_vector(forward, "forward")
    source = up_source
    if up_v is None or fw_v is None:
        s_up, s_fw = skeleton_axes(skeleton)
        if up_v is None:
            up_v, source = s_up, "skeleton"
        if fw_v is None:
            fw_v = s_fw
    up_v = snap(up_v)
    fw_v = fw_v - np.dot(fw_v, up_v) * up_v
    if np.linalg.norm(fw_v) < 1e-6:
        raise ArmatureError("the forward axis cannot be parallel to the up axis")
    fw_v = snap(fw_v / np.linalg.norm(fw_v))
    right_v = np.cross(fw_v, up_v)  # forward = up × right  ⇔  right = forward × up
    frame = frame_from_axes(right_v, up_v)
    rotation = GLTF_FRAME @ frame.T

    extent = float(np.ptp(V @ up_v)) if len(V) else 0.0
    if height is not None:
        height = float(height)
        if not (MIN_HEIGHT_M <= height <= MAX_HEIGHT_M):
            raise ArmatureError(f"height must be between {MIN_HEIGHT_M} and {MAX_HEIGHT_M} "
                                f"metres, got {height:g}")
        if not extent > 0:
            raise ArmatureError("the character has no height along its up axis")
        scale, unit, scale_source = height / extent, None, "height"
    else:
        base = float(file_scale) if file_scale and np.isfinite(file_scale) else 1.0
        unit, scale = infer_unit(extent * base)
        scale *= base
        scale_source = "inferred" if base == 1.0 else "file+inferred"
        lo, hi = FILE_SCALE_PLAUSIBLE
        if base != 1.0 and not lo <= extent * scale <= hi:
            # a file that misstates its unit (a 1-unit figure in a "centimetre" file):
            # the size alone decides
            unit, scale = infer_unit(extent)
            scale_source = "inferred (the file's scale gave an implausible height)"
    placed = scale * (V @ rotation.T)
    root = int(np.flatnonzero(np.asarray(skeleton.parents) < 0)[0])
    root_pos = scale * (rotation @ rest_joint_positions(skeleton)[root])
    translation = np.array([-root_pos[0], -placed[:, 1].min(), -root_pos[2]])
    report = {
        "up": _axis_text(up_v), "forward": _axis_text(fw_v), "axes_source": source,
        "unit": unit, "scale": float(scale), "scale_source": scale_source,
        "file_scale": float(file_scale) if file_scale else None,
        "height_m": round(float(extent * scale), 6),
        "rotated": not np.allclose(rotation, np.eye(3)),
    }
    return Placement(rotation, float(scale), translation, report)


def _conjugate(rotation: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """R q R⁻¹ for (..., 4) quaternions (x, y, z, w)."""
    from scipy.spatial.transform import Rotation

    shape = quats.shape
    r = Rotation.from_matrix(rotation)
    q = (r * Rotation.from_quat(quats.reshape(-1, 4)) * r.inv()).as_quat()
    return q.reshape(shape)  # signs are made continuous by the GLB writer


def place_skeleton(skeleton, p: Placement):
    """The skeleton in glTF space: offsets by scale·R, roots also translated."""
    parents = np.asarray(skeleton.parents)
    offsets = p.vectors(skeleton.offsets)
    offsets[parents < 0] += p.translation
    end_sites = {j: p.vectors(e) for j, e in skeleton.end_sites.items()}
    return type(skeleton)(list(skeleton.names), parents.copy(), offsets, list(skeleton.channels),
                          end_sites)


def place_motion(motion, skeleton_placed, p: Placement, *, start_at_rest: bool = True):
    """``motion`` (on the unplaced skeleton) on ``skeleton_placed``. With ``start_at_rest``
    the root path is shifted horizontally so frame 0's root stands where the rest pose's
    does (above the origin): the animation starts where the character stands."""
    from armature.bvh.model import Motion

    parents = np.asarray(skeleton_placed.parents)
    rot = _conjugate(p.rotation, np.asarray(motion.rotations, dtype=np.float64))
    tr = p.vectors(motion.translations)
    roots = parents < 0
    tr[:, roots] += p.translation
    if start_at_rest and motion.num_frames:
        shift = skeleton_placed.offsets[roots] - tr[0, roots]
        shift[:, 1] = 0.0
        tr[:, roots] += shift
    return Motion(skeleton_placed, float(motion.frame_time), rot, tr)
