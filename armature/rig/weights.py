"""Automatic skin weights by bone-heat diffusion (Baran & Popović 2007, "Automatic rigging
and animation of 3D characters", section 4).

For every joint ``j`` the weight field ``w_j`` over the surface solves

    (L + M·H) w_j = M·H·p_j

with ``L`` the cotangent Laplacian (positive semi-definite, "weak" form; the robust
intrinsic-Delaunay variant of Sharp & Crane 2020 so that skinny triangles stay well
behaved), ``M`` the lumped (Voronoi) vertex areas, ``H`` diagonal with
``H_ii = c / d_i²`` where ``d_i`` is the distance from vertex ``i`` to the nearest *visible*
bone (0 when no bone is visible), and ``p_j,i = 1`` when that nearest visible bone belongs to
joint ``j``.  This is the paper's ``-Δw + Hw = Hp`` multiplied by ``M`` so the matrix is
symmetric positive definite: it is factorized once (LDLᵀ, qdldl) and solved for every
joint's right-hand side.

Bones: a joint "owns" the segments from its rest position to each child, to its End Site,
or — for a leaf without End Site — the point where it sits; it is the joint whose rotation
moves that part of the body, which is also what a glTF skin binds to.

Nearest: bones are ranked by the distance from the vertex to the segment, as in the paper;
where the closest point of several bones is the joint they share (the outside of an elbow,
the heel, the flesh beside a hip joint) the tie goes to the bone whose direction from the
joint is closest to the vertex's (:func:`rank_bones`), not to whichever is listed first.

Visibility: a bone is visible from a vertex when the straight segment from the vertex to
the closest point of the bone does not cross the surface (tested with Embree rays through
trimesh, all vertices at once).  Only the few nearest bones of each vertex are tested, in
rounds, because the nearest bone is visible for the great majority of vertices.

Open or multi-piece meshes (clothes, hair cards, eyes, game characters made of pieces) do
not support a single diffusion; :func:`skin_weights` computes on a closed proxy surface
(given, or a volumetric envelope, :func:`envelope_proxy`) and transfers the weights to the
original vertices through the closest point of the proxy.
"""

from __future__ import annotations

import numpy as np

from armature.errors import ArmatureError

MAX_INFLUENCES = 4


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


# -- visibility -------------------------------------------------------------------------


def _segments_clear(mesh, origins, targets, scale):
    """Bool (N,): True where the segment origin→target crosses no triangle of ``mesh``.

    Each ray starts a small step along its direction so that it does not hit the triangles
    around its own vertex; a hit within that same step of the target counts as clear.
    """
    d = targets - origins
    length = np.linalg.norm(d, axis=1)
    clear = np.ones(len(origins), dtype=bool)
    ok = length > 1e-9 * scale
    if not ok.any():
        return clear
    eps = 1e-4 * scale
    dirs = d[ok] / length[ok, None]
    starts = origins[ok] + dirs * eps
    locs, ray_idx, _ = mesh.ray.intersects_location(starts, dirs, multiple_hits=False)
    hit_t = np.full(len(starts), np.inf)
    if len(ray_idx):
        hit_t[ray_idx] = np.linalg.norm(locs - starts[ray_idx], axis=1)
    clear[np.flatnonzero(ok)] = hit_t >= length[ok] - 2 * eps
    return clear


def nearest_visible_bone(vertices, faces, a, b, *, candidates=3, mesh=None):
    """For each vertex, the nearest segment that is visible from it.

    As in Baran & Popović, segments are ranked by their distance to the vertex itself
    (ties at a shared joint broken by angle, :func:`rank_bones`); the first of the
    ``candidates`` nearest whose closest point is visible (the straight segment
    vertex → closest point crosses no triangle) is taken.  (An earlier version ranked by
    the distance to a point half-way through the body behind the vertex; on the mannequin
    that handed most of the neck to the head and chest, whose fillets tilt the normals.)

    Returns ``(seg, dist, nearest)``: (V,) segment index (-1 when none of the candidates
    is visible), (V,) distance from the vertex to that segment (inf when none) and (V,) the
    nearest segment regardless of visibility.
    """
    import trimesh

    if mesh is None:
        mesh = trimesh.Trimesh(vertices, faces, process=False)
    order, q_all, dist_all = rank_bones(vertices, a, b)
    scale = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    seg = np.full(len(vertices), -1, dtype=np.int64)
    todo = np.arange(len(vertices))
    for r in range(min(candidates, a.shape[0])):
        if not len(todo):
            break
        s = order[todo, r]
        clear = _segments_clear(mesh, vertices[todo], q_all[todo, s], scale)
        seg[todo[clear]] = s[clear]
        todo = todo[~clear]
    dist = np.full(len(vertices), np.inf)
    found = seg >= 0
    dist[found] = dist_all[found, seg[found]]
    return seg, dist, order[:, 0]


