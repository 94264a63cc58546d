"""Readers of the Kinect family of skeleton recordings -> :class:`Recording`.

Layouts are those documented in ``../shared/data/MANIFEST.md``; the generic formats are
documented in ``docs/recording-formats.md``. Every reader returns positions in metres,
Y up, right-handed, obtained from the sensor's frame by a *proper* rotation (never a
mirror), so the recorded trajectory and the subject's handedness are kept.
"""

from __future__ import annotations

import re
import warnings
from itertools import repeat
from pathlib import Path

import numpy as np

from armature.errors import InputFormatError
from armature.limits import check_recording_size

from .joints import (
    KINECT_V1,
    KINECT_V1_PARENT,
    KINECT_V2,
    KINECT_V2_PARENT,
    MSR_ACTION3D,
    armature_name,
    parents_from_edges,
    parents_from_map,
    tree_error,
)
from .recording import INFERRED, MISSING, TRACKED, Recording

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001, "dm": 0.1, "in": 0.0254, "ft": 0.3048}


def _load_table(path: Path, text: str, delimiter: str | None, ncols: int | None) -> np.ndarray:
    """Numbers of a delimited text table; InputFormatError naming file and line on failure.

    The lines go to loadtxt as a list of ``str`` (split on ``\n`` only, as a text stream
    splits them): an ``io.StringIO`` of the text holds it again at 4 bytes per character
    (330 MB for an hour of Kinect v2 CSV) and parses ~1.5x slower.
    """
    try:
        return np.loadtxt(text.split("\n"), delimiter=delimiter, ndmin=2, comments="#",
                          usecols=range(ncols) if ncols else None)
    except ValueError:
        raise InputFormatError(_first_bad_line(path, text, delimiter, ncols)) from None


#: Largest magnitude a coordinate may have, in the file's unit (1e9 is a million km in
#: metres, 1,000 km in millimetres): beyond it a number is corruption, not a body.
MAX_ABS_COORD = 1e9


def _line_of_row(text: str, row: int) -> int:
    """1-based line number of the ``row``-th data row of a table (blank lines and ``#``
    comments are not rows, as for loadtxt)."""
    r = -1
    for n, line in enumerate(text.split("\n"), 1):
        if line.split("#", 1)[0].strip():
            r += 1
            if r == row:
                return n
    return n


def _check_table(path: Path, text: str, arr: np.ndarray, rows_per_frame: int = 1,
                 coords: slice = slice(None), first: str | None = None) -> None:
    """InputFormatError naming the line (and frame) of the first value that is not a finite
    number (``nan``, ``inf``, ``1e400``) or a coordinate (columns ``coords``) beyond
    :data:`MAX_ABS_COORD`: sensors write neither, and downstream they would only become
    silent gaps or overflow."""
    if arr.size == 0:
        return
    bad = ~np.isfinite(arr)
    with np.errstate(invalid="ignore"):
        bad[:, coords] |= np.abs(arr[:, coords]) > MAX_ABS_COORD
    if not bad.any():
        return
    r = int(np.flatnonzero(bad.any(axis=1))[0])
    c = int(np.flatnonzero(bad[r])[0])
    frame = r // rows_per_frame
    what = first if (c == 0 and first) else f"value {c + 1}"
    raise InputFormatError(f"{path}: line {_line_of_row(text, r)}: frame {frame}: {what} "
                           f"({arr[r, c]:g}) is not a finite number of plausible size")


def _first_bad_line(path: Path, text: str, delimiter: str | None, ncols: int | None) -> str:
    """One-line message for the first line of a table that does not parse (slow path)."""
    width = None
    for n, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        cells = [c.strip() for c in (s.split(delimiter) if delimiter else s.split())]
        if delimiter and ncols and len(cells) > ncols and not any(cells[ncols:]):
            cells = cells[:ncols]  # a trailing delimiter
        want = ncols or width or len(cells)
        width = width or len(cells)
        if len(cells) < want or (not ncols and len(cells) != want):
            return f"{path}: line {n}: expected {want} values, got {len(cells)}"
        for k, c in enumerate(cells[:want]):
            try:
                float(c)
            except ValueError:
                return f"{path}: line {n}: value {k + 1} is not a number: {c[:20]!r}"
    return f"{path}: malformed table"


def _rank_within(groups: np.ndarray) -> np.ndarray:
    """0, 1, 2, … for the successive rows of each group (groups given per row)."""
    order = np.argsort(groups, kind="stable")
    g = groups[order]
    start = np.r_[0, np.flatnonzero(np.diff(g)) + 1]
    first = np.repeat(start, np.diff(np.r_[start, len(g)]))
    rank = np.empty(len(g), dtype=np.int64)
    rank[order] = np.arange(len(g)) - first
    return rank


def _state_confidence(state: np.ndarray) -> np.ndarray:
    """Kinect trackingState (2 tracked, 1 inferred, 0 not tracked) -> confidence levels."""
    s = np.rint(state).astype(np.int64)
    return np.where(s >= 2, TRACKED, np.where(s == 1, INFERRED, MISSING)).astype(np.uint8)


def _zero_rows_missing(pos: np.ndarray, conf: np.ndarray) -> None:
    """Sensors write (0, 0, 0) for a joint they lost: mark it missing, in place."""
    conf[np.all(pos == 0.0, axis=-1)] = MISSING


def _renamed(names: list[str]) -> list[str]:
    out = [armature_name(n) for n in names]
    seen: dict[str, int] = {}
    for i, n in enumerate(out):  # keep names unique even for odd generic inputs
        if n in seen:
            seen[n] += 1
            out[i] = f"{n}_{seen[n]}"
        else:
            seen[n] = 0
    return out


