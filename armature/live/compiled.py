"""The per-frame live solve compiled (numba): :mod:`.kernel`'s computations, scalar code.

Why: even vectorized over joints (:mod:`.kernel`), one frame costs ~5 ms of numpy call
overhead (some 700 calls on arrays of a few joints); ten streams at 30 fps would need 1.5
cores for it alone. Compiled, a frame of a 25-joint rig onto a 17-joint skeleton takes a
few tens of microseconds. Nothing here decides anything: the tables (which joint is a
branch, its rest vectors, twist references, retarget keys, rest-pose corrections) are
built by :mod:`.kernel` from the offline code; this module evaluates the same formulas as
``armature.motion.rotations`` (swing, twist_angle, fit_branch, kabsch) and
``armature.retarget`` (min_rotation, _best_rotation) for one frame.
``tests/test_live_core.py`` checks it against :mod:`.kernel` to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_jit = njit(cache=True, nogil=True)


@_jit
def _norm(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@_jit
def _unit(v, eps):
    n = _norm(v)
    out = v.copy()
    if n > eps:
        out /= n
    return out


@_jit
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@_jit
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@_jit
def _axis_angle(axis, angle):
    x, y, z = axis[0], axis[1], axis[2]
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


@_jit
def _swing(a, b):
    """armature.motion.rotations.swing for one pair."""
    axis = _cross(a, b)
    s = _norm(axis)
    c = _dot(a, b)
    if s > 1e-9:
        axis = axis / max(s, 1e-300)
    else:
        helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        axis = _unit(_cross(a, helper), 1e-12)
    return _axis_angle(axis, math.atan2(s, c))


@_jit
def _min_rotation(a, b):
    """armature.retarget.rotations.min_rotation for one pair."""
    c = _dot(a, b)
    v = _cross(a, b)
    if c < -1 + 1e-9:
        helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        p = _unit(_cross(a, helper), 1e-12)
        return 2.0 * np.outer(p, p) - np.eye(3)
    scale = 1.0 / max(1.0 + c, 1e-9)
    r = np.outer(v, v * scale)
    r[0, 0] += c
    r[1, 1] += c
    r[2, 2] += c
    r[0, 1] -= v[2]
    r[0, 2] += v[1]
    r[1, 2] -= v[0]
    r[1, 0] += v[2]
    r[2, 0] -= v[1]
    r[2, 1] += v[0]
    return r


@_jit
def _kabsch(H):
    """Proper rotation maximising trace(Rᵀ H); also H's singular values."""
    U, sv, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    if d == 0:
        d = 1.0
    U = U.copy()
    U[:, 2] *= d
    return U @ Vt, sv


@_jit
def _point(pos, p):
    i, k, w = int(p[0]), int(p[1]), p[2]
    if w == 0.0:
        return pos[i].copy()
    return (1.0 - w) * pos[i] + w * pos[k]


@_jit
def solve_source(track, weight, kind, parent, child, rest, twist, ref, pa, pb, bptr, bidx,
                 brest, bprim, theta, min_sine, full_sine):
    """Global rotations (J, 3, 3) of the rig for one frame; ``theta`` (J,) is the twist
    state, updated in place."""
    J = track.shape[0]
    G = np.empty((J, 3, 3))
    eye = np.eye(3)
    for j in range(J):
        p = parent[j]
        P = G[p] if p >= 0 else eye
        k = kind[j]
        if k == 0:
            G[j] = P
        elif k == 3:  # girdle
            d = _unit(P.T @ (track[child[j]] - track[j]), 1e-12)
            G[j] = P @ _swing(rest[j], d)
        elif k == 2:  # branch: armature.motion.rotations.fit_branch
            lo, hi = bptr[j], bptr[j + 1]
            n = hi - lo
            prim = bprim[j]
            obs = np.empty((n, 3))
            w = np.empty(n)
            for e in range(n):
                obs[e] = _unit(track[bidx[lo + e]] - track[j], 1e-12)
                w[e] = min(weight[bidx[lo + e]], weight[j])
            if prim < 0:
                H = np.zeros((3, 3))
                for e in range(n):
                    H += w[e] * np.outer(obs[e], brest[lo + e])
                G[j] = _kabsch(H)[0]
            else:
                a = obs[prim]
                S = _swing(brest[lo + prim], a)
                num = 0.0
                den = 0.0
                for e in range(n):
                    if e == prim:
                        continue
                    u = S @ brest[lo + e]
                    au = _dot(a, u)
                    num += w[e] * _dot(_cross(a, u), obs[e])
                    den += w[e] * (_dot(u, obs[e]) - au * _dot(a, obs[e]))
                G[j] = _axis_angle(a, math.atan2(num, den)) @ S
        else:  # one child: swing onto the bone, then the twist
            r = rest[j]
            bone = track[child[j]] - track[j]
            if _norm(bone) > 1e-9:
                d = _unit(P.T @ bone, 1e-12)
            else:
                d = r.copy()
            G0 = P @ _swing(r, d)
            if twist[j]:
                s_obs = track[pa[j]] - track[pb[j]]
                s_local = G0.T @ s_obs
                perp = s_local - _dot(s_local, r) * r
                sine = _norm(perp) / max(_norm(s_obs), 1e-12)
                trust = min(max((sine - min_sine) / (full_sine - min_sine), 0.0), 1.0)
                rr = ref[j]
                raw = math.atan2(_dot(_cross(rr, perp), r), _dot(rr, perp))
                step = raw - theta[j]
                step = math.atan2(math.sin(step), math.cos(step))
                theta[j] = theta[j] + trust * step
                G0 = G0 @ _axis_angle(r, theta[j])
            G[j] = G0
    return G