# -- the diffusion ----------------------------------------------------------------------


def _solve_heat(vertices, faces, seg, dist, owner, num_joints, heat=1.0):
    """Dense (V, J) weights from the bone-heat system (one factorization, J solves)."""
    import qdldl
    import robust_laplacian
    import scipy.sparse as sp

    L, M = robust_laplacian.mesh_laplacian(
        np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces)
    )
    area = M.diagonal()
    found = seg >= 0
    # Heat from the nearest visible bone, floored so that a vertex lying on a bone does not
    # make the system arbitrarily stiff (the result is the same: that vertex gets weight 1).
    floor = 1e-3 * float(np.sqrt(area.sum()))
    h = np.zeros(len(vertices))
    h[found] = heat / np.maximum(dist[found], floor) ** 2
    mh = area * h
    # A tiny mass term keeps pieces that see no bone solvable (their weights come out ~0 and
    # are filled from the nearest bone afterwards).
    # (L and M·H are both dimensionless, O(1) per vertex.)
    A = (L + sp.diags(mh + 1e-8 * area / area.mean())).tocsc()
    solver = qdldl.Solver(A)
    W = np.zeros((len(vertices), num_joints))
    joint_of_vertex = np.where(found, owner[np.maximum(seg, 0)], -1)
    for j in np.unique(joint_of_vertex[found]):
        rhs = np.where(joint_of_vertex == j, mh, 0.0)
        W[:, j] = solver.solve(rhs)
    return W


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


def bone_heat_dense(vertices, faces, a, b, owner, num_joints, *, heat=1.0, candidates=3):
    """Dense (V, J) bone-heat weights (not truncated) and the (V,) nearest-bone joint,
    for a closed mesh. See the module docstring."""
    seg, dist, nearest = nearest_visible_bone(vertices, faces, a, b, candidates=candidates)
    nearest_joint = owner[nearest]
    W = _solve_heat(vertices, faces, seg, dist, owner, num_joints, heat=heat)
    return W, nearest_joint


# -- proxy transfer ---------------------------------------------------------------------


