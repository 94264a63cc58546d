"""Reading BVH (Biovision Hierarchy) files into a :class:`~armature.bvh.model.Motion`.

What real tools write, and what this reader accepts:

- keywords (``HIERARCHY``, ``ROOT``, ``JOINT``, ``End Site``, ``OFFSET``, ``CHANNELS``,
  ``MOTION``, ``Frames:``, ``Frame Time:``) in any letter case; tabs, CRLF or CR line ends,
  blank lines, a UTF-8 byte-order mark;
- 0 to 6 channels on any joint, any rotation order, different per joint; position
  channels on non-root joints (their values replace the OFFSET for that axis);
- several roots; zero-length bones; joints without an End Site;
- a ``Frames:`` count that disagrees with the data rows: the rows win and a
  :class:`BVHWarning` says so.

Malformed input raises :class:`BVHParseError`, whose one-line message names the source,
the line number and what was expected there.

Angles in the file are degrees; the rotation of a joint is the product of its rotation
channels in the listed order (scipy's intrinsic ``from_euler``), see ``model.py``.

Speed: a MOTION block of 4 MB or more goes through one compiled pass (``_compiled``, numba)
that parses and checks every row in place; a smaller one through one bulk C call
(``np.fromstring``) with a NaN sentinel at every line end, which checks each row's length
without a Python loop. Either way a Python scan runs only to word the error when something
is wrong. The Motion's arrays are transposed views of joint- and component-major buffers.
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np

from armature.bvh import _compiled
from armature.bvh.euler import euler_to_quat_cm
from armature.bvh.model import (
    POSITION_CHANNELS,
    ROTATION_CHANNELS,
    EulerCache,
    Motion,
    Skeleton,
)
from armature.errors import InputFormatError, LimitExceededError
from armature.limits import MAX_FRAME_TIME, MIN_FRAME_TIME

__all__ = ["BVHParseError", "BVHWarning", "read_bvh", "parse_bvh"]


class BVHParseError(InputFormatError):
    """A BVH file is malformed; the message names the source, line and what was expected."""


class BVHWarning(UserWarning):
    """A BVH file is readable but inconsistent (e.g. its Frames count disagrees with its rows)."""


# MOTION blocks from this size on go through the compiled parser (its import and first
# call cost more than numpy's parse of a smaller block).
_FAST_MIN_BYTES = 4 << 20
_FAST_MIN_JOINT_FRAMES = 200_000
_MAX_EMPTY_FRAMES = 10_000_000  # Frames: N believed for a skeleton without channels
# Largest magnitudes accepted: lengths (OFFSET and position channels, in any unit: 1e8
# is 100 km in millimetres) and rotation channels (degrees: a million is ~2,800 turns,
# far beyond any unwrapped angle a tool writes, and still exact to 1e-10 degrees).
# Beyond them a number is corruption or an attack (1e308 offsets overflow every product
# to inf), refused with the line like a malformed one.
MAX_ABS_LENGTH = 1e8
MAX_ABS_DEGREES = 1e6
# Hierarchy limits: real rigs have at most a few hundred joints (MakeHuman's 173) and
# chains a few dozen deep (a finger chain under the spine); 10x the largest seen.
MAX_DEPTH = 512
MAX_JOINTS = 10_000
_NUMBER_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z", re.ASCII)
_COUNT_RE = re.compile(r"\d+\Z", re.ASCII)
_ALL_CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS
_CHANNEL_BY_LOWER = {c.lower(): c for c in _ALL_CHANNELS}
_MOTION_RE = re.compile(rb"^[ \t]*MOTION[ \t]*\r?$", re.IGNORECASE | re.MULTILINE)
_FRAMES_RE = re.compile(r"^frames\s*:?\s*(.*)$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^frame\s*time\s*:?\s*(.*)$", re.IGNORECASE)


def read_bvh(path: str | os.PathLike, max_frames: int | None = None) -> Motion:
    """Read the BVH file at ``path`` (see the module docstring for what is accepted).

    max_frames: if given, more data rows than this raise LimitExceededError."""
    path = Path(path)
    return _parse(path.read_bytes(), str(path), 4, max_frames)


def parse_bvh(text: str | bytes, source: str = "<string>", max_frames: int | None = None) -> Motion:
    """Parse BVH content given as text or bytes; ``source`` names it in error messages."""
    return _parse(text, source, 4, max_frames)


def _parse(text: str | bytes, source: str, stacklevel: int, max_frames: int | None = None) -> Motion:
    """``stacklevel`` points warnings at the caller of the public function."""
    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    if b"\n" not in data and b"\r" in data:
        data = data.replace(b"\r", b"\n")  # classic Mac line ends
    m = _MOTION_RE.search(data)
    header_bytes = data[: m.start()] if m else data
    motion_line = header_bytes.count(b"\n") + 1
    skeleton = _HierarchyParser(_decode(header_bytes), source).parse(motion_line if m else None)
    return _parse_motion(data, m.end(), motion_line, skeleton, source, stacklevel, max_frames)


def _decode(b: bytes) -> str:
    try:
        return b.decode("utf-8")
    except UnicodeDecodeError:
        return b.decode("latin-1")


class _HierarchyParser:
    """Token-stream parser of the HIERARCHY section (iterative: no recursion limit)."""

    def __init__(self, text: str, source: str):
        self.source = source
        self.tokens: list[tuple[str, int, str]] = []  # (kind or word, line, joint name)
        self.last_line = 1
        for lineno, line in enumerate(text.split("\n"), start=1):
            words = line.split()
            if not words:
                continue
            self.last_line = lineno
            head = words[0].upper()
            if head in ("ROOT", "JOINT"):
                rest = words[1:]
                brace = bool(rest) and rest[-1] == "{"
                if brace:
                    rest = rest[:-1]
                if not rest:
                    self.fail(lineno, f"expected a joint name after {words[0]}")
                self.tokens.append((head, lineno, " ".join(rest)))
                if brace:
                    self.tokens.append(("{", lineno, ""))
            elif head == "END":
                rest = words[1:]
                if rest and rest[0].upper() == "SITE":
                    rest = rest[1:]
                self.tokens.append((words[0], lineno, ""))
                # some exporters name the End Site ("End Site LeftToe_end"): ignore the name
                if rest and rest[-1] == "{":
                    self.tokens.append(("{", lineno, ""))
            else:
                for w in words:
                    self.tokens.append((w, lineno, ""))

    def fail(self, line: int, what: str) -> None:
        raise BVHParseError(f"{self.source}: line {line}: {what}")

    def parse(self, motion_line: int | None) -> Skeleton:
        """The Skeleton; ``motion_line`` is the MOTION keyword's line (None if absent)."""
        motion_found = motion_line is not None
        toks = self.tokens
        if not toks or toks[0][0].upper() != "HIERARCHY":
            found = f"found {toks[0][0]!r}" if toks else "the file is empty"
            self.fail(toks[0][1] if toks else 1, f"expected HIERARCHY, {found}")
        names: list[str] = []
        parents: list[int] = []
        offsets: list[list[float] | None] = []
        channels: list[tuple[str, ...]] = []
        opened: list[int] = []
        end_sites: dict[int, list[float]] = {}
        seen: dict[str, int] = {}
        # stack entries: (joint index, is_end_site, end-site offset holder)
        stack: list[list] = []
        pending: tuple | None = None
        i, n = 1, len(toks)
        while i < n:
            word, line, name = toks[i]
            up = word.upper()
            i += 1
            if pending is not None:
                if word != "{":
                    self.fail(line, f"expected '{{' after {pending[2]}, found {word!r}")
                if len(stack) >= MAX_DEPTH:
                    self.fail(line, f"{pending[2]} is nested more than {MAX_DEPTH} levels deep "
                                    f"(no skeleton has such a chain)")
                if len(names) > MAX_JOINTS:
                    self.fail(line, f"more than {MAX_JOINTS:,} joints (the limit)")
                stack.append([pending[0], pending[1], None, pending[3], pending[2]])
                pending = None
                continue
            if up in ("ROOT", "JOINT"):
                if up == "ROOT" and stack:
                    self.fail(line, f"expected '}}' closing {self._what(stack[-1], names)} before ROOT")
                if up == "JOINT" and not stack:
                    self.fail(line, "expected ROOT or MOTION, found JOINT outside any ROOT")
                if up == "JOINT" and stack[-1][1]:
                    self.fail(line, "expected '}' closing End Site before JOINT")
                if name in seen:
                    self.fail(line, f"duplicate joint name {name!r} (first at line {seen[name]})")
                seen[name] = line
                names.append(name)
                parents.append(stack[-1][0] if stack else -1)
                offsets.append(None)
                channels.append(())
                opened.append(line)
                pending = (len(names) - 1, False, f"{up} {name}", line)
            elif up == "END":
                if not stack or stack[-1][1]:
                    self.fail(line, "expected JOINT, OFFSET, CHANNELS or '}', found End Site")
                j = stack[-1][0]
                if j in end_sites:
                    self.fail(line, f"JOINT {names[j]} has a second End Site")
                pending = (j, True, "End Site", line)
            elif word == "}":
                if not stack:
                    self.fail(line, "found '}' with no open ROOT, JOINT or End Site")
                j, is_end, off, _, _ = stack.pop()
                if is_end:
                    if off is None:
                        self.fail(line, f"expected OFFSET in the End Site of {names[j]} before '}}'")
                    end_sites[j] = off
                elif offsets[j] is None:
                    self.fail(line, f"expected OFFSET in JOINT {names[j]} before '}}'")
            elif up == "OFFSET":
                if not stack:
                    self.fail(line, "found OFFSET outside any ROOT or JOINT")
                top = stack[-1]
                if (top[2] if top[1] else offsets[top[0]]) is not None:
                    self.fail(line, f"second OFFSET in {self._what(top, names)}")
                vals = []
                for _ in range(3):
                    if i >= n:
                        self.fail(line, "expected 3 numbers after OFFSET, found the end of the hierarchy")
                    tok, tline, _ = toks[i]
                    vals.append(self._number(tok, tline, "OFFSET"))
                    i += 1
                if top[1]:
                    top[2] = vals
                else:
                    offsets[top[0]] = vals
            elif up == "CHANNELS":
                if not stack or stack[-1][1]:
                    where = "an End Site" if stack else "any ROOT or JOINT"
                    self.fail(line, f"found CHANNELS in {where}")
                j = stack[-1][0]
                if channels[j]:
                    self.fail(line, f"second CHANNELS in JOINT {names[j]}")
                if i >= n:
                    self.fail(line, "expected a channel count after CHANNELS")
                tok, tline, _ = toks[i]
                i += 1
                count = int(tok) if _COUNT_RE.match(tok) else -1
                if not 0 <= count <= 6:
                    self.fail(tline, f"expected a channel count from 0 to 6 after CHANNELS, found {tok!r}")
                chans = []
                for _ in range(count):
                    tok, tline, _ = toks[i] if i < n else ("the end of the hierarchy", line, "")
                    c = _CHANNEL_BY_LOWER.get(tok.lower())
                    if c is None:
                        self.fail(
                            tline,
                            f"unknown channel {tok!r}: CHANNELS {count} expects {count} names among "
                            + ", ".join(_ALL_CHANNELS),
                        )
                    if c in chans:
                        self.fail(tline, f"channel {c} listed twice in JOINT {names[j]}")
                    chans.append(c)
                    i += 1
                channels[j] = tuple(chans)
            elif up == "HIERARCHY":
                self.fail(line, "found a second HIERARCHY")
            elif stack:
                self.fail(
                    line,
                    f"expected JOINT, End Site, OFFSET, CHANNELS or '}}' in {self._what(stack[-1], names)}, found {word!r}",
                )
            else:
                self.fail(line, f"expected ROOT or MOTION, found {word!r}")
        if pending is not None:
            self.fail(self.last_line, f"expected '{{' after {pending[2]}")
        if stack:
            where = "MOTION" if motion_found else "the end of the file"
            opened_at = stack[-1][3]
            self.fail(
                motion_line if motion_found else self.last_line,
                f"expected '}}' closing {self._what(stack[-1], names)} (opened at line {opened_at}) before {where}",
            )
        if not names:
            self.fail(self.last_line, "expected ROOT after HIERARCHY")
        if not motion_found:
            self.fail(self.last_line, "expected MOTION after the hierarchy")
        return Skeleton(names, parents, offsets, channels, end_sites)

    @staticmethod
    def _what(entry, names) -> str:
        return f"the End Site of {names[entry[0]]}" if entry[1] else entry[4]

    def _number(self, tok: str, line: int, after: str) -> float:
        v = _number(tok)
        if v is None:
            self.fail(line, f"expected a number after {after}, found {tok!r}")
        if abs(v) > MAX_ABS_LENGTH:
            self.fail(line, f"{after} value {tok[:30]} is beyond ±{MAX_ABS_LENGTH:g} "
                            f"(no skeleton is that large in any unit)")
        return v


