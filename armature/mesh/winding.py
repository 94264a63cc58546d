"""Generalized winding numbers of triangle soups (Jacobson et al. 2013), fast (Barill et al.
2018, "Fast winding numbers for soups and clouds").

The winding number of a closed, outward-oriented surface at a point is 1 inside and 0
outside; for an open or multi-piece one (a robe open at the hem, a head open at the neck,
clothes over a body) it degrades gracefully: about the fraction of the view sphere the
surface closes around the point (a robe's inside reads ~0.8, the air between two legs ~0).
``> 0.5`` is the robust inside test the weights' voxel solid uses.

Each point sums the signed solid angles of the triangles (van Oosterom–Strackee), except
that a cluster of triangles far from the point (farther than ``BETA`` times the cluster's
radius) counts as one dipole: its area-weighted normal seen from its area-weighted centre.
The clusters are the nodes of a bounding-volume hierarchy over the triangles' centroids
(runs of their Morton order, halved), so a query costs about log(F) cluster visits
instead of F triangles.

Why our own: no BSD/MIT library on PyPI computes fast winding numbers for soups (libigl's
Python binding has it, but libigl's copyleft part may not ship in the product); this is
about 150 lines of numba.
"""

from __future__ import annotations

import numpy as np

#: A cluster counts as a dipole from farther than BETA times its radius (Barill et al.'s
#: choice: the error of the first-order expansion then stays below about 1 %).
BETA = 2.0
#: Triangles per leaf of the hierarchy.
LEAF = 8

_kernels: dict = {}


def _jit():
    if not _kernels:
        import numba

        global _solid_angle  # the kernels below call it: compiled first, as what they see
        jit = numba.njit(cache=True, nogil=True)
        _solid_angle = jit(_solid_angle)
        _kernels["build"] = jit(_build_py)
        _kernels["query"] = jit(_query_py)
        _kernels["exact"] = jit(_exact_py)
    return _kernels


def _solid_angle(tri, t, px, py, pz):
    """Triangle ``t``'s signed solid angle seen from (px, py, pz), over 2 pi (van
    Oosterom–Strackee): its share of the winding number there."""
    ax = tri[t, 0, 0] - px
    ay = tri[t, 0, 1] - py
    az = tri[t, 0, 2] - pz
    bx = tri[t, 1, 0] - px
    by = tri[t, 1, 1] - py
    bz = tri[t, 1, 2] - pz
    cx = tri[t, 2, 0] - px
    cy = tri[t, 2, 1] - py
    cz = tri[t, 2, 2] - pz
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    det = (ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx)
           + az * (bx * cy - by * cx))
    den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
           + (bx * cx + by * cy + bz * cz) * la + (cx * ax + cy * ay + cz * az) * lb)
    return np.arctan2(det, den) / (2.0 * np.pi)


def _exact_py(P, tri):
    """Every triangle's share summed at each point, in order (no dipoles)."""
    out = np.zeros(P.shape[0])
    for i in range(P.shape[0]):
        w = 0.0
        for t in range(tri.shape[0]):
            w += _solid_angle(tri, t, P[i, 0], P[i, 1], P[i, 2])
        out[i] = w
    return out


def _morton_order(cent):
    """Triangle order along a Z-order (Morton) curve of the centroids, 10 bits per axis:
    contiguous runs of it are compact clusters, so halving index ranges builds the
    hierarchy in linear time (an "LBVH") instead of sorting at every node."""
    lo = cent.min(axis=0)
    span = float(np.ptp(cent, axis=0).max()) or 1.0
    q = np.clip(((cent - lo) / span * 1023.0).astype(np.int64), 0, 1023)
    code = np.zeros(len(cent), dtype=np.int64)
    for bit in range(10):
        for k in range(3):
            code |= ((q[:, k] >> bit) & 1) << (3 * bit + (2 - k))
    return np.argsort(code, kind="stable")


