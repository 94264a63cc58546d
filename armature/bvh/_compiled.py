"""Compiled (numba) kernels for large BVH files: MOTION parsing, Euler → quaternion, the
check of read angles, and forward kinematics.

Why not numpy alone: ``np.fromstring`` goes through a locale-safe ``strtod`` per value, about
110 ns each here -- 2 s for a 100k-frame, 60-joint file, most of the 3 s budget for read +
FK. This single pass over the bytes parses decimal numbers with the exact "Clinger fast
path" (an integer mantissa below 2**53 times or divided by an exact power of ten <= 1e22:
one correctly rounded IEEE operation, so the result is bit-identical to ``strtod``) and
checks every row's length on the way. Anything outside that fast path (more than 15-16
significant digits, big exponents) makes it give up, and the caller falls back to numpy.

Forward kinematics is fused the same way: numpy's version allocates ~30 (F,)
temporaries per joint, and at 100k frames their page faults cost more than the
arithmetic (1.3-1.8 s of CPU against ~0.1 s compiled).

The Euler kernel fuses the per-axis quaternion products of every joint into one pass
(numpy needs ~20 temporaries per joint). The formatter prints ``round(v · 10^d)`` as
digits -- the same characters as ``"%.{d}f" % np.round(v, d)`` -- at ~25 ns a value,
against ~110 ns for the vectorized numpy formatter of :mod:`armature.bvh.write`; that
one is used below a few million values, where numba's ~0.4 s of import and cache load
would cost more than it saves (an 18,000-frame ``armature motion`` run).

numba is imported lazily (it costs ~0.3 s) and only for inputs big enough to pay off; the
compiled functions are cached on disk (``cache=True``).
"""

from __future__ import annotations

import numpy as np

OK, BAD_COUNT, BAD_TOKEN, NEEDS_SLOW, FULL = 0, 1, 2, 3, 4

_kernels: dict = {}


def _get_kernel(name: str = "parse"):
    if not _kernels:
        import numba

        jit = numba.njit(cache=True, nogil=True)
        _kernels["parse"] = jit(_parse_rows_py)
        _kernels["euler"] = jit(_euler_to_quat_py)
        _kernels["format"] = jit(_format_rows_py)
        _kernels["match"] = jit(_angles_match_py)
        _kernels["fk"] = jit(_fk_py)
    return _kernels[name]


def available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def parse_rows(data: bytes, start: int, C: int, rows_hint: int = 0) -> tuple[np.ndarray | None, int, int]:
    """Parse ``data[start:]`` (no copy) as whitespace-separated rows of ``C`` numbers, one
    row per non-blank line; ``rows_hint`` (the header's frame count) sizes the output, which
    is re-sized and re-parsed only if the file has more rows.

    Returns ``(values, status, line)``: on OK the (R, C) values, a transposed view of a
    column-major buffer (each channel contiguous, as the Motion builder reads them); on
    BAD_COUNT / BAD_TOKEN the 0-based index (from ``start``) of the first offending line;
    on NEEDS_SLOW a number outside the exact fast path was met (values None).
    """
    buf = np.frombuffer(data, dtype=np.uint8, offset=start)
    # a row takes at least 2 bytes per value: bounds a lying header's count
    most = (len(data) - start) // (2 * C) + 1
    cap = min(rows_hint + 2, most) if rows_hint > 0 else data.count(b"\n", start) + 1
    while True:
        out = np.empty((C, cap), dtype=np.float64)
        rows, status, line = _get_kernel("parse")(buf, C, out, _POW10)
        if status == FULL:
            cap = data.count(b"\n", start) + 1
            continue
        if status != OK:
            return None, int(status), int(line)
        return out[:, :rows].T, OK, 0


_POW10 = 10.0 ** np.arange(23)


