"""Limits on sizes that come from an input, checked before anything is allocated for them.

Every count read or derived from an input (a header's frame count, ``fps`` × a take's
duration, the frames a gap-filler would create, a glTF accessor's ``count``, a polygon's
corners, an FBX array's declared length, the joints a live stream declares) is compared
with one of these before the arrays it sizes exist; beyond it the input is refused with a
:class:`~armature.errors.LimitExceededError` (CLI: one line, exit 2; API: 413).

The values are set from what the work costs in memory (measured with
``bench/limits_memory.py``) against a budget of about 1 GB per request, and checked
against the largest real inputs in ``../shared/data`` (see each constant) so that no real
file comes near them. Older limits live beside the code they guard:
``armature.mesh.validate`` (vertices, faces), ``armature.motion.convert.MAX_FRAMES``,
``armature.bvh.parse`` (joints, nesting, magnitudes), ``armature.live.take.MAX_FRAMES``.
"""

from __future__ import annotations

import math

from armature.errors import ArmatureError, LimitExceededError

# -- time -----------------------------------------------------------------------------
#: ``Frame Time`` a BVH file may state (seconds). Real files: 1/120 s (CMU) to 1/24 s
#: (MakeHuman); a minute per frame is already a time-lapse, and 10 µs (100 kHz) is beyond
#: any capture system. Outside, the number is corruption (``1e300`` overflowed every
#: duration to infinity downstream).
MIN_FRAME_TIME = 1e-5
MAX_FRAME_TIME = 60.0
#: Output frame rates a caller may ask for (``--fps``, ``fps=``): up to 1000 Hz (the
#: fastest mocap systems), down to one frame a minute (= :data:`MAX_FRAME_TIME`, so the
#: file written can be read back).
MIN_FPS = 1.0 / MAX_FRAME_TIME
MAX_FPS = 1000.0

# -- motions ----------------------------------------------------------------------------
#: Frames × joints of a motion that is retargeted, resampled, rigged or converted from a
#: live take as a whole in memory (a retarget counts the source's and the target's joints).
#: Measured (bench/limits_memory.py): retargeting peaks at ~250 bytes per frame and joint,
#: resampling ~180 (output), rigging a GLB ~260, so 2.5 M is ~0.6 GB. That is a 31-joint
#: CMU take of 7.2 min at 120 fps onto a 17-joint skeleton, a 30-joint Kinect conversion of
#: 30 min at 30 fps; the largest real motion in the shared data has 64,470 frames × joints
#: (assimp's boxer: 3,070 frames × 21 joints), 116,660 counting a 17-joint target.
MAX_JOINT_FRAMES = 2_500_000
#: Frames × joints of the grid a recording is converted on as a whole (the Azure block
#: converter, :mod:`armature.motion.chunked`, is bounded by its blocks instead): the
#: conversion peaks at ~145 bytes per grid frame and joint, so 5 M is ~0.7 GB — an hour of a
#: 32-joint Azure Kinect take at 30 fps is 3.5 M. The largest real recording in the shared
#: data has 42,020 (UTKinect: 2,101 grid frames × 20 joints).
MAX_CONVERT_JOINT_FRAMES = 5_000_000
#: A recording's recorded frames must fill at least this share of the frame grid its
#: timestamps span (at the recording's own rate): the frames in between are made up by
#: the gap-filler, and three frames 8,000 s apart would otherwise become 480,000 made-up
#: frames (a 337 MB BVH from 2 KB). The sparsest real take, UTKinect's, fills 1/3.9 of
#: its grid (frames dropped by the tracker); every other one 0.99-1.
MIN_GRID_COVERAGE = 1.0 / 16.0
#: Grid frames a take may span before the coverage rule applies (10 s at 30 fps): a
#: short recording with one long pause is still a recording.
COVERAGE_GRACE_FRAMES = 300
#: Joints of a recording or of a live stream. Real layouts: Kinect v1 20, v2 25, Azure 32,
#: MediaPipe 33; OpenPose's whole-body model 135. The motion pipeline is linear in the
#: joints, but the rig's twist references look at every other joint of the chain.
MAX_RECORDING_JOINTS = 256
#: Rows × joints of a recording read whole (a row: one body in one frame; every cell holds
#: a position and a confidence): reading a Kinect v2 CSV peaks at ~87 bytes a cell, the
#: body selection ~24 more, so 10 M is ~0.8 GB at most. An hour of a two-person Azure
#: Kinect take is 6.9 M; a 200 MB Kinect v2 CSV (the upload limit) ~10 M; the largest
#: real recording in the shared data has 32,000 (Azure: 1,000 frames × 32 joints). A sparse
#: file (one joint or one frame per line, frames without anybody) counts at the size it
#: would become.
MAX_RECORDING_CELLS = 10_000_000
#: Rows × joints of an Azure Kinect take converted a block at a time
#: (:mod:`armature.motion.chunked`): its positions go to a scratch file (32 bytes a cell,
#: 1.3 GB at the limit), only blocks are in memory. 40 M is 500,000 frames (the frame
#: limit of a conversion, 4.6 h at 30 fps) of two 32-joint bodies and more.
MAX_STREAM_CELLS = 40_000_000

