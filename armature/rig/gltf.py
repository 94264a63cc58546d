"""glTF 2.0 binary (GLB) export of a skinned, optionally animated mesh, with pygltflib
(trimesh cannot write skins or animations).

Layout of the file:
- node 0: the skinned mesh, a scene root with no transform (glTF ignores a skinned mesh
  node's transform; the validator warns when it is not a root);
- nodes 1..J: one node per skeleton joint, named like the joint, in the skeleton's
  depth-first order, with the joint's BVH OFFSET as translation and no rotation — the BVH
  rest pose, which is the bind pose (the skeleton lives in the mesh's space, so
  ``inverseBindMatrices[j] = T(-rest_position[j])``);
- with several BVH roots, one extra node "Armature" parents them (a skin needs a common
  root).
- The animation (optional) has one rotation channel per joint with rotation channels and
  one translation channel per joint with position channels (the root's path), LINEAR,
  keyed at ``frame * frame_time`` seconds. Quaternions are (x, y, z, w) as in BVH Motion,
  made sign-continuous so that interpolation takes the short way.

The writer takes the coordinates it is given; with a ``placement``
(:mod:`armature.rig.placement`) it first moves mesh, skeleton and motion into glTF's frame
(Y-up, metres, feet on the ground, hips above the origin), which is what
:class:`armature.rig.RiggedMesh` always does. Names: the scene, the mesh node and the mesh
are called after the input (``name``), the skin ``<name>_skeleton``, the animation after
the clip. UVs are taken in the OBJ / trimesh convention (origin bottom-left) and flipped to
glTF's top-left origin.
"""

from __future__ import annotations

import io
import os

import numpy as np

from armature.errors import ArmatureError

ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963
FLOAT = 5126
UNSIGNED_BYTE = 5121
UNSIGNED_SHORT = 5123
UNSIGNED_INT = 5125


