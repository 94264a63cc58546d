"""Mesh file → skeleton → skin weights → (retargeted motion) → GLB: the steps that the
``armature rig`` command and the HTTP service share.

Typical use::

    from armature.rig import rig_file
    rig = rig_file("body.obj", motion="walk.bvh")      # builds the skeleton when none given
    rig.write_glb("body.glb")                           # or rig.glb_bytes()

The rig (mesh, skeleton, weights, motion) stays in the mesh's own coordinates and units
(CONVENTIONS.md); the GLB it writes is in glTF's frame — Y-up, metres, feet on the ground,
hips above the origin (:mod:`armature.rig.placement`; ``report["gltf"]`` says how).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armature.errors import ArmatureError, InputFormatError

# Formats whose vertex positions trimesh reads in the same space as armature.mesh does
# (no scene-graph transform), so UVs and textures can be taken from trimesh's load.
_TEXTURED_EXTS = {".obj", ".ply", ".off", ".stl"}


@dataclass
class RiggedMesh:
    """A mesh bound to a skeleton, ready for :func:`armature.rig.export_glb`.

    vertices (V, 3), faces (F, 3): the mesh in the skeleton's space and units.
    indices, weights (V, 4): skin influences. uvs (V, 2) or None (origin bottom-left);
    texture: PNG/JPEG bytes or a PIL image, or None. motion: a Motion on ``skeleton`` or
    None. report: JSON-ready facts (counts, how the weights were made, retarget report, timings).
    """

    vertices: np.ndarray
    faces: np.ndarray
    skeleton: object
    indices: np.ndarray
    weights: np.ndarray
    uvs: np.ndarray | None = None
    texture: object = None
    colors: np.ndarray | None = None
    motion: object = None
    report: dict = field(default_factory=dict)
    surface: object = None  # armature.mesh.materials.Surface: per-face materials (+ UVs)
    name: str = "armature"
    clip: str | None = None
    up: object = None
    forward: object = None
    height: float | None = None
    axes_source: str = "given"
    file_scale: float | None = None

    def placement(self):
        """The :class:`armature.rig.placement.Placement` into glTF's frame (Y-up, metres,
        on the ground): ``up``/``forward`` (mesh coordinates; None: from the skeleton's
        joints), ``height`` (metres; None: the unit is inferred)."""
        from armature.rig.placement import gltf_placement

        return gltf_placement(self.vertices, self.skeleton, up=self.up, forward=self.forward,
                              height=self.height, up_source=self.axes_source,
                              file_scale=self.file_scale)

    def glb_bytes(self) -> bytes:
        """The GLB in glTF's frame; what was chosen goes to ``report["gltf"]``."""
        from armature.rig.gltf import build_glb

        placement = self.placement()
        self.report["gltf"] = placement.report
        return build_glb(self.vertices, self.faces, self.skeleton, self.indices, self.weights,
                         uvs=self.uvs, texture=self.texture, colors=self.colors,
                         motion=self.motion, name=self.name, clip=self.clip,
                         placement=placement, surface=self.surface,
                         skin_report=self.report.get("weights"))

    def write_glb(self, path: str | os.PathLike) -> None:
        from armature.fileio import atomic_output

        data = self.glb_bytes()
        with atomic_output(path, "wb") as f:
            f.write(data)


def load_motion(path: str | os.PathLike):
    """A Motion from a BVH file, an FBX take, any recording :mod:`armature.motion` reads
    (Kinect CSV/TXT/JSON, …), or ``clip:NAME`` of the built-in library
    (:mod:`armature.clips`). Returns ``(motion, report)``."""
    from armature.clips import find_clip, is_clip_ref, load_clip

    if is_clip_ref(str(path)):
        clip = find_clip(str(path))
        return load_clip(str(path)), {"source": f"clip:{clip.name}", "format": "bvh",
                                      "clip": clip.info()}
    p = Path(path)
    if p.suffix.lower() == ".bvh":
        from armature.bvh import read_bvh

        return read_bvh(p), {"source": str(p), "format": "bvh"}
    if p.suffix.lower() == ".fbx":
        from armature.fbx import read_fbx_motion

        return read_fbx_motion(p)
    from armature.motion import convert_file

    return convert_file(p)


