"""MOTION rows as text: (F, C) channel values -> ``bytes``, fixed point, vectorized.

Every formatter here prints the same characters as the reference
:func:`percent_rows`, ``"%.{d}f" % (np.round(v, d) + 0.0)`` per value (``+ 0.0``: no
``-0.000000``), one space between values and ``\\n`` after each row:

* :func:`table_rows` (6 decimals, ``|v| < 10**6``: every BVH this project writes) puts
  each value in a 16-byte slot of four 32-bit words looked up in small digit tables,
  then drops the slots' unused bytes: ~40 ns a value (18,000 frames x 105 channels in
  ~0.08 s);
* :func:`digit_rows` (any ``decimals``, ``|v| * 10**d < 2**53``) fills the digits one
  column at a time by integer division: ~100-160 ns a value;
* :func:`percent_rows` (anything, nan and inf included): Python's %-formatting, ~300 ns
  a value plus a tuple per row.

Why not Python's formatting: its ~0.3 µs a value was a second of an 18,000-frame
``armature motion``; numba would be as fast as the tables but its import and cache load
alone take ~0.4 s of a short command (:mod:`._compiled` keeps a compiled formatter for
motions of many millions of values).

All of them print the integer ``k = rint(v * 10**d)`` with the point put ``d`` digits
from the right: ``np.round(v, d)`` is ``rint(v * 10**d) / 10**d`` and ``%.{d}f`` prints
that quotient back as exactly the digits of ``k`` (``|k| < 2**53``), so the characters
are the same.
"""

from __future__ import annotations

import numpy as np

__all__ = ["format_rows", "table_rows", "digit_rows", "percent_rows"]

_POW10 = 10 ** np.arange(19, dtype=np.int64)
# Values per table_rows pass: its ~15 temporaries then stay in the CPU's L2 cache (about
# 1.5x faster than 10^5 values at once).
_TABLE_BLOCK = 1 << 15


def format_rows(values: np.ndarray, decimals: int) -> bytes:
    """The rows of (R, C) ``values``: the fastest formatter that takes them."""
    text = table_rows(values) if decimals == 6 else digit_rows(values, decimals)
    return percent_rows(values, decimals) if text is None else text


