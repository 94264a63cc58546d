"""Mesh -> curve skeleton: proxy, contraction, surgery, refinement, clean-up.

The public entry point is :func:`compute_curve_skeleton`; the CLI, the HTTP service and
the skeleton builder (issue 5) call it. Stages:

1. proxy (:func:`armature.mesh.prepare_proxy`): one closed manifold surface, ~5k vertices;
2. contraction (:func:`armature.contraction.contract`);
3. surgery (:func:`armature.curve_skeleton.surgery.collapse_to_graph`): a graph homotopic
   to the proxy, spurious short cycles beyond the proxy's genus collapsed;
4. refinement: each node to the area-weighted centre of the ORIGINAL surface region
   mapped to it (input vertices map to their nearest proxy vertex);
5. clean-up: merge near-duplicate nodes, prune spurious leaf branches (short relative
   to the local radius, or carrying < 2 % of the surface), radius per node, and make
   sure every node lies inside the proxy.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from armature.curve_skeleton.model import CurveSkeleton
from armature.mesh.model import Mesh

#: Leaf branches shorter than this many radii of their junction are pruned (stubs of
#: the edge collapse, envelope bumps; a human limb is 4-15 radii long, a head 2.5-3).
PRUNE_FACTOR = 2.0
#: Leaf branches carrying less than this fraction of the surface area are pruned:
#: fingers, toes, ears, noses (each < 1 % of a body); a head or limb carries > 4 %.
#: (Fingers are 2.5-3.4 palm radii long on MakeHuman, as long as a head is relative
#: to the chest, so length alone cannot tell them apart.)
MIN_BRANCH_AREA = 0.02
#: Adjacent nodes closer than this fraction of their radius are merged.
MERGE_FACTOR = 0.35

#: Nodes owning fewer input vertices than this keep their contracted position.
MIN_REGION = 4

STAGES = ("proxy", "contraction", "surgery", "refinement", "cleanup")


def _push_inside(points: np.ndarray, radius: np.ndarray, proxy, tree) -> np.ndarray:
    """Move points that lie outside the proxy just inside it, behind their nearest vertex.

    Tries steps of radius x 2^-k against the nearest vertex's normal; a node on the outer
    side of a thin part (e.g. under a flat sole) ends up inside that part.
    """
    from armature.curve_skeleton.geometry import inside, vertex_normals

    normals = vertex_normals(proxy.vertices, proxy.faces)
    _, i = tree.query(points)
    out = points.copy()
    base = proxy.vertices[i]
    todo = np.ones(len(points), dtype=bool)
    for k in range(8):
        cand = base - normals[i] * (np.maximum(radius, 1e-12) * 0.5**k)[:, None]
        ok = todo & inside(cand, proxy.vertices, proxy.faces, tree=tree)
        out[ok] = cand[ok]
        todo &= ~ok
        if not todo.any():
            break
    return out


def compute_curve_skeleton(
    mesh: Mesh,
    *,
    target_vertices: int = 5000,
    progress: Callable[[str, float], None] | None = None,
    prune_factor: float = PRUNE_FACTOR,
    min_branch_area: float = MIN_BRANCH_AREA,
    merge_factor: float = MERGE_FACTOR,
    contraction: dict | None = None,
    proxy_base=None,
) -> CurveSkeleton:
    """The 1D curve skeleton of ``mesh`` with a node for every input vertex.

    mesh: an :class:`armature.mesh.Mesh` (validated; any units and axes — the result is
    in the same coordinates). target_vertices: working resolution of the proxy.
    progress(stage, fraction): optional callback, stage in :data:`STAGES`, fraction in
    [0, 1] within that stage. prune_factor / merge_factor: clean-up thresholds in units
    of the local radius; min_branch_area: leaf branches with a smaller fraction of the
    surface area are pruned. contraction: extra keyword arguments for
    :func:`armature.contraction.contract`. proxy_base: the ``proxy_base`` of a curve
    skeleton of the same ``mesh`` at another resolution (:class:`armature.mesh.proxy.
    ProxyBase`): the mesh is then not cleaned and enveloped again.
    """
    from scipy.spatial import cKDTree

    from armature.contraction import contract, vertex_areas
    from armature.curve_skeleton.geometry import inside
    from armature.curve_skeleton.graph import (
        collapse_short_cycles,
        merge_short_edges,
        n_components,
        n_cycles,
        node_radius,
        prune_branches,
    )
    from armature.curve_skeleton.surgery import collapse_to_graph
    from armature.mesh.proxy import prepare_proxy
    from armature.mesh.validate import validate_arrays

    def report(stage: str, fraction: float) -> None:
        if progress is not None:
            progress(stage, float(min(max(fraction, 0.0), 1.0)))

    # A Mesh built by hand has not been through load_mesh: check it once here (cheap).
    validate_arrays(mesh.vertices, mesh.faces, mesh.source or "mesh", max_vertices=None, max_faces=None)
    stats: dict = {"input_vertices": mesh.n_vertices, "input_faces": mesh.n_faces}
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    # 1. proxy
    report("proxy", 0.0)
    t = time.perf_counter()
    proxy = prepare_proxy(mesh, target_vertices, base=proxy_base)
    timings["proxy"] = time.perf_counter() - t
    stats.update(
        proxy_vertices=len(proxy.vertices),
        proxy_faces=len(proxy.faces),
        enveloped=proxy.enveloped,
        genus=proxy.genus,
    )
    report("proxy", 1.0)

    # 2. contraction
    t = time.perf_counter()
    opts = {"laplacian": "robust", "solver": "qdldl"}
    opts.update(contraction or {})
    res = contract(
        proxy.vertices, proxy.faces, progress=lambda it, fr: report("contraction", fr), **opts
    )
    timings["contraction"] = time.perf_counter() - t
    stats.update(
        iterations=res.iterations,
        stop_reason=res.stop_reason,
        area_ratio=res.history[-1]["area_ratio"] if res.history else 1.0,
    )
    report("contraction", 1.0)

    # 3. surgery
    report("surgery", 0.0)
    t = time.perf_counter()
    nodes, edges, proxy_node = collapse_to_graph(res.vertices, proxy.faces)
    timings["surgery"] = time.perf_counter() - t
    stats["surgery_nodes"] = len(nodes)
    report("surgery", 1.0)

    # 4. refinement: every node to the centre of the ORIGINAL surface region mapped to it
    report("refinement", 0.0)
    t = time.perf_counter()
    nv = mesh.n_vertices
    proxy_tree = cKDTree(proxy.vertices)
    _, nearest = proxy_tree.query(mesh.vertices)
    vmap = np.concatenate([proxy_node[nearest], proxy_node])  # input vertices, then proxy
    area = vertex_areas(mesh.vertices, mesh.faces)
    tiny = 1e-9 * max(float(area.mean()), 1e-300)
    pw = np.concatenate([area + tiny, np.full(len(proxy.vertices), tiny * 1e-3)])

    def centroids(vm: np.ndarray, values: np.ndarray, n: int, w: np.ndarray) -> np.ndarray:
        tot = np.bincount(vm, weights=w, minlength=n)
        return np.stack(
            [np.bincount(vm, weights=w * values[:, k], minlength=n) for k in range(3)], 1
        ) / np.maximum(tot, 1e-300)[:, None]

    input_tree = cKDTree(mesh.vertices)

    def place(vm: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Node positions and radii from the vertices mapped to each node.

        A node owning at least MIN_REGION input vertices goes to the area-weighted centre
        of that region of the original surface and its radius is their mean distance; a
        node with fewer (a sliver of the collapse) stays at the centroid of its contracted
        vertices, with the distance to the nearest input vertex as its radius.
        """
        cnt = np.bincount(vm[:nv], minlength=n)
        surf = centroids(vm[:nv], mesh.vertices, n, pw[:nv])
        contracted = centroids(vm[nv:], res.vertices, n, np.ones(len(res.vertices)))
        ok = cnt >= MIN_REGION
        pos = np.where(ok[:, None], surf, contracted)
        r_region = node_radius(pos, mesh.vertices, vm[:nv])
        r_near = input_tree.query(pos)[0]
        return pos, np.where(ok, r_region, r_near)

    node_w = np.bincount(vmap, weights=pw, minlength=len(nodes))
    nodes, edges, vmap, node_w = collapse_short_cycles(nodes, edges, vmap, node_w, proxy.genus)
    nodes, radius = place(vmap, len(nodes))
    timings["refinement"] = time.perf_counter() - t
    report("refinement", 1.0)

    # 5. clean-up: merge near-duplicates, prune spurs, radius
    report("cleanup", 0.0)
    t = time.perf_counter()
    nodes, edges, vmap, node_w = merge_short_edges(
        nodes, edges, vmap, node_w, merge_factor * radius
    )
    nodes, radius = place(vmap, len(nodes))
    pruned: list[dict] = []
    nodes, edges, vmap, node_w = prune_branches(
        nodes, edges, vmap, node_w, radius, prune_factor, min_mass=min_branch_area, log=pruned
    )
    stats["pruned_branches"] = len(pruned)
    # a pruned junction keeps its place (its spurs' vertices only widen its region)
    radius = place(vmap, len(nodes))[1]
    report("cleanup", 0.5)

    # every node must lie inside the proxy: fall back to the contracted position
    outside = ~inside(nodes, proxy.vertices, proxy.faces, tree=proxy_tree)
    stats["nodes_moved_inside"] = int(outside.sum())
    if outside.any():
        pos_c = centroids(vmap[nv:], res.vertices, len(nodes), np.ones(len(res.vertices)))
        nodes[outside] = pos_c[outside]
        still = np.flatnonzero(~inside(nodes, proxy.vertices, proxy.faces, tree=proxy_tree))
        if len(still):
            nodes[still] = _push_inside(nodes[still], radius[still], proxy, proxy_tree)
    stats["nodes_outside"] = int((~inside(nodes, proxy.vertices, proxy.faces, tree=proxy_tree)).sum())
    timings["cleanup"] = time.perf_counter() - t
    report("cleanup", 1.0)

    stats.update(
        nodes=len(nodes),
        edges=len(edges),
        leaves=int((np.bincount(edges.reshape(-1), minlength=len(nodes)) == 1).sum()),
        components=n_components(len(nodes), edges),
        cycles=n_cycles(len(nodes), edges),
    )
    timings["total"] = time.perf_counter() - t_all
    stats["seconds"] = timings
    return CurveSkeleton(
        nodes=nodes,
        edges=edges,
        radius=radius,
        vertex_node=vmap[:nv].astype(np.int64),
        stats=stats,
        contracted_vertices=res.vertices,
        proxy_vertices=proxy.vertices,
        proxy_faces=proxy.faces,
        proxy_base=proxy.base,
    )