def fit_motion(skeleton, motion, *, in_place: bool = False, feet: str | None = None,
               mapping: dict | None = None, fps: float | None = None):
    """``motion`` on ``skeleton``: as is when it already has the skeleton's joints and
    offsets (and no option asks for a change), else retargeted
    (:func:`armature.retarget.retarget`, with ``in_place``, ``feet``, ``mapping`` — joint
    pairs overriding the automatic ones — and ``fps``, the output frame rate). Returns
    (motion, report)."""
    same = (list(motion.skeleton.names) == list(skeleton.names)
            and motion.skeleton.offsets.shape == skeleton.offsets.shape
            and np.allclose(motion.skeleton.offsets, skeleton.offsets, atol=1e-6))
    if same and not in_place and feet in (None, "none") and not mapping and (
            fps is None or abs(float(fps) - motion.fps) < 1e-9):
        return motion, {"retargeted": False}
    from armature.retarget import retarget

    out, report = retarget(skeleton, motion, in_place=in_place,
                           feet=None if feet in (None, "none") else feet, mapping=mapping,
                           fps=fps)
    return out, {"retargeted": True, **report}


def _textured_load(path: Path, vertices: np.ndarray):
    """(vertices, faces, uvs, texture) from trimesh when the file carries UVs and trimesh's
    geometry lies in the same space as ``vertices`` (same bounding box); else None."""
    if path.suffix.lower() not in _TEXTURED_EXTS:
        return None
    try:
        import trimesh

        tm = trimesh.load(path, force="mesh", process=False)
    except Exception:  # noqa: BLE001 - an optional extra; the geometry path already succeeded
        return None
    uv = getattr(tm.visual, "uv", None)
    if uv is None or len(uv) != len(tm.vertices) or len(tm.faces) == 0:
        return None
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    tol = 1e-6 * float(np.linalg.norm(hi - lo) or 1.0)
    if not (np.allclose(tm.vertices.min(axis=0), lo, atol=tol)
            and np.allclose(tm.vertices.max(axis=0), hi, atol=tol)):
        return None
    mat = getattr(tm.visual, "material", None)
    image = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
    # trimesh gives UV-mapped meshes without a material a flat 2x2 placeholder image: that
    # is no texture (the GLB then gets the default material).
    if image is not None and hasattr(image, "getextrema"):
        ext = image.getextrema()
        bands = ext if isinstance(ext[0], tuple) else (ext,)
        if all(lo == hi for lo, hi in bands):
            image = None
    return (np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces, dtype=np.int64),
            np.asarray(uv, dtype=np.float64), image)


def _gltf_surface(path: Path, mesh):
    """The glTF file's materials and UVs lined up with ``mesh`` (None on any doubt:
    geometry only, the default material)."""
    from armature.mesh.materials import gltf_surface

    try:
        return gltf_surface(path, len(mesh.vertices), len(mesh.faces))
    except Exception:  # noqa: BLE001 - optional extras; the geometry was read already
        return None


def rig_arrays(vertices, faces, skeleton, *, motion=None, uvs=None, texture=None,
               colors=None, in_place: bool = False, feet: str | None = None,
               mapping: dict | None = None, fps: float | None = None):
    """Skin weights for (vertices, faces) on ``skeleton`` and, with ``motion``, the motion
    fitted to the skeleton (:func:`fit_motion`). Returns a :class:`RiggedMesh`."""
    import time

    from armature.rig.weights import bind_skin

    mreport = None
    if motion is not None:  # first: a motion beyond the limits is refused before the weights
        motion, mreport = fit_motion(skeleton, motion, in_place=in_place, feet=feet,
                                     mapping=mapping, fps=fps)
    t0 = time.perf_counter()
    binding = bind_skin(vertices, faces, skeleton)
    idx, w = binding.indices, binding.weights
    report = {"vertices": int(len(vertices)), "faces": int(len(faces)),
              "joints": int(skeleton.num_joints), "weights_s": round(time.perf_counter() - t0, 4),
              "weights": binding.report}
    if motion is not None:
        report["motion"] = {"frames": int(motion.num_frames), "fps": float(motion.fps), **mreport}
    return RiggedMesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64),
                      skeleton, idx, w, uvs=uvs, texture=texture, colors=colors, motion=motion,
                      report=report)


def _axis_or_none(spec):
    return None if spec is None or str(spec).lower() == "auto" else spec


def safe_name(text: str, default: str = "armature") -> str:
    """A display name for glTF objects from a file name or clip id: its stem, printable,
    at most 64 characters."""
    stem = Path(str(text)).stem if text else ""
    stem = "".join(c if c.isprintable() and c not in '"\\' else "_" for c in stem).strip()
    return stem[:64] or default