def _parse_motion(
    block: bytes,
    start: int,
    motion_line: int,
    skeleton: Skeleton,
    source: str,
    stacklevel: int = 2,
    max_frames: int | None = None,
) -> Motion:
    """Frames / Frame Time and the rows of ``block[start:]`` (not sliced: no copy)."""

    def fail(line: int, what: str):
        raise BVHParseError(f"{source}: line {line}: {what}")

    # The rest of the MOTION line (usually just its line end), then Frames / Frame Time.
    nl = block.find(b"\n", start)
    pos = len(block) if nl < 0 else nl + 1
    line = motion_line + 1
    frames_hdr = frame_time = None
    while (frames_hdr is None or frame_time is None) and pos < len(block):
        nl = block.find(b"\n", pos)
        end = len(block) if nl < 0 else nl
        text = _decode(block[pos:end]).strip()
        pos = end + 1
        if text:
            mf, mt = _FRAMES_RE.match(text), _FRAME_TIME_RE.match(text)
            if mt and frame_time is None:
                frame_time = _number(mt.group(1))
                if frame_time is None or not frame_time > 0:
                    fail(line, f"expected a positive number of seconds after 'Frame Time:', found {mt.group(1)!r}")
                if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
                    fail(line, f"'Frame Time: {mt.group(1)[:24]}' is outside {MIN_FRAME_TIME:g} to "
                               f"{MAX_FRAME_TIME:g} seconds")
            elif mf and frames_hdr is None:
                frames_hdr = int(mf.group(1)) if _COUNT_RE.match(mf.group(1)) else -1
                if frames_hdr < 0:
                    fail(line, f"expected a frame count after 'Frames:', found {mf.group(1)!r}")
            else:
                want = "'Frames: N'" if frames_hdr is None else "'Frame Time: seconds'"
                fail(line, f"expected {want}, found {text[:40]!r}")
        line += 1
    if frames_hdr is None or frame_time is None:
        want = "'Frames: N'" if frames_hdr is None else "'Frame Time: seconds'"
        fail(line, f"expected {want} after MOTION, found the end of the file")
    first_data_line = line
    C = skeleton.num_channels
    if C == 0 and frames_hdr > (max_frames if max_frames is not None else _MAX_EMPTY_FRAMES):
        # rows without values cannot be counted: the header is all there is to go by
        raise LimitExceededError(
            f"{source}: Frames: {frames_hdr} on a skeleton without channels is too many to believe"
        )
    values = _parse_rows(block, pos, C, first_data_line, frames_hdr, source)
    if max_frames is not None and values.shape[0] > max_frames:
        raise LimitExceededError(
            f"{source}: {values.shape[0]} frames, more than the limit of {max_frames}"
        )
    _check_magnitudes(values, skeleton, block[pos:], first_data_line, source)
    rows = values.shape[0]
    if rows != frames_hdr:
        warnings.warn(
            f"{source}: the header says Frames: {frames_hdr} but there are {rows} data rows; using {rows}",
            BVHWarning,
            stacklevel=stacklevel,
        )
    return _motion_from_channels(skeleton, frame_time, values)