def _parse_rows_py(buf, C, out, pow10):  # compiled by numba; plain Python otherwise
    n = buf.shape[0]
    i = 0
    line = 0
    row = 0
    col = 0
    while i < n:
        ch = buf[i]
        if ch == 10:  # '\n'
            if col != 0:
                if col != C:
                    return row, BAD_COUNT, line
                row += 1
                col = 0
            line += 1
            i += 1
            continue
        if ch == 32 or ch == 9 or ch == 13 or ch == 11 or ch == 12:
            i += 1
            continue
        if col == C:
            return row, BAD_COUNT, line
        if row == out.shape[1]:
            return row, FULL, line
        neg = False
        if ch == 45 or ch == 43:  # '-' '+'
            neg = ch == 45
            i += 1
        mant = 0
        nd = 0  # significant digits taken into mant
        exp10 = 0
        digits = 0
        while i < n and 48 <= buf[i] <= 57:
            d = buf[i] - 48
            if mant != 0 or d != 0:
                nd += 1
            mant = mant * 10 + d
            digits += 1
            i += 1
        if i < n and buf[i] == 46:  # '.'
            i += 1
            while i < n and 48 <= buf[i] <= 57:
                d = buf[i] - 48
                if mant != 0 or d != 0:
                    nd += 1
                mant = mant * 10 + d
                exp10 -= 1
                digits += 1
                i += 1
        if digits == 0:
            return row, BAD_TOKEN, line
        if nd > 18:
            return row, NEEDS_SLOW, line
        if i < n and (buf[i] == 101 or buf[i] == 69):  # 'e' 'E'
            i += 1
            eneg = False
            if i < n and (buf[i] == 45 or buf[i] == 43):
                eneg = buf[i] == 45
                i += 1
            e = 0
            ed = 0
            while i < n and 48 <= buf[i] <= 57:
                if e < 100000:
                    e = e * 10 + (buf[i] - 48)
                ed += 1
                i += 1
            if ed == 0:
                return row, BAD_TOKEN, line
            exp10 += -e if eneg else e
        if i < n:
            c2 = buf[i]
            if not (c2 == 32 or c2 == 9 or c2 == 10 or c2 == 13 or c2 == 11 or c2 == 12):
                return row, BAD_TOKEN, line
        if mant >= 9007199254740992:  # 2**53: not exact as a double
            return row, NEEDS_SLOW, line
        if mant == 0:
            v = 0.0
        elif 0 <= exp10 <= 22:
            v = mant * pow10[exp10]
        elif -22 <= exp10 < 0:
            v = mant / pow10[-exp10]
        else:
            return row, NEEDS_SLOW, line
        out[col, row] = -v if neg else v
        col += 1
    if col != 0:
        if col != C:
            return row, BAD_COUNT, line
        row += 1
    return row, OK, line


def euler_columns_to_quat(cols: np.ndarray, rot_cols: np.ndarray, axes: np.ndarray, out: np.ndarray) -> None:
    """Quaternions of every joint from its rotation-channel columns, in one compiled pass.

    cols:     (C, F) channel values (degrees for rotation channels), C-contiguous.
    rot_cols: (J, 3) column of each joint's 1st/2nd/3rd rotation channel, -1 if absent.
    axes:     (J, 3) axis (0 = X, 1 = Y, 2 = Z) of those channels.
    out:      (J, 4, F) receives x, y, z, w; identity for joints without rotation channels.
    The product is intrinsic (``R = R1 · R2 · R3``), like ``euler.euler_to_quat``.
    """
    _get_kernel("euler")(cols, rot_cols.astype(np.int64), axes.astype(np.int64), out)


def _euler_to_quat_py(cols, rot_cols, axes, out):  # compiled by numba
    J = rot_cols.shape[0]
    F = cols.shape[1]
    half = np.pi / 360.0
    for j in range(J):
        for f in range(F):
            x = 0.0
            y = 0.0
            z = 0.0
            w = 1.0
            for r in range(3):
                c0 = rot_cols[j, r]
                if c0 < 0:
                    break
                h = cols[c0, f] * half
                s = np.sin(h)
                c = np.cos(h)
                a = axes[j, r]
                if a == 0:
                    x, y, z, w = x * c + w * s, y * c + z * s, z * c - y * s, w * c - x * s
                elif a == 1:
                    x, y, z, w = x * c - z * s, y * c + w * s, z * c + x * s, w * c - y * s
                else:
                    x, y, z, w = x * c + y * s, y * c - x * s, z * c + w * s, w * c - z * s
            out[j, 0, f] = x
            out[j, 1, f] = y
            out[j, 2, f] = z
            out[j, 3, f] = w


def format_rows(values: np.ndarray, decimals: int) -> bytes | None:
    """The (F, C) values as text rows: ``decimals`` digits after the point, one space
    between values, ``\n`` after each row, no ``-0``. None when a value is too large for
    exact integer digits (|v| · 10^decimals ≥ 2^53) or not finite: use Python then."""
    F, C = values.shape
    with np.errstate(invalid="ignore", over="ignore"):
        k = np.rint(values * 10.0**decimals)
    if not np.isfinite(k).all() or (k.size and np.abs(k).max() >= 2.0**53):
        return None
    k = k.astype(np.int64)
    width = len(str(int(np.abs(k).max()))) if k.size else 1
    out = np.empty(F * (C * (max(width, decimals + 1) + 3) + 1), dtype=np.uint8)
    n = _get_kernel("format")(k, decimals, out)
    return out[:n].tobytes()


