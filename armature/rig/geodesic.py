"""Distances from each joint's bones to every vertex, measured through the character's
solid (:mod:`armature.rig.voxels`): a path may not leave the body, so the left leg is far
from the right knee even where the knees touch, and a hanging arm is far from the hip it
rests on — the leaks of straight-line distances and of diffusion over an envelope.

Cells are joined to their 26 neighbours (edge lengths 1, √2, √3 cells); the distances are
Dijkstra's over that graph, seeded at the cells around each bone with the exact distance
from the bone to the cell's centre (so a bone between cell centres starts at its true
offset, and a bone through a hollow limb, whose shell alone is solid, enters it straight
through the cavity).

Work is kept near O(cells): one pass from every bone at once labels each cell with its
nearest joint; then each joint's own distances are computed only over the cells labelled
with it or with a joint next to it in the skeleton (parent, children): the only distances
the blend across a joint needs (:mod:`armature.rig.falloff`). A vertex takes the best of
the solid cells around it plus the straight step from the vertex to that cell's centre.

Why our own Dijkstra (numba) and not scipy.sparse.csgraph: scipy needs the graph as a
matrix (26 edges per cell built and stored for each call) and has no restriction to a
region; here the grid is the graph. ~40 lines.
"""

from __future__ import annotations

import numpy as np

_kernels: dict = {}

OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                    if (i, j, k) != (0, 0, 0)], dtype=np.int64)


def _jit():
    if not _kernels:
        import numba

        _kernels["dijkstra"] = numba.njit(cache=True, nogil=True)(_dijkstra_py)
    return _kernels["dijkstra"]


def _dijkstra_py(ids, coords, offs, lens, seed_node, seed_dist, seed_label, allowed):
    """Multi-source Dijkstra on the grid graph. ids: grid of node index (-1: not solid);
    coords (N, 3); offs (26, 3) / lens (26,): neighbour steps and their lengths; seeds: node,
    start distance and label; allowed (N,): the nodes a path may use. Returns (dist (N,),
    label (N,)) — inf and -1 where unreachable."""
    N = coords.shape[0]
    dist = np.full(N, np.inf)
    label = np.full(N, -1, np.int64)
    cap = max(16, 4 * seed_node.shape[0])
    hk = np.empty(cap)
    hn = np.empty(cap, np.int64)
    size = 0
    for s in range(seed_node.shape[0]):
        v = seed_node[s]
        if seed_dist[s] < dist[v]:
            dist[v] = seed_dist[s]
            label[v] = seed_label[s]
    for v in range(N):
        if dist[v] < np.inf:
            if size == cap:
                cap *= 2
                hk = np.concatenate((hk, np.empty(cap - hk.shape[0])))
                hn = np.concatenate((hn, np.empty(cap - hn.shape[0], np.int64)))
            # push (sift up)
            i = size
            size += 1
            while i > 0:
                p = (i - 1) // 2
                if hk[p] <= dist[v]:
                    break
                hk[i], hn[i] = hk[p], hn[p]
                i = p
            hk[i], hn[i] = dist[v], v
    nx, ny, nz = ids.shape
    while size > 0:
        key, v = hk[0], hn[0]
        size -= 1
        # pop (sift down the last element)
        lk, ln = hk[size], hn[size]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= size:
                break
            if c + 1 < size and hk[c + 1] < hk[c]:
                c += 1
            if hk[c] >= lk:
                break
            hk[i], hn[i] = hk[c], hn[c]
            i = c
        if size > 0:
            hk[i], hn[i] = lk, ln
        if key > dist[v]:
            continue  # a stale entry
        x, y, z = coords[v, 0], coords[v, 1], coords[v, 2]
        for o in range(offs.shape[0]):
            a, b, c = x + offs[o, 0], y + offs[o, 1], z + offs[o, 2]
            if a < 0 or b < 0 or c < 0 or a >= nx or b >= ny or c >= nz:
                continue
            u = ids[a, b, c]
            if u < 0 or not allowed[u]:
                continue
            nd = key + lens[o]
            if nd < dist[u]:
                dist[u] = nd
                label[u] = label[v]
                if size == cap:
                    cap *= 2
                    hk = np.concatenate((hk, np.empty(cap - hk.shape[0])))
                    hn = np.concatenate((hn, np.empty(cap - hn.shape[0], np.int64)))
                i = size
                size += 1
                while i > 0:
                    p = (i - 1) // 2
                    if hk[p] <= nd:
                        break
                    hk[i], hn[i] = hk[p], hn[p]
                    i = p
                hk[i], hn[i] = nd, u
    return dist, label


