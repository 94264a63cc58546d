"""Small graph operations on a curve skeleton: merging nodes, cycles, pruning, radii.

A skeleton graph is ``nodes (N, 3)``, ``edges (E, 2)`` (i < j, no duplicates, no self
loops) plus ``vertex_node (V,)`` mapping each mesh vertex to a node. Every operation that
removes nodes returns the new arrays and keeps ``vertex_node`` pointing at surviving
nodes. Graphs here have a few hundred nodes, so plain Python/networkx is fast enough.
"""

from __future__ import annotations

import numpy as np


def relabel(
    nodes: np.ndarray,
    edges: np.ndarray,
    vertex_node: np.ndarray,
    label: np.ndarray,
    weights: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Merge nodes with the same ``label`` (N,) at their ``weights``-weighted centroid.

    Returns nodes, edges, vertex_node, and the merged weights (M,).
    """
    _, lab = np.unique(label, return_inverse=True)
    m = int(lab.max()) + 1 if len(lab) else 0
    w = np.bincount(lab, weights=weights, minlength=m)
    safe = np.where(w > 0, w, 1.0)
    new = np.stack([np.bincount(lab, weights=weights * nodes[:, k], minlength=m) for k in range(3)], 1)
    # nodes whose merged weight is zero keep their plain mean
    cnt = np.bincount(lab, minlength=m)
    plain = np.stack([np.bincount(lab, weights=nodes[:, k], minlength=m) for k in range(3)], 1)
    new = np.where((w > 0)[:, None], new / safe[:, None], plain / np.maximum(cnt, 1)[:, None])
    e = lab[edges] if len(edges) else np.zeros((0, 2), dtype=np.int64)
    e = np.sort(e, axis=1)
    e = np.unique(e[e[:, 0] != e[:, 1]], axis=0) if len(e) else e
    return new, e.reshape(-1, 2).astype(np.int64), lab[vertex_node], w


def adjacency(n: int, edges: np.ndarray) -> list[list[int]]:
    adj: list[list[int]] = [[] for _ in range(n)]
    for a, b in edges.tolist():
        adj[a].append(b)
        adj[b].append(a)
    return adj


def n_components(n: int, edges: np.ndarray) -> int:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if n == 0:
        return 0
    g = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return int(connected_components(g, directed=False)[0])


def n_cycles(n: int, edges: np.ndarray) -> int:
    """Number of independent cycles (first Betti number) E - N + C."""
    return int(len(edges) - n + n_components(n, edges))


def collapse_short_cycles(
    nodes, edges, vertex_node, weights, keep: int, *, min_length: np.ndarray | None = None
):
    """Collapse the shortest cycles until at most ``keep`` remain.

    Each removed cycle's nodes merge into one (its weighted centroid): contraction and edge
    collapse sometimes leave small spurious loops; a genus-g surface keeps its g loops.
    min_length: optional (N,) per-node length; a cycle shorter than the mean of it over its
    nodes is collapsed even when that leaves fewer than ``keep`` cycles.
    """
    import networkx as nx

    for _ in range(10_000):
        c = n_cycles(len(nodes), edges)
        if c == 0:
            break
        g = nx.Graph()
        g.add_nodes_from(range(len(nodes)))
        ln = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)
        g.add_weighted_edges_from((int(a), int(b), float(w)) for (a, b), w in zip(edges, ln, strict=True))
        basis = nx.minimum_cycle_basis(g, weight="weight")
        lengths = []
        for cyc in basis:
            cyc_nodes = list(cyc)
            sub = g.subgraph(cyc_nodes)
            lengths.append(sum(d["weight"] for _, _, d in sub.edges(data=True)))
        order = np.argsort(lengths)
        first = basis[order[0]]
        too_short = min_length is not None and lengths[order[0]] < float(
            np.mean(min_length[list(first)])
        )
        if c <= keep and not too_short:
            break
        label = np.arange(len(nodes))
        label[list(first)] = min(first)
        nodes, edges, vertex_node, weights = relabel(nodes, edges, vertex_node, label, weights)
        if min_length is not None:
            ml = np.zeros(int(label.max()) + 1)
            _, lab = np.unique(label, return_inverse=True)
            ml = np.bincount(lab, weights=min_length) / np.bincount(lab)
            min_length = ml
    return nodes, edges, vertex_node, weights


def merge_short_edges(nodes, edges, vertex_node, weights, threshold: np.ndarray):
    """Merge the ends of every edge shorter than min(threshold[a], threshold[b]).

    Edges on a cycle whose other edges are all short too would collapse the cycle, which
    is accepted: such a cycle is shorter than the local thickness.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(edges) == 0:
        return nodes, edges, vertex_node, weights
    ln = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)
    short = ln < np.minimum(threshold[edges[:, 0]], threshold[edges[:, 1]])
    n = len(nodes)
    g = coo_matrix((np.ones(int(short.sum())), (edges[short, 0], edges[short, 1])), shape=(n, n))
    _, label = connected_components(g, directed=False)
    return relabel(nodes, edges, vertex_node, label, weights)