# -- Kinect v2 CSV -------------------------------------------------------------------------
def read_kinect_v2_csv(path: Path, text: str) -> Recording:
    """Kinect v2 CSV: ``timestamp, (x, y, z, trackingState) × 25`` per body, 100-ns ticks.

    Camera space is already Y up, right-handed, metres. Several lines with one timestamp
    are several bodies of one frame (numbered 0, 1, … in file order).
    """
    arr = _load_table(path, text, ",", 1 + 4 * 25)
    if len(arr) == 0:
        raise InputFormatError(f"{path}: no frames")
    _check_table(path, text, arr, coords=slice(1, None), first="timestamp")
    ticks = arr[:, 0]
    frames, frame_of_row = np.unique(ticks, return_inverse=True)
    data = arr[:, 1:].reshape(len(arr), 25, 4)
    pos = data[:, :, :3].copy()
    conf = _state_confidence(data[:, :, 3])
    _zero_rows_missing(pos, conf)
    return Recording(pos, conf, (ticks - frames[0]) * 1e-7, _renamed(KINECT_V2),
                     parents_from_map(KINECT_V2, KINECT_V2_PARENT), _rank_within(frame_of_row),
                     frame_of_row, "kinect-v2-csv", str(path), 30.0, list(KINECT_V2))


# -- Kinect v1 text (UTKinect) -------------------------------------------------------------
def read_kinect_v1_text(path: Path, text: str) -> Recording:
    """Kinect v1 text: ``frameNo x1 y1 z1 … x20 y20 z20`` per line, metres, nominal 30 Hz.

    Frame numbers have gaps (their timestamps say so) and duplicates (the first row of a
    frame is kept, as a re-send of the same frame).
    """
    arr = _load_table(path, text, None, None)
    if arr.shape[1] != 61:
        raise InputFormatError(f"{path}: line 1: expected 61 values (frame + 20 × xyz), "
                               f"got {arr.shape[1]}")
    _check_table(path, text, arr, coords=slice(1, None), first="frame number")
    fn = np.rint(arr[:, 0]).astype(np.int64)
    if np.any(np.diff(fn) < 0):
        bad = int(np.flatnonzero(np.diff(fn) < 0)[0]) + 2
        raise InputFormatError(f"{path}: line {bad}: frame numbers go backwards")
    _, keep = np.unique(fn, return_index=True)
    arr, fn = arr[keep], fn[keep]
    pos = arr[:, 1:].reshape(len(arr), 20, 3)
    conf = np.full(pos.shape[:2], TRACKED, dtype=np.uint8)
    _zero_rows_missing(pos, conf)
    return Recording(pos, conf, (fn - fn[0]) / 30.0, _renamed(KINECT_V1),
                     parents_from_map(KINECT_V1, KINECT_V1_PARENT), np.zeros(len(fn)), fn,
                     "kinect-v1-text", str(path), 30.0, list(KINECT_V1))


# -- MSRC-12 and KERAAL (whitespace tables, one body per line) -----------------------------
def read_msrc12(path: Path, text: str) -> Recording:
    """MSRC-12 ``.csv`` (space-separated despite the name): ``timestamp x0 y0 z0 w0 … x19
    y19 z19 w19`` per line, 81 values, Kinect v1 joint order, metres, camera space.

    The timestamp is in microseconds (about 33,000 a row at 30 Hz). Rows whose 80 joint
    values are all zero come before tracking starts: no body (they are trimmed). The
    fourth value per joint is 1 throughout and undocumented, so it is not read as a
    tracking state; every joint of a non-empty row is tracked, an all-zero joint missing.
    """
    arr = _load_table(path, text, None, None)
    if arr.shape[1] != 81:
        raise InputFormatError(f"{path}: line 1: expected 81 values (timestamp + 20 × x y z w), "
                               f"got {arr.shape[1]}")
    _check_table(path, text, arr, coords=slice(1, None), first="timestamp")
    us = arr[:, 0]
    if np.any(np.diff(us) <= 0):
        bad = int(np.flatnonzero(np.diff(us) <= 0)[0]) + 2
        raise InputFormatError(f"{path}: line {bad}: timestamps do not increase")
    data = arr[:, 1:].reshape(len(arr), 20, 4)
    pos = data[:, :, :3].copy()
    conf = np.full(pos.shape[:2], TRACKED, dtype=np.uint8)
    _zero_rows_missing(pos, conf)
    empty = np.all(conf == MISSING, axis=1)
    F = len(arr)
    return Recording(pos, conf, (us - us[0]) * 1e-6, _renamed(KINECT_V1),
                     parents_from_map(KINECT_V1, KINECT_V1_PARENT), np.where(empty, -1, 0),
                     np.arange(F), "msrc-12", str(path), 30.0, list(KINECT_V1))


def read_keraal(path: Path, text: str) -> Recording:
    """KERAAL Kinect ``.txt``: ``x y z qx qy qz qw`` × 25 per line (175 values), Kinect v2
    joint order, metres, camera space, 30 Hz, no timestamps (the line is the time base).

    The orientation quaternions (w last; 0 0 0 0 on leaf joints) are not used: the motion
    is solved from the positions, as for every format. An all-zero position is missing.
    """
    arr = _load_table(path, text, None, None)
    if arr.shape[1] != 175:
        raise InputFormatError(f"{path}: line 1: expected 175 values (25 × x y z qx qy qz qw), "
                               f"got {arr.shape[1]}")
    _check_table(path, text, arr)
    pos = arr.reshape(len(arr), 25, 7)[:, :, :3].copy()
    conf = np.full(pos.shape[:2], TRACKED, dtype=np.uint8)
    _zero_rows_missing(pos, conf)
    F = len(arr)
    empty = np.all(conf == MISSING, axis=1)
    return Recording(pos, conf, np.arange(F) / 30.0, _renamed(KINECT_V2),
                     parents_from_map(KINECT_V2, KINECT_V2_PARENT), np.where(empty, -1, 0),
                     np.arange(F), "keraal", str(path), 30.0, list(KINECT_V2))