def _check_magnitudes(values: np.ndarray, skeleton: Skeleton, data: bytes, first_line: int,
                      source: str) -> None:
    """BVHParseError naming the line of the first row whose rotation channel is beyond
    ±MAX_ABS_DEGREES or position channel beyond ±MAX_ABS_LENGTH."""
    if not values.size:
        return
    kinds = [c in ROTATION_CHANNELS for chans in skeleton.channels for c in chans]
    limit = np.where(np.array(kinds), MAX_ABS_DEGREES, MAX_ABS_LENGTH)
    over = np.abs(values) > limit
    if not over.any():
        return
    r, c = (int(v[0]) for v in np.nonzero(over))
    row = -1
    for k, raw in enumerate(data.split(b"\n")):  # the r-th non-blank line (error path)
        if raw.strip():
            row += 1
            if row == r:
                what = "degrees" if kinds[c] else "length"
                raise BVHParseError(
                    f"{source}: line {first_line + k}: value {c + 1} of frame {r} "
                    f"({values[r, c]:g} {what}) is beyond ±{limit[c]:g}")
    raise BVHParseError(f"{source}: frame {r}: value {c + 1} is beyond ±{limit[c]:g}")


def _number(tok: str | bytes) -> float | None:
    """A finite decimal number as BVH writers print it, else None (Python's float() would
    also take "1_000", "infinity" or "nan")."""
    if isinstance(tok, bytes):
        tok = tok.decode("latin-1")
    if not _NUMBER_RE.match(tok):
        return None
    v = float(tok)
    return v if np.isfinite(v) else None