def _digit_tables() -> tuple[np.ndarray, ...]:
    """The 32-bit words (little-endian: first character in the lowest byte) of a slot;
    0 bytes are padding, dropped at the end.

    high: sign slot (0) + the integer part's digits above the last three, leading zeros
    dropped (index ``q // 1000`` < 1000); low: its last three digits and the point
    (index ``q % 1000``, plus 1000 to keep leading zeros when there are higher digits);
    four: four fraction digits; two: two fraction digits and the separator (a space)."""
    n = np.arange(10000)
    d4 = (np.stack([n // 1000, n // 100, n // 10, n], axis=1) % 10 + 48).astype(np.uint8)
    three = d4[:1000, 1:]  # "000" .. "999"
    lead = (np.arange(1000)[:, None] < np.array([100, 10, 1])[None, :])  # a leading zero
    high = np.zeros((1000, 4), np.uint8)
    high[:, 1:] = np.where(lead, 0, three)
    low = np.zeros((2000, 4), np.uint8)
    low[:1000, :3] = np.where(lead & (np.arange(3) < 2), 0, three)  # "0.", "7.", "42."
    low[1000:, :3] = three
    low[:, 3] = ord(".")
    two = np.zeros((100, 4), np.uint8)
    two[:, :2] = d4[:100, 2:]
    two[:, 2] = ord(" ")
    return tuple(t.view("<u4").ravel() for t in (high, low, d4, two))


_HIGH, _LOW, _FOUR, _TWO = _digit_tables()
_MINUS = np.uint32(ord("-"))
_NEWLINE = np.uint32((ord("\n") ^ ord(" ")) << 16)  # turns word 3's separator into "\n"


def table_rows(values: np.ndarray) -> bytes | None:
    """Rows of (R, C) ``values`` with 6 decimals by table look-ups; None when a value is
    not finite or ``|round(v, 6)| >= 10**6`` (7 integer digits do not fit the slot).

    Slot of a value (16 bytes, unused ones 0): ``[-][ddd][ddd.][ffff][ff ]`` -- the sign
    byte, the integer part's higher three digits, its last three and the point, the
    fraction's first four digits, its last two and the separator (``\\n`` ending a row).
    """
    R, C = values.shape
    if R == 0 or C == 0:
        return b"\n" * R
    out = []
    rows = max(1, _TABLE_BLOCK // C)
    for s in range(0, R, rows):
        text = _table_block(values[s:s + rows])
        if text is None:
            return None
        out.append(text)
    return b"".join(out)


def _table_block(values: np.ndarray) -> bytes | None:
    R, C = values.shape
    with np.errstate(invalid="ignore", over="ignore"):
        k = np.rint(values * 1e6)  # exactly the digit formatter's k (as a float)
    a = np.abs(k)
    if not a.max() < 1e12:  # also False for NaN
        return None
    # a < 1e12 is an exact integer: a / 1e6 is correctly rounded and never reaches the
    # next integer (the integer part has at most 6 digits), so floor gives the quotient
    q = np.floor(a / 1e6)
    r = (a - q * 1e6).astype(np.int32).ravel()  # exact: integers below 2**53
    q = q.astype(np.int32).ravel()
    qh = q // 1000
    ql = q - qh * 1000
    ql += 1000 * (qh > 0)
    rh = r // 100
    rl = r - rh * 100
    slot = np.empty((r.size, 4), np.uint32)
    w = _HIGH[qh]
    w |= (k < 0).ravel().view(np.uint8) * _MINUS  # k is -0.0 for a tiny negative: no sign
    slot[:, 0] = w
    slot[:, 1] = _LOW[ql]
    slot[:, 2] = _FOUR[rh]
    w = _TWO[rl]
    w.reshape(R, C)[:, -1] ^= _NEWLINE
    slot[:, 3] = w
    b = slot.view(np.uint8).ravel()
    return b[b != 0].tobytes()


def percent_rows(values: np.ndarray, decimals: int) -> bytes:
    """Python %-formatting of the rows: the reference, and what the vectorized
    formatters decline (nan, inf, magnitudes of 2**53 / 10**decimals and more)."""
    R, C = values.shape
    if C == 0:
        return b"\n" * R
    v = np.round(values, decimals) + 0.0  # + 0.0: no "-0.000000"
    fmt = " ".join([f"%.{decimals}f"] * C)
    return ("\n".join([fmt % tuple(row) for row in v.tolist()]) + "\n").encode("ascii")


def digit_rows(values: np.ndarray, decimals: int) -> bytes | None:
    """Rows of (R, C) ``values`` in fixed point with any ``decimals``, vectorized; None
    if a value is not finite or ``|v| · 10**decimals`` reaches 2**53 (its digits would
    not be exact).

    All fields are laid out at the widest width in a (N, W) byte array, digits filled
    right to left by whole-column integer division, then the unused leading bytes of
    each field are dropped by one boolean mask.
    """
    R, C = values.shape
    if R == 0 or C == 0:
        return b"\n" * R
    with np.errstate(invalid="ignore", over="ignore"):
        k = np.rint(values * 10.0**decimals)
    if not np.isfinite(k).all() or np.abs(k).max() >= 2.0**53:
        return None
    k = k.astype(np.int64).ravel()
    neg = k < 0
    x = np.abs(k)
    frac = decimals + 1 if decimals else 0  # the point and the fraction digits
    whole = x // _POW10[decimals]
    wint = len(str(int(whole.max())))
    nint = np.ones(x.size, dtype=np.int64)  # digits of the integer part (at least one: "0.5")
    for p in range(1, wint):
        nint += whole >= _POW10[p]
    W = 1 + wint + frac + 1  # sign, integer digits, point and fraction, separator
    buf = np.empty((x.size, W), dtype=np.uint8)
    col = W - 2
    for i in range(decimals + wint):
        if i == decimals and decimals:
            buf[:, col] = ord(".")
            col -= 1
        q = x // 10
        buf[:, col] = x - q * 10 + ord("0")
        x = q
        col -= 1
    buf[:, W - 1] = ord(" ")
    buf[C - 1 :: C, W - 1] = ord("\n")
    start = (W - 1 - frac) - nint - neg  # first byte of each field
    where = np.flatnonzero(neg)
    buf[where, start[where]] = ord("-")
    keep = np.arange(W, dtype=np.int64) >= start[:, None]
    return buf.reshape(-1)[keep.reshape(-1)].tobytes()  # a 1-D mask is ~2x faster