# -- MSR Action3D --------------------------------------------------------------------------
def _up_rotation(up: str) -> np.ndarray:
    """Proper rotation (3×3) taking the axis ``up`` (``+x`` … ``-z``) to +Y."""
    m = re.fullmatch(r"\s*([+-]?)([xyz])\s*", up.lower())
    if not m:
        raise InputFormatError(f"up axis must be one of +x -x +y -y +z -z, got {up!r}")
    sign = -1.0 if m.group(1) == "-" else 1.0
    axis = m.group(2)
    if axis == "y":
        return np.eye(3) if sign > 0 else np.diag([1.0, -1.0, -1.0])  # half-turn about X
    if axis == "z":  # quarter turn about X: +z -> +y (sign -1: -z -> +y)
        return np.array([[1, 0, 0], [0, 0, sign], [0, -sign, 0]], dtype=float)
    return np.array([[0, -sign, 0], [sign, 0, 0], [0, 0, 1]], dtype=float)  # about Z


def _resolve_sides(names: list[str], pos: np.ndarray) -> list[str]:
    """Name the ``…A``/``…B`` pairs Left/Right from the body's own geometry.

    The subject's left is ``up × facing``. Facing is where the feet point (ankle -> foot,
    horizontally); without feet, the subject is taken to face the sensor (-Z).
    """
    idx = {n: i for i, n in enumerate(names)}
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        facing = np.array([0.0, 0.0, -1.0])
        toe = [pos[:, idx[f"Foot{s}"]] - pos[:, idx[f"Ankle{s}"]] for s in "AB"]
        f = np.nanmedian(np.concatenate(toe), axis=0) if np.isfinite(toe[0]).any() else None
        if f is not None and np.all(np.isfinite(f)) and np.hypot(f[0], f[2]) > 1e-6:
            facing = np.array([f[0], 0.0, f[2]])
        left = np.cross([0.0, 1.0, 0.0], facing)
        side = [np.nanmedian((pos[:, idx[f"{k}A"]] - pos[:, idx[f"{k}B"]]) @ left)
                for k in ("Shoulder", "Hip", "Elbow", "Knee")]
    a_is_left = np.nansum(np.sign(side)) >= 0
    la, lb = ("Left", "Right") if a_is_left else ("Right", "Left")
    out = []
    for n in names:
        if n.endswith("A") and n[:-1] in ("Shoulder", "Hip", "Elbow", "Wrist", "Hand", "Knee",
                                          "Ankle", "Foot"):
            out.append(n[:-1] + la)
        elif n.endswith("B") and n[:-1] in ("Shoulder", "Hip", "Elbow", "Wrist", "Hand", "Knee",
                                            "Ankle", "Foot"):
            out.append(n[:-1] + lb)
        else:
            out.append(n)
    return out


def read_msr_action3d(path: Path, text: str) -> Recording:
    """MSR Action3D ``skeleton3D.txt``: 20 lines ``x y z confidence`` per frame, 15 Hz.

    Column 2 is vertical (+Y up when the head is above the hips; otherwise the frame is
    turned half a turn about X). An all-zero joint is missing; a zero confidence marks
    the joint inferred. The A/B pairs get Left/Right from the geometry
    (:func:`_resolve_sides`), assuming the file's axes are right-handed like the Kinect's.
    """
    arr = _load_table(path, text, None, None)
    if arr.shape[1] != 4:
        raise InputFormatError(f"{path}: line 1: expected 4 values (x y z confidence), "
                               f"got {arr.shape[1]}")
    if len(arr) % 20:
        raise InputFormatError(f"{path}: {len(arr)} lines is not a whole number of 20-joint "
                               f"frames (frame {len(arr) // 20} is cut short)")
    _check_table(path, text, arr, rows_per_frame=20)
    data = arr.reshape(-1, 20, 4)
    pos = data[:, :, :3].copy()
    conf = np.where(data[:, :, 3] > 0, TRACKED, INFERRED).astype(np.uint8)
    _zero_rows_missing(pos, conf)
    pos[conf == MISSING] = np.nan
    names = _resolve_sides(MSR_ACTION3D, pos)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        up = np.nanmedian(pos[:, names.index("Head"), 1] - pos[:, names.index("HipCenter"), 1])
    if np.isfinite(up) and up < 0:
        pos = pos @ _up_rotation("-y").T
    F = len(pos)
    return Recording(pos, conf, np.arange(F) / 15.0, _renamed(names),
                     parents_from_map(names, KINECT_V1_PARENT), np.zeros(F), np.arange(F),
                     "msr-action3d", str(path), 15.0, list(MSR_ACTION3D))


