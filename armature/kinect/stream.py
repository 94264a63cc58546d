"""An Azure Kinect Body Tracking JSON take read a chunk of frames at a time.

msgspec (like orjson and the standard parser) decodes one JSON document in one call, so
the whole file is read and every frame decoded before the first one can be used: for an
hour-long take that is 480 MB of file pages plus all the arrays at once. Here the
``"frames"`` array is cut into chunks of whole frames and each chunk is decoded on its own
(the same typed structures, :mod:`.jsonio`), the file's pages being released as they are
consumed, so the memory held is one chunk's, whatever the take's length.

Finding where a chunk may end without a tokenizer of our own: a candidate cut is a
``}`` followed by ``,`` (a frame object's end, or a body's inside a frame); the chunk
``[`` + frames + ``]`` decodes only when the cut closes a frame at the array's level (a
cut inside a frame leaves a bracket open, a cut inside a string an unterminated string),
so a failed decode just moves on to the next candidate. ijson would stream the document
token by token, but builds a Python object per number: several seconds for a 10-minute
take, against msgspec's 0.2 s.

Anything this cannot read the way :func:`.readers.read_azure_json` would (``joint_names``
not before ``frames``, nulls or odd types that need the exact path, malformed JSON) gives
:class:`NotStreamable`; the caller then reads the file whole, which names the error.
"""

from __future__ import annotations

import mmap
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import msgspec
import numpy as np

from armature.errors import LimitExceededError
from armature.limits import MAX_RECORDING_JOINTS, MAX_STREAM_CELLS, check_count

from .jsonio import _AzureFrame, frames_to_rows
from .recording import MISSING

#: Bytes of JSON decoded per chunk (about 450 frames of a one-body take).
CHUNK_BYTES = 2 << 20
_FRAMES_KEY = re.compile(rb'"frames"\s*:\s*\[')
_FIRST_KEY = re.compile(rb'\{\s*("(?:[^"\\]|\\.)*")')
_CUT = re.compile(rb"}\s*,")
_LAST = re.compile(rb"}\s*\]")
_SPACE = re.compile(rb"\s*")
_FRAMES_DECODER = msgspec.json.Decoder(list[_AzureFrame])
_DECODE_ERRORS = (msgspec.DecodeError, msgspec.ValidationError, RecursionError)
# Candidate cuts tried per chunk. Those where the next object opens with the first
# frame's first key come first (a frame's start, in the SDK's layout: one decode per
# chunk however many bodies a frame holds), then any "}," (a frame of k bodies has
# k - 1 of them inside it). Bounded, so a malformed file costs a few decodes, not one per
# candidate: it is then read whole, which names the error.
_MAX_TRIES = 8
class NotStreamable(Exception):
    """The file cannot be read in chunks the way the whole-file reader reads it."""


class _Head(msgspec.Struct):
    """The document's keys besides the frames (the typed ones of :class:`.jsonio._AzureDoc`;
    ``frames`` only to see that the tail does not give it again)."""

    joint_names: list[str] | None = None
    bone_list: list[list[str]] | None = None
    frames: msgspec.Raw = None


@dataclass
class Rows:
    """A chunk of rows (frame, body), as :class:`~armature.kinect.Recording` holds them:
    positions (R, J, 3) metres Y up (NaN where missing), confidence (R, J) levels,
    times (R,) seconds as in the file (not yet relative to the first frame), body ids
    (R,) (-1: a frame with no body), frame index (R,)."""

    positions: np.ndarray
    confidence: np.ndarray
    times: np.ndarray
    body_ids: np.ndarray
    frame_index: np.ndarray


