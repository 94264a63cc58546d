"""Mesh file → skeleton → skin weights → (retargeted motion) → GLB: the steps that the
``armature rig`` command and the HTTP service share.

Typical use::

    from armature.rig import rig_file
    rig = rig_file("body.obj", motion="walk.bvh")      # builds the skeleton when none given
    rig.write_glb("body.glb")                           # or rig.glb_bytes()

Everything stays in the mesh's own coordinates and units (CONVENTIONS.md).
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
    None. report: JSON-ready facts (counts, proxy use, retarget report, timings).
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

    def glb_bytes(self) -> bytes:
        from armature.rig.gltf import build_glb

        return build_glb(self.vertices, self.faces, self.skeleton, self.indices, self.weights,
                         uvs=self.uvs, texture=self.texture, colors=self.colors,
                         motion=self.motion)

    def write_glb(self, path: str | os.PathLike) -> None:
        from armature.fileio import atomic_output

        data = self.glb_bytes()
        with atomic_output(path, "wb") as f:
            f.write(data)


def load_motion(path: str | os.PathLike):
    """A Motion from a BVH file, an FBX take, or from any recording :mod:`armature.motion` reads
    (Kinect CSV/TXT/JSON, …). Returns ``(motion, report)``."""
    p = Path(path)
    if p.suffix.lower() == ".bvh":
        from armature.bvh import read_bvh

        return read_bvh(p), {"source": str(p), "format": "bvh"}
    if p.suffix.lower() == ".fbx":
        from armature.fbx import read_fbx_motion

        return read_fbx_motion(p)
    from armature.motion import convert_file

    return convert_file(p)


def fit_motion(skeleton, motion, *, in_place: bool = False, feet: str | None = None):
    """``motion`` on ``skeleton``: as is when it already has the skeleton's joints and
    offsets (and no option asks for a change), else retargeted
    (:func:`armature.retarget.retarget`, with ``in_place`` and ``feet``). Returns
    (motion, report)."""
    same = (list(motion.skeleton.names) == list(skeleton.names)
            and motion.skeleton.offsets.shape == skeleton.offsets.shape
            and np.allclose(motion.skeleton.offsets, skeleton.offsets, atol=1e-6))
    if same and not in_place and feet in (None, "none"):
        return motion, {"retargeted": False}
    from armature.retarget import retarget

    out, report = retarget(skeleton, motion, in_place=in_place,
                           feet=None if feet in (None, "none") else feet)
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


def _gltf_visuals(path: Path, num_vertices: int):
    """(uvs, texture bytes, colors) of a .gltf/.glb in the vertex order of
    :func:`armature.mesh.load_mesh` (primitives of the scene's mesh instances, in turn).

    UVs and the base-colour image are kept when every primitive has TEXCOORD_0 and they
    all use one image; otherwise per-vertex colours come from each primitive's material
    ``baseColorFactor`` when those differ. Returns (None, None, None) when the file does not
    line up with the loaded vertices (any doubt: geometry only).
    """
    import base64

    from armature.mesh import gltf as G  # the mesh reader's own traversal, same order

    try:
        data = path.read_bytes()
        doc, bin_chunk = G._split_container(str(path), data)
        buffers = G._load_buffers(str(path), doc, bin_chunk)
        reader = G._AccessorReader(str(path), doc, buffers)
        meshes = doc.get("meshes", []) or []
        prims = [p for mi, _, _, _ in G._mesh_instances(str(path), doc, {})
                 for p in G._primitives(str(path), meshes, mi)]
        counts = [reader.count(p["attributes"]["POSITION"]) for p in prims]
        if sum(counts) != num_vertices or not prims:
            return None, None, None
        materials = doc.get("materials", []) or []

        def pbr(p):
            m = p.get("material")
            return (materials[m].get("pbrMetallicRoughness", {}) or {}) if m is not None else {}

        images = set()
        for p in prims:
            tex = pbr(p).get("baseColorTexture")
            images.add(None if tex is None else doc["textures"][tex["index"]].get("source"))
        if all("TEXCOORD_0" in p["attributes"] for p in prims) and len(images) == 1 \
                and None not in images:
            uv = np.concatenate([reader.read(p["attributes"]["TEXCOORD_0"]).astype(np.float64)
                                 for p in prims])
            img = doc["images"][images.pop()]
            if "bufferView" in img:
                bv = doc["bufferViews"][img["bufferView"]]
                raw = buffers[bv.get("buffer", 0)]
                blob = bytes(raw[bv.get("byteOffset", 0): bv.get("byteOffset", 0) + bv["byteLength"]])
            elif str(img.get("uri", "")).startswith("data:"):
                blob = base64.b64decode(img["uri"].split(",", 1)[1])
            else:
                return None, None, None
            # glTF UVs have a top-left origin; RiggedMesh keeps OBJ's bottom-left one.
            return np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]), blob, None
        factors = [tuple(pbr(p).get("baseColorFactor", (1.0, 1.0, 1.0, 1.0))) for p in prims]
        if len(set(factors)) > 1:
            return None, None, np.repeat(np.array(factors, dtype=np.float64)[:, :3], counts, axis=0)
    except Exception:  # noqa: BLE001 - optional extras; the geometry was read already
        return None, None, None
    return None, None, None


def rig_arrays(vertices, faces, skeleton, *, motion=None, proxy=None, uvs=None, texture=None,
               colors=None, in_place: bool = False, feet: str | None = None):
    """Skin weights for (vertices, faces) on ``skeleton`` and, with ``motion``, the motion
    fitted to the skeleton (:func:`fit_motion`). Returns a :class:`RiggedMesh`."""
    import time

    from armature.rig.weights import skin_weights

    t0 = time.perf_counter()
    idx, w = skin_weights(vertices, faces, skeleton, proxy=proxy)
    report = {"vertices": int(len(vertices)), "faces": int(len(faces)),
              "joints": int(skeleton.num_joints), "weights_s": round(time.perf_counter() - t0, 4)}
    if motion is not None:
        motion, mreport = fit_motion(skeleton, motion, in_place=in_place, feet=feet)
        report["motion"] = {"frames": int(motion.num_frames), "fps": float(motion.fps), **mreport}
    return RiggedMesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64),
                      skeleton, idx, w, uvs=uvs, texture=texture, colors=colors, motion=motion,
                      report=report)


def rig_file(mesh_path, *, skeleton=None, motion=None, part=None, up="auto", forward="auto",
             in_place: bool = False, feet: str | None = None):
    """Rig the mesh file at ``mesh_path``.

    skeleton: a Skeleton in the mesh's space, a path to such a BVH, or None to build one
        (:func:`armature.skeleton.build_skeleton`; its report is kept).
    motion: a Motion, a path (BVH or a recording), or None.
    part: one named part of the file (as for ``armature skeleton --part``).
    in_place, feet: retargeting options (no horizontal root travel; "lock" pins the feet).
    """
    from armature.mesh import load_mesh

    path = Path(mesh_path)
    mesh = load_mesh(path, part=part)
    report: dict = {"mesh": str(path)}
    if skeleton is None:
        from armature.skeleton import build_skeleton

        res = build_skeleton(path, up=up, forward=forward, part=part)
        skeleton = res.skeleton
        report["skeleton"] = res.report
    elif isinstance(skeleton, (str, os.PathLike)):
        from armature.bvh import read_bvh

        skeleton = read_bvh(skeleton).skeleton
    if isinstance(motion, (str, os.PathLike)):
        motion, report["motion_source"] = load_motion(motion)

    vertices, faces, uvs, texture, colors = mesh.vertices, mesh.faces, None, None, None
    if part is None and path.suffix.lower() in (".glb", ".gltf"):
        uvs, texture, colors = _gltf_visuals(path, len(mesh.vertices))
    textured = _textured_load(path, mesh.vertices) if part is None else None
    if textured is not None:
        vertices, faces, uvs, texture = textured
        if texture is not None and not hasattr(texture, "save"):
            texture = None
    if len(vertices) == 0:
        raise InputFormatError(f"{path}: the mesh has no vertices")
    try:
        rig = rig_arrays(vertices, faces, skeleton, motion=motion, uvs=uvs, texture=texture,
                         colors=colors, in_place=in_place, feet=feet)
    except ArmatureError as e:
        raise type(e)(f"{path}: {e}") from None
    rig.report = {**report, **rig.report, "uvs": uvs is not None, "texture": texture is not None,
                  "colors": colors is not None}
    return rig
