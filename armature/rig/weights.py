"""Automatic skin weights for production meshes: geodesic voxel binding.

The method (Dionne & de Lasa 2013, "Geodesic voxel binding for production character
meshes", Maya's default bind), as measured on the development characters:

1. The character's solid as voxels (:mod:`armature.rig.voxels`: shell, enclosed cells and
   the inside of open pieces by their winding number), RESOLUTION cells along its longest
   side.
2. The distance of every vertex from each joint's bones measured through that solid
   (:mod:`armature.rig.geodesic`), so legs and arms do not connect through air.
3. Each vertex on its nearest joint, blended across a joint with the joint's skeleton
   neighbours only, over the body's thickness at the joint (:mod:`armature.rig.falloff`).
4. Separate pieces that one bone or no bone runs through follow one joint rigidly
   (:mod:`armature.rig.pieces`).
5. At most ``max_influences`` joints per vertex, renormalized.

Bones: a joint "owns" the segments from its rest position to each child, to its End Site,
or — for a leaf without End Site — the point where it sits; it is the joint whose rotation
moves that part of the body, which is also what a glTF skin binds to.

Measured with ``../shared/tools/score_skin.py`` (the surface under 16 random poses of the
artist's skeleton, against the artist's own weights; % of height, mean / p95) on the 22
development characters: this method 0.38 / 1.95; the rigid nearest-bone baseline 0.87 /
5.22; the bone-heat diffusion it replaces (Baran & Popović 2007, on the mesh or, for open
and multi-piece meshes, on a closed envelope around them) 1.34 / 4.67. Candidates that
lost: straight-line instead of through-the-solid distances 0.51 / 2.90; a soft minimum
over all joints' distances instead of the skeleton-neighbour blend (weight leaks across
the legs) 1.05 / 4.64 before the piece binding; the straight-line distance wherever the
through-the-solid one is within 10-20 % of it (to take the grid's 26-neighbour
metrication error out) 0.44 / 2.26-2.30; bone heat on each smoothly weighted piece's own
surface (heat from the nearest joint through the solid, no weight beyond a skeleton
neighbour) instead of the blend 0.46 / 2.02 (better on CesiumMan, 0.27 against 0.33; worse
on the cleric, the platformer robot and the metarig). Blender's automatic weights (bone
heat; ``bench/skin_blender.py``): 0.54 / 2.81, and 11 of the 22 characters partly
unweighted (19,626 vertices).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from armature.errors import ArmatureError

MAX_INFLUENCES = 4
#: Cells of the voxel solid along the character's longest side. Development set, mean /
#: p95 % of height (characters worse than rigid): 64 cells 0.47 / 2.54 (2), 80 0.42 / 2.22
#: (3), 96 0.42 / 2.22 (2), 128 0.44 / 2.33 (2).
RESOLUTION = 96


# -- bones ------------------------------------------------------------------------------


def rest_joint_positions(skeleton) -> np.ndarray:
    """(J, 3) global rest positions of a :class:`~armature.bvh.Skeleton` (rotations zero:
    each joint sits at its parent's position plus its OFFSET), in the skeleton's units."""
    offsets = np.asarray(skeleton.offsets, dtype=np.float64)
    pos = np.zeros_like(offsets)
    for j, p in enumerate(skeleton.parents):  # J is tens of joints; parents[j] < j
        pos[j] = offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos


def bone_segments(skeleton=None, *, positions=None, parents=None, end_sites=None):
    """The segments that carry each joint's influence.

    Either a Skeleton, or ``positions`` (J, 3) with ``parents`` (J,) (-1 for a root) and an
    optional ``end_sites`` {joint: global (3,) position}.

    Returns ``(a, b, owner)``: (S, 3) segment starts, (S, 3) ends (global rest positions,
    the skeleton's units) and (S,) the joint index each segment belongs to.
    """
    if skeleton is not None:
        positions = rest_joint_positions(skeleton)
        parents = np.asarray(skeleton.parents)
        end_sites = {j: positions[j] + np.asarray(e) for j, e in skeleton.end_sites.items()}
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    parents = np.asarray(parents, dtype=np.int64)
    end_sites = end_sites or {}
    if len(parents) != len(positions):
        raise ValueError("positions and parents must have one entry per joint")
    a, b, owner = [], [], []
    for j in range(len(positions)):
        ends = [positions[c] for c in np.flatnonzero(parents == j)]
        if j in end_sites:
            ends.append(np.asarray(end_sites[j], dtype=np.float64))
        for e in ends or [positions[j]]:
            a.append(positions[j])
            b.append(e)
            owner.append(j)
    return np.array(a), np.array(b), np.array(owner, dtype=np.int64)


def closest_points_on_segments(points, a, b):
    """Closest points of every segment to every point: (N, S, 3) points and (N, S) distances."""
    q, d, _ = _closest_with_angle(points, a, b)
    return q, d


def _closest_with_angle(points, a, b):
    """As :func:`closest_points_on_segments`, plus (N, S) the cosine of the angle between
    ``point - closest`` and the bone's direction from the closest point to the bone's far
    end: 0 when the closest point is inside the segment, negative when the point lies past
    an end (-1 straight along the bone's continuation)."""
    ab = b - a  # (S, 3)
    denom = np.einsum("sk,sk->s", ab, ab)
    denom = np.where(denom > 0, denom, 1.0)
    t = np.einsum("nsk,sk->ns", points[:, None, :] - a[None], ab) / denom
    t = np.clip(t, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    diff = points[:, None, :] - q
    d = np.sqrt(np.einsum("nsk,nsk->ns", diff, diff))
    # Past the start (t = 0) the bone runs along +ab from q, past the end along -ab.
    sign = np.where(t <= 0.0, 1.0, np.where(t >= 1.0, -1.0, 0.0))
    length = np.sqrt(denom)
    cos = sign * np.einsum("nsk,sk->ns", diff, ab) / (np.maximum(d, 1e-300) * length[None])
    return q, d, np.minimum(cos, 0.0)


def rank_bones(points, a, b):
    """``(order, closest, dist)``: (N, S) segment indices of each point, nearest first;
    (N, S, 3) closest points and (N, S) distances as :func:`closest_points_on_segments`.

    A point whose closest point on several bones is the joint they share (it lies past
    the end of one and before the start of the next: around an elbow's or a heel's
    outside, the flesh beside a hip joint) is equally near all of them; ranking them by
    index order would hand that whole region to whichever bone is listed first (the
    parent). The tie is broken by angle instead: the bone whose direction from the joint
    is closest to the point's direction wins — the bisector of the joint's angle, the
    boundary of each bone's region when the bones are taken as rays from the joint.
    """
    q, d, cos = _closest_with_angle(points, a, b)
    # Relative 1e-9: far below any real difference in distance, far above rounding.
    key = d * (1.0 - 1e-9 * cos)
    return np.argsort(key, axis=1, kind="stable"), q, d


# -- influences ---------------------------------------------------------------------


def limit_influences(W, max_influences=MAX_INFLUENCES, fallback=None, min_weight=1e-3):
    """Keep the ``max_influences`` largest weights of each row of a dense (V, J) array,
    drop those below ``min_weight`` of the row, renormalize.

    Rows with no positive weight take joint ``fallback[i]`` with weight 1.
    Returns ``(indices (V, k) int64, weights (V, k) float64)``, sorted by decreasing weight;
    empty slots have index 0 and weight 0.
    """
    W = np.clip(np.asarray(W, dtype=np.float64), 0.0, None)
    V, J = W.shape
    k = min(max_influences, J)
    idx = np.argsort(-W, axis=1)[:, :k]
    w = np.take_along_axis(W, idx, axis=1)
    total = w.sum(axis=1, keepdims=True)
    w = np.where(w >= min_weight * np.maximum(total, 1e-300), w, 0.0)
    total = w.sum(axis=1, keepdims=True)
    empty = total[:, 0] <= 0
    if empty.any():
        if fallback is None:
            raise ArmatureError("skin weights: some vertices received no weight")
        idx[empty] = 0
        idx[empty, 0] = np.asarray(fallback)[empty]
        w[empty] = 0.0
        w[empty, 0] = 1.0
        total = w.sum(axis=1, keepdims=True)
    w = w / total
    idx = np.where(w > 0, idx, 0)
    if k < max_influences:
        pad = max_influences - k
        idx = np.hstack([idx, np.zeros((V, pad), dtype=idx.dtype)])
        w = np.hstack([w, np.zeros((V, pad))])
    return idx.astype(np.int64), w


# -- the binding ------------------------------------------------------------------------


@dataclass
class SkinBinding:
    """Skin weights and how they were made.

    indices, weights: (V, max_influences) joint indices (int64) and weights (float64), each
    row sorted by decreasing weight, summing to 1, index 0 on empty slots.
    report: JSON-ready: method, voxel size and counts, the pieces and how each was bound,
    timings (s); ``warnings`` lists pieces that could not be bound sensibly.
    """

    indices: np.ndarray
    weights: np.ndarray
    report: dict = field(default_factory=dict)


def _segments_of(skeleton_or_joint_positions, parents, end_sites):
    if hasattr(skeleton_or_joint_positions, "parents"):
        sk = skeleton_or_joint_positions
        a, b, owner = bone_segments(sk)
        return a, b, owner, np.asarray(sk.parents), rest_joint_positions(sk), list(sk.names)
    if parents is None:
        raise ValueError("joint positions need parents")
    pos = np.asarray(skeleton_or_joint_positions, dtype=np.float64).reshape(-1, 3)
    a, b, owner = bone_segments(positions=pos, parents=parents, end_sites=end_sites)
    names = [f"joint {j}" for j in range(len(pos))]
    return a, b, owner, np.asarray(parents), pos, names


def _check_mesh(vertices, faces):
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ArmatureError(f"skin weights: vertices must be (V, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or faces.dtype.kind not in "iu":
        raise ArmatureError(f"skin weights: faces must be (F, 3) triangles, got {faces.shape}")
    faces = faces.astype(np.int64)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ArmatureError(
            f"skin weights: face index {int(faces.max())} out of range for {len(vertices)} vertices"
        )
    if not np.isfinite(vertices).all():
        raise ArmatureError("skin weights: vertices contain NaN or infinity")
    if not float(np.ptp(vertices, axis=0).max()) > 0:
        raise ArmatureError("skin weights: the mesh has no extent")
    return vertices, faces


def bind_skin(vertices, faces, skeleton_or_joint_positions, *, parents=None, end_sites=None,
              max_influences: int = MAX_INFLUENCES, resolution: int | None = None
              ) -> SkinBinding:
    """Skin weights of a triangle mesh for a skeleton in the mesh's space, with a report.

    vertices, faces: (V, 3) float and (F, 3) int triangles, in the skeleton's units; open,
        multi-piece and self-intersecting meshes are fine.
    skeleton_or_joint_positions: an :class:`armature.bvh.Skeleton` whose rest pose (all
        rotations zero) sits inside the mesh, or (J, 3) global joint positions together
        with ``parents`` (J,) and optional ``end_sites`` {joint: global position}.
    max_influences: at most this many joints per vertex (4 for glTF's JOINTS_0).
    resolution: cells of the voxel solid along the mesh's longest side (default
        :data:`RESOLUTION`).
    """
    from scipy import ndimage

    from armature.mesh.proxy import vertex_components
    from armature.rig.falloff import joint_blend
    from armature.rig.geodesic import SolidGraph, joint_distances, vertex_distances
    from armature.rig.pieces import bind_pieces
    from armature.rig.voxels import open_piece_faces, voxel_solid

    t0 = time.perf_counter()
    vertices, faces = _check_mesh(vertices, faces)
    a, b, owner, parents, joints, names = _segments_of(skeleton_or_joint_positions, parents,
                                                       end_sites)
    J = len(parents)
    # UV and normal seams split vertices that share a position; the two sides of a seam
    # must get the same weights (or it cracks when animated), and pieces are what faces
    # join: weights are computed on the welded mesh and copied back.
    welded, inverse = np.unique(vertices, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    wf = inverse[faces]
    wf = wf[(wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 2] != wf[:, 0])]
    if len(wf) == 0:
        raise ArmatureError("skin weights: every face is degenerate")
    resolution = RESOLUTION if resolution is None else int(resolution)
    cell = float(np.ptp(welded, axis=0).max()) / max(resolution, 8)
    timings = {}
    t = time.perf_counter()
    count, labels = vertex_components(len(welded), wf)
    vox = voxel_solid(welded, wf, cell, open_piece_faces(wf, labels), labels)
    graph = SolidGraph(vox)
    timings["voxels_s"] = time.perf_counter() - t
    t = time.perf_counter()
    D, _ = joint_distances(graph, a, b, owner, parents)
    Dv = vertex_distances(graph, D, welded)
    timings["distances_s"] = time.perf_counter() - t
    t = time.perf_counter()
    depth = ndimage.distance_transform_edt(vox.solid) * cell
    jc = np.clip(np.floor((joints - vox.origin) / cell).astype(np.int64), 0,
                 np.array(vox.solid.shape) - 1)
    radius = np.maximum(depth[jc[:, 0], jc[:, 1], jc[:, 2]], cell)
    reached = np.isfinite(Dv).any(axis=1)
    W = joint_blend(np.where(reached[:, None], Dv, 0.0), parents, radius)
    pieces = bind_pieces(W, welded, wf, a, b, owner, parents, (count, labels))
    nearest = owner[rank_bones(welded, a, b)[0][:, 0]]
    warnings = []
    for p in np.unique(pieces.labels[~reached]):
        m = pieces.labels == p
        j = int(np.bincount(nearest[m], minlength=J).argmax())
        W[m] = 0.0
        W[m, j] = 1.0
        pieces.rigid[int(p)] = j
        warnings.append(f"piece {int(p)} ({int(m.sum())} vertices) is not connected to the "
                        f"body: bound rigidly to its nearest joint, {names[j]}")
    timings["weights_s"] = time.perf_counter() - t
    idx, w = limit_influences(W, max_influences, fallback=nearest)
    rigid_by_joint: dict = {}
    for j in pieces.rigid.values():
        rigid_by_joint[names[j]] = rigid_by_joint.get(names[j], 0) + 1
    report = {
        "method": "geodesic voxel binding",
        "voxel_size": cell,
        "voxel_grid": list(vox.solid.shape),
        "solid_voxels": int(vox.solid.sum()),
        "pieces": int(pieces.count),
        "pieces_rigid": len(pieces.rigid),
        "pieces_smooth": len(pieces.smooth),
        "pieces_rigid_by_joint": rigid_by_joint,
        "max_influences": int(max_influences),
        "warnings": warnings,
        **{k: round(v, 4) for k, v in timings.items()},
        "seconds": round(time.perf_counter() - t0, 4),
    }
    return SkinBinding(indices=idx[inverse], weights=w[inverse], report=report)


def skin_weights(vertices, faces, skeleton_or_joint_positions, *, parents=None, end_sites=None,
                 max_influences: int = MAX_INFLUENCES):
    """Skin weights of a triangle mesh for a skeleton in the mesh's space (:func:`bind_skin`
    without its report).

    Returns ``(indices, weights)``: (V, max_influences) int64 joint indices and float64
    weights, each row sorted by decreasing weight, summing to 1, with index 0 on empty
    (zero-weight) slots.
    """
    b = bind_skin(vertices, faces, skeleton_or_joint_positions, parents=parents,
                  end_sites=end_sites, max_influences=max_influences)
    return b.indices, b.weights
