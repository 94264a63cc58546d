"""Transformed copies of a skeleton case (a mesh and its ground-truth joints), for
bench/skeleton_accuracy.py: the same character as other files and tools hand it over.

A case is ``(V, F, gt)``: vertices (N, 3), triangles (M, 3) and the parsed ``gt.json``
(``joints`` in the mesh's coordinates, ``height``, ``up`` such as ``"+z"``, optional
``forward``). Each variant returns a new case whose ground truth is transformed with the
mesh, so that the official scorer reads it unchanged:

- ``mirrored``: reflected through the first axis, faces reversed so the surface stays
  outward; any reflection swaps the character's sides, so Left and Right joints trade
  names (an artist's mirrored export, a character built for the other hand).
- ``up-swapped``: a +Y-up file turned to +Z-up (glTF +Z forward becomes Blender's -Y) and a
  +Z-up file to +Y-up: the same character from the other convention, right side up.
- ``turned:DEG``: turned DEG degrees about its own up axis (a scan, a posed export).
- ``scaled``: 37 times larger and moved three heights off the origin (centimetres, a
  scene placement).
- ``subdivided``: every triangle split in four at its edges' midpoints (the same
  surface, four times the triangles: a smoothed or re-exported copy).
- ``decimated``: quadric-decimated to half its triangles (a game LOD); None below
  DECIMATE_MIN_FACES, where half the triangles is no longer the same character.
"""

from __future__ import annotations

import copy

import numpy as np

#: Meshes with fewer triangles are not decimated (a 300-triangle body halved loses limbs).
DECIMATE_MIN_FACES = 3000
SCALE, SHIFT_HEIGHTS = 37.0, 3.0
VARIANTS = ("as-is", "mirrored", "up-swapped", "turned:10", "turned:25", "scaled",
            "subdivided", "decimated")


def swap_side(name: str) -> str:
    """LShoulder <-> RShoulder (the scorer's canonical names); others unchanged."""
    if len(name) > 1 and name[0] in "LR" and name[1].isupper():
        return ("R" if name[0] == "L" else "L") + name[1:]
    return name


def axis_vector(spec: str | None, default: str = "+y") -> np.ndarray:
    """The unit vector of an axis name such as ``"-z"`` (``default`` when None)."""
    spec = spec or default
    v = np.zeros(3)
    v["xyz".index(spec[-1])] = -1.0 if spec.startswith("-") else 1.0
    return v


def _rotation(axis: np.ndarray, deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.radians(deg) * axis).as_matrix()


def _affine(V, F, gt, M: np.ndarray, t: np.ndarray | None = None, *, swap: bool = False,
            up: str | None = None, forward: str | None = None):
    """(V, F, gt) under x -> M x + t (M a 3x3 linear map); joints renamed when ``swap``."""
    t = np.zeros(3) if t is None else np.asarray(t, float)
    V2 = np.asarray(V, float) @ M.T + t
    F2 = np.asarray(F)[:, ::-1].copy() if np.linalg.det(M) < 0 else np.asarray(F).copy()
    g = copy.deepcopy(gt)
    joints = {}
    for k, v in gt["joints"].items():
        # a joint (3,) or a list of points (n, 3), as gt.json's "_all"
        joints[swap_side(k) if swap else k] = (np.asarray(v, float) @ M.T + t).tolist()
    g["joints"] = joints
    g["height"] = float(gt["height"]) * float(abs(np.linalg.det(M)) ** (1 / 3))
    if up is not None:
        g["up"] = up
    if forward is not None:
        g["forward"] = forward
    if swap and "missing" in g:
        g["missing"] = [swap_side(k) for k in g["missing"]]
    return V2, F2, g


def _name(v: np.ndarray) -> str:
    i = int(np.argmax(np.abs(v)))
    return ("+" if v[i] > 0 else "-") + "xyz"[i]


def make_variant(name: str, V, F, gt):
    """The case transformed by variant ``name`` (see the module docstring), or None when
    the variant does not apply to it (``decimated`` on a small mesh)."""
    V = np.asarray(V, float)
    F = np.asarray(F, dtype=np.int64)
    up = axis_vector(gt.get("up"), "+y")
    if name == "as-is":
        return V, F, gt
    if name == "mirrored":
        M = np.diag([-1.0, 1.0, 1.0])
        fw = gt.get("forward")
        return _affine(V, F, gt, M, swap=True,
                       forward=None if fw is None else _name(M @ axis_vector(fw, "+z")))
    if name == "up-swapped":
        # +90 degrees about x takes +y to +z (and +z forward to -y); its inverse the reverse
        M = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
        M = M if abs(up[1]) > 0.5 else M.T
        fw = gt.get("forward")
        return _affine(V, F, gt, M, up=_name(M @ up),
                       forward=None if fw is None else _name(M @ axis_vector(fw, "+z")))
    if name.startswith("turned:"):
        V2, F2, g = _affine(V, F, gt, _rotation(up, float(name.split(":", 1)[1])))
        g.pop("forward", None)  # off the axes: no axis names it
        return V2, F2, g
    if name == "scaled":
        shift = SHIFT_HEIGHTS * SCALE * float(gt["height"]) * np.ones(3) / np.sqrt(3.0)
        return _affine(V, F, gt, SCALE * np.eye(3), shift)
    if name == "subdivided":
        import trimesh

        V2, F2 = trimesh.remesh.subdivide(V, F)
        return np.asarray(V2), np.asarray(F2), gt
    if name == "decimated":
        if len(F) < DECIMATE_MIN_FACES:
            return None
        import fast_simplification

        V2, F2 = fast_simplification.simplify(V.astype(np.float32), F.astype(np.int32),
                                              target_reduction=0.5)
        return np.asarray(V2, float), np.asarray(F2, dtype=np.int64), gt
    raise ValueError(f"unknown variant {name!r} (known: {', '.join(VARIANTS)})")
