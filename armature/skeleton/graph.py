"""The curve skeleton as a tree: joining pieces, breaking loops, pruning spurs, tree paths.

A curve skeleton of a real character is rarely the clean five-limb tree of a textbook
figure: fingers, toes, ears, a nose or a hat leave short spurs, a multi-piece character can
give several pieces, and a hand touching the body closes a loop. This module turns any
curve-skeleton graph into a tree and prunes it down to its significant extremities, keeping
for every removed node the tree node it was absorbed into (so the surface vertices mapped to
a finger still count for the hand).

All lengths are in the curve skeleton's (= the mesh's) units; nothing here depends on the
orientation or the scale of the character (thresholds are relative to the tree's size and to
the local radius).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import cKDTree


@dataclass
class Tree:
    """A pruned tree over a subset of the curve-skeleton nodes.

    nodes:   (N, 3) all curve-skeleton node positions (mesh units).
    radius:  (N,) per-node radius (mesh units).
    adj:     (N, N) sparse symmetric adjacency of the pruned tree, weights = edge lengths.
    alive:   (N,) bool, nodes kept in the pruned tree.
    owner:   (N,) int, for every node the alive node it was absorbed into (itself if alive).
    leaves:  indices of the alive degree-1 nodes (the extremities), sorted.
    pruned:  number of spur branches removed.
    components: number of pieces of the input graph (joined before pruning).
    loops:   number of loop-closing edges removed.
    """

    nodes: np.ndarray
    radius: np.ndarray
    adj: sp.csr_matrix
    alive: np.ndarray
    owner: np.ndarray
    leaves: np.ndarray
    pruned: int
    components: int
    loops: int

    def distances(self, sources) -> tuple[np.ndarray, np.ndarray]:
        """Tree (geodesic) distances and predecessors from each source node: (S, N) each."""
        d, pred = csgraph.dijkstra(self.adj, directed=False, indices=np.atleast_1d(sources),
                                   return_predecessors=True)
        return d, pred

    def path(self, pred_row: np.ndarray, target: int) -> np.ndarray:
        """Node indices from the source of ``pred_row`` to ``target`` (inclusive)."""
        out = [int(target)]
        while pred_row[out[-1]] >= 0:
            out.append(int(pred_row[out[-1]]))
        return np.array(out[::-1])

    def degree(self) -> np.ndarray:
        return np.diff(self.adj.indptr)


def _edge_matrix(n: int, edges: np.ndarray, nodes: np.ndarray) -> sp.csr_matrix:
    w = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)
    # zero-length edges would vanish from a sparse matrix: keep them with a tiny weight
    w = np.maximum(w, 1e-12 * max(1.0, float(np.ptp(nodes))))
    m = sp.coo_matrix((w, (edges[:, 0], edges[:, 1])), shape=(n, n))
    return (m + m.T).tocsr()


def _join_components(nodes: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, int]:
    """Add the shortest bridge edges that connect all pieces (a minimum spanning forest of
    the pieces under closest-point distance). Returns (edges, number of pieces)."""
    n = len(nodes)
    ncomp, label = csgraph.connected_components(_edge_matrix(n, edges, nodes), directed=False)
    if ncomp == 1:
        return edges, 1
    # closest node pair between every two pieces, via one KD-tree per piece
    members = [np.flatnonzero(label == c) for c in range(ncomp)]
    trees = [cKDTree(nodes[m]) for m in members]
    dist = np.full((ncomp, ncomp), np.inf)
    pair = {}
    for a in range(ncomp):
        for b in range(a + 1, ncomp):
            d, j = trees[b].query(nodes[members[a]])
            i = int(np.argmin(d))
            dist[a, b] = dist[b, a] = d[i] + 1e-12
            pair[a, b] = (members[a][i], members[b][j[i]])
    mst = csgraph.minimum_spanning_tree(sp.csr_matrix(np.where(np.isfinite(dist), dist, 0)))
    a_idx, b_idx = mst.nonzero()
    bridges = [pair[min(a, b), max(a, b)] for a, b in zip(a_idx, b_idx, strict=True)]
    return np.vstack([edges, np.array(bridges, dtype=np.int64).reshape(-1, 2)]), ncomp


def loop_cut_candidates(nodes, edges, *, per_loop: int = 6) -> list[list[tuple[int, int]]]:
    """For each independent loop of the curve skeleton (after joining its pieces as
    :func:`build_tree` does), the edges where it could be opened: the loop's edges that
    touch a junction (a node of degree >= 3), at most ``per_loop`` of them.

    A limb resting on the body closes a loop between the limb's own junction and the
    contact; opening it next to the right junction decides whether the limb hangs from
    the shoulder or from the hip, which only the body recognition can tell — the caller
    tries the combinations (armature.skeleton.stages). Edges are (i, j) with i < j.
    """
    import networkx as nx

    nodes = np.asarray(nodes, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    edges = edges[edges[:, 0] != edges[:, 1]]
    if len(edges):
        edges = np.unique(np.sort(edges, axis=1), axis=0)
    edges, _ = _join_components(nodes, edges)
    g = nx.Graph()
    g.add_nodes_from(range(len(nodes)))
    g.add_edges_from(edges.tolist())
    deg = dict(g.degree())
    out = []
    for cycle in nx.cycle_basis(g):
        ring = list(zip(cycle, cycle[1:] + cycle[:1], strict=True))
        cand = [tuple(sorted((int(a), int(b)))) for a, b in ring if deg[a] >= 3 or deg[b] >= 3]
        out.append(list(dict.fromkeys(cand))[:per_loop])
    return out


def build_tree(nodes, edges, radius, *, points=None, vertex_node=None,
               min_leaves: int = 4, drop_edges=None) -> Tree:
    """Make the curve skeleton a tree and prune short spurs down to its extremities.

    nodes (N, 3), edges (E, 2) int, radius (N,) in mesh units. Pieces are joined by their
    closest nodes, loops are opened at their longest-for-its-radius edge, then leaf
    branches are pruned least significant first. A branch's
    *protrusion* is how far the surface it carries reaches beyond its junction's sphere:
    ``max |p - junction| - radius(junction)`` over the surface points ``points`` (V, 3)
    mapped to the branch by ``vertex_node`` (V,), or, without a surface, the branch length
    plus its tip radius. A branch is a spur when its protrusion is under ``max(1.5 ×
    junction radius, 6 % of the tree's longest path)`` (fingers, toes, ears, crotch spurs).
    Every spur goes, however many extremities that leaves (a spur kept to make up a count
    would be read as a limb), down to ``min_leaves``; a long sixth branch (a tail, a
    trunk) is no spur and survives to be reported. ``drop_edges``: optional (i, j) pairs
    removed before the loops are opened (one way of opening them, see
    :func:`loop_cut_candidates`); a pair whose removal would split the graph is kept.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    n = len(nodes)
    edges, ncomp, loops = _connected_edges(nodes, edges, drop_edges)
    rad = _usable_radius(np.asarray(radius, dtype=np.float64), n)
    adj = _spanning_tree(nodes, edges, rad, loops)
    if points is not None and vertex_node is not None:
        points = np.asarray(points, dtype=np.float64)
        vertex_node = np.asarray(vertex_node, dtype=np.int64)
    else:
        points = vertex_node = None
    alive, owner, nbrs, wts, pruned = _prune_spurs(nodes, adj, rad, points, vertex_node,
                                                   min_leaves)
    keep_rows, keep_cols, keep_w = [], [], []
    for (i, j), w in wts.items():
        if alive[i] and alive[j] and j in nbrs[i]:
            keep_rows.append(i)
            keep_cols.append(j)
            keep_w.append(w)
    pruned_adj = sp.csr_matrix((keep_w, (keep_rows, keep_cols)), shape=(n, n))
    deg = np.diff(pruned_adj.indptr)
    leaves = np.flatnonzero(alive & (deg == 1))
    return Tree(nodes=nodes, radius=rad, adj=pruned_adj, alive=alive, owner=owner,
                leaves=leaves, pruned=pruned, components=ncomp, loops=max(loops, 0))


def _connected_edges(nodes: np.ndarray, edges, drop_edges):
    """The edges without self-loops and duplicates, the pieces joined by their closest
    nodes, then the ``drop_edges`` removed that do not split the graph. Returns
    ``(edges (E, 2), pieces before joining, independent loops before dropping)``."""
    n = len(nodes)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    edges = edges[edges[:, 0] != edges[:, 1]]
    if len(edges):
        edges = np.unique(np.sort(edges, axis=1), axis=0)
    edges, ncomp = _join_components(nodes, edges)
    loops = len(edges) - (n - 1)
    for a, b in drop_edges or ():
        hit = ((edges[:, 0] == min(a, b)) & (edges[:, 1] == max(a, b)))
        if hit.any():
            rest = edges[~hit]
            if csgraph.connected_components(_edge_matrix(n, rest, nodes),
                                            directed=False)[0] == 1:
                edges = rest
    return edges, ncomp, loops


def _usable_radius(radius: np.ndarray, n: int) -> np.ndarray:
    """Node radii with the missing or non-positive ones set to the median of the others
    (1e-9 everywhere when none is usable)."""
    rad = np.where(np.isfinite(radius) & (radius > 0), radius, np.nan)
    if np.isnan(rad).all():
        return np.full(n, 1e-9)
    return np.where(np.isnan(rad), np.nanmedian(rad), rad)


def _spanning_tree(nodes: np.ndarray, edges: np.ndarray, rad: np.ndarray,
                   loops: int) -> sp.csr_matrix:
    """The symmetric adjacency (edge lengths) of a spanning tree of the graph.

    Loops (a hand resting on a hip, an arm against the body) are opened at the edge that
    is longest for its thickness (weight length / min radius, so the minimum spanning
    tree drops it): a contact bridge between a thin wrist and a thigh goes, a long but
    thick torso edge stays."""
    n = len(nodes)
    full = _edge_matrix(n, edges, nodes)
    if loops > 0:
        length = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)
        thin = (length + 1e-12 * float(np.ptp(nodes))) / np.maximum(
            np.minimum(rad[edges[:, 0]], rad[edges[:, 1]]), 1e-300)
        w = sp.coo_matrix((thin, (edges[:, 0], edges[:, 1])), shape=(n, n))
        keep = csgraph.minimum_spanning_tree((w + w.T).tocsr()).tocoo()
        return _edge_matrix(n, np.stack([keep.row, keep.col], axis=1), nodes)
    mst = csgraph.minimum_spanning_tree(full)
    return (mst + mst.T).tocsr()