def _build_py(cent, tri, order, leaf):
    """Hierarchy over the triangles in ``order`` by halving index ranges. Returns (order,
    per node: first, count, left, right (-1 for leaves), centre (3), area normal (3),
    radius)."""
    T = cent.shape[0]
    cap = 2 * T + 1  # halving leaves at least leaf/2 + 1 triangles per leaf
    first = np.zeros(cap, np.int64)
    count = np.zeros(cap, np.int64)
    left = -np.ones(cap, np.int64)
    right = -np.ones(cap, np.int64)
    count[0] = T
    n = 1
    for node in range(cap):  # breadth first: children are always appended after
        if node >= n:
            break
        c = count[node]
        if c <= leaf:
            continue
        h = c // 2
        left[node], right[node] = n, n + 1
        first[n], count[n] = first[node], h
        first[n + 1], count[n + 1] = first[node] + h, c - h
        n += 2
    # per-triangle area vectors, then per node: area-weighted centre and normal, radius
    # over the triangles' corners (each level of the tree visits every triangle once)
    an = np.zeros((T, 3))
    ar = np.zeros(T)
    for t in range(T):
        e1x = tri[t, 1, 0] - tri[t, 0, 0]
        e1y = tri[t, 1, 1] - tri[t, 0, 1]
        e1z = tri[t, 1, 2] - tri[t, 0, 2]
        e2x = tri[t, 2, 0] - tri[t, 0, 0]
        e2y = tri[t, 2, 1] - tri[t, 0, 1]
        e2z = tri[t, 2, 2] - tri[t, 0, 2]
        an[t, 0] = 0.5 * (e1y * e2z - e1z * e2y)
        an[t, 1] = 0.5 * (e1z * e2x - e1x * e2z)
        an[t, 2] = 0.5 * (e1x * e2y - e1y * e2x)
        ar[t] = np.sqrt(an[t, 0] ** 2 + an[t, 1] ** 2 + an[t, 2] ** 2)
    centre = np.zeros((n, 3))
    normal = np.zeros((n, 3))
    radius = np.zeros(n)
    for node in range(n):
        f, c = first[node], count[node]
        area = 0.0
        for i in range(f, f + c):
            t = order[i]
            for k in range(3):
                normal[node, k] += an[t, k]
                centre[node, k] += ar[t] * cent[t, k]
            area += ar[t]
        for k in range(3):
            centre[node, k] = centre[node, k] / area if area > 0 else cent[order[f], k]
        r = 0.0
        for i in range(f, f + c):
            t = order[i]
            for q in range(3):
                d = ((tri[t, q, 0] - centre[node, 0]) ** 2 + (tri[t, q, 1] - centre[node, 1]) ** 2
                     + (tri[t, q, 2] - centre[node, 2]) ** 2)
                if d > r:
                    r = d
        radius[node] = np.sqrt(r)
    return (order, first[:n], count[:n], left[:n], right[:n], centre, normal, radius)


def _query_py(P, tri, order, first, count, left, right, centre, normal, radius, beta):
    out = np.zeros(P.shape[0])
    stack = np.zeros(256, np.int64)
    inv4pi = 1.0 / (4.0 * np.pi)
    for i in range(P.shape[0]):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        w = 0.0
        top = 1
        stack[0] = 0
        while top > 0:
            top -= 1
            node = stack[top]
            dx = centre[node, 0] - px
            dy = centre[node, 1] - py
            dz = centre[node, 2] - pz
            d2 = dx * dx + dy * dy + dz * dz
            r = radius[node]
            if d2 > (beta * r) ** 2:
                d3 = d2 * np.sqrt(d2)
                w += (dx * normal[node, 0] + dy * normal[node, 1] + dz * normal[node, 2]) / d3 * inv4pi
                continue
            if left[node] < 0:
                for j in range(first[node], first[node] + count[node]):
                    w += _solid_angle(tri, order[j], px, py, pz)
                continue
            if top + 2 > stack.shape[0]:
                stack = np.concatenate((stack, np.zeros(stack.shape[0], np.int64)))
            stack[top] = left[node]
            stack[top + 1] = right[node]
            top += 2
        out[i] = w
    return out


class WindingField:
    """Winding numbers of one triangle soup at any points: ``WindingField(V, F)(points)``.

    vertices (V, 3), faces (F, 3) int; the hierarchy is built once (about 20 ms for 30k
    triangles) and each query point costs about a hundred cluster visits.
    """

    def __init__(self, vertices, faces):
        k = _jit()
        self.tri = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[np.asarray(faces)])
        cent = np.ascontiguousarray(self.tri.mean(axis=1))
        self.tree = (k["build"](cent, self.tri, _morton_order(cent), LEAF)
                     if len(cent) else None)

    def __call__(self, points) -> np.ndarray:
        P = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        if self.tree is None or len(P) == 0:
            return np.zeros(len(P))
        return _jit()["query"](P, self.tri, *self.tree, BETA)


def exact_winding_numbers(vertices, faces, points) -> np.ndarray:
    """(N,) winding number at each point summed over every triangle (no far-field
    approximation: what a point-in-solid test right at the surface needs), compiled."""
    P = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    tri = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64)[np.asarray(faces)])
    return _jit()["exact"](P, tri)


def winding_numbers(vertices, faces, points) -> np.ndarray:
    """(N,) winding number of the soup (vertices, faces) at each of ``points`` (N, 3)."""
    return WindingField(vertices, faces)(points)
