"""How large a skinned glTF character is in its own scene, relative to the bind-space
vertices the geometry reader returns (:mod:`armature.mesh.gltf`: a skinned primitive keeps
its stored positions, as the spec's skinning rule asks).

Exporters often store the bind-space vertices in another unit than the scene and let a
scaled armature node bring them to metres (Blender's FBX→glTF path: a 1.9 m character
stored 0.019 units tall under a scale-100 node). The scale that matters for a glTF file is
therefore the one its scene shows at rest: the joints' global matrices times the inverse
bind matrices, applied to the stored vertices.
"""

from __future__ import annotations

import numpy as np

from armature.limits import MAX_SKIN_JOINTS, check_count


def scene_scale(path) -> float | None:
    """The scale a skinned .gltf / .glb's scene applies to its stored (bind-space)
    vertices: the median over the skins' joints of ``|det(G_j · IBM_j)|^(1/3)`` (``G_j``
    the joint's global matrix at rest). Posing only rotates, so the node rest pose may
    differ from the bind pose; a scaled armature node shows. None when nothing is skinned
    or the matrices are unusable, or when some mesh is rigid (then the geometry reader
    returns scene-space vertices already)."""
    from armature.mesh import gltf as G

    data = open(path, "rb").read()
    doc, bin_chunk = G._split_container(str(path), data)
    buffers = G._load_buffers(str(path), doc, bin_chunk)
    reader = G._AccessorReader(str(path), doc, buffers)
    worlds: dict[int, np.ndarray] = {}
    instances = list(G._mesh_instances(str(path), doc, worlds))
    if not instances or any(skin is None for _, _, skin, _ in instances):
        return None  # the reader then gives scene-space vertices: nothing to rescale
    skins_used = {skin for _, _, skin, _ in instances}
    skins = doc.get("skins", []) or []
    scales = []
    for k in sorted(skins_used):
        if not 0 <= k < len(skins):
            continue
        joints = skins[k].get("joints", []) or []
        check_count("skin joints", len(joints), MAX_SKIN_JOINTS, f"{path}: skin {k}")
        if "inverseBindMatrices" in skins[k]:
            check_count("inverse bind matrices", reader.count(skins[k]["inverseBindMatrices"]),
                        MAX_SKIN_JOINTS, f"{path}: skin {k}")
            ibm = reader.read(skins[k]["inverseBindMatrices"]).astype(np.float64)
            ibm = np.transpose(ibm.reshape(-1, 4, 4), (0, 2, 1))  # column-major
        else:
            ibm = np.tile(np.eye(4), (len(joints), 1, 1))
        for i, j in enumerate(joints[: len(ibm)]):
            m = worlds.get(j, np.eye(4)) @ ibm[i]
            scales.append(abs(float(np.linalg.det(m[:3, :3]))) ** (1.0 / 3.0))
    scales = [x for x in scales if np.isfinite(x) and x > 0]
    return float(np.median(scales)) if scales else None