def _prune_spurs(nodes, adj, rad, points, vertex_node, min_leaves):
    """Prune the least protruding spur (see :func:`build_tree`) until none is left or
    ``min_leaves`` leaves remain. Returns ``(alive (N,) bool, owner (N,): the node each
    pruned node's surface now belongs to, neighbour sets, edge weights, spurs pruned)``."""
    n = len(nodes)
    alive = np.ones(n, dtype=bool)
    owner = np.arange(n)
    lil = adj.tolil()
    nbrs = [set(r) for r in lil.rows]
    wts = {(i, j): w for i, row, dat in zip(range(n), lil.rows, lil.data, strict=True)
           for j, w in zip(row, dat, strict=True)}

    # size of the tree: its longest path (double sweep is exact on trees)
    d0 = csgraph.dijkstra(adj, directed=False, indices=0)
    far = int(np.argmax(np.where(np.isfinite(d0), d0, -1)))
    diameter = float(np.max(csgraph.dijkstra(adj, directed=False, indices=far)))
    min_len = 0.06 * diameter

    def branch(leaf: int) -> tuple[list[int], float]:
        """Nodes from a leaf up to (excluding) its first junction, and the branch length."""
        path, length, prev, cur = [leaf], 0.0, -1, leaf
        while True:
            nxt = [k for k in nbrs[cur] if k != prev]
            if len(nxt) != 1:
                return path, length
            length += wts[(cur, nxt[0])]
            prev, cur = cur, nxt[0]
            if len(nbrs[cur]) != 2:
                return path, length
            path.append(cur)

    pruned = 0
    while True:
        leaves = [i for i in range(n) if alive[i] and len(nbrs[i]) == 1]
        if len(leaves) <= min_leaves:
            break
        best, best_score = None, np.inf
        for lf in leaves:
            path, length = branch(lf)
            end = path[-1]
            junction = next(iter(k for k in nbrs[end] if k not in path), None)
            if junction is None or len(nbrs[junction]) < 3:
                continue  # the tree is a single path: nothing to prune
            threshold = max(1.5 * rad[junction], min_len)
            if points is not None:
                in_path = np.zeros(n, dtype=bool)
                in_path[path] = True
                carried = in_path[owner[vertex_node]]
                if carried.any():
                    reach = np.linalg.norm(points[carried] - nodes[junction], axis=1).max()
                else:
                    reach = length
                protrusion = reach - rad[junction]
            else:
                protrusion = length + rad[lf] - rad[junction]
            score = protrusion / threshold
            if score < best_score:
                best, best_score = (path, junction), score
        if best is None or best_score >= 1.0:
            break
        path, junction = best
        for k in path:
            alive[k] = False
            owner[owner == k] = junction
            for m in nbrs[k]:
                nbrs[m].discard(k)
            nbrs[k] = set()
        pruned += 1
    return alive, owner, nbrs, wts, pruned