def needs_proxy(vertices, faces) -> bool:
    """True when the mesh is open or has several pieces, so bone heat must run on a proxy."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=True, validate=False)
    if not mesh.is_watertight:
        return True
    return len(mesh.split(only_watertight=False)) > 1


def envelope_proxy(vertices, faces, *, target_vertices=8000):
    """A closed envelope around an open / multi-piece mesh, for the diffusion.

    Openings are capped first (pymeshlab ``meshing_close_holes``): the envelope of an open
    piece would otherwise be a thick-walled cup whose cavity holds the bones, and no bone
    would be visible from its outer wall. (Non-manifold input can make that filter refuse;
    the envelope is then built around the pieces as they are.) The envelope itself is the
    mesh module's proxy (:func:`armature.mesh.prepare_proxy` with ``envelope=True``:
    voxelize, dilate, fill, marching cubes, outer shell, decimate) — the same surface the
    skeleton is built from, and ~10x faster than pymeshlab's volumetric resampling.
    Returns ``(proxy_vertices, proxy_faces)`` in the mesh's space.
    """
    import pymeshlab

    from armature.mesh import Mesh, prepare_proxy

    if not float(np.ptp(vertices, axis=0).max()) > 0:
        raise ArmatureError("skin weights: the mesh has no extent")
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(vertices, float), np.asarray(faces, np.int32)))
    try:
        ms.meshing_close_holes(maxholesize=max(30, len(vertices) // 4), selfintersection=False)
    except pymeshlab.PyMeshLabException:
        pass
    m = ms.current_mesh()
    closed = Mesh(vertices=np.asarray(m.vertex_matrix(), dtype=np.float64),
                  faces=np.asarray(m.face_matrix(), dtype=np.int64))
    proxy = prepare_proxy(closed, target_vertices=target_vertices, envelope=True)
    return proxy.vertices, proxy.faces


def closest_points_on_mesh(vertices, faces, points, candidates=12):
    """Closest point of a triangle mesh to each point: ``(closest (N, 3), triangle (N,))``.

    The candidate triangles of a point are the ``candidates`` whose centroids are nearest
    (scipy KD-tree), then the exact point-triangle distance picks among them (vectorized).
    On the fairly uniform proxies used here this finds the true closest triangle; it avoids
    trimesh.proximity, which needs rtree and took 24 s for 48k points.
    """
    import trimesh
    from scipy.spatial import cKDTree

    tris = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    k = min(candidates, len(tris))
    _, cand = cKDTree(tris.mean(axis=1)).query(points, k=k)
    cand = cand.reshape(len(points), k)
    pts = np.repeat(points, k, axis=0)
    cp = trimesh.triangles.closest_point(tris[cand.reshape(-1)], pts).reshape(len(points), k, 3)
    d = np.linalg.norm(cp - points[:, None, :], axis=2)
    best = np.argmin(d, axis=1)
    rows = np.arange(len(points))
    return cp[rows, best], cand[rows, best]


def transfer_weights(W_proxy, proxy_vertices, proxy_faces, vertices):
    """Interpolate dense (P, J) proxy weights at the closest proxy point of each vertex
    (barycentric on the closest triangle). Returns dense (V, J)."""
    import trimesh

    pv = np.asarray(proxy_vertices, dtype=np.float64)
    pf = np.asarray(proxy_faces, dtype=np.int64)
    closest, tri = closest_points_on_mesh(pv, pf, np.asarray(vertices, dtype=np.float64))
    corners = pf[tri]  # (V, 3)
    bary = trimesh.triangles.points_to_barycentric(pv[corners], closest)
    bary = np.clip(np.nan_to_num(bary, nan=1.0 / 3), 0.0, None)
    bary /= np.maximum(bary.sum(axis=1, keepdims=True), 1e-12)
    return np.einsum("vc,vcj->vj", bary, W_proxy[corners])


# -- the public function ----------------------------------------------------------------


def skin_weights(
    vertices,
    faces,
    skeleton_or_joint_positions,
    *,
    parents=None,
    end_sites=None,
    proxy=None,
    max_influences: int = MAX_INFLUENCES,
    heat: float = 1.0,
    candidates: int = 3,
):
    """Bone-heat skin weights of a triangle mesh for a skeleton in the mesh's space.

    vertices, faces: (V, 3) float and (F, 3) int triangle mesh, in the skeleton's units.
    skeleton_or_joint_positions: an :class:`armature.bvh.Skeleton` whose rest pose (all
        rotations zero) sits inside the mesh, or (J, 3) global joint positions together
        with ``parents`` (J,) and optional ``end_sites`` {joint: global position}.
    proxy: optional ``(proxy_vertices, proxy_faces)`` closed surface to diffuse on; by
        default the mesh itself when it is closed and in one piece, otherwise a volumetric
        envelope (:func:`envelope_proxy`). Weights are transferred to the original vertices
        through the closest proxy point.
    max_influences: at most this many joints per vertex (4 for glTF's JOINTS_0).
    heat: Baran & Popović's ``c`` (1.0 in the paper).

    Returns ``(indices, weights)``: (V, max_influences) int64 joint indices and float64
    weights, each row sorted by decreasing weight, summing to 1, with index 0 on empty
    (zero-weight) slots.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise ArmatureError(f"skin weights: vertices must be (V, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ArmatureError(f"skin weights: faces must be (F, 3) triangles, got {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ArmatureError(
            f"skin weights: face index {int(faces.max())} out of range for {len(vertices)} vertices"
        )
    if not np.isfinite(vertices).all():
        raise ArmatureError("skin weights: vertices contain NaN or infinity")

    if hasattr(skeleton_or_joint_positions, "parents"):
        a, b, owner = bone_segments(skeleton_or_joint_positions)
        num_joints = skeleton_or_joint_positions.num_joints
    else:
        if parents is None:
            raise ValueError("joint positions need parents")
        a, b, owner = bone_segments(
            positions=skeleton_or_joint_positions, parents=parents, end_sites=end_sites
        )
        num_joints = len(parents)

    if proxy is None:
        # UV and normal seams split vertices that share a position; diffusing on the split
        # mesh would let the two sides of a seam drift apart (a crack when animated), so
        # the weights are computed on the welded mesh and copied back.
        welded, inverse = np.unique(vertices, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        wf = inverse[faces]
        wf = wf[(wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 2] != wf[:, 0])]
        if len(wf) and not needs_proxy(welded, wf):
            W, nearest = bone_heat_dense(welded, wf, a, b, owner, num_joints, heat=heat,
                                         candidates=candidates)
            return limit_influences(W[inverse], max_influences, fallback=nearest[inverse])
        proxy = envelope_proxy(vertices, faces)
    pv = np.asarray(proxy[0], dtype=np.float64)
    pf = np.asarray(proxy[1], dtype=np.int64)
    Wp, _ = bone_heat_dense(pv, pf, a, b, owner, num_joints, heat=heat, candidates=candidates)
    W = transfer_weights(Wp, pv, pf, vertices)
    nearest = owner[rank_bones(vertices, a, b)[0][:, 0]]
    return limit_influences(W, max_influences, fallback=nearest)