@_jit
def solve_target(pos_s, rot_s, A, kind, parent, driver, post, kptr, krest, kfrom, kto, kw,
                 kprim):
    """Target global rotations (Jt, 3, 3): armature.retarget.align.solve_global_rotations
    for one frame."""
    J = kind.shape[0]
    G = np.empty((J, 3, 3))
    At = A.T
    for j in range(J):
        k = kind[j]
        p = parent[j]
        if k == 0:
            G[j] = G[p] if p >= 0 else np.eye(3)
            continue
        g0 = A @ rot_s[driver[j]] @ post[j]
        if k == 1:
            G[j] = g0
            continue
        lo, hi = kptr[j], kptr[j + 1]
        n = hi - lo
        cur = np.empty((n, 3))
        want = np.empty((n, 3))
        for e in range(n):
            cur[e] = _unit(g0 @ krest[lo + e], 1e-12)
            want[e] = _unit(At @ (_point(pos_s, kto[lo + e]) - _point(pos_s, kfrom[lo + e])), 1e-12)
        prim = kprim[j]
        if n == 1:
            delta = _min_rotation(cur[0], want[0])
        elif prim >= 0:
            r1 = _min_rotation(cur[prim], want[prim])
            nn = want[prim]
            num = 0.0
            den = 0.0
            for e in range(n):
                if e == prim:
                    continue
                c = r1 @ cur[e]
                c = c - _dot(c, nn) * nn
                d = want[e] - _dot(want[e], nn) * nn
                num += kw[lo + e] * _dot(_cross(c, d), nn)
                den += kw[lo + e] * _dot(c, d)
            delta = _axis_angle(nn, math.atan2(num, den)) @ r1
        else:
            H = np.zeros((3, 3))
            for e in range(n):
                H += kw[lo + e] * np.outer(want[e], cur[e])
            delta, sv = _kabsch(H)
            if sv[1] < 1e-6 * max(sv[0], 1e-300):
                best = lo
                for e in range(lo, hi):
                    if kw[e] > kw[best]:
                        best = e
                delta = _min_rotation(cur[best - lo], want[best - lo])
        G[j] = delta @ g0
    return G


@_jit
def straighten(G, offsets, path, turn, u):
    """armature.retarget.align.straighten_torso for one frame, in place on G (J, 3, 3):
    ``path`` is hips, spine…, neck; ``turn`` the joints turned; ``u`` the unit source
    hips → neck direction in the target's world."""
    n = path.shape[0]
    s = G[path[0]] @ offsets[path[1]]
    v = np.zeros(3)
    w = np.zeros(3)
    for i in range(1, n - 1):
        j, c = path[i], path[i + 1]
        b = G[j] @ offsets[c]
        inside = False
        for t in turn:
            if t == j:
                inside = True
        if inside:
            v += b
        else:
            w += b
    r2 = _dot(v, v)
    if not r2 > 0:
        return
    q = s + w
    uq = _dot(u, q)
    t = uq + math.sqrt(max(uq * uq - _dot(q, q) + r2, 0.0))
    rc = _min_rotation(_unit(v, 1e-12), _unit(t * u - q, 1e-12))
    for j in turn:
        G[j] = rc @ G[j]


@_jit
def _quat(m):
    """armature.retarget.rotations.matrix_to_quat for one matrix."""
    sq = np.array([1 + m[0, 0] - m[1, 1] - m[2, 2], 1 - m[0, 0] + m[1, 1] - m[2, 2],
                   1 - m[0, 0] - m[1, 1] + m[2, 2], 1 + m[0, 0] + m[1, 1] + m[2, 2]])
    k = int(np.argmax(sq))
    big = 0.5 * math.sqrt(max(sq[k], 1e-300))
    inv = 0.25 / big
    sx, sy, sz = (m[2, 1] - m[1, 2]) * inv, (m[0, 2] - m[2, 0]) * inv, (m[1, 0] - m[0, 1]) * inv
    pxy, pxz, pyz = (m[0, 1] + m[1, 0]) * inv, (m[0, 2] + m[2, 0]) * inv, (m[1, 2] + m[2, 1]) * inv
    if k == 0:
        q = np.array([big, pxy, pxz, sx])
    elif k == 1:
        q = np.array([pxy, big, pyz, sy])
    elif k == 2:
        q = np.array([pxz, pyz, big, sz])
    else:
        q = np.array([sx, sy, sz, big])
    q /= math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[3] < 0:
        q = -q
    return q


@_jit
def fk_and_locals(G, parents, offsets, root):
    """(positions (J, 3) with ``root`` at the origin and other roots at their OFFSET,
    local rotations as quaternions (J, 4) x y z w) of a skeleton posed by globals G."""
    J = G.shape[0]
    P = np.zeros((J, 3))
    Q = np.empty((J, 4))
    for j in range(J):
        p = parents[j]
        if p >= 0:
            P[j] = P[p] + G[p] @ offsets[j]
            Q[j] = _quat(G[p].T @ G[j])
        else:
            if j != root:
                P[j] = offsets[j]
            Q[j] = _quat(G[j])
    return P, Q