def surface_radius(nodes: np.ndarray, surface_points: np.ndarray) -> np.ndarray:
    """Distance from each node to the nearest surface sample (N,), in mesh units.

    The radius of the largest ball centred on the node that stays inside a closed surface;
    used instead of a mean vertex distance because junction nodes of a curve skeleton carry
    far-away vertices and would look much fatter than they are.
    """
    d, _ = cKDTree(surface_points).query(nodes)
    return d


def graft_missing_head(tree: Tree, points: np.ndarray, vertex_node: np.ndarray) -> Tree:
    """A four-extremity tree whose head branch the curve skeleton lost (a short neck
    merged into the shoulders): graft a head tip at the surface point that rises farthest
    beyond the arms' junction along the torso. Returns ``tree`` unchanged when it does not
    look like that (not four leaves, or no clear head above the arms).

    The two pairs of limbs are the tree's two cherries (the pairing with the shortest
    within-pair paths); the arms are the thinner pair (mean node radius along their
    paths). The head tip is the surface point within 40 % of the torso's length of the
    torso's axis that rises farthest beyond the arms' junction; it must rise by at least
    30 % of the torso's length. ``vertex_node`` is accepted for symmetry with the other
    steps; the head's surface may be mapped to any node.
    """
    leaves = [int(x) for x in tree.leaves]
    if len(leaves) != 4:
        return tree
    d, pred = tree.distances(leaves)
    M = d[:, leaves]
    pairings = [((0, 1), (2, 3)), ((0, 2), (1, 3)), ((0, 3), (1, 2))]
    p, q = min(pairings, key=lambda pr: M[pr[0]] + M[pr[1]])

    def mean_radius(pair):
        path = tree.path(pred[pair[0]], leaves[pair[1]])
        return float(np.mean(tree.radius[path]))

    arms, legs = (p, q) if mean_radius(p) < mean_radius(q) else (q, p)
    top = int(np.argmin(d[arms[0]] + d[arms[1]] + d[legs[0]]))
    bottom = int(np.argmin(d[legs[0]] + d[legs[1]] + d[arms[0]]))
    axis = tree.nodes[top] - tree.nodes[bottom]
    torso = float(np.linalg.norm(axis))
    if torso <= 0:
        return tree
    axis /= torso
    rel = np.asarray(points, dtype=np.float64) - tree.nodes[top]
    rise = rel @ axis
    off = np.linalg.norm(rel - np.outer(rise, axis), axis=1)
    rise = np.where(off < 0.4 * torso, rise, -np.inf)
    i = int(np.argmax(rise))
    if not rise[i] > 0.3 * torso:
        return tree
    tip = points[i]
    n = len(tree.nodes)
    nodes = np.vstack([tree.nodes, tip])
    radius = np.r_[tree.radius, tree.radius[top]]
    adj = sp.lil_matrix((n + 1, n + 1))
    adj[:n, :n] = tree.adj
    adj[top, n] = adj[n, top] = float(np.linalg.norm(tip - tree.nodes[top]))
    return Tree(nodes=nodes, radius=radius, adj=adj.tocsr(), alive=np.r_[tree.alive, True],
                owner=np.r_[tree.owner, n], leaves=np.sort(np.r_[tree.leaves, n]),
                pruned=tree.pruned, components=tree.components, loops=tree.loops)
