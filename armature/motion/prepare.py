"""From a :class:`~armature.kinect.Recording` to one clean, uniformly timed body track.

Steps: choose the body, trim frames without it at both ends, fill untracked joints,
put the frames on a uniform time grid. All vectorized over frames (loops run over joints).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armature.errors import ArmatureError
from armature.kinect import INFERRED, MISSING, TRACKED, Recording


@dataclass
class Track:
    """One body on a uniform time grid.

    positions: (F, J, 3) metres, Y up, every value finite.
    weight:    (F, J) how much each sample is trusted: 1 tracked, 0.5 inferred,
               0.1 filled in (for the rotation fits).
    fps:       frames per second of the grid.
    """

    positions: np.ndarray
    weight: np.ndarray
    fps: float


#: How the performer is chosen when a take holds several bodies (report and docs say it).
BODY_RULE = ("the body tracked in the most frames; on a tie, the one nearest the sensor's "
             "centre line (smallest mean |x|, the lateral offset from the optical axis); "
             "--body / body picks another")


def list_bodies(rec: Recording) -> list[dict]:
    """Every body of the take: ``{"id", "tracked_frames", "mean_offset_m"}`` in the order of
    :data:`BODY_RULE` (the default performer first).

    tracked_frames: frames in which at least one of its joints is tracked;
    mean_offset_m: mean |x| (metres) of its known joints, the distance across the sensor's
    centre line (x is lateral in every Kinect camera space, and Y-up turns keep it).
    """
    return bodies_from_rows(rec.body_ids, *body_row_stats(rec.positions, rec.confidence))


def body_row_stats(positions: np.ndarray, confidence: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row (frame, body) of a recording, what :func:`list_bodies` needs: (any joint
    tracked (R,), sum of |x| over the known joints (R,), number of known joints (R,)).
    Row by row, so the rows of a take read in chunks give the same values."""
    known = confidence != MISSING
    absx = np.where(known, np.abs(np.nan_to_num(positions[..., 0])), 0.0).sum(axis=1)
    return np.any(confidence == TRACKED, axis=1), absx, known.sum(axis=1)


def bodies_from_rows(body_ids: np.ndarray, tracked: np.ndarray, absx: np.ndarray,
                     nknown: np.ndarray) -> list[dict]:
    """:func:`list_bodies` from the rows' body ids and :func:`body_row_stats`."""
    seen = tracked & (body_ids >= 0)  # as Recording.body_frame_counts
    ids, n_seen = np.unique(body_ids[seen], return_counts=True)
    counts = {int(i): int(c) for i, c in zip(ids, n_seen, strict=True)}
    if not counts:
        return []
    out = []
    for bid, frames in counts.items():  # a handful of bodies: one pass over the rows each
        rows = body_ids == bid
        n = int(nknown[rows].sum())
        offset = float(absx[rows].sum() / n) if n else float("inf")
        out.append({"id": bid, "tracked_frames": frames, "mean_offset_m": round(offset, 4)})
    out.sort(key=lambda b: (-b["tracked_frames"], b["mean_offset_m"], b["id"]))
    return out


def choose_body(rec: Recording, body: int | None, source: str) -> tuple[int, list[dict]]:
    """(body id, :func:`list_bodies`): the performer by :data:`BODY_RULE`, or ``body``;
    ArmatureError when there is none, or no body with that id."""
    return pick_body(list_bodies(rec), body, source)


def pick_body(bodies: list[dict], body: int | None, source: str) -> tuple[int, list[dict]]:
    """:func:`choose_body` from the :func:`list_bodies` list."""
    if not bodies:
        raise ArmatureError(f"no tracked body in {source}")
    if body is None:
        return bodies[0]["id"], bodies
    if body not in {b["id"] for b in bodies}:
        raise ArmatureError(f"{source}: no tracked body with id {body} "
                            f"(bodies: {', '.join(str(b['id']) for b in bodies)})")
    return body, bodies


def trim(rec: Recording) -> tuple[Recording, int, int]:
    """Drop the frames at both ends where no joint of the body is tracked or inferred."""
    present = np.flatnonzero(np.any(rec.confidence != MISSING, axis=1))
    lo, hi = int(present[0]), int(present[-1]) + 1
    if lo == 0 and hi == rec.num_rows:
        return rec, 0, 0
    sl = slice(lo, hi)
    out = Recording(rec.positions[sl], rec.confidence[sl], rec.timestamps[sl] - rec.timestamps[lo],
                    rec.joint_names, rec.parents, rec.body_ids[sl], rec.frame_index[sl],
                    rec.format, rec.source, rec.nominal_fps, rec.source_joint_names)
    return out, lo, rec.num_rows - hi