def leaf_branches(n: int, edges: np.ndarray) -> list[list[int]]:
    """Each leaf's branch: [leaf, ..., last node before the first junction, junction].

    For a graph without junctions (a path) the branches are empty.
    """
    adj = adjacency(n, edges)
    deg = np.array([len(a) for a in adj])
    out = []
    if not (deg >= 3).any():
        return out
    for leaf in np.flatnonzero(deg == 1).tolist():
        path = [leaf]
        prev, cur = -1, leaf
        while True:
            nxt = [x for x in adj[cur] if x != prev]
            if len(nxt) != 1:
                break
            prev, cur = cur, nxt[0]
            path.append(cur)
            if deg[cur] >= 3:
                break
        if deg[path[-1]] >= 3:
            out.append(path)
    return out


def prune_branches(
    nodes,
    edges,
    vertex_node,
    weights,
    radius: np.ndarray,
    factor: float,
    *,
    min_mass: float = 0.0,
    log: list | None = None,
):
    """Remove spurious leaf branches, the least significant first, until none is left.

    A branch (leaf ... junction) is spurious when its length is below ``factor`` x the
    radius at its junction, or when the nodes of the branch (junction excluded) carry
    less than ``min_mass`` of the total ``weights`` (surface area mapped to them:
    fingers, toes, ears, noses are under 1 % of a body, a head or a limb over 4 %).
    Removing a spur can turn its junction into a plain node and lengthen the
    neighbouring branch, so the branches are recomputed after each removal. The removed
    nodes' vertices go to the junction, which keeps its position. ``radius`` is per
    node. ``log`` (optional) receives one dict per removed branch.
    """
    total = float(weights.sum()) or 1.0
    while True:
        branches = leaf_branches(len(nodes), edges)
        if not branches:
            break
        cand = []
        for b in branches:
            ln = float(np.linalg.norm(np.diff(nodes[b], axis=0), axis=1).sum())
            jr = float(radius[b[-1]])
            mass = float(weights[b[:-1]].sum()) / total
            rel = ln / max(jr, 1e-300)
            if rel < factor or mass < min_mass:
                cand.append((min(rel / max(factor, 1e-300), mass / max(min_mass, 1e-300)), b, rel, mass))
        if not cand:
            break
        _, b, rel, mass = min(cand, key=lambda t: t[0])
        if log is not None:
            log.append({"nodes": len(b) - 1, "length_over_radius": rel, "mass": mass})
        label = np.arange(len(nodes))
        label[b[:-1]] = b[-1]
        w = weights.copy()
        w[b[:-1]] = 0.0  # the junction keeps its place: only its weight grows
        new_nodes, edges, vertex_node, _ = relabel(nodes, edges, vertex_node, label, w)
        _, lab = np.unique(label, return_inverse=True)
        weights = np.bincount(lab, weights=weights)
        gone = np.zeros(len(nodes), dtype=bool)
        gone[b[:-1]] = True
        radius = np.bincount(lab, weights=np.where(gone, 0.0, radius))
        nodes = new_nodes
    return nodes, edges, vertex_node, weights


def node_radius(nodes: np.ndarray, points: np.ndarray, point_node: np.ndarray, fallback=None):
    """(N,) mean distance from each node to the points mapped to it (fallback where none)."""
    d = np.linalg.norm(points - nodes[point_node], axis=1)
    n = len(nodes)
    cnt = np.bincount(point_node, minlength=n)
    r = np.bincount(point_node, weights=d, minlength=n) / np.maximum(cnt, 1)
    if fallback is not None:
        r = np.where(cnt > 0, r, fallback)
    return r
