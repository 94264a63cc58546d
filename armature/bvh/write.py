"""Writing a :class:`~armature.bvh.model.Motion` as BVH text.

The output is deterministic: tab indentation, ``\\n`` line ends, joints depth-first in
index order, every number in fixed-point with ``decimals`` digits (6 by default: a
read→write→read round trip moves no channel by more than 5e-7, in degrees or file units),
``-0`` printed as ``0``. Euler angles are continuous across frames (see
:mod:`armature.bvh.euler`); angles read from a file are written back unchanged.
Files are written atomically (nothing half-written is left on failure).

Speed: the MOTION rows are printed by the vectorized fixed-point formatters of
:mod:`.rows` (the compiled one of :mod:`._compiled` from 5M values on), a block of
frames at a time streamed to the file, so a long motion is never held as one giant
string.
"""

from __future__ import annotations

import os

import numpy as np

from armature.bvh import _compiled
from armature.bvh.euler import motion_euler
from armature.bvh.model import POSITION_CHANNELS, Motion, Skeleton
from armature.bvh.ops import set_rotation_order
from armature.bvh.rows import format_rows
from armature.fileio import atomic_output

__all__ = ["format_bvh", "write_bvh", "write_bvh_blocks", "channel_values"]

# Values formatted per block: bounds the formatter's scratch memory (~20 bytes a value).
_BLOCK_VALUES = 1 << 17
# From this many values on, rows are formatted by the compiled kernel (same characters,
# ~25 ns a value against the digit tables' ~45) in larger blocks: from 5M when numba is
# loaded already (a big file was read with the compiled parser), else from 20M, where
# it saves more than its ~0.4 s of import and cache load.
_COMPILED_MIN_VALUES = 5_000_000
_COMPILED_COLD_MIN_VALUES = 20_000_000
_COMPILED_BLOCK_VALUES = 1 << 20


def write_bvh(
    motion: Motion,
    path: str | os.PathLike,
    order: str | dict | None = None,
    decimals: int = 6,
) -> None:
    """Write ``motion`` to ``path`` atomically.

    order: None keeps each joint's rotation order; a string such as ``"ZXY"`` sets it for
    every joint with rotation channels; a dict ``{joint name or index: order}`` sets it per
    joint (a joint without rotation channels gains them).
    decimals: digits after the decimal point for every number (default 6).
    """
    header, values = _format_parts(motion, order, decimals)
    with atomic_output(path, "wb") as f:
        f.write(header.encode("utf-8"))
        for block in _row_blocks(values, decimals):
            f.write(block)


def format_bvh(motion: Motion, order: str | dict | None = None, decimals: int = 6) -> str:
    """The BVH text of ``motion`` (see :func:`write_bvh` for ``order`` and ``decimals``)."""
    header, values = _format_parts(motion, order, decimals)
    return header + b"".join(_row_blocks(values, decimals)).decode("ascii")


def _format_parts(motion: Motion, order, decimals: int) -> tuple[str, np.ndarray]:
    """(header text, (F, C) channel values)."""
    decimals = int(decimals)
    if not 0 <= decimals <= 15:
        raise ValueError(f"decimals must be between 0 and 15, got {decimals}")
    if order is not None:
        motion = set_rotation_order(motion, order)
    values = channel_values(motion)
    skel = motion.skeleton
    header = "".join([
        "HIERARCHY\n",
        _format_hierarchy(skel, decimals),
        f"MOTION\nFrames: {motion.num_frames}\nFrame Time: {_short(motion.frame_time)}\n",
    ])
    return header, values