class _Bin:
    """Accumulates the binary chunk and the bufferViews / accessors that point into it."""

    def __init__(self, gltf):
        self.gltf = gltf
        self.chunks: list[bytes] = []
        self.size = 0

    def view(self, data: np.ndarray, target=None) -> int:
        import pygltflib as g

        raw = np.ascontiguousarray(data).tobytes()
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        self.gltf.bufferViews.append(
            g.BufferView(buffer=0, byteOffset=self.size, byteLength=len(raw), target=target)
        )
        self.chunks.append(raw)
        self.size += len(raw)
        return len(self.gltf.bufferViews) - 1

    def accessor(self, data: np.ndarray, type_: str, *, target=None, minmax=False,
                 normalized=None) -> int:
        import pygltflib as g

        ctype = {np.float32: FLOAT, np.uint8: UNSIGNED_BYTE, np.uint16: UNSIGNED_SHORT,
                 np.uint32: UNSIGNED_INT}[data.dtype.type]
        acc = g.Accessor(bufferView=self.view(data, target), componentType=ctype,
                         count=int(data.shape[0]), type=type_, normalized=normalized)
        if minmax:
            flat = data.reshape(data.shape[0], -1)
            acc.min = [float(x) for x in flat.min(axis=0)]
            acc.max = [float(x) for x in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def blob(self) -> bytes:
        data = b"".join(self.chunks)
        return data + b"\0" * ((-len(data)) % 4)


def _vertex_normals(vertices, faces):
    import trimesh

    n = trimesh.Trimesh(vertices, faces, process=False).vertex_normals
    return np.asarray(n, dtype=np.float64)


def _unit_rows(x, fallback):
    """Rows scaled to unit length in float32 (rows of ~zero length take ``fallback``)."""
    x = np.asarray(x, dtype=np.float64)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    x = np.where(n > 1e-12, x / np.where(n > 0, n, 1.0), np.asarray(fallback, dtype=np.float64))
    x32 = x.astype(np.float32)
    # Renormalize in float32 so the validator's unit-length check holds to float precision.
    return (x32 / np.linalg.norm(x32, axis=1, keepdims=True)).astype(np.float32)


def _weights_f32(weights):
    """float32 weights whose rows sum to 1 in float32 (the largest slot absorbs rounding)."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum(axis=1, keepdims=True)
    w32 = w.astype(np.float32)
    big = np.argmax(w32, axis=1)
    rows = np.arange(len(w32))
    others = w32.sum(axis=1, dtype=np.float32) - w32[rows, big]
    w32[rows, big] = np.float32(1.0) - others
    return w32


def continuous_quaternions(q):
    """(F, ..., 4) quaternions with signs flipped so consecutive frames have dot ≥ 0."""
    q = np.asarray(q, dtype=np.float64)
    if len(q) < 2:
        return q.copy()
    dots = np.einsum("f...k,f...k->f...", q[1:], q[:-1])
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    out = q.copy()
    out[1:] *= flips[..., None]
    return out


def _texture_image(texture):
    """(bytes, mime) of a base-colour texture given as PNG/JPEG bytes, a path or a PIL image."""
    if texture is None:
        return None
    if isinstance(texture, (str, os.PathLike)):
        with open(texture, "rb") as f:
            data = f.read()
    elif isinstance(texture, (bytes, bytearray, memoryview)):
        data = bytes(texture)
    elif hasattr(texture, "save"):  # a PIL image
        buf = io.BytesIO()
        texture.save(buf, format="PNG")
        data = buf.getvalue()
    else:
        raise ArmatureError(f"glTF export: unsupported texture type {type(texture).__name__}")
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return data, "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return data, "image/jpeg"
    raise ArmatureError("glTF export: the texture is neither PNG nor JPEG")


def _rest_positions(skeleton):
    from armature.rig.weights import rest_joint_positions

    return rest_joint_positions(skeleton)


def build_glb(vertices, faces, skeleton, indices, weights, *, normals=None, uvs=None,
              texture=None, colors=None, motion=None, name="armature", clip=None,
              placement=None, surface=None, skin_report=None):
    """The GLB file as bytes; see :func:`export_glb`. skin_report: how the weights were
    made (:class:`armature.rig.weights.SkinBinding`'s report), kept in the skin's
    ``extras.armature_weights``."""
    import pygltflib as g

    V = np.asarray(vertices, dtype=np.float64)
    if placement is not None:  # to glTF's frame: Y-up, metres, on the ground
        from armature.rig.placement import place_motion, place_skeleton

        placed = place_skeleton(skeleton, placement)
        if motion is not None and list(motion.skeleton.names) == list(skeleton.names):
            motion = place_motion(motion, placed, placement)
        skeleton, V = placed, placement.points(V)
        if normals is not None:
            normals = np.asarray(normals, dtype=np.float64) @ placement.rotation.T
    name = str(name or "armature")
    Fc = np.asarray(faces, dtype=np.int64)
    idx = np.asarray(indices, dtype=np.int64)
    w = np.asarray(weights, dtype=np.float64)
    J = skeleton.num_joints
    if V.ndim != 2 or V.shape[1] != 3 or not len(V):
        raise ArmatureError(f"glTF export: vertices must be (V, 3), got {V.shape}")
    if Fc.ndim != 2 or Fc.shape[1] != 3 or not len(Fc) or Fc.min() < 0 or Fc.max() >= len(V):
        raise ArmatureError("glTF export: faces must be (F, 3) indices into the vertices")
    if idx.shape != w.shape or idx.shape[0] != len(V) or idx.shape[1] > 4:
        raise ArmatureError(f"glTF export: indices/weights must be (V, ≤4), got {idx.shape}/{w.shape}")
    if idx.min() < 0 or idx.max() >= J:
        raise ArmatureError(f"glTF export: joint index {int(idx.max())} out of range for {J} joints")
    if np.any(w < 0) or np.any(w.sum(axis=1) <= 0):
        raise ArmatureError("glTF export: weights must be non-negative with a positive sum per vertex")
    if idx.shape[1] < 4:
        pad = 4 - idx.shape[1]
        idx = np.hstack([idx, np.zeros((len(V), pad), np.int64)])
        w = np.hstack([w, np.zeros((len(V), pad))])
    w32 = _weights_f32(w)
    idx = np.where(w32 > 0, idx, 0)

    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="armature"))
    gltf.scene = 0
    buf = _Bin(gltf)

    # -- mesh ---------------------------------------------------------------------------
    if normals is None:
        normals = _vertex_normals(V, Fc)
    arrays: dict[str, tuple[np.ndarray, str]] = {
        "POSITION": (V.astype(np.float32), "VEC3"),
        "NORMAL": (_unit_rows(normals, (0.0, 1.0, 0.0)), "VEC3")}
    if surface is not None:
        fm = np.asarray(surface.face_material, dtype=np.int64)
        if fm.shape != (len(Fc),) or not surface.materials or fm.min() < 0 \
                or fm.max() >= len(surface.materials):
            raise ArmatureError("glTF export: the surface's face materials do not match the faces")
        uvs = surface.uvs
    if uvs is not None:
        uv = np.asarray(uvs, dtype=np.float64)
        if uv.shape != (len(V), 2):
            raise ArmatureError(f"glTF export: uvs must be (V, 2), got {uv.shape}")
        arrays["TEXCOORD_0"] = (np.column_stack([uv[:, 0], 1.0 - uv[:, 1]]).astype(np.float32),
                                "VEC2")
    if colors is not None:
        col = np.asarray(colors, dtype=np.float64)
        if col.ndim != 2 or col.shape[0] != len(V) or col.shape[1] not in (3, 4):
            raise ArmatureError(f"glTF export: colors must be (V, 3) or (V, 4), got {col.shape}")
        arrays["COLOR_0"] = (np.clip(col, 0.0, 1.0).astype(np.float32),
                             "VEC3" if col.shape[1] == 3 else "VEC4")
    arrays["JOINTS_0"] = (idx.astype(np.uint8 if J <= 256 else np.uint16), "VEC4")
    arrays["WEIGHTS_0"] = (w32, "VEC4")

    if surface is None:  # one material: the texture, the vertex colours or a neutral grey
        from armature.mesh.materials import Material, Surface

        image = _texture_image(texture) if uvs is not None else None
        base = (1.0, 1.0, 1.0, 1.0) if image is not None or colors is not None \
            else (0.8, 0.78, 0.75, 1.0)
        surface = Surface(uvs, [Material(name=f"{name}_material", base_color=base,
                                         image=None if image is None else image[0])],
                          np.zeros(len(Fc), np.int64))
    # One primitive per material, each with the vertices its faces use (so every reader,
    # ours and trimesh included, reads each vertex once); they share the skin.
    image_index: dict[bytes, int] = {}
    primitives = []
    fm = np.asarray(surface.face_material, dtype=np.int64)
    for mi, mat in enumerate(surface.materials):
        faces_m = Fc[fm == mi]
        if not len(faces_m):
            continue
        if len(surface.materials) == 1:
            used, local = None, faces_m
        else:
            used, inverse = np.unique(faces_m.reshape(-1), return_inverse=True)
            local = inverse.reshape(-1, 3)
        attrs = g.Attributes()
        for key, (arr, type_) in arrays.items():
            sub = arr if used is None else arr[used]
            setattr(attrs, key, buf.accessor(np.ascontiguousarray(sub), type_,
                                             target=ARRAY_BUFFER, minmax=key == "POSITION"))
        pbr = g.PbrMetallicRoughness(metallicFactor=0.0, roughnessFactor=0.9,
                                     baseColorFactor=[float(c) for c in mat.base_color])
        if mat.image is not None and uvs is not None:
            if mat.image not in image_index:
                data, mime = _texture_image(mat.image)
                if not gltf.samplers:
                    gltf.samplers.append(g.Sampler(magFilter=9729, minFilter=9987, wrapS=10497,
                                                   wrapT=10497))
                gltf.images.append(g.Image(bufferView=buf.view(np.frombuffer(data, np.uint8)),
                                           mimeType=mime, name=f"{name}_texture_{len(gltf.images)}"))
                gltf.textures.append(g.Texture(source=len(gltf.images) - 1, sampler=0))
                image_index[mat.image] = len(gltf.textures) - 1
            pbr.baseColorTexture = g.TextureInfo(index=image_index[mat.image])
        gltf.materials.append(g.Material(
            name=mat.name or f"{name}_material_{mi}", pbrMetallicRoughness=pbr,
            doubleSided=mat.double_sided, alphaMode=mat.alpha_mode,
            alphaCutoff=mat.alpha_cutoff if mat.alpha_mode == "MASK" else None))
        count = len(V) if used is None else len(used)
        itype = np.uint16 if count < 65535 else np.uint32
        ind = buf.accessor(local.reshape(-1).astype(itype), "SCALAR", target=ELEMENT_ARRAY_BUFFER)
        primitives.append(g.Primitive(attributes=attrs, indices=ind,
                                      material=len(gltf.materials) - 1, mode=4))
    gltf.meshes.append(g.Mesh(name=name, primitives=primitives))

    # -- skeleton -----------------------------------------------------------------------
    rest = _rest_positions(skeleton)
    parents = np.asarray(skeleton.parents)
    roots = [int(r) for r in np.flatnonzero(parents < 0)]
    base = 1  # node index of joint 0
    gltf.nodes.append(g.Node(name=name, mesh=0, skin=0))
    for j in range(J):
        gltf.nodes.append(g.Node(
            name=skeleton.names[j],
            translation=[float(x) for x in skeleton.offsets[j]],
            children=[base + int(c) for c in np.flatnonzero(parents == j)] or None,
        ))
    joint_nodes = list(range(base, base + J))
    if len(roots) > 1:
        gltf.nodes.append(g.Node(name="Armature", children=[base + r for r in roots]))
        top = len(gltf.nodes) - 1
        joint_nodes.append(top)
        ibm_pos = np.vstack([rest, np.zeros((1, 3))])
    else:
        top = base + roots[0]
        ibm_pos = rest
    ibm = np.tile(np.eye(4), (len(joint_nodes), 1, 1))
    ibm[:, :3, 3] = -ibm_pos
    # glTF matrices are column-major: write each matrix transposed.
    ibm_acc = buf.accessor(ibm.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), "MAT4")
    gltf.skins.append(g.Skin(name=f"{name}_skeleton", joints=joint_nodes, inverseBindMatrices=ibm_acc,
                             skeleton=top,
                             extras={"armature_weights": skin_report} if skin_report else {}))
    gltf.scenes.append(g.Scene(name=name, nodes=[0, top]))
    if placement is not None:  # how the input was placed, for tools that read extras
        gltf.scenes[0].extras = {"armature_placement": placement.report}

    # -- animation ----------------------------------------------------------------------
    if motion is not None:
        if list(motion.skeleton.names) != list(skeleton.names):
            raise ArmatureError("glTF export: the motion's joints differ from the skeleton's "
                                "(retarget it onto this skeleton first)")
        F = motion.num_frames
        if F < 1 or not motion.frame_time > 0:
            raise ArmatureError("glTF export: the motion has no frames or no frame time")
        times = (np.arange(F) * float(motion.frame_time)).astype(np.float32)
        t_acc = buf.accessor(times, "SCALAR", minmax=True)
        q = continuous_quaternions(motion.rotations)
        norms = np.linalg.norm(q, axis=2, keepdims=True)
        if not np.all(np.isfinite(q)) or np.any(norms < 1e-6):
            raise ArmatureError("glTF export: the motion has invalid rotations")
        q32 = (q / norms).astype(np.float32)
        q32 /= np.linalg.norm(q32, axis=2, keepdims=True)
        anim = g.Animation(name=str(clip or getattr(motion, "name", None) or "motion"))
        for j in range(J):
            if skeleton.rotation_order(j) is None and not np.any(motion.rotations[:, j, 3] < 1 - 1e-9):
                continue
            out = buf.accessor(np.ascontiguousarray(q32[:, j]), "VEC4")
            anim.samplers.append(g.AnimationSampler(input=t_acc, output=out, interpolation="LINEAR"))
            anim.channels.append(g.AnimationChannel(
                sampler=len(anim.samplers) - 1,
                target=g.AnimationChannelTarget(node=base + j, path="rotation")))
        for j in range(J):
            if not skeleton.has_position(j):
                continue
            out = buf.accessor(motion.translations[:, j].astype(np.float32), "VEC3")
            anim.samplers.append(g.AnimationSampler(input=t_acc, output=out, interpolation="LINEAR"))
            anim.channels.append(g.AnimationChannel(
                sampler=len(anim.samplers) - 1,
                target=g.AnimationChannelTarget(node=base + j, path="translation")))
        if anim.channels:
            gltf.animations.append(anim)

    blob = buf.blob()
    gltf.buffers.append(g.Buffer(byteLength=len(blob)))
    gltf.set_binary_blob(blob)
    return b"".join(gltf.save_to_bytes())


def export_glb(path, vertices, faces, skeleton, indices, weights, *, normals=None, uvs=None,
               texture=None, colors=None, motion=None, name=None, clip=None,
               placement=None, surface=None) -> None:
    """Write a skinned (and, with ``motion``, animated) mesh as a GLB file, atomically.

    vertices (V, 3), faces (F, 3): the mesh, in the skeleton's space and units.
    skeleton: :class:`armature.bvh.Skeleton` whose rest pose is the bind pose.
    indices, weights: (V, ≤4) joint indices and weights (e.g. from :func:`skin_weights`).
    normals: (V, 3) vertex normals (computed from the faces when None).
    uvs: (V, 2) texture coordinates, origin bottom-left; texture: PNG/JPEG bytes, a path or
        a PIL image, used as base colour when ``uvs`` are given.
    colors: (V, 3) or (V, 4) linear RGB(A) in [0, 1] as COLOR_0 (e.g. per-piece material
        colours of a multi-material input).
    motion: an :class:`armature.bvh.Motion` on the same skeleton (same joint names), written
        as one LINEAR animation.
    name: what the scene, mesh node and mesh are called (the skin ``<name>_skeleton``, the
        material ``<name>_material``); default the output file's stem. clip: the
        animation's name (default "motion").
    placement: an :class:`armature.rig.placement.Placement` taking the mesh's space to
        glTF's (Y-up, metres, on the ground), or None to write the coordinates as given.
    surface: an :class:`armature.mesh.materials.Surface` (UVs + per-face materials with
        their base colours and textures): one primitive per material, sharing the
        vertices and the skin; it replaces ``uvs`` and ``texture``.
    """
    from armature.fileio import atomic_output

    name = name or os.path.splitext(os.path.basename(str(path)))[0] or "armature"
    data = build_glb(vertices, faces, skeleton, indices, weights, normals=normals, uvs=uvs,
                     texture=texture, colors=colors, motion=motion, name=name, clip=clip,
                     placement=placement, surface=surface)
    with atomic_output(path, "wb") as f:
        f.write(data)


def build_surface_glb(vertices, faces, *, name="mesh", extras=None) -> bytes:
    """A plain (unskinned) GLB of the triangle mesh ``vertices`` (V, 3), ``faces`` (F, 3)
    **in its own coordinates and units** (no placement, whatever glTF's Y-up/metres say):
    one node with no transform, positions (with min/max), vertex normals, uint32 indices,
    one neutral grey material. ``extras`` (JSON-able) is kept as the scene's
    ``extras.armature``. The viewer's marker mode shows it, so that a point picked on it is
    a point in the mesh's coordinates (what ``--markers`` takes)."""
    import pygltflib as g

    V = np.asarray(vertices, dtype=np.float64)
    Fc = np.asarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or not len(V):
        raise ArmatureError(f"glTF export: vertices must be (V, 3), got {V.shape}")
    if Fc.ndim != 2 or Fc.shape[1] != 3 or not len(Fc) or Fc.min() < 0 or Fc.max() >= len(V):
        raise ArmatureError("glTF export: faces must be (F, 3) indices into the vertices")
    name = str(name or "mesh")
    gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="armature"))
    gltf.scene = 0
    buf = _Bin(gltf)
    pos = buf.accessor(V.astype(np.float32), "VEC3", target=ARRAY_BUFFER, minmax=True)
    nrm = buf.accessor(_unit_rows(_vertex_normals(V, Fc), (0.0, 1.0, 0.0)), "VEC3",
                       target=ARRAY_BUFFER)
    ind = buf.accessor(Fc.reshape(-1).astype(np.uint32), "SCALAR",
                       target=ELEMENT_ARRAY_BUFFER, minmax=True)
    gltf.materials.append(g.Material(
        name=f"{name}_material", doubleSided=True,
        pbrMetallicRoughness=g.PbrMetallicRoughness(baseColorFactor=[0.8, 0.78, 0.75, 1.0],
                                                    metallicFactor=0.0, roughnessFactor=0.8)))
    gltf.meshes.append(g.Mesh(name=name, primitives=[g.Primitive(
        attributes=g.Attributes(POSITION=pos, NORMAL=nrm), indices=ind, material=0)]))
    gltf.nodes.append(g.Node(name=name, mesh=0))
    gltf.scenes.append(g.Scene(name=name, nodes=[0],
                               extras={"armature": extras} if extras is not None else {}))
    blob = buf.blob()
    gltf.buffers.append(g.Buffer(byteLength=len(blob)))
    gltf.set_binary_blob(blob)
    return b"".join(gltf.save_to_bytes())