def bone_seeds(centres, tree, a, b, owner, num_joints, spacing, k=8):
    """Seed cells of every joint: each bone sample (every ``spacing`` along the joint's
    segments) seeds its ``k`` nearest solid cells at their distance from the sample.
    Returns (node, distance, joint) arrays, the best distance per (cell, joint)."""
    nodes, dists, joints = [], [], []
    for s in range(len(a)):
        length = float(np.linalg.norm(b[s] - a[s]))
        n = max(int(np.ceil(length / spacing)), 1)
        t = np.linspace(0.0, 1.0, n + 1)
        pts = a[s] + t[:, None] * (b[s] - a[s])
        d, i = tree.query(pts, k=min(k, len(centres)))
        nodes.append(np.asarray(i).reshape(-1))
        dists.append(np.asarray(d).reshape(-1))
        joints.append(np.full(np.asarray(i).size, owner[s]))
    node = np.concatenate(nodes)
    dist = np.concatenate(dists)
    joint = np.concatenate(joints)
    key = joint * len(centres) + node
    order = np.lexsort((dist, key))
    key, node, dist, joint = key[order], node[order], dist[order], joint[order]
    first = np.ones(len(key), dtype=bool)
    first[1:] = key[1:] != key[:-1]
    del num_joints
    return node[first], dist[first], joint[first]


class SolidGraph:
    """The solid cells of a :class:`~armature.rig.voxels.VoxelSolid` as a graph."""

    def __init__(self, vox):
        from scipy.spatial import cKDTree

        self.vox = vox
        self.coords = np.argwhere(vox.solid)
        self.ids = np.full(vox.solid.shape, -1, dtype=np.int64)
        self.ids[tuple(self.coords.T)] = np.arange(len(self.coords))
        self.centres = vox.centres(self.coords)
        self.tree = cKDTree(self.centres)
        self.lens = np.linalg.norm(OFFSETS, axis=1) * vox.cell

    def dijkstra(self, node, dist, label, allowed=None):
        if allowed is None:
            allowed = np.ones(len(self.coords), dtype=bool)
        return _jit()(self.ids, self.coords, OFFSETS, self.lens, np.asarray(node, np.int64),
                      np.asarray(dist, np.float64), np.asarray(label, np.int64), allowed)


def joint_distances(graph: SolidGraph, a, b, owner, parents) -> tuple[np.ndarray, np.ndarray]:
    """(J, N) distance of every solid cell from each joint's bones through the solid (inf
    where not computed: beyond the cells of the joint and its skeleton neighbours), and
    (N,) the nearest joint of each cell."""
    J = len(parents)
    node, dist, joint = bone_seeds(graph.centres, graph.tree, a, b, owner, J,
                                   0.5 * graph.vox.cell)
    _, nearest = graph.dijkstra(node, dist, joint)
    D = np.full((J, len(graph.coords)), np.inf)
    parents = np.asarray(parents)
    for j in range(J):
        mine = joint == j
        if not mine.any():
            continue
        near = {j, *np.flatnonzero(parents == j).tolist()}
        if parents[j] >= 0:
            near.add(int(parents[j]))
        allowed = np.isin(nearest, list(near))
        allowed[node[mine]] = True
        D[j], _ = graph.dijkstra(node[mine], dist[mine], joint[mine], allowed)
    return D, nearest


def vertex_distances(graph: SolidGraph, D: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(V, J) distances of ``points`` from each joint: the best over the solid cells whose
    centres surround the point (the 8 nearest cell centres) of the cell's distance plus the
    straight step to it; a point with none of them solid takes its nearest solid cell."""
    vox = graph.vox
    g = (points - vox.origin) / vox.cell - 0.5
    base = np.floor(g).astype(np.int64)
    shape = np.array(vox.solid.shape)
    best = np.full((len(points), D.shape[0]), np.inf)
    for o in ((0, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 1), (1, 0, 0), (1, 0, 1), (1, 1, 0),
              (1, 1, 1)):
        q = np.clip(base + np.array(o), 0, shape - 1)
        cell = graph.ids[q[:, 0], q[:, 1], q[:, 2]]
        ok = cell >= 0
        step = np.linalg.norm(points[ok] - graph.centres[cell[ok]], axis=1)
        best[ok] = np.minimum(best[ok], D[:, cell[ok]].T + step[:, None])
    lost = ~np.isfinite(best).any(axis=1)
    if lost.any():
        d, cell = graph.tree.query(points[lost])
        best[lost] = D[:, cell].T + d[:, None]
    return best