def _format_rows_py(k, decimals, out):  # compiled by numba
    F, C = k.shape
    scale = 1
    for _ in range(decimals):
        scale *= 10
    digits = np.empty(24, dtype=np.uint8)
    p = 0
    for f in range(F):
        for c in range(C):
            if c > 0:
                out[p] = 32
                p += 1
            v = k[f, c]
            if v < 0:
                out[p] = 45
                p += 1
                v = -v
            ip = v // scale
            fp = v - ip * scale
            nd = 0
            while True:
                digits[nd] = 48 + ip % 10
                nd += 1
                ip //= 10
                if ip == 0:
                    break
            for i in range(nd - 1, -1, -1):
                out[p] = digits[i]
                p += 1
            if decimals > 0:
                out[p] = 46
                p += 1
                for i in range(decimals - 1, -1, -1):
                    out[p + i] = 48 + fp % 10
                    fp //= 10
                p += decimals
        out[p] = 10
        p += 1
    return p


def angles_match(angles: np.ndarray, rotations: np.ndarray, axes: np.ndarray, nax: np.ndarray,
                 tol: float = 1e-12) -> np.ndarray:
    """(J,) bool: joint j's (F, J, 3) Euler angles (degrees, its first ``nax[j]`` axes
    ``axes[j]``, intrinsic) give its (F, J, 4) quaternions to ``tol`` in every component,
    up to sign, on every frame. ``nax[j] == 0`` means "do not check" (False). Any layout."""
    ok = np.zeros(angles.shape[1], dtype=np.bool_)
    _get_kernel("match")(angles, rotations, axes.astype(np.int64), nax.astype(np.int64), tol, ok)
    return ok


def _angles_match_py(angles, rotations, axes, nax, tol, ok):  # compiled by numba
    F, J = angles.shape[0], angles.shape[1]
    half = np.pi / 360.0
    for j in range(J):
        if nax[j] == 0:
            continue
        good = True
        for f in range(F):
            x = 0.0
            y = 0.0
            z = 0.0
            w = 1.0
            for r in range(nax[j]):
                h = angles[f, j, r] * half
                s = np.sin(h)
                c = np.cos(h)
                a = axes[j, r]
                if a == 0:
                    x, y, z, w = x * c + w * s, y * c + z * s, z * c - y * s, w * c - x * s
                elif a == 1:
                    x, y, z, w = x * c - z * s, y * c + w * s, z * c + x * s, w * c - y * s
                else:
                    x, y, z, w = x * c + y * s, y * c - x * s, z * c + w * s, w * c - z * s
            qx = rotations[f, j, 0]
            qy = rotations[f, j, 1]
            qz = rotations[f, j, 2]
            qw = rotations[f, j, 3]
            dp = max(abs(x - qx), abs(y - qy), abs(z - qz), abs(w - qw))
            dm = max(abs(x + qx), abs(y + qy), abs(z + qz), abs(w + qw))
            if min(dp, dm) > tol:
                good = False
                break
        ok[j] = good


def forward_kinematics(local_r: np.ndarray, local_t: np.ndarray, parents: np.ndarray,
                       glob_r: np.ndarray, glob_p: np.ndarray) -> None:
    """Global rotations / positions, (J, 4, F) and (J, 3, F), from local ones of the same
    shapes (any memory layout); ``parents[j] < j``. See ``fk.forward_kinematics``."""
    _get_kernel("fk")(local_r, local_t, parents.astype(np.int64), glob_r, glob_p)


def _fk_py(lr, lt, parents, gr, gp):  # compiled by numba
    J = lr.shape[0]
    F = lr.shape[2]
    for j in range(J):
        p = parents[j]
        if p < 0:
            for f in range(F):
                for i in range(4):
                    gr[j, i, f] = lr[j, i, f]
                for i in range(3):
                    gp[j, i, f] = lt[j, i, f]
            continue
        for f in range(F):
            ax = gr[p, 0, f]
            ay = gr[p, 1, f]
            az = gr[p, 2, f]
            aw = gr[p, 3, f]
            bx = lr[j, 0, f]
            by = lr[j, 1, f]
            bz = lr[j, 2, f]
            bw = lr[j, 3, f]
            gr[j, 0, f] = aw * bx + ax * bw + ay * bz - az * by
            gr[j, 1, f] = aw * by - ax * bz + ay * bw + az * bx
            gr[j, 2, f] = aw * bz + ax * by - ay * bx + az * bw
            gr[j, 3, f] = aw * bw - ax * bx - ay * by - az * bz
            vx = lt[j, 0, f]
            vy = lt[j, 1, f]
            vz = lt[j, 2, f]
            tx = 2.0 * (ay * vz - az * vy)
            ty = 2.0 * (az * vx - ax * vz)
            tz = 2.0 * (ax * vy - ay * vx)
            gp[j, 0, f] = gp[p, 0, f] + vx + aw * tx + (ay * tz - az * ty)
            gp[j, 1, f] = gp[p, 1, f] + vy + aw * ty + (az * tx - ax * tz)
            gp[j, 2, f] = gp[p, 2, f] + vz + aw * tz + (ax * ty - ay * tx)