class AzureStream:
    """``names`` / ``source_names`` / ``parents`` of the take, and :meth:`chunks`.

    Raises :class:`NotStreamable` (here or while iterating) where the whole-file reader
    must be used instead.
    """

    def __init__(self, path: str | Path, chunk_bytes: int = CHUNK_BYTES):
        from .readers import _renamed

        self.path = Path(path)
        self.chunk_bytes = int(chunk_bytes)
        with open(self.path, "rb") as f:
            try:
                self._mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            except ValueError:  # empty file
                raise NotStreamable("empty") from None
        self._base = 3 if self._mm[:3] == b"\xef\xbb\xbf" else 0
        m = _FRAMES_KEY.search(self._mm, self._base, self._base + (1 << 20))
        if m is None:
            self.close()
            raise NotStreamable("no frames array near the start")
        self._start = m.end()  # just after the frames array's "["
        try:
            head = msgspec.json.decode(self._mm[self._base:m.start()] + b'"frames": []}',
                                       type=_Head)
        except _DECODE_ERRORS:
            self.close()
            raise NotStreamable("the document before the frames is not a plain object") from None
        if not head.joint_names:
            self.close()
            raise NotStreamable("joint_names does not come before the frames")
        self.source_names = [str(n) for n in head.joint_names]
        try:
            check_count("joints", len(self.source_names), MAX_RECORDING_JOINTS, str(self.path))
        except LimitExceededError:
            self.close()
            raise
        self.names = _renamed(self.source_names)
        self._edges = head.bone_list
        self.parents: np.ndarray | None = None  # known once the tail is read (bone_list)
        self._conf_absent: bool | None = None

    def close(self) -> None:
        self._mm.close()

    def _release(self, upto: int) -> None:
        """Drop the file's pages before byte ``upto`` from this process (they were read)."""
        end = upto - upto % mmap.PAGESIZE
        if end > 0 and hasattr(self._mm, "madvise"):
            self._mm.madvise(mmap.MADV_DONTNEED, 0, end)

    def _frame_chunks(self) -> Iterator[tuple[int, list]]:
        """(index of the chunk's first frame, decoded frames) up to the array's end."""
        mm, pos, first = self._mm, self._start, 0
        n = len(mm)
        head = _SPACE.match(mm, pos).end()
        key = _FIRST_KEY.match(mm, head)
        keyed = None if key is None else \
            re.compile(rb"}\s*,\s*(?=\{\s*" + re.escape(key.group(1)) + rb")")
        while True:
            head = _SPACE.match(mm, pos).end()
            if head < n and mm[head:head + 1] == b"]":
                self._tail = head + 1
                return
            frames = None
            target = pos + self.chunk_bytes
            if target < n:
                for cut in (keyed, _CUT):
                    if cut is None:
                        continue
                    for _, m in zip(range(_MAX_TRIES), cut.finditer(mm, target), strict=False):
                        try:
                            frames = _FRAMES_DECODER.decode(b"[" + mm[pos:m.start() + 1] + b"]")
                        except _DECODE_ERRORS:
                            continue
                        pos = m.end()
                        break
                    if frames is not None:
                        break
            if frames is None:  # the last frames: the array closes at a "}" then "]"
                if n - pos > 4 * self.chunk_bytes:  # not near the end: an odd layout
                    raise NotStreamable("no frame boundary among the candidates")
                ends = [m.start() + 1 for m in _LAST.finditer(mm, pos)]
                for end in ends[::-1][:_MAX_TRIES]:
                    try:
                        frames = _FRAMES_DECODER.decode(b"[" + mm[pos:end] + b"]")
                    except _DECODE_ERRORS:
                        continue
                    pos = end
                    break
                if frames is None:
                    raise NotStreamable("the frames array could not be cut into frames")
            if frames:
                yield first, frames
                first += len(frames)
            self._release(pos)

    def _read_tail(self) -> None:
        tail = bytes(self._mm[self._tail:])
        try:
            t = msgspec.json.decode(b'{"": 0' + tail, type=_Head)  # tail: ', ...}' or '}'
        except _DECODE_ERRORS:
            raise NotStreamable("the document after the frames is not a plain object") from None
        if t.joint_names is not None or t.frames is not None or \
                (t.bone_list is not None and self._edges is not None):
            raise NotStreamable("a key given twice")
        edges = self._edges if self._edges is not None else t.bone_list
        from .readers import azure_parents

        self.parents = azure_parents(self.source_names, [e for e in edges or [] if len(e) == 2])

    def chunks(self) -> Iterator[Rows]:
        """The take's rows, a chunk of frames at a time, as the whole-file reader gives
        them (same checks, same frame numbers in errors). After the last chunk,
        :attr:`parents` is set."""
        from .readers import azure_rows

        J = len(self.source_names)
        total = 0
        for first, frames in self._frame_chunks():
            total += sum(len(f.bodies) if f.bodies else 1 for f in frames)
            check_count("frames × joints", total * J, MAX_STREAM_CELLS, str(self.path),
                        f"{total:,} rows of {J} joints so far")
            rows = frames_to_rows(frames, J, first, str(self.path))
            if rows is None:
                raise NotStreamable("a value needs the exact reader")
            pos, c, ts, bodies, fidx = rows
            have = bodies >= 0
            if have.any():  # the whole reader takes its exact path for a mix of both
                absent = bool(np.isinf(c[have, 0]).all())  # inf: no joint_confidence
                if self._conf_absent is not None and absent != self._conf_absent:
                    raise NotStreamable("joint_confidence given for some bodies only")
                self._conf_absent = absent
            if len(np.unique(np.stack([fidx, bodies], axis=1), axis=0)) != len(fidx):
                # Recording.select_body keeps the first of the rows: not done here
                raise NotStreamable("a body listed twice in one frame")
            pos, conf = azure_rows(self.path, pos, c, ts, fidx)
            # as Recording.__post_init__: a non-finite position is missing, and a missing
            # joint has no position
            conf[~np.all(np.isfinite(pos), axis=-1)] = MISSING
            pos[conf == MISSING] = np.nan
            yield Rows(pos, conf, ts, bodies, fidx)
        self._read_tail()