def write_bvh_blocks(path: str | os.PathLike, skeleton: Skeleton, frame_time: float,
                     num_frames: int, blocks, decimals: int = 6) -> None:
    """Write a BVH motion given as successive blocks of frames, atomically: ``blocks``
    yields ``(rotations (B, J, 4), translations (B, J, 3))`` for ``num_frames`` frames in
    all. The same text as :func:`write_bvh` of the whole motion (Euler angles continued
    from block to block, :func:`~armature.bvh.euler.motion_euler` ``state``), with one
    block's arrays in memory at a time. Nothing is left at ``path`` if a block fails."""
    decimals = int(decimals)
    if not 0 <= decimals <= 15:
        raise ValueError(f"decimals must be between 0 and 15, got {decimals}")
    header = "".join([
        "HIERARCHY\n",
        _format_hierarchy(skeleton, decimals),
        f"MOTION\nFrames: {int(num_frames)}\nFrame Time: {_short(frame_time)}\n",
    ])
    state: dict = {}
    n = 0
    # a formatter block of frames at a time (~1,000): the Euler conversion's temporaries
    # then stay in the CPU's caches (twice as fast as 4,000 frames at once)
    rows = max(1, _BLOCK_VALUES // max(1, sum(len(c) for c in skeleton.channels)))
    with atomic_output(path, "wb") as f:
        f.write(header.encode("utf-8"))
        for rotations, translations in blocks:
            for s in range(0, len(rotations), rows):
                m = Motion(skeleton, frame_time, rotations[s:s + rows], translations[s:s + rows])
                values = channel_values(m, state)
                for text in _row_blocks(values, decimals, compiled=False):
                    f.write(text)
                n += len(values)
            # not held while the next block is made
            rotations = translations = m = values = None
        if n != num_frames:
            raise ValueError(f"{n} frames written, the header says {num_frames}")


def channel_values(motion: Motion, euler_state: dict | None = None) -> np.ndarray:
    """(F, C) channel values in the skeleton's channel layout: positions in file units,
    rotations in degrees (continuous; ``euler_state``: see :func:`write_bvh_blocks`).
    Raises ValueError when the motion holds what its
    channels cannot express (a rotation on a joint without rotation channels, or a
    translation other than the OFFSET on an axis without a position channel)."""
    skel = motion.skeleton
    F = motion.num_frames
    angles = motion_euler(motion, euler_state)
    cols: list[np.ndarray] = []
    for j, chans in enumerate(skel.channels):
        _check_expressible(motion, j)
        r = 0
        for c in chans:
            if c in POSITION_CHANNELS:
                cols.append(motion.translations[:, j, "XYZ".index(c[0])])
            else:
                cols.append(angles[:, j, r])
                r += 1
    if not cols:
        return np.zeros((F, 0))
    return np.stack(cols, axis=1)


def _check_expressible(motion: Motion, j: int) -> None:
    skel = motion.skeleton
    name = skel.names[j]
    if motion.num_frames == 0:
        return
    if skel.rotation_order(j) is None:
        q = motion.rotations[:, j]
        if np.abs(np.abs(q[:, 3]) - 1.0).max() > 1e-12:
            raise ValueError(
                f"joint {name!r} rotates but has no rotation channels; give it some with "
                "set_rotation_order (or write with order={joint: 'ZXY'})"
            )
    missing = [a for a, c in enumerate(POSITION_CHANNELS) if c not in skel.channels[j]]
    if missing:
        t = motion.translations[:, j, missing]
        off = skel.offsets[j, missing]
        if np.abs(t - off).max() > 1e-9 * (1.0 + np.abs(off).max()):
            axes = "".join("XYZ"[a] for a in missing)
            raise ValueError(
                f"joint {name!r} moves away from its OFFSET along {axes} but has no position "
                "channel for it; add Xposition/Yposition/Zposition channels to its skeleton"
            )


def _short(x: float) -> str:
    return repr(float(x))


def _fmt(values, decimals: int) -> str:
    v = np.round(np.asarray(values, dtype=np.float64), decimals) + 0.0  # no "-0.000000"
    return " ".join(f"{x:.{decimals}f}" for x in v.tolist())


def _check_name(name: str) -> None:
    if not name.strip() or name != name.strip() or any(ch in name for ch in "\r\n{}"):
        raise ValueError(f"joint name {name!r} cannot be written to BVH")


def _format_hierarchy(skel: Skeleton, decimals: int) -> str:
    out: list[str] = []
    children: list[list[int]] = [[] for _ in range(skel.num_joints)]
    for j, p in enumerate(skel.parents.tolist()):
        if p >= 0:
            children[p].append(j)

    # Iterative depth-first emission: stack items are ("open" | "end" | "close", joint, depth).
    stack: list[tuple[str, int, int]] = [("open", r, 0) for r in reversed(skel.roots)]
    while stack:
        kind, j, d = stack.pop()
        ind = "\t" * d
        if kind == "close":
            out.append(f"{ind}}}\n")
            continue
        if kind == "end":
            out.append(f"{ind}End Site\n{ind}{{\n")
            out.append(f"{ind}\tOFFSET {_fmt(skel.end_sites[j], decimals)}\n{ind}}}\n")
            continue
        name = skel.names[j]
        _check_name(name)
        word = "ROOT" if skel.parents[j] < 0 else "JOINT"
        out.append(f"{ind}{word} {name}\n{ind}{{\n")
        out.append(f"{ind}\tOFFSET {_fmt(skel.offsets[j], decimals)}\n")
        chans = skel.channels[j]
        out.append(f"{ind}\tCHANNELS {len(chans)}{''.join(' ' + c for c in chans)}\n")
        stack.append(("close", j, d))
        if j in skel.end_sites:  # after the child joints, as most exporters do
            stack.append(("end", j, d + 1))
        for c in reversed(children[j]):
            stack.append(("open", c, d + 1))
    return "".join(out)


def _row_blocks(values: np.ndarray, decimals: int, compiled: bool | None = None):
    """The MOTION rows of ``values`` (F, C) as successive ``bytes`` blocks of whole rows
    (:mod:`.rows`: ``decimals`` digits after the point, one space between values, ``\n``
    after each row, never ``-0``)."""
    F, C = values.shape
    if F == 0:
        return
    if C == 0:
        yield b"\n" * F
        return
    if compiled is None:
        import sys

        least = _COMPILED_MIN_VALUES if "numba" in sys.modules else _COMPILED_COLD_MIN_VALUES
        compiled = values.size >= least and _compiled.available()
    rows = max(1, (_COMPILED_BLOCK_VALUES if compiled else _BLOCK_VALUES) // C)
    for s in range(0, F, rows):
        block = values[s : s + rows]
        text = _compiled.format_rows(block, decimals) if compiled else None
        yield format_rows(block, decimals) if text is None else text
