"""Connectivity surgery: collapse a contracted mesh into a 1D graph (Au et al. 2008 §4.2).

Edges are collapsed shortest first (the seed paper's rule) until no triangle is left;
edges that no longer belong to any triangle are kept as skeleton edges. The surviving
node takes the centroid of all the contracted vertices merged into it (the seed uses
the midpoint; the centroid keeps clusters centred where many vertices pile up). The
result keeps the surface's handles as graph cycles (a tree for a genus-0 body, up to a
few spurious short cycles that :mod:`armature.curve_skeleton.graph` removes).

Why a Python loop: each collapse changes the neighbourhood it touches and the order of
the following ones, which no vectorised formulation reproduces; on a 5k-vertex proxy it
takes ~0.1 s. A bulk pre-merge of edges far shorter than the typical edge (vectorised,
union-find through scipy) shrinks the work first; those edges sit inside the clusters a
contraction produces, where collapsing them in any order gives the same graph
(measured on MakeHuman at 0.2 / 0.5: 5,000 -> 2,400 / 1,600 vertices, 127 -> 115 / 97
nodes after surgery, the same leaves after pruning; 0.35 is the default).
"""

from __future__ import annotations

import heapq
from math import inf, sqrt

import numpy as np


def _bulk_merge(points: np.ndarray, faces: np.ndarray, eps: float):
    """Merge vertices joined by mesh edges shorter than ``eps``; returns labels (V,)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    short = np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1) < eps
    n = len(points)
    g = coo_matrix((np.ones(int(short.sum())), (e[short, 0], e[short, 1])), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return labels


def collapse_to_graph(
    points: np.ndarray, faces: np.ndarray, *, premerge: float = 0.35
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Collapse the triangles of a contracted mesh into a graph.

    points (V, 3) contracted positions, faces (F, 3). premerge: edges shorter than this
    fraction of the median edge length are merged in bulk first (0 disables).
    Returns nodes (N, 3), edges (E, 2) int64 with i < j, vertex_node (V,) int64.
    """
    points = np.asarray(points, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if premerge > 0:
        e = faces[:, [0, 1]]
        med = float(np.median(np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1)))
        labels = _bulk_merge(points, faces, premerge * med) if med > 0 else np.arange(len(points))
    else:
        labels = np.arange(len(points))
    _, labels = np.unique(labels, return_inverse=True)
    n = int(labels.max()) + 1
    weight = np.bincount(labels, minlength=n).astype(np.float64)
    psum = np.zeros((n, 3))
    for k in range(3):
        psum[:, k] = np.bincount(labels, weights=points[:, k], minlength=n)
    pos = psum / weight[:, None]

    tri = labels[faces]
    ok = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    tri = np.sort(tri[ok], axis=1)
    # unique rows through one int64 key per row (np.unique(axis=0) is ~10x slower); the
    # keys sort the rows lexicographically, as np.unique(axis=0) does
    tri = tri[np.unique((tri[:, 0] * n + tri[:, 1]) * n + tri[:, 2], return_index=True)[1]]
    # Edges of the merged complex: those of its faces plus mesh edges whose triangles
    # degenerated in the merge (they are already 1D).
    all_e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    all_e = np.sort(labels[all_e], axis=1)
    all_e = all_e[all_e[:, 0] != all_e[:, 1]]
    all_e = all_e[np.unique(all_e[:, 0] * n + all_e[:, 1], return_index=True)[1]]

    nbrs: list[set[int]] = [set() for _ in range(n)]
    for a, b in all_e.tolist():
        nbrs[a].add(b)
        nbrs[b].add(a)
    node_faces: list[set[int]] = [set() for _ in range(n)]
    face_list: list[tuple[int, int, int] | None] = [tuple(t) for t in tri.tolist()]
    face_of_key: dict[tuple[int, int, int], int] = {}
    for fid, (a, b, c) in enumerate(face_list):
        node_faces[a].add(fid)
        node_faces[b].add(fid)
        node_faces[c].add(fid)
        face_of_key[(a, b, c)] = fid  # tri rows are sorted
    n_faces = len(face_list)
    parent = list(range(n))
    alive = [True] * n  # Python lists: numpy scalar indexing in the loop cost ~15 %
    P = pos.tolist()
    W = weight.tolist()

    def length(a: int, b: int) -> float:
        pa, pb = P[a], P[b]
        dx, dy, dz = pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2]
        return sqrt(dx * dx + dy * dy + dz * dz)

    # the triangles' edges (sorted triples: (a, b), (b, c), (a, c) have i < j) and their
    # lengths, vectorised: the same IEEE operations in the same order as length()
    te = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]])
    te = te[np.unique(te[:, 0] * n + te[:, 1], return_index=True)[1]]
    dv = pos[te[:, 0]] - pos[te[:, 1]]
    tlen = np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1] + dv[:, 2] * dv[:, 2])
    tu, tv, td = te[:, 0].tolist(), te[:, 1].tolist(), tlen.tolist()
    queued: dict[tuple[int, int], float] = dict(zip(zip(tu, tv, strict=True), td, strict=True))
    heap = list(zip(td, tu, tv, strict=True))
    heapq.heapify(heap)

    while n_faces > 0 and heap:
        d, u, v = heapq.heappop(heap)
        if not (alive[u] and alive[v]) or v not in nbrs[u]:
            continue
        if node_faces[u].isdisjoint(node_faces[v]):
            continue  # a skeleton edge now: keep it
        cur = length(u, v)
        if cur > d * (1 + 1e-9) + 1e-300:
            queued[(u, v)] = cur
            heapq.heappush(heap, (cur, u, v))
            continue
        # collapse v into u
        wu, wv = W[u], W[v]
        P[u] = [(P[u][k] * wu + P[v][k] * wv) / (wu + wv) for k in range(3)]
        W[u] = wu + wv
        parent[v] = u
        alive[v] = False
        for fid in list(node_faces[v]):
            f = face_list[fid]
            del face_of_key[f]
            if u in f:
                for x in f:
                    node_faces[x].discard(fid)
                face_list[fid] = None
                n_faces -= 1
                continue
            g = tuple(sorted(u if x == v else x for x in f))
            node_faces[v].discard(fid)
            if g in face_of_key:  # the same triangle exists already: drop the copy
                for x in g:
                    node_faces[x].discard(fid)
                face_list[fid] = None
                n_faces -= 1
            else:
                face_list[fid] = g
                face_of_key[g] = fid
                node_faces[u].add(fid)
        node_faces[v] = set()
        nbrs[u].discard(v)
        for w in nbrs[v]:
            if w != u:
                nbrs[w].discard(v)
                nbrs[w].add(u)
                nbrs[u].add(w)
        nbrs[v] = set()
        # An edge needs a new heap entry only when it got shorter than its queued one (a
        # longer one is re-queued lazily when popped): pushing every edge of u after each
        # collapse made hubs quadratic.
        fu = node_faces[u]
        x0, y0, z0 = P[u]
        for w in nbrs[u]:
            key = (u, w) if u < w else (w, u)
            pw = P[w]  # length(u, w), inlined (the hottest line)
            dx, dy, dz = x0 - pw[0], y0 - pw[1], z0 - pw[2]
            ln = sqrt(dx * dx + dy * dy + dz * dz)
            if ln < queued.get(key, inf) and not fu.isdisjoint(node_faces[w]):
                queued[key] = ln
                heapq.heappush(heap, (ln, key[0], key[1]))

    # resolve the vertex -> node map through the collapse chains
    root = np.asarray(parent, dtype=np.int64)
    for _ in range(64):
        nxt = root[root]
        if np.array_equal(nxt, root):
            break
        root = nxt
    keep = np.flatnonzero(np.asarray(alive, dtype=bool))
    new_index = np.full(n, -1, dtype=np.int64)
    new_index[keep] = np.arange(len(keep))
    nodes = np.asarray(P, dtype=np.float64)[keep]
    edges = sorted({(min(a, b), max(a, b)) for a in keep.tolist() for b in nbrs[a]})
    edges_arr = new_index[np.asarray(edges, dtype=np.int64).reshape(-1, 2)]
    vertex_node = new_index[root[labels]]
    return nodes, edges_arr, vertex_node