#: Values (numbers, strings, objects, arrays) of a JSON document decoded into Python
#: objects (the generic JSON recordings, an Azure take the typed reader cannot take, glTF):
#: each costs 32-64 bytes there, so 16 M is ~0.5-1 GB; counted (commas and brackets)
#: before decoding. An hour of a 25-joint generic JSON take is ~11 M values; the largest
#: real JSON in the shared data, the Azure take, has 297,131 (a glTF: 51,376).
MAX_JSON_VALUES = 16_000_000

# -- meshes -----------------------------------------------------------------------------
#: Joints of one glTF skin (its ``joints`` list and ``inverseBindMatrices``): the 23
#: skinned glTF files in the shared data have 19 (CesiumMan) to 121 (a VRM 1 rig); the
#: BVH reader's joint limit (MakeHuman's BVH rig has 173).
MAX_SKIN_JOINTS = 10_000
#: Bytes one binary FBX array may inflate to, and all of them together (declared in each
#: array's header; deflate packs 1032 bytes into one, so a 2 MB file can declare gigabytes).
#: The largest array a mesh within the mesh limits needs is its normals stored per
#: polygon corner: 4 M triangles × 3 corners × 3 doubles = 288 MB. The real FBX files in
#: the shared data hold at most 2.0 MiB of arrays in all (a Unity mocap take), 0.28 MiB in
#: one.
MAX_FBX_ARRAY_BYTES = 320 << 20
MAX_FBX_TOTAL_ARRAY_BYTES = 1 << 30

# -- live streams -----------------------------------------------------------------------
#: Bytes of one WebSocket message (a frame of 256 joints is ~10 kB of JSON, a start
#: message naming 256 joints with parents ~20 kB).
MAX_LIVE_MESSAGE_BYTES = 256 * 1024
#: Grid frames × (the stream's joints + the rig's extra ones + the target's) of a live take:
#: its end (the offline conversion and retargeting of the whole take, in a builder process)
#: peaks at ~520 bytes per frame and joint, so 1.5 M is ~0.8 GB: 30,000 frames (16.7 min at
#: 30 fps) of a Kinect v2 stream onto a 17-joint skeleton.
MAX_LIVE_JOINT_FRAMES = 1_500_000
#: Frames a live session may send per second, sustained, and at once (a replay sent as
#: fast as the socket allows; sensors send 15-90).
MAX_LIVE_FRAME_RATE = 1000.0
MAX_LIVE_FRAME_BURST = 2000


def check_count(what: str, n: float, limit: float | None, where: str = "",
                hint: str = "") -> None:
    """LimitExceededError ``"<where>: <n> <what> exceed the limit of <limit>"`` when ``n``
    is above ``limit`` (None: no limit) or not a finite number."""
    if limit is None:
        return
    if not (isinstance(n, (int, float)) and math.isfinite(n)) or n > limit:
        shown = f"{n:,.0f}" if isinstance(n, (int, float)) and math.isfinite(n) else "unbounded"
        prefix = f"{where}: " if where else ""
        raise LimitExceededError(f"{prefix}{shown} {what} exceed the limit of {limit:,}"
                                 + (f" ({hint})" if hint else ""))


def check_fps(fps, what: str = "fps") -> float:
    """``fps`` as a float within [:data:`MIN_FPS`, :data:`MAX_FPS`]; ArmatureError naming
    ``what`` otherwise (infinity, NaN and numbers that overflow included)."""
    try:
        v = float(fps)
    except (TypeError, ValueError, OverflowError):
        raise ArmatureError(f"{what} must be a number of frames per second, got {fps!r}") from None
    if not (math.isfinite(v) and MIN_FPS <= v <= MAX_FPS):
        raise ArmatureError(f"{what} must be between {MIN_FPS:.4g} and {MAX_FPS:g} frames per "
                         f"second, got {fps}")
    return v


def check_recording_size(rows: float, joints: int, where: str) -> None:
    """LimitExceededError (naming ``where``) when a recording of ``rows`` rows (a body in a
    frame) and ``joints`` joints is beyond :data:`MAX_RECORDING_JOINTS` or
    :data:`MAX_RECORDING_CELLS` — called with the counts, before the arrays exist."""
    check_count("joints", joints, MAX_RECORDING_JOINTS, where)
    check_count("frames × joints", rows * joints, MAX_RECORDING_CELLS, where,
                f"{rows:,.0f} rows of {joints} joints")


def check_json_size(data, where: str) -> None:
    """LimitExceededError (naming ``where``) when the JSON text ``data`` (bytes-like) holds
    more than :data:`MAX_JSON_VALUES` values, counted as its commas and opening brackets
    (an upper bound: commas inside strings count too) without decoding it."""
    if isinstance(data, (bytes, bytearray)):
        chunks = (data,)
    else:  # a memoryview or mmap: counted a slice at a time, never copied whole
        view = memoryview(data)
        chunks = (bytes(view[i:i + (16 << 20)]) for i in range(0, len(view), 16 << 20))
    n = 1 + sum(c.count(b",") + c.count(b"[") + c.count(b"{") for c in chunks)
    check_count("JSON values", n, MAX_JSON_VALUES, where)
