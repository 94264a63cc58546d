"""A live take: frames in (validated, recorded, filtered), poses out, the BVH files at the end.

Processing of one frame is causal (no look-ahead): the sensor's axes and units are turned
into Armature's (:mod:`.layouts`); an untracked joint holds its last known position (the
offline converter interpolates short gaps, which needs the frame after the gap); the
positions are filtered (:mod:`.filter`) on the grid of the format's rate; bone lengths are
estimated as frames arrive (:mod:`.lengths`); the pose is computed by :mod:`.poser`.

:meth:`LiveTake.finish` runs the offline pipeline (``armature.motion.convert_recording``
with the same filter, then ``armature.retarget.retarget``) on every recorded frame, so
the saved ``motion.bvh`` has the take's bone lengths fixed (the weighted median over all
of it, the estimate the live one converges to) and ``retarget.bvh`` is what ``armature
retarget`` makes of it. Frames whose pose was skipped under load are recorded all the same.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from armature.bvh.model import Motion, Skeleton
from armature.errors import ArmatureError
from armature.limits import COVERAGE_GRACE_FRAMES, MAX_LIVE_JOINT_FRAMES, MIN_GRID_COVERAGE
from armature.motion.filters import OneEuroParams

from .filter import OnlineOneEuro, Passthrough
from .layouts import UNIT_SCALE, LiveInputError, StreamLayout
from .lengths import RunningBoneLengths
from .poser import LivePoser, rest_pose

#: Frames one take may hold (2 h at 30 fps); beyond it the stream is refused. The frame
#: grid of the saved BVHs is bounded too, by the memory their conversion takes at the
#: end: (grid frames) × (the take's joints + :data:`RIG_EXTRA_JOINTS` + the target's
#: joints) stay within :data:`armature.limits.MAX_LIVE_JOINT_FRAMES` (~30,000 frames, 17 min
#: at 30 fps, for a Kinect v2 stream onto a 17-joint skeleton), and the frames sent must
#: fill at least :data:`~armature.limits.MIN_GRID_COVERAGE` of it (as offline).
MAX_FRAMES = 216_000
#: Joints the motion rig may add to a stream's (the spine and girdle joints inserted).
RIG_EXTRA_JOINTS = 8
#: Frames after a failed first rig build (no body mapped yet) before the next try.
RETRY_FRAMES = 15
#: Frame counts after which the poser is rebuilt from all frames so far (0.5, 2, 10, 30 s at
#: 30 fps); the rig is first built from the first frame that shows the body.
REBUILD_AT = (15, 60, 300, 900)
#: Longest sensor gap (s) bridged by interpolating the grid frames in it (as offline);
#: after a longer one the filter restarts from the new frame.
MAX_BRIDGE_S = 0.5
#: The newest frames whose state is kept so that they can still be posed after a newer one
#: arrived (a server busy building the first rig poses them in order afterwards): 0.5 s
#: at 30 fps.
RECENT_FRAMES = 15


def build_poser(target, names, parents, track, conf, fps, feet, raw
                ) -> tuple[LivePoser | None, ArmatureError | None]:
    """(poser, None), or (None, the error) when the body cannot be mapped (yet)."""
    try:
        return LivePoser(target, names, parents, track, conf, fps, feet, samples=raw), None
    except ArmatureError as e:
        return None, e


class LiveTake:
    """One body streamed live onto ``target``.

    layout: the stream's joints (:func:`.layouts.layout_for`); units: of the positions sent
    (default: the format's own); filter: ``one-euro`` or ``none``; feet: ``lock`` or
    ``none``; fps: the grid rate (default: the format's nominal rate).
    """

    def __init__(self, target: Skeleton, layout: StreamLayout, *, units: str | None = None,
                 filter: str = "one-euro", feet: str = "none", fps: float | None = None,
                 one_euro_params: OneEuroParams | None = None, max_frames: int = MAX_FRAMES):
        if filter not in ("one-euro", "none"):
            raise LiveInputError(f"filter: unknown {filter!r} (one-euro or none)")
        if feet not in ("lock", "none"):
            raise LiveInputError(f"feet: unknown {feet!r} (lock or none)")
        units = units or layout.units
        if units not in UNIT_SCALE:
            raise LiveInputError(f"start: units: unknown {units!r} ({', '.join(UNIT_SCALE)})")
        self.target, self.layout, self.filter_name, self.feet = target, layout, filter, feet
        self.scale = UNIT_SCALE[units]
        self.fps = float(fps or layout.nominal_fps)
        self.params = one_euro_params or OneEuroParams()
        self.max_frames = max_frames
        self.max_grid = min(max_frames, MAX_LIVE_JOINT_FRAMES // (
            layout.num_joints + RIG_EXTRA_JOINTS + target.num_joints))
        self.retry_at = 0  # frames to wait for before the first rig is built again
        self.filter = OnlineOneEuro(self.fps, self.params) if filter == "one-euro" else Passthrough()
        J = layout.num_joints
        self.times: list[float] = []
        self.raw: list[np.ndarray] = []
        self.conf: list[np.ndarray] = []
        self.held = np.full((J, 3), np.nan)
        self.held_conf = np.zeros(J, dtype=np.uint8)
        self.filtered: np.ndarray | None = None
        # (frame, filtered, held, held_conf) of the newest RECENT_FRAMES frames
        self.recent: deque[tuple] = deque(maxlen=RECENT_FRAMES)
        self.lengths: RunningBoneLengths | None = None
        self.poser: LivePoser | None = None
        self.slot = -1
        self.slots: list[int] = []
        self.track_hist: list[np.ndarray] = []  # filtered frames, up to REBUILD_AT[-1]
        self.built_at = 0  # grid frame of each frame received (the saved BVH's)
        self.t0: float | None = None

    @property
    def num_frames(self) -> int:
        return len(self.times)

    # -- frames in ---------------------------------------------------------------------
    def parse_frame(self, t, positions, confidence=None) -> tuple[float, np.ndarray, np.ndarray]:
        """Validate one frame message's fields -> (t, positions (J, 3) metres in Armature
        axes, NaN where untracked; confidence levels (J,))."""
        n = self.layout.num_sent
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise LiveInputError("frame: t must be a finite number of seconds")
        if not isinstance(positions, list) or len(positions) != n:
            got = len(positions) if isinstance(positions, list) else type(positions).__name__
            raise LiveInputError(f"frame: positions must list {n} joints "
                                 f"({self.layout.format}), got {got}")
        rows = None
        if None not in positions:  # fast path: a numeric (n, 3) array
            try:
                arr = np.array(positions)
            except (ValueError, TypeError):  # ragged: the slow path names the entry
                arr = np.zeros(0)
            if arr.shape == (n, 3) and arr.dtype.kind in "fi":
                rows = arr.astype(float)
        if rows is None:
            rows = self._rows(positions, n)
        if confidence is None:
            c = np.where(np.all(np.isfinite(rows), axis=1), 2, 0).astype(np.uint8)
        else:
            try:
                carr = np.array(confidence) if isinstance(confidence, list) else None
            except (ValueError, TypeError):
                carr = None
            if carr is None or carr.shape != (n,) or carr.dtype.kind not in "fi":
                raise LiveInputError(f"frame: confidence must list {n} numbers")
            c = self.layout.levels(carr.astype(float))
        J = self.layout.num_joints
        pos = np.full((J, 3), np.nan)
        conf = np.zeros(J, dtype=np.uint8)
        idx = self.layout.order if self.layout.order is not None else np.arange(J)
        pos[idx] = rows * self.scale
        conf[idx] = c
        bad = ~np.all(np.isfinite(pos), axis=1) | np.all(pos == 0.0, axis=1)  # as the readers
        conf[bad] = 0
        pos[conf == 0] = np.nan
        pos = pos @ self.layout.rotation.T
        return float(t), pos, conf

    @staticmethod
    def _rows(positions: list, n: int) -> np.ndarray:
        """Positions with nulls (untracked) or malformed entries, checked one by one."""
        rows = np.full((n, 3), np.nan)
        for i, p in enumerate(positions):
            if p is None:
                continue
            if (not isinstance(p, list) or len(p) != 3
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)):
                raise LiveInputError(f"frame: positions[{i}] must be [x, y, z] or null")
            rows[i] = p
        return rows

    def push(self, t, positions, confidence=None) -> int:
        """Record and filter one frame (cheap: no rotation solve); returns its number."""
        t, pos, conf = self.parse_frame(t, positions, confidence)
        if self.times and t <= self.times[-1]:
            raise LiveInputError(f"frame {len(self.times)}: t = {t:g} s does not increase "
                                 f"(previous {self.times[-1]:g} s)")
        if len(self.times) >= self.max_frames:
            raise LiveInputError(f"the take reached the limit of {self.max_frames:,} frames")
        slot = self._slot_of(t)  # checked before the frame is recorded
        if self.layout.settle_sides and (conf > 0).sum() >= 10:
            self.layout = self.layout.settle(pos)
        self.times.append(t)
        self.raw.append(pos)
        self.conf.append(conf)
        known = conf > 0
        self.held[known] = pos[known]
        self.held_conf = np.where(known, conf, np.minimum(self.held_conf, 1))
        if self.t0 is None:
            self.t0 = t
        steps = slot - self.slot if self.slot >= 0 else 1
        if steps * 1.0 / self.fps > MAX_BRIDGE_S and isinstance(self.filter, OnlineOneEuro):
            self.filter = OnlineOneEuro(self.fps, self.params)
            steps = 1
        self.slot = slot
        self.slots.append(slot)
        seen = np.all(np.isfinite(self.held), axis=1)
        x = np.where(seen[:, None], self.held, 0.0)
        self.filtered = np.where(seen[:, None], self.filter(x, steps), np.nan)
        if len(self.track_hist) < REBUILD_AT[-1]:
            self.track_hist.append(self.filtered)
        if self.lengths is None:
            self.lengths = RunningBoneLengths(self.layout.parents)
        self.lengths.add(pos, conf)
        n = len(self.times) - 1
        self.recent.append((n, self.filtered, self.held.copy(), self.held_conf))
        return n

    def _slot_of(self, t: float) -> int:
        """The grid slot of a frame at ``t`` (the next free one at least), after the checks
        that bound the grid: LiveInputError beyond :attr:`max_grid` frames, or when the
        frames sent would fill less than MIN_GRID_COVERAGE of it."""
        t0 = t if self.t0 is None else self.t0
        at = (t - t0) * self.fps  # a float: t may be 1e300
        if not at < self.max_grid:
            raise LiveInputError(f"t = {t:g} s is {t - t0:.6g} s after the first frame: the "
                                 f"take would be {at + 1:,.0f} frames at {self.fps:g} fps, "
                                 f"more than the limit of {self.max_grid:,}")
        slot = max(self.slot + 1, int(round(at)))
        if slot >= self.max_grid:
            raise LiveInputError(f"the take reached the limit of {self.max_grid:,} frames at "
                                 f"{self.fps:g} fps")
        grid, sent = slot + 1, len(self.times) + 1
        if grid > COVERAGE_GRACE_FRAMES and sent < MIN_GRID_COVERAGE * grid:
            raise LiveInputError(
                f"t = {t:g} s: more made-up frames than the limit of "
                f"{round(1 / MIN_GRID_COVERAGE) - 1} per frame sent ({sent:,} frames over "
                f"{grid:,} frames of the take at {self.fps:g} fps)")
        return slot

    # -- pose out ----------------------------------------------------------------------
    def poser_inputs(self) -> tuple | None:
        """What to build the poser from, when one is due, else None: at the first frame that
        shows a body (the root and at least 8 joints known), then again after
        :data:`REBUILD_AT` frames, from all frames so far (the rig's rest layout and its
        inserted joints are statistics over the take, as offline; a longer window gives
        the offline ones). Copies: building may run in a thread while frames arrive."""
        if self.filtered is None:
            return None
        if self.poser is None:
            if self.num_frames < self.retry_at:  # the last try mapped no body: wait a bit
                return None
            known = np.isfinite(self.held).all(axis=1)
            if not known[0] or np.count_nonzero(known) < 8:
                return None
            return (self.held.copy(), np.where(known, np.maximum(self.held_conf, 1), 0), None)
        due = [n for n in REBUILD_AT if n <= self.num_frames and n > self.built_at]
        if not due:
            return None
        self.built_at = due[-1]
        track = np.array(self.track_hist)
        conf = np.array(self.conf[:len(track)])
        raw = np.array(self.raw[:len(track)])
        for j in range(track.shape[1]):  # joints seen late: their first position before
            ok = np.flatnonzero(np.isfinite(track[:, j]).all(axis=1))
            if len(ok) and ok[0] > 0:
                track[:ok[0], j] = track[ok[0], j]
        return track, conf, raw

    def poser_args(self, inputs: tuple) -> tuple:
        """Arguments of :func:`build_poser` for :meth:`poser_inputs`' result: plain data
        (picklable: the build may run in another thread or process)."""
        track, conf, raw = inputs
        return (self.target, self.layout.names, self.layout.parents, track, conf, self.fps,
                self.feet, raw)

    def adopt(self, poser: LivePoser | None, error: ArmatureError | None = None) -> None:
        """Take a built poser (or the error its build raised): the current one is kept when
        the new body could not be mapped; ArmatureError when no body could be for 5 s."""
        if poser is None:
            if self.poser is None and self.num_frames > 5 * self.fps:
                raise error or LiveInputError("no usable body in the stream for 5 s")
            if self.poser is None:
                self.retry_at = self.num_frames + RETRY_FRAMES
            return
        old = self.poser
        if old is not None:  # the same character: keep its floor, hemispheres, contacts
            poser.lift, poser.prev_q = old.lift, old.prev_q
            poser.floor_s, poser.contacts, poser.prev_ankle = old.floor_s, old.contacts, old.prev_ankle
        self.poser = poser

    def make_poser(self, inputs: tuple) -> None:
        """Build and adopt the poser here (tens of ms)."""
        poser, error = build_poser(*self.poser_args(inputs))
        self.adopt(poser, error)

    def keeps(self, frame: int) -> bool:
        """Whether frame number ``frame`` can still be posed (see :meth:`pose`)."""
        return frame == self.num_frames - 1 or any(r[0] == frame for r in self.recent)

    def pose(self, frame: int | None = None, build: bool = True) -> dict:
        """The pose on the target of frame number ``frame`` (the newest by default; one
        of the newest RECENT_FRAMES, and poses are asked for in frame order):
        ``{"root", "rotations", "positions", "tracked"}`` (arrays; see
        :meth:`pose_message` for the JSON form). Before a body is seen: the target's rest
        pose, ``tracked`` false. The root's place scales with the bone-length estimate of
        the call (for an older frame, a newer estimate than it had). ``build`` False: a rig
        that is due is not built here (a server builds it elsewhere, :meth:`poser_args`,
        and :meth:`adopt` s it), so the call stays a few hundred microseconds."""
        inputs = self.poser_inputs() if build else None
        if inputs is not None:
            self.make_poser(inputs)
        if self.poser is None:
            root, q, p = rest_pose(self.target)
            return {"root": root, "rotations": q, "positions": p, "tracked": False}
        filtered, held, held_conf = self.filtered, self.held, self.held_conf
        if frame is not None and frame != self.num_frames - 1:
            state = next((r[1:] for r in self.recent if r[0] == frame), None)
            if state is None:
                raise LiveInputError(f"frame {frame} is no longer kept: only the newest "
                                     f"{RECENT_FRAMES} can be posed")
            filtered, held, held_conf = state
        rig_src = self.poser.rig.source
        track = filtered.copy()
        missing = ~np.isfinite(track[rig_src]).all(axis=1)
        if missing.any():  # a rig joint unknown since the rig was built: hold its position
            track[rig_src[missing]] = held[rig_src[missing]]
        weight = np.where(held_conf == 2, 1.0, np.where(held_conf == 1, 0.5, 0.1))
        legs = [c for c, _ in self.poser.leg_bones]
        root, q, p = self.poser.pose(track, weight, self.lengths.lengths(legs))
        return {"root": root, "rotations": q, "positions": p, "tracked": True}

    def pose_message(self, frame: int, build: bool = True) -> dict:
        """The ``pose`` message of the protocol for frame number ``frame`` (see
        :meth:`pose`)."""
        pose = self.pose(frame, build)
        names = self.target.names
        rot = np.round(pose["rotations"], 6).tolist()
        pos = np.round(pose["positions"], 5).tolist()
        return {"type": "pose", "frame": frame, "t": self.times[frame],
                "root": np.round(pose["root"], 5).tolist(),
                "rotations": dict(zip(names, rot, strict=True)),
                "positions": dict(zip(names, pos, strict=True)),
                "tracked": pose["tracked"]}

    # -- end ---------------------------------------------------------------------------
    def recording(self):
        """The recorded frames as a :class:`armature.kinect.Recording` (one body)."""
        from armature.kinect import Recording

        F = self.num_frames
        t = np.array(self.times)
        return Recording(np.array(self.raw).reshape(F, self.layout.num_joints, 3),
                         np.array(self.conf).reshape(F, self.layout.num_joints),
                         t - t[0] if F else t, list(self.layout.names), self.layout.parents,
                         np.zeros(F), np.arange(F), self.layout.format, "live stream",
                         self.fps, list(self.layout.sensor_names))

    def finish_args(self) -> tuple:
        """Arguments of :func:`finish_recording` (plain data: it may run in another
        process)."""
        if self.num_frames == 0:
            raise LiveInputError("the take has no frames")
        lengths = self.lengths.lengths() if self.lengths is not None else None
        live = None if lengths is None else {
            n: round(float(v), 4) for n, v in zip(self.layout.names, lengths, strict=True) if v > 0}
        return (self.target, self.recording(), self.filter_name, self.fps, self.params,
                self.feet, live)

    def finish(self) -> tuple[Motion, dict, Motion, dict]:
        """(motion, report, retargeted motion, retarget report) from the whole take, by the
        offline pipeline; ArmatureError when the take has no usable body."""
        return finish_recording(*self.finish_args())


def finish_recording(target: Skeleton, recording, filter: str, fps: float,
                     params: OneEuroParams, feet: str, live_lengths: dict | None = None
                     ) -> tuple[Motion, dict, Motion, dict]:
    """The offline pipeline on a live take's recording: ``convert_recording`` (same filter
    and grid) then ``retarget`` onto ``target``. The take keeps the sensor's placement
    (``origin="keep"``), as the poses streamed during the session did, so the saved BVHs
    replay exactly what the client saw (docs/live.md)."""
    from armature.motion import convert_recording
    from armature.retarget import retarget

    motion, report = convert_recording(recording, filter=filter, fps=fps,
                                       one_euro_params=params, source="live stream",
                                       origin="keep")
    out, rt_report = retarget(target, motion, feet=feet)
    if live_lengths is not None:
        report["live_bone_lengths_m"] = live_lengths
    return motion, report, out, rt_report


def finish_files(target: Skeleton, recording, filter: str, fps: float, params: OneEuroParams,
                 feet: str, live_lengths: dict | None = None) -> tuple[bytes, dict, bytes, dict]:
    """(motion BVH, report, retargeted BVH, retarget report): :func:`finish_recording` with
    both motions formatted as BVH text (UTF-8 bytes), for a server that runs the end of a
    take in another process and stores the files."""
    from armature.bvh import format_bvh

    motion, report, out, rt_report = finish_recording(target, recording, filter, fps, params,
                                                      feet, live_lengths)
    return format_bvh(motion).encode(), report, format_bvh(out).encode(), rt_report