def _parse_rows(
    whole: bytes, start: int, C: int, first_line: int, frames_hdr: int, source: str
) -> np.ndarray:
    """(R, C) channel values, one row per non-blank line of ``whole[start:]``."""
    if len(whole) - start >= _FAST_MIN_BYTES and _compiled.available() and C:
        values, status, bad_line = _compiled.parse_rows(whole, start, C, frames_hdr)
        if status == _compiled.OK:
            return values
        if status != _compiled.NEEDS_SLOW:
            _diagnose(whole[start:], bad_line, C, first_line, source)
    data = whole[start:]
    if C == 0:
        if data.strip():
            _diagnose(data, 0, C, first_line, source)
        return np.zeros((frames_hdr, 0))
    n_lines = data.count(b"\n") + 1
    # One NaN sentinel per line: rows are the runs between sentinels, so their lengths
    # (and the line of any bad row) fall out of the NaN positions.
    buf = data.replace(b"\n", b" nan\n") + b" nan"
    vals = _bulk_floats(buf)
    if vals is None:  # a non-number somewhere
        _diagnose(data, _first_unparsable_line(data), C, first_line, source)
    nan_idx = np.flatnonzero(np.isnan(vals))
    if len(nan_idx) != n_lines:  # a 'nan' in the data itself
        _diagnose(data, 0, C, first_line, source)
    lengths = np.diff(nan_idx, prepend=-1) - 1
    bad = np.flatnonzero((lengths != 0) & (lengths != C))
    if len(bad):
        _diagnose(data, int(bad[0]), C, first_line, source)
    full = np.flatnonzero(lengths == C)
    R = len(full)
    if R and full[-1] == R - 1:  # no blank line before the last row: a strided view
        values = vals[: R * (C + 1)].reshape(R, C + 1)[:, :C]
    else:
        values = vals[~np.isnan(vals)].reshape(R, C)
    if not np.isfinite(values).all():
        r = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
        _diagnose(data, int(full[r]), C, first_line, source)
    return values