def fill_gaps(pos: np.ndarray, known: np.ndarray, t: np.ndarray, max_gap: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """Fill unknown samples of every joint; returns (filled (F, J, 3), filled mask (F, J)).

    A gap lasting at most ``max_gap`` seconds (between the known samples around it) is
    interpolated linearly; a longer one holds the last known position; before the first
    and after the last known sample the nearest one is held. A joint never known stays
    NaN (the caller drops it).
    """
    out = pos.copy()
    filled = np.zeros(known.shape, dtype=bool)
    for j in range(pos.shape[1]):
        k = np.flatnonzero(known[:, j])
        if len(k) == 0 or len(k) == len(t):
            continue
        miss = np.flatnonzero(~known[:, j])
        tk = t[k]
        for c in range(3):
            out[miss, j, c] = np.interp(t[miss], tk, pos[k, j, c])
        nxt = np.searchsorted(k, miss)  # index into k of the next known sample
        inside = (nxt > 0) & (nxt < len(k))
        prev_k = k[np.clip(nxt - 1, 0, len(k) - 1)]
        next_k = k[np.clip(nxt, 0, len(k) - 1)]
        long_gap = inside & ((t[next_k] - t[prev_k]) > max_gap)
        out[miss[long_gap], j] = pos[prev_k[long_gap], j]
        filled[miss, j] = True
    return out, filled


def nominal_fps(rec: Recording, fps: float | None) -> float:
    """The frame rate to write: ``fps`` if given, else the format's, else the median one."""
    if fps:
        return float(fps)
    if rec.nominal_fps:
        return float(rec.nominal_fps)
    dt = np.diff(rec.timestamps)
    dt = dt[dt > 0]
    if len(dt) == 0:
        return 30.0
    est = 1.0 / float(np.median(dt))
    return float(round(est)) if abs(est - round(est)) < 0.01 * est else est


def grid_slots(t: np.ndarray, fps: float) -> np.ndarray | None:
    """Frame number on the ``fps`` grid of each sample, when the timestamps are a jittered
    version of it (dropped frames allowed); None when they are not (then resample).

    Each interval is rounded to a whole number of frames (≥ 1), so slow clock drift does
    not accumulate; the slots are accepted when every sample lies within 0.3 frame of a
    straight-line fit ``t ≈ t0 + slot · T``.
    """
    if len(t) < 2:
        return np.zeros(len(t), dtype=np.int64)
    steps = np.rint(np.diff(t) * fps).astype(np.int64)
    if np.any(steps < 1) or np.any(np.abs(np.diff(t) * fps - steps) > 0.3):
        return None
    slots = np.concatenate([[0], np.cumsum(steps)])
    T = np.polyfit(slots, t, 1)[0]
    resid = t - (t[0] + slots * T)
    if np.max(np.abs(resid - np.median(resid))) * fps > 0.3 or abs(T * fps - 1.0) > 0.02:
        return None
    return slots


def to_grid(pos: np.ndarray, weight: np.ndarray, t: np.ndarray, fps: float
            ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Samples (F, J, 3) at times ``t`` -> frames on the uniform ``fps`` grid.

    Returns (positions, weights, resampled). Samples that already sit on grid slots are
    kept exactly (the frames between them, dropped by the sensor, are interpolated);
    otherwise positions are interpolated linearly at ``t0 + k / fps``.
    """
    plan = grid_plan(t, fps)
    if plan is None:
        return pos, weight, False
    i, w = plan
    out, wout = apply_grid(pos, weight, i, w)
    return out, wout, True


def grid_plan(t: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray] | None:
    """How :func:`to_grid` makes each grid frame: (i, w), frame k being sample ``i[k] - 1``
    weighted ``1 - w[k]`` plus sample ``i[k]`` weighted ``w[k]``; None when the samples
    are the grid already (every slot filled)."""
    slots = grid_slots(t, fps)
    if slots is not None:
        if slots[-1] + 1 == len(t):
            return None
        grid_t = slots.astype(float)
        sample_t = np.arange(slots[-1] + 1, dtype=float)
        src_t = grid_t
    else:
        n = int(np.floor((t[-1] - t[0]) * fps + 1e-6)) + 1
        sample_t = np.arange(n) / fps
        src_t = t - t[0]
    i = np.clip(np.searchsorted(src_t, sample_t, side="right"), 1, len(src_t) - 1)
    t0, t1 = src_t[i - 1], src_t[i]
    w = np.clip((sample_t - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0, 1.0)
    return i, w


def apply_grid(pos: np.ndarray, weight: np.ndarray, i: np.ndarray, w: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Grid frames (positions, weights) from samples ``pos`` / ``weight`` by the
    :func:`grid_plan` ``(i, w)`` (``i`` indexing ``pos``). Frame by frame, so a block of
    frames gives the values of the whole take."""
    out = pos[i - 1] * (1.0 - w)[:, None, None] + pos[i] * w[:, None, None]
    wout = np.minimum(weight[i - 1], weight[i])
    exact = np.isclose(w, 0.0) | np.isclose(w, 1.0)
    wout = np.where(exact[:, None], np.where(np.isclose(w, 0.0)[:, None], weight[i - 1],
                                             weight[i]), np.minimum(wout, 0.5))
    return out, wout


def sample_weights(conf: np.ndarray, filled: np.ndarray) -> np.ndarray:
    """Trust of each sample for the fits: 1 tracked, 0.5 inferred, 0.1 filled in."""
    w = np.where(conf == TRACKED, 1.0, np.where(conf == INFERRED, 0.5, 0.1))
    return np.where(filled, 0.1, w)