# -- Azure Kinect Body Tracking JSON ---------------------------------------------------------
def _body_rows(path: Path, frames: list, body_key: str, pos_key: str, conf_key: str | None,
               J: int, time_of, id_key: str = "id"):
    """Rows (frame, body) of a JSON frames list; a frame with no body gives one empty row.
    The rows are counted first and checked against the limits before any array exists."""
    R = 0
    for f, frame in enumerate(frames):
        if not isinstance(frame, dict):
            raise InputFormatError(f"{path}: frame {f}: not an object")
        blist = frame.get(body_key) or []
        if not isinstance(blist, list) or not all(isinstance(b, dict) for b in blist):
            raise InputFormatError(f"{path}: frame {f}: {body_key!r} must be a list of objects")
        R += len(blist) or 1
    check_recording_size(R, J, str(path))
    pos = np.full((R, J, 3), np.nan)
    conf = np.zeros((R, J))
    times = np.empty(R)
    bodies = np.full(R, -1, dtype=np.int64)
    fidx = np.empty(R, dtype=np.int64)
    r = 0
    for f, frame in enumerate(frames):
        t = time_of(frame, f)
        blist = frame.get(body_key) or []
        if not blist:
            times[r], fidx[r] = t, f
            r += 1
            continue
        for b, body in enumerate(blist):
            try:
                p = np.array([[np.nan] * 3 if q is None else q for q in body[pos_key]],
                             dtype=float)
            except (KeyError, TypeError, ValueError, OverflowError):
                raise InputFormatError(f"{path}: frame {f}: body {b}: bad {pos_key!r}") from None
            if p.shape != (J, 3):
                raise InputFormatError(f"{path}: frame {f}: body {b}: {pos_key} must be "
                                       f"{J} × 3, got {'×'.join(map(str, p.shape))}")
            c = body.get(conf_key) if conf_key else None
            try:
                c = np.full(J, np.inf) if c is None else np.asarray(c, dtype=float).reshape(J)
                bid = body.get(id_key, b)
                if isinstance(bid, float) and not bid.is_integer():
                    raise ValueError(bid)
                bid = int(bid)
                if not 0 <= bid < 2**63:
                    raise ValueError(bid)
            except (TypeError, ValueError, OverflowError):
                raise InputFormatError(f"{path}: frame {f}: body {b}: bad {conf_key!r} or "
                                       f"{id_key!r} (need {J} numbers and an integer id "
                                       f"in [0, 2^63))") from None
            pos[r], conf[r], times[r], bodies[r], fidx[r] = p, c, t, bid, f
            r += 1
    return pos, conf, times, bodies, fidx


def read_azure_json(path: Path, doc, strict: bool = True) -> Recording:
    """Azure Kinect Body Tracking JSON (offline_processor layout).

    Millimetres, depth-camera axes (+X right, +Y down, +Z forward): turned half a turn
    about X to Y up (a proper rotation). ``bone_list`` gives the hierarchy, rooted at
    PELVIS. A ``joint_confidence`` list per body, when present, uses the SDK levels
    (0 none, 1 low, 2 medium, 3 high): 0 -> missing, 1 -> inferred, ≥2 -> tracked.

    ``doc`` is the file's bytes (parsed by :func:`.jsonio.read_azure_arrays`, the fast
    path: positions as one flat array, orientations skipped) or an already parsed dict;
    bytes that need the exact checks (nulls, odd types) are parsed again as a dict.
    """
    fast = None
    if not isinstance(doc, dict):
        from .jsonio import load_json, read_azure_arrays

        fast = read_azure_arrays(path, doc, strict)
        if fast is None:
            doc = load_json(path, doc)
    if fast is not None:
        names, edges, pos, c, ts, bodies, fidx = fast
        names = [str(n) for n in names]
    else:
        names = [str(n) for n in doc.get("joint_names") or []]
        if not names:
            raise InputFormatError(f"{path}: no joint_names")
        frames = doc.get("frames")
        if not isinstance(frames, list):
            raise InputFormatError(f"{path}: no frames list")

        def time_of(frame, f):
            t = frame.get("timestamp_usec")
            try:
                return f / 30.0 if t is None else float(t) * 1e-6
            except (TypeError, ValueError):
                raise InputFormatError(f"{path}: frame {f}: timestamp_usec must be a number, "
                                       f"got {t!r:.40}") from None

        pos, c, ts, bodies, fidx = _body_rows(path, frames, "bodies", "joint_positions",
                                              "joint_confidence", len(names), time_of,
                                              "body_id")
        edges = [tuple(map(str, e)) for e in doc.get("bone_list") or []
                 if isinstance(e, list | tuple) and len(e) == 2]
    pos, conf = azure_rows(path, pos, c, ts, fidx)
    parents = azure_parents(names, edges)
    t0 = ts[0] if len(ts) else 0.0
    return Recording(pos, conf, ts - t0, _renamed(names), parents, bodies, fidx,
                     "azure-json", str(path), 30.0, names)


def azure_parents(names: list[str], edges) -> np.ndarray:
    """Parent index of each Azure joint from ``bone_list`` pairs, rooted at PELVIS."""
    root = "PELVIS" if "PELVIS" in names else names[0]
    return parents_from_edges(names, [tuple(map(str, e)) for e in edges], root)