def _bulk_floats(buf: bytes) -> np.ndarray | None:
    """All whitespace-separated numbers of ``buf`` in one C call, or None if one is not a
    number (numpy >= 2.3 raises, older versions warn and stop early)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            vals = np.fromstring(buf, sep=" ")
        except ValueError:
            return None
    return None if caught else vals


def _first_unparsable_line(data: bytes, chunk: int = 1 << 20) -> int:
    """Index of a line at or shortly before the one where bulk parsing fails: chunks of
    whole lines are parsed in bulk to find the failing one, whose first line is returned,
    so that only that chunk needs a line-by-line scan."""
    start, line = 0, 0
    while start < len(data):
        end = data.find(b"\n", min(start + chunk, len(data)))
        end = len(data) if end < 0 else end + 1
        if _bulk_floats(data[start:end]) is None:
            return line
        line += data.count(b"\n", start, end)
        start = end
    return 0


def _diagnose(data: bytes, start: int, C: int, first_line: int, source: str) -> None:
    """Find the first bad data line at or after line index ``start`` and raise for it."""
    lines = data.split(b"\n")
    frame = sum(1 for ln in lines[:start] if ln.strip())
    for k in range(start, len(lines)):
        words = lines[k].split()
        if not words:
            continue
        frame += 1
        where = f"{source}: line {first_line + k}"
        for v, w in enumerate(words, start=1):
            if _number(w) is None:
                raise BVHParseError(
                    f"{where}: expected a number, found {_decode(w)[:30]!r} (value {v} of frame {frame})"
                )
        if len(words) != C:
            raise BVHParseError(
                f"{where}: expected {C} values in frame {frame} (one per channel), found {len(words)}"
            )
    raise BVHParseError(f"{source}: line {first_line + start}: unreadable MOTION data")


def _motion_from_channels(skeleton: Skeleton, frame_time: float, values: np.ndarray) -> Motion:
    """Build a Motion from (F, C) channel values laid out as ``skeleton.channels``.

    The arrays are allocated joint- and component-major, (J, 4 or 3, F), and handed to the
    Motion as (F, J, ·) transposed views: every per-joint, per-component step here and in
    forward kinematics then runs over contiguous memory with no copy."""
    F, J = values.shape[0], skeleton.num_joints
    cols = values.T  # (C, F): each channel contiguous as the compiled parser leaves them
    if F and cols.strides[1] != cols.itemsize:
        cols = np.ascontiguousarray(cols)
    rot = np.empty((J, 4, F))
    tr = np.empty((J, 3, F))
    rot_cols = np.full((J, 3), -1, dtype=np.int64)
    axes = np.zeros((J, 3), dtype=np.int64)
    orders: list[str | None] = []
    col = 0
    for j, chans in enumerate(skeleton.channels):
        tr[j] = skeleton.offsets[j][:, None]
        r = 0
        for c in chans:
            if c in POSITION_CHANNELS:
                tr[j, "XYZ".index(c[0])] = cols[col]
            else:
                rot_cols[j, r] = col
                axes[j, r] = "XYZ".index(c[0])
                r += 1
            col += 1
        orders.append(skeleton.rotation_order(j))
    if F * J >= _FAST_MIN_JOINT_FRAMES and _compiled.available():
        _compiled.euler_columns_to_quat(cols, rot_cols, axes, rot)
    else:
        for j, order in enumerate(orders):
            if order:
                euler_to_quat_cm([cols[c] for c in rot_cols[j, : len(order)]], order, rot[j])
            else:
                rot[j] = np.array([0.0, 0.0, 0.0, 1.0])[:, None]
    return Motion(
        skeleton,
        frame_time,
        rot.transpose(2, 0, 1),
        tr.transpose(2, 0, 1),
        EulerCache(orders, columns=cols, rot_cols=rot_cols),
    )
