"""A mesh's appearance, kept apart from its geometry: per-vertex texture coordinates and
per-face materials (base colour factor and base-colour image), so a rigged export keeps
one textured primitive per input material instead of flattening them to vertex colours.

The geometry readers (:mod:`armature.mesh.io`, :mod:`armature.mesh.gltf`) do not change:
:func:`gltf_surface` reads a glTF file's materials in the same primitive order as
:func:`armature.mesh.load_mesh` lays out its vertices and faces, and gives up (None) when
anything does not line up.

Conventions: ``uvs`` (V, 2) with the origin at the bottom-left (OBJ / trimesh; glTF's
top-left V is flipped on reading and on writing); colours linear RGBA in [0, 1].
"""

from __future__ import annotations

import base64
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Material:
    """One surface material: ``base_color`` RGBA factor, ``image`` PNG/JPEG bytes of the
    base-colour texture (or None), ``alpha_mode`` ("OPAQUE", "MASK", "BLEND") with
    ``alpha_cutoff`` for MASK, ``double_sided``."""

    name: str = ""
    base_color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    image: bytes | None = None
    alpha_mode: str = "OPAQUE"
    alpha_cutoff: float | None = None
    double_sided: bool = True


@dataclass(frozen=True)
class Surface:
    """uvs (V, 2) or None; materials; face_material (F,) int64 index into ``materials``."""

    uvs: np.ndarray | None
    materials: list[Material] = field(default_factory=list)
    face_material: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def textured(self) -> int:
        """How many materials carry a base-colour image."""
        return sum(m.image is not None for m in self.materials)


def _face_count(reader, prim) -> int:
    idx = prim.get("indices")
    n = reader.count(idx) if idx is not None else reader.count(prim["attributes"]["POSITION"])
    mode = prim.get("mode", 4)
    return n // 3 if mode == 4 else max(n - 2, 0)


def _image_bytes(doc, buffers, image_index) -> bytes | None:
    images = doc.get("images", []) or []
    if not isinstance(image_index, int) or not 0 <= image_index < len(images):
        return None
    img = images[image_index]
    if "bufferView" in img:
        bv = doc["bufferViews"][img["bufferView"]]
        raw = buffers[bv.get("buffer", 0)]
        off = bv.get("byteOffset", 0)
        data = bytes(raw[off: off + bv["byteLength"]])
    elif str(img.get("uri", "")).startswith("data:"):
        data = base64.b64decode(img["uri"].split(",", 1)[1])
    else:
        return None  # external files are never read (as for buffers)
    if data[:8] == b"\x89PNG\r\n\x1a\n" or data[:3] == b"\xff\xd8\xff":
        return data
    return None  # WebP/KTX2 need extensions our writer does not declare


def gltf_surface(path, num_vertices: int, num_faces: int) -> Surface | None:
    """The materials and UVs of a .gltf / .glb in the vertex and face order of
    :func:`armature.mesh.load_mesh` (the primitives of the scene's mesh instances, in
    turn); None when the counts do not line up or the file has nothing but the default
    material."""
    from armature.mesh import gltf as G  # the geometry reader's own traversal, same order

    data = open(path, "rb").read()
    doc, bin_chunk = G._split_container(str(path), data)
    buffers = G._load_buffers(str(path), doc, bin_chunk)
    reader = G._AccessorReader(str(path), doc, buffers)
    meshes = doc.get("meshes", []) or []
    prims = [p for mi, _, _, _ in G._mesh_instances(str(path), doc, {})
             for p in G._primitives(str(path), meshes, mi)]
    vcounts = [reader.count(p["attributes"]["POSITION"]) for p in prims]
    fcounts = [_face_count(reader, p) for p in prims]
    if not prims or sum(vcounts) != num_vertices or sum(fcounts) != num_faces:
        return None
    materials_in = doc.get("materials", []) or []
    textures = doc.get("textures", []) or []
    keys: dict[tuple, int] = {}
    materials: list[Material] = []
    face_material = np.zeros(num_faces, np.int64)
    uv_parts, any_uv, f0 = [], False, 0
    for p, nv, nf in zip(prims, vcounts, fcounts, strict=True):
        m = p.get("material")
        src = materials_in[m] if isinstance(m, int) and 0 <= m < len(materials_in) else {}
        pbr = src.get("pbrMetallicRoughness", {}) or {}
        image, tex_coord = None, 0
        info = pbr.get("baseColorTexture")
        if isinstance(info, dict) and isinstance(info.get("index"), int) \
                and 0 <= info["index"] < len(textures):
            tex_coord = int(info.get("texCoord", 0) or 0)
            image = _image_bytes(doc, buffers, textures[info["index"]].get("source"))
        attr = f"TEXCOORD_{tex_coord}"
        if image is not None and attr in p["attributes"]:
            uv = reader.read(p["attributes"][attr], nv).astype(np.float64)[:, :2]
            uv_parts.append(np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]))  # glTF top-left
            any_uv = True
        else:
            image = None
            uv_parts.append(np.zeros((nv, 2)))
        color = tuple(float(c) for c in (pbr.get("baseColorFactor") or (1.0, 1.0, 1.0, 1.0)))
        mat = Material(name=str(src.get("name") or ""), base_color=color, image=image,
                       alpha_mode=str(src.get("alphaMode", "OPAQUE")),
                       alpha_cutoff=src.get("alphaCutoff", 0.5) if src.get("alphaMode") == "MASK"
                       else None)  # double-sided always: open game meshes show their backs
        key = (mat.name, mat.base_color, mat.alpha_mode, mat.alpha_cutoff,
               None if image is None else hash(image))
        if key not in keys:
            keys[key] = len(materials)
            materials.append(mat)
        face_material[f0: f0 + nf] = keys[key]
        f0 += nf
    if not any_uv and len(materials) == 1 and materials[0].base_color == (1.0, 1.0, 1.0, 1.0):
        return None
    uvs = np.concatenate(uv_parts) if any_uv else None
    return Surface(uvs=uvs, materials=materials, face_material=face_material)
