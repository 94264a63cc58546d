"""Mesh -> curve skeleton: proxy, contraction, surgery, refinement, clean-up.

The public entry point is :func:`compute_curve_skeleton`; the CLI, the HTTP service and
the skeleton builder (issue 5) call it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from armature.curve_skeleton.model import CurveSkeleton
from armature.mesh.model import Mesh

#: Leaf branches shorter than this many radii of their junction are pruned (fingers,
#: heels, noses, breasts, envelope bumps; a human limb is 5-15 radii long).
PRUNE_FACTOR = 2.5
#: Adjacent nodes closer than this fraction of their radius are merged.
MERGE_FACTOR = 0.35

STAGES = ("proxy", "contraction", "surgery", "refinement", "cleanup")


def compute_curve_skeleton(
    mesh: Mesh,
    *,
    target_vertices: int = 5000,
    progress: Callable[[str, float], None] | None = None,
    prune_factor: float = PRUNE_FACTOR,
    merge_factor: float = MERGE_FACTOR,
    contraction: dict | None = None,
) -> CurveSkeleton:
    """The 1D curve skeleton of ``mesh`` with a node for every input vertex.

    mesh: an :class:`armature.mesh.Mesh` (validated; any units and axes — the result is
    in the same coordinates). target_vertices: working resolution of the proxy.
    progress(stage, fraction): optional callback, stage in :data:`STAGES`, fraction in
    [0, 1] within that stage. prune_factor / merge_factor: clean-up thresholds in units
    of the local radius. contraction: extra keyword arguments for
    :func:`armature.contraction.contract`.
    """
    from scipy.spatial import cKDTree

    from armature.contraction import contract, vertex_areas
    from armature.curve_skeleton.geometry import winding_number
    from armature.curve_skeleton.graph import (
        collapse_short_cycles,
        merge_short_edges,
        n_components,
        n_cycles,
        node_radius,
        prune_branches,
        relabel,
    )
    from armature.curve_skeleton.surgery import collapse_to_graph
    from armature.mesh.proxy import prepare_proxy

    def report(stage: str, fraction: float) -> None:
        if progress is not None:
            progress(stage, float(min(max(fraction, 0.0), 1.0)))

    stats: dict = {"input_vertices": mesh.n_vertices, "input_faces": mesh.n_faces}
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    # 1. proxy
    report("proxy", 0.0)
    t = time.perf_counter()
    proxy = prepare_proxy(mesh, target_vertices)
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
    _, nearest = cKDTree(proxy.vertices).query(mesh.vertices)
    vmap = np.concatenate([proxy_node[nearest], proxy_node])  # input vertices, then proxy
    area = vertex_areas(mesh.vertices, mesh.faces)
    tiny = 1e-9 * max(float(area.mean()), 1e-300)
    pts = np.concatenate([mesh.vertices, proxy.vertices])
    pw = np.concatenate([area + tiny, np.full(len(proxy.vertices), tiny * 1e-3)])
    cont = np.concatenate([mesh.vertices * 0.0, res.vertices])

    def centroids(vm: np.ndarray, values: np.ndarray, n: int, w: np.ndarray) -> np.ndarray:
        tot = np.bincount(vm, weights=w, minlength=n)
        return np.stack(
            [np.bincount(vm, weights=w * values[:, k], minlength=n) for k in range(3)], 1
        ) / np.maximum(tot, 1e-300)[:, None]

    node_w = np.bincount(vmap, weights=pw, minlength=len(nodes))
    nodes, edges, vmap, node_w = collapse_short_cycles(nodes, edges, vmap, node_w, proxy.genus)
    nodes = centroids(vmap, pts, len(nodes), pw)
    timings["refinement"] = time.perf_counter() - t
    report("refinement", 1.0)

    # 5. clean-up: merge near-duplicates, prune spurs, radius
    report("cleanup", 0.0)
    t = time.perf_counter()
    radius = node_radius(nodes, pts[:nv], vmap[:nv], fallback=node_radius(nodes, pts, vmap))
    nodes, edges, vmap, node_w = merge_short_edges(
        nodes, edges, vmap, node_w, merge_factor * radius
    )
    nodes = centroids(vmap, pts, len(nodes), pw)
    radius = node_radius(nodes, pts[:nv], vmap[:nv], fallback=node_radius(nodes, pts, vmap))
    nodes, edges, vmap, node_w = prune_branches(nodes, edges, vmap, node_w, radius, prune_factor)
    # a pruned junction keeps its place: recompute only the radius
    radius = node_radius(nodes, pts[:nv], vmap[:nv], fallback=node_radius(nodes, pts, vmap))
    report("cleanup", 0.5)

    # every node must lie inside the proxy: fall back to the contracted position
    wn = winding_number(nodes, proxy.vertices, proxy.faces)
    outside = wn < 0.5
    if outside.any():
        pos_c = centroids(vmap[nv:], res.vertices, len(nodes), np.ones(len(res.vertices)))
        nodes[outside] = pos_c[outside]
        wn2 = winding_number(nodes[outside], proxy.vertices, proxy.faces)
        stats["nodes_moved_inside"] = int(outside.sum())
        stats["nodes_outside"] = int((wn2 < 0.5).sum())
    else:
        stats["nodes_moved_inside"] = 0
        stats["nodes_outside"] = 0
    del cont
    timings["cleanup"] = time.perf_counter() - t
    report("cleanup", 1.0)

    _ = relabel  # (re-exported helper used by the stages above)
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
    )