def azure_rows(path: Path, pos: np.ndarray, c: np.ndarray, ts: np.ndarray, fidx: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Rows of an Azure take as in the file (mm, +Y down; SDK confidence levels, inf when
    absent) -> (positions (R, J, 3) metres Y up, confidence (R, J) levels), after the
    checks that name the frame of an implausible value. Row by row: a take read in
    chunks gives the same rows (:mod:`.stream`)."""
    _check_finite(path, pos, fidx, "joint position")
    _check_finite(path, np.where(np.isinf(c), 0.0, c), fidx, "joint confidence")
    _check_finite(path, ts, fidx, "timestamp")
    conf = np.where(c >= 2, TRACKED, np.where(c >= 1, INFERRED, MISSING)).astype(np.uint8)
    pos = pos * 1e-3 @ _up_rotation("-y").T
    _zero_rows_missing(pos, conf)
    return pos, conf


def _check_finite(path: Path, values: np.ndarray, frame_of_row: np.ndarray, what: str,
                  limit: float = 1e9) -> None:
    """InputFormatError naming the first frame whose ``what`` is infinite or beyond
    ``limit`` in magnitude (1e9 m, mm or s is no body; NaN means missing and passes)."""
    v = values.reshape(len(values), -1) if values.ndim > 1 else values[:, None]
    with np.errstate(invalid="ignore"):
        bad = np.any(np.isinf(v) | (np.abs(np.nan_to_num(v)) > limit), axis=1)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        raise InputFormatError(f"{path}: frame {int(frame_of_row[r])}: {what} is not a finite "
                               f"number of plausible size")


# -- NTU RGB+D .skeleton ---------------------------------------------------------------------
def read_ntu_skeleton(path: Path, text: str) -> Recording:
    """NTU RGB+D ``.skeleton`` (Kinect v2 camera space, metres, 30 Hz).

    Layout (shahroudy/NTURGB-D read_skeleton_file.m): frame count; per frame a body
    count; per body a line of 10 values (bodyID clipedEdges handLeftConfidence
    handLeftState handRightConfidence handRightState isRestricted leanX leanY
    trackingState), the joint count, then one line of 12 values per joint (x y z depthX
    depthY colorX colorY orientW orientX orientY orientZ trackingState).
    """
    lines = text.splitlines()
    p = 0

    def line_no() -> int:
        return p + 1

    def take_int(what: str) -> int:
        nonlocal p
        while p < len(lines) and not lines[p].strip():
            p += 1
        if p >= len(lines):
            raise InputFormatError(f"{path}: line {line_no()}: file ends where {what} should be")
        try:
            v = int(lines[p].split()[0])
        except ValueError:
            raise InputFormatError(f"{path}: line {line_no()}: expected {what}, "
                                   f"got {lines[p].strip()[:40]!r}") from None
        p += 1
        return v

    nframes = take_int("the frame count")
    J = 25
    # a frame with nobody is one line ("0"): the rows are counted as they come, and such
    # a frame stores no array of its own (None), so two bytes cannot cost 800
    pos_rows, state_rows, bodies, fidx = [], [], [], []
    empty = np.full((1, J, 3), np.nan), np.zeros((1, J))
    for f in range(nframes):
        nb = take_int(f"the body count of frame {f}")
        check_recording_size(len(fidx) + max(nb, 1), J, str(path))
        if nb == 0:
            pos_rows.append(empty[0])
            state_rows.append(empty[1])
            bodies.append(-1)
            fidx.append(f)
        for _ in range(nb):
            info = lines[p].split() if p < len(lines) else []
            if len(info) != 10:
                raise InputFormatError(f"{path}: line {line_no()}: frame {f}: expected 10 body "
                                       f"values, got {len(info)}")
            p += 1
            nj = take_int(f"the joint count of frame {f}")
            if nj != J:
                raise InputFormatError(f"{path}: line {p}: frame {f}: expected 25 joints, "
                                       f"got {nj}")
            block = lines[p:p + nj]
            try:
                vals = np.array(" ".join(block).split(), dtype=float)
                vals = vals.reshape(nj, 12)
            except ValueError:
                raise InputFormatError(f"{path}: line {line_no()}: frame {f}: malformed "
                                       f"joint lines (12 numbers each expected)") from None
            bad = ~np.isfinite(vals).all(axis=1) | (np.abs(vals[:, :3]) > MAX_ABS_COORD).any(axis=1)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise InputFormatError(f"{path}: line {p + k + 1}: frame {f}: joint {k}: a value "
                                       f"is not a finite number of plausible size")
            p += nj
            pos_rows.append(vals[None, :, :3])
            state_rows.append(vals[None, :, 11])
            try:
                bodies.append(int(info[0]))
            except (ValueError, IndexError):
                raise InputFormatError(f"{path}: line {line_no()}: frame {f}: the body id "
                                       f"{(info or [''])[0][:30]!r} is not an integer") from None
            fidx.append(f)
    if not pos_rows:
        raise InputFormatError(f"{path}: no frames")
    pos = np.concatenate(pos_rows)
    conf = _state_confidence(np.concatenate(state_rows))
    _zero_rows_missing(pos, conf)
    fidx_a = np.array(fidx)
    return Recording(pos, conf, fidx_a / 30.0, _renamed(KINECT_V2),
                     parents_from_map(KINECT_V2, KINECT_V2_PARENT), np.array(bodies), fidx_a,
                     "ntu-skeleton", str(path), 30.0, list(KINECT_V2))


# -- generic formats ---------------------------------------------------------------------
_CONF_WORDS = {"tracked": 1.0, "inferred": 0.25, "missing": 0.0, "": 1.0}


def _generic_confidence(c: np.ndarray) -> np.ndarray:
    """Generic confidence (0 missing, (0, 0.5) inferred, ≥ 0.5 tracked) -> levels."""
    return np.where(c >= 0.5, TRACKED, np.where(c > 0, INFERRED, MISSING)).astype(np.uint8)


def _generic_parents(path: Path, names: list[str], given: dict[str, str | None]) -> np.ndarray:
    """Parents from the file, else from the Kinect layout the names belong to;
    InputFormatError when the given parents form no tree (a cycle, no root)."""
    if any(v for v in given.values()):
        for child, par in given.items():
            if par and par not in given:
                raise InputFormatError(f"{path}: joint {child!r}: parent {par!r} is not a joint")
        parents = parents_from_map(names, {k: v for k, v in given.items() if v})
        bad = tree_error(names, parents)
        if bad:
            raise InputFormatError(f"{path}: {bad}")
        return parents
    for layout, pmap in ((KINECT_V2, KINECT_V2_PARENT), (KINECT_V1, KINECT_V1_PARENT)):
        if set(names) <= set(layout):
            return parents_from_map(names, pmap)
    # Armature names of a Kinect layout (Hips, LeftShoulder, …)
    for layout, pmap in ((KINECT_V2, KINECT_V2_PARENT), (KINECT_V1, KINECT_V1_PARENT)):
        ren = {armature_name(k): armature_name(v) for k, v in pmap.items()}
        if set(names) <= {armature_name(n) for n in layout}:
            return parents_from_map(names, ren)
    raise InputFormatError(f"{path}: joint hierarchy unknown: give each joint's parent "
                           f"(see docs/recording-formats.md)")


def _apply_frame(pos: np.ndarray, units: str, up: str, handedness: str, path: Path):
    scale = UNIT_SCALE.get(str(units).lower())
    if scale is None:
        raise InputFormatError(f"{path}: units must be one of {', '.join(UNIT_SCALE)}, "
                               f"got {units!r}")
    pos = pos * scale
    if str(handedness).lower().startswith("l"):
        pos = pos * np.array([1.0, 1.0, -1.0])  # left-handed tracker: flip Z to right-handed
    try:
        rot = _up_rotation(str(up))
    except InputFormatError as e:  # name the file: the reader's message has no path
        raise InputFormatError(f"{path}: {e}") from None
    # one (N, 3) @ (3, 3) product, not one per frame (a stacked matmul of (J, 3) blocks)
    return (pos.reshape(-1, 3) @ rot.T).reshape(pos.shape)


def _meta_fps(path: Path, value) -> float | None:
    """The ``fps`` a generic file declares, checked (a positive finite number) or None."""
    if value is None:
        return None
    try:
        fps = float(value)
    except (TypeError, ValueError):
        fps = float("nan")
    if not (np.isfinite(fps) and 0 < fps <= 1000):
        raise InputFormatError(f"{path}: fps must be a number in (0, 1000], got {value!r}")
    return fps


def _int_cell(cell: str) -> int:
    """A frame or body number written as an integer or a float (``12``, ``12.0``);
    ValueError for non-finite or absurd values (beyond 2**53), so the caller names the line."""
    v = float(cell)
    if not np.isfinite(v) or abs(v) > 2.0**53:
        raise ValueError(cell)
    return int(v)


def _generic_rows_slow(path: Path, lines: list[str], start: int, header: list[str],
                       col: dict[str, int]):
    """Rows of a generic CSV parsed one by one with :mod:`csv` (quotes, comments, ragged
    rows, words, odd numbers): the reference the fast path must equal, and the one that
    names the file and line of a bad row. Same tuple as :func:`_generic_rows_fast`."""
    import csv

    reader = csv.reader(lines[start + 1:])
    names: list[str] = []
    jindex: dict[str, int] = {}
    parent_of: dict[str, str | None] = {}
    rec_f, rec_t, rec_j, rec_b, rec_xyz, rec_c = [], [], [], [], [], []
    for k, row in enumerate(reader):
        ln = start + 2 + k
        if not row or (len(row) == 1 and not row[0].strip()) or row[0].lstrip().startswith("#"):
            continue
        if len(row) < len(header):
            raise InputFormatError(f"{path}: line {ln}: {len(row)} columns, header has "
                                   f"{len(header)}")
        try:
            name = row[col["joint"]].strip()
            if name not in jindex:
                jindex[name] = len(names)
                names.append(name)
                parent_of[name] = None
            if "parent" in col and row[col["parent"]].strip():
                parent_of[name] = row[col["parent"]].strip()
            rec_f.append(_int_cell(row[col["frame"]]))
            t = row[col["time"]].strip() if "time" in col else ""
            rec_t.append(float(t) if t else np.nan)
            rec_j.append(jindex[name])
            rec_b.append(_int_cell(row[col["body"]]) if "body" in col and row[col["body"]].strip() else 0)
            xyz = [row[col[a]].strip() for a in "xyz"]
            rec_xyz.append([float(v) if v and v.lower() != "nan" else np.nan for v in xyz])
            cs = row[col["confidence"]].strip().lower() if "confidence" in col else ""
            rec_c.append(_CONF_WORDS[cs] if cs in _CONF_WORDS else float(cs))
        except (ValueError, KeyError):
            raise InputFormatError(f"{path}: line {ln}: malformed row {','.join(row)[:60]!r}") from None
    return (names, parent_of, np.array(rec_f, dtype=np.int64), np.array(rec_t, dtype=float),
            np.array(rec_j, dtype=np.int64), np.array(rec_b, dtype=np.int64),
            np.array(rec_xyz, dtype=float).reshape(-1, 3), np.array(rec_c, dtype=float))


# widths of the text cells the fast path reads (longer ones go to the slow path): joint and
# parent names, confidence
_FAST_STR = {"joint": 32, "parent": 32, "confidence": 16}
_FAST_NUM = ("frame", "time", "body", "x", "y", "z")


def _few_unique(raw: np.ndarray):
    """``np.unique(raw, return_index=True, return_inverse=True)`` for a column with few
    distinct values (joint names): the values of a sample, every row located among them by
    ``searchsorted`` and checked, the rows not found added. Exact, and several times faster
    than sorting 450k strings."""
    uniq, first = np.unique(raw[:4096], return_index=True)
    at = np.minimum(np.searchsorted(uniq, raw), len(uniq) - 1)
    miss = np.flatnonzero(uniq[at] != raw)
    if len(miss):  # values first seen after the sample (none of them is in uniq)
        u1, f1 = np.unique(raw[miss], return_index=True)
        uniq, first = np.concatenate([uniq, u1]), np.concatenate([first, miss[f1]])
        order = np.argsort(uniq, kind="stable")
        uniq, first = uniq[order], first[order]
        at = np.searchsorted(uniq, raw)
    return uniq, first, at


def _generic_rows_fast(text: str, lines: list[str], start: int, header: list[str],
                       col: dict[str, int]):
    """Rows of a generic CSV through numpy's C ``loadtxt`` (structured dtype), grouped with
    vectorized numpy; ``None`` when the file needs :func:`_generic_rows_slow` (quotes,
    ``#`` after the header, NUL, ragged rows, non-numeric or odd cells, long names, an
    empty first or last cell), which then names the bad line. Returns exactly what the
    slow path returns (``tests/test_kinect_generic_fast.py`` compares them).

    Empty inner cells: loadtxt has no "empty float", so the lines holding ``,,`` get them
    written ``nan`` and those rows read ``nan`` back as "empty" (time/x/y/z NaN, body 0,
    confidence tracked, joint/parent ''); such a line that already says ``nan`` somewhere
    sends the file to the slow path.
    """
    data_lines = lines[start + 1:]
    if any(ch in text for ch in ('"', "\0")) or text.count("#") != sum(
            ln.count("#") for ln in lines[:start + 1]):
        return None
    if "" in data_lines:
        data_lines = [ln for ln in data_lines if ln]  # loadtxt skips them: rows = lines
    if not data_lines:
        return None
    fmask = None  # rows whose 'nan' cells were empty: None none, True all, else a mask
    if ",," in text and "nan" not in text.lower():
        data_lines = list(map(str.replace, data_lines, repeat(",,"), repeat(",nan,")))
        if ",,," in text:
            data_lines = list(map(str.replace, data_lines, repeat(",,"), repeat(",nan,")))
        fmask = True
    elif ",," in text:  # the file says 'nan' somewhere: note which lines were filled
        fmask = np.fromiter(map(str.__contains__, data_lines, repeat(",,")), dtype=bool,
                            count=len(data_lines))
        data_lines = list(data_lines)
        for i in np.flatnonzero(fmask).tolist():
            ln = data_lines[i]
            if "nan" in ln.lower():
                return None
            data_lines[i] = ln.replace(",,", ",nan,").replace(",,", ",nan,")
    used = sorted({col[c] for c in (*_FAST_NUM, *_FAST_STR) if c in col} | {len(header) - 1})
    # the last header column is always read so that a short row fails, as in the slow path
    name_of = {i: h for h, i in col.items()}
    kind = "S" if text.isascii() else "U"  # 1 byte per character when it can
    fields = [(f"c{i}", f"{kind}{_FAST_STR[name_of[i]]}" if name_of.get(i) in _FAST_STR
               else "f8" if name_of.get(i) in _FAST_NUM else "S1") for i in used]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # e.g. "input contained no data"
            tab = np.loadtxt(data_lines, dtype=np.dtype(fields), delimiter=",",
                             comments=None, usecols=used, ndmin=1)
    except (ValueError, UserWarning):
        return None
    n = len(tab)
    if n != len(data_lines):
        return None

    def column(name):
        return tab[f"c{col[name]}"]

    def strings(name):
        """(unique values, first row of each, per-row index) of a text column, unstripped;
        None if a cell may have been cut at the field width."""
        raw = column(name)
        if fmask is not None and fmask is not True:  # an inner empty cell written 'nan'
            empty = b"" if kind == "S" else ""
            raw = np.where(fmask & (raw == (b"nan" if kind == "S" else "nan")), empty, raw)
        uniq, first, inv = _few_unique(raw)
        vals = [u.decode("ascii") if kind == "S" else str(u) for u in uniq.tolist()]
        if any(len(u) >= _FAST_STR[name] for u in vals):
            return None
        if fmask is True:  # every 'nan' was an empty cell
            vals = ["" if u == "nan" else u for u in vals]
        return vals, first, inv

    def integers(name):
        v = column(name)
        if fmask is not None and name == "body":
            v = np.where(fmask & np.isnan(v), 0.0, v)  # an empty body cell means 0
        if not (np.isfinite(v).all() and (np.abs(v) <= 2.0**53).all()):
            return None
        return v.astype(np.int64)  # truncates toward zero, as int(float(cell))

    joints = strings("joint")
    fr = integers("frame")
    bd = integers("body") if "body" in col else np.zeros(n, dtype=np.int64)
    if joints is None or fr is None or bd is None:
        return None
    # joint names in order of first appearance of the stripped name
    uj, first, inv = joints
    stripped = [u.strip() for u in uj]
    first_of: dict[str, int] = {}
    for s, f in zip(stripped, first.tolist(), strict=True):
        first_of[s] = min(f, first_of.get(s, f))
    names = sorted(first_of, key=first_of.__getitem__)
    rank = {nm: i for i, nm in enumerate(names)}
    ji = np.array([rank[s] for s in stripped], dtype=np.int64)[inv]
    parent_of: dict[str, str | None] = dict.fromkeys(names)
    if "parent" in col:
        par = strings("parent")
        if par is None:
            return None
        up, _, pinv = par
        pnames = np.array([u.strip() for u in up], dtype=object)
        given = np.flatnonzero(pnames[pinv] != "")[::-1]
        # the last non-empty parent of each joint wins (first in the reversed rows)
        js, at = np.unique(ji[given], return_index=True)
        for j, p in zip(js.tolist(), pinv[given[at]].tolist(), strict=True):
            parent_of[names[j]] = pnames[p]
    rec_t = column("time").copy() if "time" in col else np.full(n, np.nan)
    xyz = np.stack([column(a) for a in "xyz"], axis=1)
    if "confidence" in col:
        conf = strings("confidence")
        if conf is None:
            return None
        uc, _, cinv = conf
        cvals = []
        for u in uc:
            cs = u.strip().lower()
            try:
                cvals.append(_CONF_WORDS[cs] if cs in _CONF_WORDS else float(cs))
            except ValueError:
                return None
        rec_c = np.array(cvals, dtype=float)[cinv]
    else:
        rec_c = np.full(n, 1.0)
    return names, parent_of, fr, rec_t, ji, bd, xyz, rec_c


def read_generic_csv(path: Path, text: str) -> Recording:
    """Armature generic CSV (docs/recording-formats.md): one row per joint per frame.

    Header ``frame,time,joint,x,y,z,confidence`` (any order; optional ``body`` and
    ``parent`` columns); ``# key: value`` lines before it set ``units`` (default m),
    ``up`` (default +y), ``fps`` and ``handedness`` (default right).
    """
    import csv

    meta: dict[str, str] = {}
    lines = text.splitlines()
    start = 0
    while start < len(lines) and (not lines[start].strip() or lines[start].lstrip().startswith("#")):
        m = re.match(r"\s*#\s*([A-Za-z_]+)\s*[:=]\s*(.*?)\s*$", lines[start])
        if m:
            meta[m.group(1).lower()] = m.group(2)
        start += 1
    reader = csv.reader(lines[start:])
    try:
        header = [h.strip().lower() for h in next(reader)]
    except StopIteration:
        raise InputFormatError(f"{path}: no header line") from None
    need = ["frame", "joint", "x", "y", "z"]
    missing = [c for c in need if c not in header]
    if missing:
        raise InputFormatError(f"{path}: line {start + 1}: header lacks {', '.join(missing)}")
    col = {h: i for i, h in enumerate(header)}
    rows = _generic_rows_fast(text, lines, start, header, col)
    if rows is None:
        rows = _generic_rows_slow(path, lines, start, header, col)
    names, parent_of, fr, rec_t, ji, bd, rec_xyz, rec_c = rows
    with np.errstate(invalid="ignore"):
        bad = (np.isinf(rec_xyz).any(axis=1) | (np.abs(np.nan_to_num(rec_xyz)) > MAX_ABS_COORD).any(axis=1)
               | np.isinf(rec_t) | np.isinf(rec_c))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        data = [n for n, ln in enumerate(lines[start + 1:], start + 2)
                if ln.strip() and not ln.lstrip().startswith("#")]
        raise InputFormatError(f"{path}: line {data[k] if k < len(data) else '?'}: a coordinate, "
                               f"time or confidence is not a finite number of plausible size")
    if not len(fr):
        raise InputFormatError(f"{path}: no data rows")
    # rows grouped by (frame, body) in lexicographic order, as np.unique(axis=0) of the
    # pairs would (without its slow sort of row records); fidx: rank of each row's frame
    uf, finv = np.unique(fr, return_inverse=True)
    ub, binv = np.unique(bd, return_inverse=True)
    finv, binv = finv.reshape(-1), binv.reshape(-1)
    if len(ub) == 1:
        row_of, fidx, bsel = finv, np.arange(len(uf)), np.zeros(len(uf), dtype=np.int64)
    else:
        code, row_of = np.unique(finv * len(ub) + binv, return_inverse=True)
        row_of, fidx, bsel = row_of.reshape(-1), code // len(ub), code % len(ub)
    uniq = np.stack([uf[fidx], ub[bsel]], axis=1)
    J = len(names)
    check_recording_size(len(uniq), J, str(path))
    pos = np.full((len(uniq), J, 3), np.nan)
    conf_v = np.zeros((len(uniq), J))
    pos[row_of, ji] = rec_xyz
    conf_v[row_of, ji] = rec_c
    times = np.full(len(uniq), np.nan)
    times[row_of] = rec_t
    fps = _meta_fps(path, meta.get("fps"))
    frames = uniq[:, 0]
    if np.isnan(times).any():
        if fps is None:
            raise InputFormatError(f"{path}: rows without a time need a '# fps: N' line")
        times = np.where(np.isnan(times), frames / fps, times)
    pos = _apply_frame(pos, meta.get("units", "m"), meta.get("up", "+y"),
                       meta.get("handedness", "right"), path)
    conf = _generic_confidence(conf_v)
    return Recording(pos, conf, times - times.min(), _renamed(names),
                     _generic_parents(path, names, parent_of), uniq[:, 1], fidx,
                     "generic-csv", str(path), fps, names)


def read_generic_json(path: Path, doc: dict) -> Recording:
    """Armature generic JSON (docs/recording-formats.md).

    ``{"fps", "units", "up", "handedness", "joints": [{"name", "parent"}], "frames":
    [{"time", "positions": [[x, y, z] | null, …], "confidence": [c, …]}]}``; a frame may
    instead hold ``"bodies": [{"id", "positions", "confidence"}]``.
    """
    joints = doc.get("joints")
    if not isinstance(joints, list) or not joints:
        raise InputFormatError(f"{path}: 'joints' must be a non-empty list")
    try:
        names = [str(j["name"]) if isinstance(j, dict) else str(j) for j in joints]
        parent_of = {n: (j.get("parent") if isinstance(j, dict) else None)
                     for n, j in zip(names, joints, strict=True)}
    except KeyError:
        raise InputFormatError(f"{path}: every joint needs a 'name'") from None
    frames = doc.get("frames")
    if not isinstance(frames, list):
        raise InputFormatError(f"{path}: 'frames' must be a list")
    check_recording_size(len(frames), len(names), str(path))  # at least a row per frame
    fps = _meta_fps(path, doc.get("fps") or None)

    def time_of(frame, f):
        t = frame.get("time")
        if t is None:
            if fps is None:
                raise InputFormatError(f"{path}: frame {f}: no 'time' and no 'fps'")
            return f / fps
        try:
            return float(t)
        except (TypeError, ValueError):
            raise InputFormatError(f"{path}: frame {f}: 'time' must be a number, got {t!r:.40}") from None

    wrapped = [fr if "bodies" in fr else {**fr, "bodies": [fr]} if fr.get("positions") is not None
               else {**fr, "bodies": []} for fr in frames if isinstance(fr, dict)]
    if len(wrapped) != len(frames):
        raise InputFormatError(f"{path}: every frame must be an object")
    pos, c, ts, bodies, fidx = _body_rows(path, wrapped, "bodies", "positions", "confidence",
                                          len(names), time_of, "id")
    _check_finite(path, pos, fidx, "joint position", MAX_ABS_COORD)
    _check_finite(path, ts, fidx, "time")
    c = np.where(np.isinf(c), 1.0, c)
    pos = _apply_frame(pos, doc.get("units", "m"), doc.get("up", "+y"),
                       doc.get("handedness", "right"), path)
    parents = _generic_parents(path, names, {k: (str(v) if v else None)
                                             for k, v in parent_of.items()})
    t0 = ts.min() if len(ts) else 0.0
    return Recording(pos, _generic_confidence(c), ts - t0, _renamed(names), parents, bodies,
                     fidx, "generic-json", str(path), fps, names)
