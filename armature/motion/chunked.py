"""A long Azure Kinect JSON take converted to BVH a block of frames at a time.

The whole-take pipeline (:func:`.convert.convert_recording`) holds every stage's
(frames × joints) arrays at once: 850 MB at its peak for an hour. Here memory is one
block's, whatever the take's length (plus ~60 bytes a frame of timestamps, body ids and
the grid plan), and the BVH is written as the blocks are done. The values are the
whole-take pipeline's, to rounding (tests/test_motion_chunked.py):

1. **scan** (:class:`~armature.kinect.stream.AzureStream`, chunks of whole frames): the
   rows go to a temporary file; kept in memory are per row its time, body, frame and the
   :func:`.prepare.body_row_stats` the body choice needs, per body its first known
   position of each joint (a joint missing at the start holds it, as in
   :func:`.prepare.fill_gaps`). Then the body is chosen, trimmed, and the timestamps
   checked and put on the grid (:func:`.prepare.grid_plan`) as in the whole take.
2. **track**: the body's frames read back in order: gaps filled (:class:`_GapFiller`,
   which waits until ``max_gap`` seconds of later frames are in, so a gap it
   interpolates has both ends), put on the grid, One Euro filtered with its state carried
   (:class:`.filters.OneEuroStream`); the filtered track goes to a second temporary file,
   and the evenly spaced frames the rig is fitted on (:func:`.rig.sample_rows`, at most
   3,000, the whole take's choice) are kept. Then the rig (:func:`.rig.build_rig`).
3. **solve and write**: blocks of :data:`BLOCK_FRAMES` grid frames, each solved with
   a margin of frames on either side (the twist smoother and the rate limiters of
   :mod:`.solve` look both ways), the block's own frames kept. Two neighbouring blocks
   must give the same rotations around their seam, where one has the shortest context
   and the other a block more: where they do not, both are solved again with twice the
   margin (:func:`_agreed_blocks`, from :data:`SOLVE_MARGIN_S` up to
   :data:`MAX_MARGIN_FRAMES`). Quaternion signs, placement (:class:`.place.FloorPlacement`,
   from the first block) and Euler angles (:func:`~armature.bvh.write.write_bvh_blocks`)
   are continued from block to block, and the BVH written to a temporary file renamed
   over the output at the end.

Anything the stream reader cannot read exactly as the whole-file reader would (and any
error in the file, so that the message is the whole reader's), and a solve whose reach
is longer than the largest margin, raise :class:`~armature.kinect.stream.NotStreamable`
before the output is in place (nothing is left at ``output``): the caller then converts
the whole take.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from armature.errors import ArmatureError, InputFormatError
from armature.kinect import MISSING
from armature.kinect.stream import AzureStream, NotStreamable

from .convert import (
    DEFAULT_MAX_GAP,
    JOINT_CHANNELS,
    MAX_FRAMES,
    ROOT_CHANNELS,
    UNITS,
    check_options,
    check_span,
    check_times,
    make_report,
)
from .filters import OneEuroParams, OneEuroStream
from .prepare import (
    apply_grid,
    bodies_from_rows,
    body_row_stats,
    grid_plan,
    pick_body,
    sample_weights,
)

#: Grid frames solved per block (with the margins, ~100 MB of temporaries for 32 joints).
BLOCK_FRAMES = 8192
#: Seconds of frames solved on either side of a block and dropped, to start with: the
#: twist smoother and the rate limiters of :mod:`.solve` look both ways, and their reach
#: is mostly short (a twist's prior pulls it back within TWIST_PRIOR_TIME), but where
#: nothing defines a twist it is carried from as far as the last frame that did. Each
#: seam is checked (:func:`_agreed_blocks`) and the margin grown where it was too short.
#: 8 s: no block re-solved on the bench's takes (each re-solve costs two blocks' solves).
SOLVE_MARGIN_S = 8.0
#: From this size on ``armature motion`` converts an Azure JSON take in blocks (about
#: 3 minutes at 30 fps in the SDK's layout, 8 MB a minute); smaller takes are converted
#: whole (faster for them, and the same output).
STREAM_MIN_BYTES = 24 << 20
#: A ``max_gap`` above this (s) is converted whole (the gap filler holds that many
#: seconds of frames).
_MAX_STREAM_GAP_S = 60.0
#: Frames either side of a seam compared between two blocks' solutions (:func:`_agree`).
SEAM_FRAMES = 4
#: Largest quaternion component difference taken as the same rotation at a seam: 1e-10,
#: an angle of ~1e-8 degrees, far below the 6 decimals of the BVH (and far above the
#: rounding differences of a solve on another window, ~1e-15).
SEAM_TOLERANCE = 1e-10
#: The most grid frames a margin grows to (9 minutes at 30 fps: the windows then hold
#: at most five times :data:`BLOCK_FRAMES`); a take whose solve reaches further (a
#: twist nothing defines for minutes) is converted whole.
MAX_MARGIN_FRAMES = 2 * 8192
_AZURE_FPS = 30.0


class _Spill:
    """A temporary file of fixed-size records (one per row), read back by ranges: what a
    long take would otherwise hold in memory. Written and read with plain file calls, so
    the pages are the kernel's cache, not this process's memory."""

    def __init__(self, dtypes: list[tuple[np.dtype, tuple]]):
        self.parts = [(np.dtype(d), tuple(s), int(np.prod(s, dtype=np.int64)) * np.dtype(d).itemsize)
                      for d, s in dtypes]
        self.record = sum(p[2] for p in self.parts)
        self.f = tempfile.TemporaryFile()
        self.rows = 0

    def append(self, *arrays: np.ndarray) -> None:
        n = len(arrays[0])
        buf = np.empty((n, self.record), dtype=np.uint8)
        o = 0
        for a, (d, _, size) in zip(arrays, self.parts, strict=True):
            buf[:, o:o + size] = np.ascontiguousarray(a, dtype=d).reshape(n, -1).view(np.uint8)
            o += size
        self.f.write(buf.tobytes())  # one copy: the write below must not see a view
        self.rows += n

    def read(self, start: int, stop: int) -> list[np.ndarray]:
        n = stop - start
        self.f.seek(start * self.record)
        buf = np.empty((n, self.record), dtype=np.uint8)
        if self.f.readinto(memoryview(buf).cast("B")) != buf.nbytes:
            raise OSError("temporary file truncated")
        out, o = [], 0
        for d, s, size in self.parts:
            out.append(np.ascontiguousarray(buf[:, o:o + size]).view(d).reshape((n,) + s))
            o += size
        return out

    def close(self) -> None:
        self.f.close()


class _GapFiller:
    """:func:`.prepare.fill_gaps` over a take given a block of frames at a time.

    A frame is filled once the frames after it span more than ``max_gap`` seconds (or
    the take has ended): a gap it interpolates then has its far end in view, and a gap
    whose far end is not in view is longer than ``max_gap`` (held). The last known
    sample of each joint before the frames in view is carried; before a joint's first
    known sample its first known position (from the scan) is held. ``np.interp`` between
    the same two samples as in the whole take: the same values.
    """

    def __init__(self, first_known: np.ndarray, ever_known: np.ndarray, max_gap: float):
        J = len(ever_known)
        self.first_known, self.ever_known, self.max_gap = first_known, ever_known, max_gap
        self.prev_t = np.full(J, np.nan)
        self.prev_pos = np.full((J, 3), np.nan)
        self.pos = np.empty((0, J, 3))
        self.conf = np.empty((0, J), dtype=np.uint8)
        self.t = np.empty(0)
        self.filled_count = np.zeros(J, dtype=np.int64)

    def push(self, pos: np.ndarray, conf: np.ndarray, t: np.ndarray, last: bool):
        """Add frames; returns the frames now settled: (filled positions, weights)."""
        self.pos = np.concatenate([self.pos, pos])
        self.conf = np.concatenate([self.conf, conf])
        self.t = np.concatenate([self.t, t])
        if last:
            n = len(self.t)
        elif len(self.t):
            n = int(np.count_nonzero(self.t[-1] - self.t > self.max_gap))
        else:
            n = 0
        if n == 0:
            return None
        out, filled = self._fill(n)
        weight = sample_weights(self.conf[:n], filled)
        known = self.conf[:n] != MISSING
        for j in np.flatnonzero(known.any(axis=0)):  # the last known sample before what stays
            k = int(np.flatnonzero(known[:, j])[-1])
            self.prev_t[j], self.prev_pos[j] = self.t[k], self.pos[k, j]
        self.filled_count += filled.sum(axis=0)
        self.pos, self.conf, self.t = self.pos[n:], self.conf[n:], self.t[n:]
        return out, weight

    def _fill(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        pos, t = self.pos, self.t
        known = self.conf != MISSING
        out = pos[:n].copy()
        filled = np.zeros((n, pos.shape[1]), dtype=bool)
        for j in range(pos.shape[1]):
            if not self.ever_known[j]:
                continue
            miss = np.flatnonzero(~known[:n, j])
            if len(miss) == 0:
                continue
            k = np.flatnonzero(known[:, j])
            have_prev = not np.isnan(self.prev_t[j])
            if have_prev:  # the carried sample, at index -1
                k = np.concatenate([[-1], k])
                tk = np.concatenate([[self.prev_t[j]], t[k[1:]]])
                fp = np.concatenate([self.prev_pos[j][None], pos[k[1:], j]])
            else:
                tk, fp = t[k], pos[k, j]
            filled[miss, j] = True
            if len(k) == 0:  # nothing known yet: the first known position is held
                out[miss, j] = self.first_known[j]
                continue
            for c in range(3):
                out[miss, j, c] = np.interp(t[miss], tk, fp[:, c])
            nxt = np.searchsorted(k, miss)
            inside = (nxt > 0) & (nxt < len(k))
            prev_i = np.clip(nxt - 1, 0, len(k) - 1)
            next_i = np.clip(nxt, 0, len(k) - 1)
            long_gap = inside & ((tk[next_i] - tk[prev_i]) > self.max_gap)
            out[miss[long_gap], j] = fp[prev_i[long_gap]]
        return out, filled


class _Grid:
    """:func:`.prepare.apply_grid` of the :func:`.prepare.grid_plan` ``(i, w)`` over
    samples arriving a block at a time (``plan`` None: the samples are the grid)."""

    def __init__(self, plan):
        self.plan = plan
        self.k = 0  # next grid frame
        self.base = 0  # sample index of the first buffered sample
        self.pos = self.weight = None

    def push(self, pos: np.ndarray, weight: np.ndarray):
        if self.plan is None:
            return pos, weight
        if self.pos is None:
            self.pos, self.weight = pos, weight
        else:
            self.pos = np.concatenate([self.pos, pos])
            self.weight = np.concatenate([self.weight, weight])
        i, w = self.plan
        end = self.base + len(self.pos)
        stop = int(np.searchsorted(i, end, side="left"))  # frames whose samples are all in
        if stop == self.k:
            return None
        ii = i[self.k:stop] - self.base
        out = apply_grid(self.pos, self.weight, ii, w[self.k:stop])
        self.k = stop
        if stop < len(i):  # keep from the sample the next frame starts from
            drop = int(i[stop]) - 1 - self.base
            self.pos, self.weight = self.pos[drop:], self.weight[drop:]
            self.base += drop
        return out


@dataclass
class _Solved:
    """The rotations solved on a window of grid frames around a block ``k0 .. k1``, kept
    on the block and :data:`SEAM_FRAMES` either side of it: local (n, J, 4) from frame
    ``f0``; the block's root positions (B, 3) in rig order, and for the first block its
    track (B, J, 3) (the floor is found on it); its turn-rate limited frame counts;
    ``whole``: the window was the whole take."""

    k0: int
    k1: int
    margin: int
    f0: int
    local: np.ndarray
    root: np.ndarray
    track: np.ndarray | None
    limited: dict
    whole: bool

    def own(self) -> np.ndarray:
        return self.at(self.k0, self.k1)

    def at(self, f0: int, f1: int) -> np.ndarray:
        """local rotations of grid frames f0 .. f1 (within those kept)."""
        return self.local[f0 - self.f0:f1 - self.f0]


def _agree(a: _Solved, b: _Solved, seam: int) -> bool:
    """Blocks ``a`` and ``b`` (following it) give the same rotations, to well below the
    BVH's printed precision, on the frames around their seam (:data:`SEAM_FRAMES` either
    side, where each window is the shortest). Both are then taken as the whole take's
    there: at the seam ``a`` has a block more context on the left than ``b`` and ``b`` a
    block more on the right, so a window edge whose effect reaches the seam shows as a
    difference. What it cannot see is a reach longer than a block and the margin
    together (a twist nothing defines, carried unchanged for minutes at 8192 frames a
    block)."""
    f0, f1 = max(a.f0, seam - SEAM_FRAMES), min(seam + SEAM_FRAMES, b.f0 + len(b.local))
    qa, qb = a.at(f0, f1), b.at(f0, f1)
    # q and -q are the same rotation
    d = np.minimum(np.abs(qa - qb).max(axis=-1), np.abs(qa + qb).max(axis=-1))
    return bool(np.all(d <= SEAM_TOLERANCE))  # NaN (never) fails


def _agreed_blocks(solve, G: int, step: int, margin: int, max_margin: int):
    """Solved blocks of ``step`` grid frames covering ``0 .. G``, in order: each solved
    with ``margin`` frames of context either side (``solve(k0, k1, margin)``), and a
    block and the next re-solved with twice the larger margin while they disagree at
    their seam (:func:`_agree`), up to ``max_margin``; :class:`NotStreamable` beyond it (the reach
    of the solve's smoothers there is longer than bounded memory allows)."""
    cur = solve(0, min(G, step), margin)
    for k0 in range(step, G, step):
        k1 = min(G, k0 + step)
        m = margin
        nxt = solve(k0, k1, m)
        while not _agree(cur, nxt, k0):
            if cur.whole and nxt.whole:
                break  # both windows are the whole take: nothing is cut (never: they agree)
            if m >= max_margin:
                raise NotStreamable("the solve's reach is longer than the margin allowed")
            # never less than the margin ``cur`` agreed with its predecessor on
            m = min(2 * max(m, cur.margin), max_margin)
            cur = solve(cur.k0, cur.k1, m)
            nxt = solve(k0, k1, m)
        yield cur
        cur = nxt
    yield cur


class _Stages:
    """Adds the CPU time since its last call to ``cpu[stage]`` (nothing when ``cpu`` is
    None)."""

    def __init__(self, cpu: dict | None):
        import time

        self.cpu, self._clock = cpu, time.process_time
        self.last = self._clock()

    def __call__(self, stage: str) -> None:
        if self.cpu is not None:
            now = self._clock()
            self.cpu[stage] = self.cpu.get(stage, 0.0) + now - self.last
            self.last = now


def convert_azure_chunked(path: str | os.PathLike, output: str | os.PathLike, *,
                          body: int | None = None, filter: str = "one-euro",
                          fps: float | None = None, units: str = "cm",
                          max_gap: float = DEFAULT_MAX_GAP, symmetric: bool = False,
                          one_euro_params: OneEuroParams | None = None,
                          origin: str = "floor", max_frames: int | None = MAX_FRAMES,
                          chunk_bytes: int | None = None, block_frames: int | None = None,
                          margin_s: float | None = None, cpu: dict | None = None) -> dict:
    """Convert an Azure Kinect JSON take to the BVH file ``output`` in blocks; returns the
    report of :func:`.convert.convert_recording` (same options, same values).

    cpu: a dict that receives the CPU seconds (this process) of each stage: ``read`` (the
    scan), ``track`` (gaps, grid, filter), ``rig``, ``solve`` and ``write`` (the rest of
    the last pass: blocks read back, Euler angles, text, file), for bench/motion.py.

    chunk_bytes (JSON bytes decoded at a time), block_frames (grid frames solved at a time;
    at least the floor's window and the seam's frames) and margin_s (seconds of context solved around a block) default to
    :data:`~armature.kinect.stream.CHUNK_BYTES`, :data:`BLOCK_FRAMES` and
    :data:`SOLVE_MARGIN_S`. Raises :class:`NotStreamable` (nothing written) where the
    whole take must be converted instead, and the whole take's ArmatureError for what it
    would refuse.
    """
    from armature.kinect import stream as _stream

    chunk_bytes = _stream.CHUNK_BYTES if chunk_bytes is None else chunk_bytes
    block_frames = BLOCK_FRAMES if block_frames is None else int(block_frames)
    margin_s = SOLVE_MARGIN_S if margin_s is None else margin_s
    src = str(Path(path))
    check_options(filter, units, origin, fps)
    if not (max_gap <= _MAX_STREAM_GAP_S):
        raise NotStreamable(f"max_gap above {_MAX_STREAM_GAP_S} s")
    clock = _Stages(cpu)
    stream = AzureStream(path, chunk_bytes)
    spill = None
    try:
        spill, scan = _scan(stream)
        clock("read")
        return _convert(stream, spill, scan, output, src, body, filter, fps, units, max_gap,
                        symmetric, one_euro_params, origin, max_frames, block_frames, margin_s,
                        clock)
    finally:
        stream.close()
        if spill is not None:
            spill.close()


def _scan(stream: AzureStream):
    J = len(stream.source_names)
    spill = _Spill([(np.float64, (J, 3)), (np.uint8, (J,))])
    times, bodies, frames, tracked, absx, nknown = [], [], [], [], [], []
    first_known: dict[int, np.ndarray] = {}
    ever: dict[int, np.ndarray] = {}
    try:
        for rows in stream.chunks():
            spill.append(rows.positions, rows.confidence)
            tr, ax, nk = body_row_stats(rows.positions, rows.confidence)
            for a, lst in ((rows.times, times), (rows.body_ids, bodies),
                           (rows.frame_index, frames), (tr, tracked), (ax, absx), (nk, nknown)):
                lst.append(a)
            known = rows.confidence != MISSING
            for bid in np.unique(rows.body_ids[rows.body_ids >= 0]).tolist():
                sel = np.flatnonzero(rows.body_ids == bid)
                if bid not in ever:
                    ever[bid] = np.zeros(J, dtype=bool)
                    first_known[bid] = np.full((J, 3), np.nan)
                kb = known[sel]
                new = kb.any(axis=0) & ~ever[bid]
                for j in np.flatnonzero(new):
                    first_known[bid][j] = rows.positions[sel[np.argmax(kb[:, j])], j]
                ever[bid] |= new
    except InputFormatError as e:  # the whole-file reader names it, as it would
        spill.close()
        raise NotStreamable(str(e)) from None
    except BaseException:
        spill.close()
        raise
    cat = [np.concatenate(x) if x else np.empty(0) for x in
           (times, bodies, frames, tracked, absx, nknown)]
    scan = dict(zip(("times", "bodies", "frames", "tracked", "absx", "nknown"), cat, strict=True))
    scan["bodies"] = scan["bodies"].astype(np.int64)
    scan["frames"] = scan["frames"].astype(np.int64)
    scan["tracked"] = scan["tracked"].astype(bool)
    scan["first_known"], scan["ever"] = first_known, ever
    return spill, scan


def _body_frames(spill: _Spill, scan: dict, bid: int, lo: int, hi: int, J: int, step: int):
    """The body's frames lo..hi (as Recording.select_body gives them: NaN / MISSING where
    it is absent), ``step`` rows of the file at a time: (positions, confidence, frame
    numbers)."""
    rows_frame = scan["frames"]
    start = int(np.searchsorted(rows_frame, lo, side="left"))
    end = int(np.searchsorted(rows_frame, hi, side="left"))
    s = start
    while s < end:
        e = min(end, s + step)
        if e < end:  # whole frames
            e = int(np.searchsorted(rows_frame, rows_frame[e], side="left"))
            if e <= s:
                e = int(np.searchsorted(rows_frame, rows_frame[s], side="right"))
        f0, f1 = int(rows_frame[s]), int(rows_frame[e - 1]) + 1
        pos = np.full((f1 - f0, J, 3), np.nan)
        conf = np.zeros((f1 - f0, J), dtype=np.uint8)
        mine = np.flatnonzero(scan["bodies"][s:e] == bid)
        if len(mine):
            p, c = spill.read(s, e)
            slot = rows_frame[s:e][mine] - f0
            pos[slot] = p[mine]
            conf[slot] = c[mine]
        yield pos, conf, np.arange(f0, f1)
        s = e


def _convert(stream, spill, scan, output, src, body, filter, fps, units, max_gap, symmetric,
             one_euro_params, origin, max_frames, block_frames, margin_s, clock) -> dict:
    from armature.bvh.model import Skeleton
    from armature.bvh.write import write_bvh_blocks

    from .place import FLOOR_WINDOW_S, FloorPlacement
    from .rig import build_rig, rig_track, sample_rows
    from .rotations import make_continuous
    from .solve import solve_rotations

    names, parents = stream.names, stream.parents
    J = len(names)
    bodies = bodies_from_rows(scan["bodies"], scan["tracked"], scan["absx"], scan["nknown"])
    body_id, bodies = pick_body(bodies, body, src)

    # Recording.select_body + prepare.trim: the body's frames, from the first to the last
    # in which one of its joints is known
    rows_frame = scan["frames"]
    if len(rows_frame) and np.any(np.diff(rows_frame) < 0):
        raise NotStreamable("frames out of order")
    t_rel = scan["times"] - (scan["times"][0] if len(scan["times"]) else 0.0)
    frame_ids, first_row = np.unique(rows_frame, return_index=True)
    if len(frame_ids) and (frame_ids[0] != 0 or frame_ids[-1] != len(frame_ids) - 1):
        raise NotStreamable("frame numbers with holes")
    frame_t = t_rel[first_row]
    n_frames = len(frame_ids)
    mine = scan["bodies"] == body_id
    present = np.zeros(n_frames, dtype=bool)
    present[rows_frame[mine & (scan["nknown"] > 0)]] = True
    pf = np.flatnonzero(present)
    lo, hi = int(pf[0]), int(pf[-1]) + 1
    cut_start, cut_end = lo, n_frames - hi
    ever, first_known = scan["ever"][body_id], scan["first_known"][body_id]
    root = names.index("Hips") if "Hips" in names else 0
    if not ever[root]:
        raise ArmatureError(f"no tracked body in {src} (the root joint is never tracked)")
    if np.count_nonzero(scan["tracked"][mine]) == 0:
        raise ArmatureError(f"no tracked body in {src}")
    t = frame_t[lo:hi] - frame_t[lo]
    check_times(src, t, cut_start, max_frames)
    rate = float(fps) if fps else _AZURE_FPS
    check_span(src, t, rate, max_frames, cut_start=cut_start, nominal=_AZURE_FPS)
    plan = grid_plan(t, rate)
    G = len(t) if plan is None else len(plan[0])
    params = one_euro_params or OneEuroParams()

    # 2. the track: filled, gridded, filtered, spilled; the rig's frames kept
    track_spill = _Spill([(np.float64, (J, 3)), (np.float64, (J,))])
    try:
        n_body = hi - lo
        s_rows = sample_rows(n_body)
        g_rows = sample_rows(G)
        samples, samples_conf = np.empty((len(s_rows), J, 3)), np.empty((len(s_rows), J), np.uint8)
        fit_tr, fit_wt = np.empty((len(g_rows), J, 3)), np.empty((len(g_rows), J))
        filler = _GapFiller(first_known, ever, max_gap)
        grid = _Grid(plan)
        smooth = OneEuroStream(rate, params) if filter == "one-euro" else None
        # the first block holds the floor's window (FloorPlacement), each block a seam
        step = max(block_frames, 2 * SEAM_FRAMES, int(np.ceil(FLOOR_WINDOW_S * rate)))
        done = 0
        frames_in = _body_frames(spill, scan, body_id, lo, hi, J, step)
        ahead = next(frames_in, None)
        while ahead is not None:
            pos, conf, fr = ahead
            ahead = next(frames_in, None)
            r0 = int(fr[0]) - lo
            sel = s_rows[(s_rows >= r0) & (s_rows < r0 + len(fr))]
            samples[np.searchsorted(s_rows, sel)] = pos[sel - r0]
            samples_conf[np.searchsorted(s_rows, sel)] = conf[sel - r0]
            got = filler.push(pos, conf, t[r0:r0 + len(fr)], ahead is None)
            if got is None:
                continue
            got = grid.push(*got)
            if got is None:
                continue
            tr, wt = got
            if smooth is not None:
                tr = smooth(tr)
            track_spill.append(tr, wt)
            sel = g_rows[(g_rows >= done) & (g_rows < done + len(tr))]
            fit_tr[np.searchsorted(g_rows, sel)] = tr[sel - done]
            fit_wt[np.searchsorted(g_rows, sel)] = wt[sel - done]
            done += len(tr)
        if done != G:
            raise AssertionError(f"{done} grid frames made, {G} planned")
        spill.close()

        clock("track")
        rig, fit_tr, fit_wt = build_rig(names, parents, samples, samples_conf, fit_tr, fit_wt,
                                        symmetric=symmetric)
        del samples, samples_conf

        # 3. solve, place and write, block by block
        scale = UNITS[units]
        R = len(rig.names)
        channels = [ROOT_CHANNELS] + [JOINT_CHANNELS] * (R - 1)
        skel = Skeleton(rig.names, rig.parents, rig.offsets * scale, channels,
                        {j: v * scale for j, v in rig.end_sites.items()})
        turn = np.radians(params.max_turn_rate) if filter == "one-euro" else None
        limited: dict[str, int] = {}
        state: dict = {}

        def solved(k0: int, k1: int, margin: int) -> _Solved:
            w0, w1 = max(0, k0 - margin), min(G, k1 + margin)
            tr, wt = rig_track(rig, *track_spill.read(w0, w1))
            lim: dict[str, int] = {}
            clock("write")  # what the writer did since the last solve
            local = solve_rotations(rig, tr, wt, rate, turn, lim, slice(k0 - w0, k1 - w0))
            clock("solve")
            f0, f1 = max(w0, k0 - SEAM_FRAMES), min(w1, k1 + SEAM_FRAMES)
            own = slice(k0 - w0, k1 - w0)
            return _Solved(k0, k1, margin, f0, local[f0 - w0:f1 - w0].copy(),
                           tr[own, 0].copy(), tr[own].copy() if k0 == 0 else None, lim,
                           w0 == 0 and w1 == G)

        def motion_blocks():
            last = None
            margin = int(np.ceil(margin_s * rate))
            for b in _agreed_blocks(solved, G, step, margin, max(margin, MAX_MARGIN_FRAMES)):
                for n, c in b.limited.items():
                    limited[n] = limited.get(n, 0) + c
                local = b.own()
                if last is not None:  # continue the signs from the previous block
                    local = make_continuous(np.concatenate([last[None], local]), inplace=True)[1:]
                else:
                    local = make_continuous(local, inplace=True)
                last = local[-1].copy()
                root_pos = b.root
                if origin == "floor":
                    if "place" not in state:  # frame 0 and the floor window: the first block
                        state["place"] = FloorPlacement(local[:, 0], root_pos, b.track, rate)
                    local[:, 0], root_pos = state["place"].apply(local[:, 0], root_pos)
                translations = np.broadcast_to(skel.offsets, (len(local), R, 3)).copy()
                translations[:, 0] = root_pos * scale
                yield local, translations
                del b, local, translations, root_pos  # not held while the next is solved

        clock("rig")
        write_bvh_blocks(output, skel, 1.0 / rate, G, motion_blocks())
        clock("write")
    finally:
        track_spill.close()

    filter_report = params.as_dict() if filter == "one-euro" else {"name": "none"}
    placement = state["place"].report if origin == "floor" else {"origin": "keep"}
    return make_report(src, "azure-json", body_id, bodies, body, n_frames, cut_start, cut_end,
                       G, rate, plan is not None, names, filler.filled_count, max_gap, rig,
                       symmetric, filter_report, limited, units, placement)