def rig_file(mesh_path, *, skeleton=None, motion=None, part=None, up="auto", forward="auto",
             in_place: bool = False, feet: str | None = None, height: float | None = None,
             mapping: dict | None = None, fps: float | None = None,
             name: str | None = None, clip: str | None = None):
    """Rig the mesh file at ``mesh_path``.

    skeleton: a Skeleton in the mesh's space, a path to such a BVH, or None to build one
        (:func:`armature.skeleton.build_skeleton`; its report is kept).
    motion: a Motion, a path (BVH, a recording, or ``clip:NAME`` of the built-in library),
        or None.
    part: one named part of the file (as for ``armature skeleton --part``).
    up, forward: the mesh's up and facing axes ("auto", "+z", …, or a 3-vector): for
        building the skeleton and for turning the GLB upright; with "auto" and a built
        skeleton the detected axes are used, with a given skeleton its joints tell.
    in_place, feet, mapping, fps: retargeting options (no horizontal root travel; "lock"
        pins the feet; joint pairs overriding the automatic mapping; output frame rate).
    height: the character's height in the GLB, metres (None: the unit is inferred).
    name, clip: what the GLB's objects and animation are called (default: the mesh file's
        stem and the motion file's stem or clip name).
    """
    from armature.mesh import load_mesh

    path = Path(mesh_path)
    mesh = load_mesh(path, part=part)
    report: dict = {"mesh": str(path)}
    gl_up, gl_forward = _axis_or_none(up), _axis_or_none(forward)
    axes_source = "given"
    if skeleton is None:
        from armature.skeleton import build_skeleton

        res = build_skeleton(path, up=up, forward=forward, part=part)
        skeleton = res.skeleton
        report["skeleton"] = res.report
        if gl_up is None:
            axes_source = "detected"
        gl_up = gl_up or (res.report.get("up") or {}).get("vector")
        gl_forward = gl_forward or (res.report.get("forward") or {}).get("vector")
    elif isinstance(skeleton, (str, os.PathLike)):
        from armature.bvh import read_bvh

        skeleton = read_bvh(skeleton).skeleton
    if isinstance(motion, (str, os.PathLike)):
        if clip is None:
            clip = safe_name(str(motion).removeprefix("clip:"), "motion")
        motion, report["motion_source"] = load_motion(motion)

    vertices, faces, uvs, texture, colors = mesh.vertices, mesh.faces, None, None, None
    surface, file_scale = None, None
    if path.suffix.lower() in (".glb", ".gltf"):
        from armature.mesh.gltf_scale import scene_scale

        file_scale = scene_scale(path)  # the file was read already: no new failure here
        if part is None:
            surface = _gltf_surface(path, mesh)
    if mesh.frame is not None:
        # the file's own scale to metres (FBX: its unit and the bind/node matrices over
        # the stored vertices); the inference from the size then only corrects a file
        # that misstates it
        M = np.asarray(mesh.frame.to_metres_y_up, dtype=float)[:3, :3]
        file_scale = float(abs(np.linalg.det(M)) ** (1.0 / 3.0)) or None
        if gl_up is None:
            gl_up, axes_source = mesh.frame.up, "file"
        report["source_frame"] = mesh.frame.as_report()
    textured = _textured_load(path, mesh.vertices) if part is None else None
    if textured is not None:
        vertices, faces, uvs, texture = textured
        if texture is not None and not hasattr(texture, "save"):
            texture = None
    if len(vertices) == 0:
        raise InputFormatError(f"{path}: the mesh has no vertices")
    try:
        rig = rig_arrays(vertices, faces, skeleton, motion=motion, uvs=uvs, texture=texture,
                         colors=colors, in_place=in_place, feet=feet, mapping=mapping,
                         fps=fps)
    except ArmatureError as e:
        raise type(e)(f"{path}: {e}") from None
    rig.surface = surface
    rig.report = {**report, **rig.report,
                  "uvs": uvs is not None or (surface is not None and surface.uvs is not None),
                  "texture": texture is not None or (surface is not None and surface.textured > 0),
                  "colors": colors is not None,
                  "materials": len(surface.materials) if surface is not None else 1,
                  "textures": surface.textured if surface is not None else int(texture is not None)}
    rig.name = safe_name(name or path.name)
    rig.clip = clip
    rig.up, rig.forward, rig.height, rig.axes_source = gl_up, gl_forward, height, axes_source
    rig.file_scale = file_scale
    try:
        rig.report["gltf"] = rig.placement().report
    except ArmatureError as e:
        raise type(e)(f"{path}: {e}") from None
    return rig
