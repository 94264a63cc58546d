"""Recording -> BVH :class:`~armature.bvh.Motion` (the public pipeline).

1. choose the body (:data:`~.prepare.BODY_RULE`, or ``body``); 2. trim frames without it at
both ends; 3. fill untracked joints (interpolate gaps up to ``max_gap`` seconds, hold
longer ones); 4. put frames on a uniform grid at the nominal rate (or ``fps``);
5. One Euro filter on positions (``filter="one-euro"``, :class:`OneEuroParams`);
6. fixed bone lengths (weighted median over the take, optionally symmetric) and a
T-pose rest (:mod:`.rig`); 7. per-frame local rotations (:mod:`.solve`); the root's
position channels follow the hips; 8. placement (:mod:`.place`): by default turned and
moved so frame 0's root is above the origin, on the floor, facing +Z. Output: Y up,
right-handed, lengths in ``units`` (cm by default), ZXY rotation channels.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from armature.bvh.model import Motion, Skeleton
from armature.errors import ArmatureError, LimitExceededError
from armature.kinect import MISSING, TRACKED, Recording, read_recording
from armature.limits import (
    COVERAGE_GRACE_FRAMES,
    MAX_CONVERT_JOINT_FRAMES,
    MIN_FPS,
    MIN_FRAME_TIME,
    MIN_GRID_COVERAGE,
    check_count,
    check_fps,
)

from .filters import OneEuroParams, one_euro
from .place import ORIGINS, place_on_floor
from .prepare import BODY_RULE, choose_body, fill_gaps, nominal_fps, sample_weights, to_grid, trim
from .rig import build_rig
from .rotations import make_continuous
from .solve import solve_rotations

UNITS = {"cm": 100.0, "m": 1.0, "mm": 1000.0}
ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
JOINT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
DEFAULT_MAX_GAP = 0.5  # seconds
#: Longest motion written (frames on the output grid); 500k frames = 4.6 h at 30 fps.
#: Above it LimitExceededError, before any per-frame work (issue 9: bounded work per job).
MAX_FRAMES = 500_000


def convert_recording(recording: Recording, *, body: int | None = None,
                      filter: str = "one-euro", fps: float | None = None, units: str = "cm",
                      max_gap: float = DEFAULT_MAX_GAP, symmetric: bool = False,
                      one_euro_params: OneEuroParams | None = None,
                      source: str | None = None, origin: str = "floor",
                      max_frames: int | None = MAX_FRAMES,
                      max_joint_frames: int | None = MAX_CONVERT_JOINT_FRAMES
                      ) -> tuple[Motion, dict]:
    """Convert an in-memory recording; returns (motion, report dict).

    filter: ``"one-euro"`` or ``"none"``; fps: output rate (default: the recording's
    nominal rate); units: ``"cm"``, ``"m"`` or ``"mm"``; max_gap: longest gap (s)
    interpolated, longer ones are held; symmetric: average left/right bone lengths;
    origin: ``"floor"`` (default: at frame 0 the root stands above the origin, the floor
    is y = 0 and the body faces +Z, :mod:`.place`) or ``"keep"`` (the sensor's placement).
    Raises ArmatureError ``no tracked body in <source>`` when no body is usable, and
    LimitExceededError when the output would exceed ``max_frames`` frames or
    ``max_joint_frames`` frames × joints, or when the recorded frames fill less than
    :data:`armature.limits.MIN_GRID_COVERAGE` of the frame grid their timestamps span
    (the gap-filler would make up the rest) — all before any per-frame work.
    """
    src = source or recording.source or "<recording>"
    check_options(filter, units, origin, fps)
    body_id, bodies = choose_body(recording, body, src)
    rec = recording.select_body(body_id)
    frames_read = rec.num_rows
    rec, cut_start, cut_end = trim(rec)
    known = rec.confidence != MISSING
    if not known.any(axis=0)[rec.joint_names.index("Hips") if "Hips" in rec.joint_names else 0]:
        raise ArmatureError(f"no tracked body in {src} (the root joint is never tracked)")
    if np.count_nonzero(np.any(rec.confidence == TRACKED, axis=1)) == 0:
        raise ArmatureError(f"no tracked body in {src}")

    t = rec.timestamps
    check_times(src, t, cut_start, max_frames)
    rate = nominal_fps(rec, fps)
    check_span(src, t, rate, max_frames, joints=rec.num_joints, cut_start=cut_start,
               nominal=nominal_fps(rec, None), max_joint_frames=max_joint_frames)
    filled_pos, filled = fill_gaps(rec.positions, known, t, max_gap)
    weight = sample_weights(rec.confidence, filled)
    track, weight, resampled = to_grid(filled_pos, weight, t, rate)
    params = one_euro_params or OneEuroParams()
    if filter == "one-euro":
        # joints never seen stay NaN; the filter leaves them so
        track = one_euro(track, rate, params)
        filter_report = params.as_dict()
    else:
        filter_report = {"name": "none"}

    del filled_pos
    rig, tr, wt = build_rig(rec.joint_names, rec.parents, rec.positions, rec.confidence,
                            track, weight, symmetric=symmetric)
    del track, weight  # the rig-ordered copies tr, wt are what is used from here (memory)
    limited: dict[str, int] = {}
    turn = np.radians(params.max_turn_rate) if filter == "one-euro" else None
    local = make_continuous(solve_rotations(rig, tr, wt, rate, turn, limited), inplace=True)
    del wt

    root_pos = tr[:, 0]
    if origin == "floor":
        local[:, 0], root_pos, placement = place_on_floor(local[:, 0], root_pos, tr, rate)
    else:
        placement = {"origin": "keep"}
    scale = UNITS[units]
    J = len(rig.names)
    channels = [ROOT_CHANNELS] + [JOINT_CHANNELS] * (J - 1)
    skel = Skeleton(rig.names, rig.parents, rig.offsets * scale, channels,
                    {j: v * scale for j, v in rig.end_sites.items()})
    translations = np.broadcast_to(skel.offsets, (len(tr), J, 3)).copy()
    translations[:, 0] = root_pos * scale
    motion = Motion(skel, 1.0 / rate, local, translations)

    report = make_report(
        src, recording.format, body_id, bodies, body, frames_read, cut_start, cut_end,
        motion.num_frames, rate, resampled, rec.joint_names, filled.sum(axis=0), max_gap,
        rig, symmetric, filter_report, limited, units, placement)
    return motion, report


def check_options(filter: str, units: str, origin: str, fps: float | None) -> None:
    """ArmatureError for an unknown filter, units or origin, or an fps out of range."""
    if filter not in ("one-euro", "none"):
        raise ArmatureError(f"unknown filter {filter!r} (one-euro or none)")
    if units not in UNITS:
        raise ArmatureError(f"unknown units {units!r} ({', '.join(UNITS)})")
    if origin not in ORIGINS:
        raise ArmatureError(f"unknown origin {origin!r} ({' or '.join(ORIGINS)})")
    if fps is not None:
        check_fps(fps)


def check_times(src: str, t: np.ndarray, cut_start: int, max_frames: int | None) -> None:
    """The body's timestamps (after the trim of ``cut_start`` frames) are finite and
    increase, and their number is within ``max_frames``; else the error naming the frame."""
    if not np.isfinite(t).all():
        bad = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ArmatureError(f"{src}: frame {bad + cut_start}: timestamp is not a finite number")
    if max_frames is not None and len(t) > max_frames:
        raise LimitExceededError(f"{src}: {len(t):,} frames exceed the limit of {max_frames:,}")
    if np.any(np.diff(t) <= 0):
        bad = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ArmatureError(f"{src}: frame {bad + cut_start}: timestamps do not increase")


def check_span(src: str, t: np.ndarray, rate: float, max_frames: int | None, *,
               joints: int = 0, cut_start: int = 0, nominal: float | None = None,
               max_joint_frames: int | None = None) -> None:
    """The output grid of the body's timestamps ``t`` at ``rate`` fps, checked before it
    exists: LimitExceededError when it exceeds ``max_frames`` frames, or ``joints`` ×
    frames exceed ``max_joint_frames``, or (``nominal``: the recording's own rate) the
    recorded frames fill less than :data:`~armature.limits.MIN_GRID_COVERAGE` of the grid
    at that rate (the error names the longest gap, counting frames from ``cut_start``).
    A rate (the output's or the recording's) beyond the frame times a BVH may have is an
    ArmatureError (timestamps far apart and no stated rate)."""
    for r in (rate, nominal or rate):
        if not (MIN_FPS <= r <= 1.0 / MIN_FRAME_TIME):
            raise ArmatureError(f"{src}: the frames are {1.0 / r:.6g} s apart (a frame rate of "
                                f"{r:.6g} fps, outside {MIN_FPS:.4g}-{1.0 / MIN_FRAME_TIME:g})")
    duration = float(t[-1] - t[0]) if len(t) else 0.0
    if nominal and len(t) > 1:
        grid = duration * nominal + 1
        if grid > COVERAGE_GRACE_FRAMES and len(t) < MIN_GRID_COVERAGE * grid:
            gap = int(np.argmax(np.diff(t)))
            raise LimitExceededError(
                f"{src}: {len(t):,} frames over {duration:.6g} s ({grid:,.0f} frames at "
                f"{nominal:g} fps): the gaps would be filled with {grid - len(t):,.0f} made-up "
                f"frames, beyond the limit of {round(1 / MIN_GRID_COVERAGE) - 1} per recorded one "
                f"(longest gap: {t[gap + 1] - t[gap]:.6g} s after frame {gap + cut_start})")
    span = duration * rate + 1 if len(t) else 0
    if max_frames is not None and span > max_frames:
        raise LimitExceededError(f"{src}: {duration:.6g} s at {rate:g} fps is {span:,.0f} frames, "
                                 f"above the limit of {max_frames:,}")
    if joints:
        check_count("frames × joints", span * joints, max_joint_frames, src,
                    f"{duration:.6g} s at {rate:g} fps is {span:,.0f} frames of {joints} joints")


def make_report(src, fmt: str, body_id: int, bodies: list[dict], body: int | None,
                frames_read: int, cut_start: int, cut_end: int, frames_out: int, rate: float,
                resampled: bool, joint_names: list[str], filled: np.ndarray, max_gap: float,
                rig, symmetric: bool, filter_report: dict, limited: dict, units: str,
                placement: dict) -> dict:
    """The conversion report (``filled``: samples filled in per recording joint)."""
    J = len(rig.names)
    gaps = {joint_names[j]: int(filled[j]) for j in range(len(joint_names)) if filled[j]}
    limited = {n: limited[n] for n in rig.names if n in limited}  # in joint order
    return {
        "source": str(src),
        "format": fmt,
        "body": body_id,
        "bodies": bodies,
        "body_rule": BODY_RULE if body is None else "chosen by the caller",
        "frames_in": int(frames_read),
        "frames_trimmed": {"start": cut_start, "end": cut_end},
        "frames_out": int(frames_out),
        "fps": rate,
        "frame_time": 1.0 / rate,
        "resampled": bool(resampled),
        "duration_s": float((frames_out - 1) / rate),
        "gaps_filled": gaps,
        "max_gap_s": max_gap,
        "joints": rig.names,
        "joints_dropped": rig.dropped,
        "joints_added": [rig.names[j] for j in sorted(rig.branch_joints | rig.girdles)],
        "bone_lengths_m": {rig.names[j]: round(float(rig.lengths[j]), 5) for j in range(1, J)},
        "symmetric": symmetric,
        "filter": filter_report,
        "turn_rate_limited_frames": limited,
        "units": units,
        "axes": "Y up, right-handed, rest pose facing +Z",
        "placement": placement,
    }


def convert_file(path: str | os.PathLike, *, format: str = "auto", body: int | None = None,
                 filter: str = "one-euro", fps: float | None = None, units: str = "cm",
                 origin: str = "floor", **kw) -> tuple[Motion, dict]:
    """Read a recording file and convert it; returns (motion, report dict)."""
    rec = read_recording(path, format=format)
    return convert_recording(rec, body=body, filter=filter, fps=fps, units=units,
                             origin=origin, source=str(Path(path)), **kw)


def convert_file_to_bvh(path: str | os.PathLike, output: str | os.PathLike, *,
                        format: str = "auto", body: int | None = None,
                        filter: str = "one-euro", fps: float | None = None, units: str = "cm",
                        origin: str = "floor", chunked: bool | None = None, **kw) -> dict:
    """Convert a recording file to the BVH file ``output`` (written atomically); returns
    the report. An Azure Kinect JSON take of :data:`.chunked.STREAM_MIN_BYTES` or more
    (``chunked`` None), or any Azure take with ``chunked=True``, is converted a block of
    frames at a time in bounded memory (:mod:`.chunked`: the same values); one the
    block reader cannot take exactly as the whole-file reader would is converted whole,
    as is everything with ``chunked=False``."""
    from armature.bvh import write_bvh

    if chunked is not False and format in ("auto", "azure-json"):
        from .chunked import STREAM_MIN_BYTES, NotStreamable, convert_azure_chunked

        try:
            big = os.path.getsize(path) >= STREAM_MIN_BYTES
        except OSError:
            big = False
        if (chunked or big) and _azure_head(path):
            try:
                return convert_azure_chunked(path, output, body=body, filter=filter, fps=fps,
                                             units=units, origin=origin, **kw)
            except NotStreamable:
                pass  # the whole take below: it reads what the block reader cannot
    motion, report = convert_file(path, format=format, body=body, filter=filter, fps=fps,
                                  units=units, origin=origin, **kw)
    write_bvh(motion, output)
    return report


def _azure_head(path: str | os.PathLike) -> bool:
    """The file opens as a JSON object naming ``joint_names`` early, as the whole-file
    reader's Azure detection wants (``armature.kinect``)."""
    try:
        with open(path, "rb") as f:
            head = f.read(65536)
    except OSError:
        return False
    if head.startswith(b"\xef\xbb\xbf"):
        head = head[3:]
    return head.lstrip()[:1] == b"{" and b'"joint_names"' in head
