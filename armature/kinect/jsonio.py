"""JSON recordings read with msgspec: fast, depth-limited, and with errors that name the
line (malformed JSON) or the frame (a bad value).

Why msgspec and not :mod:`json`: the standard parser builds a Python float for every
number (an 18,000-frame Azure take holds 4 million, 2.5 s) and recurses without a limit
of its own (a 200,000-level upload ended in RecursionError). msgspec decodes into typed
structures, *skips* the fields it is not asked for (the Azure joint orientations, half
the numbers) and can hand a field over as raw JSON text (:class:`msgspec.Raw`), so all
the joint positions of a take are parsed in one call into a flat list of floats. It
refuses NaN/Infinity literals and numbers beyond a double, like the JSON spec.
"""

from __future__ import annotations

import mmap
import os
import re
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from armature.errors import InputFormatError
from armature.limits import check_json_size, check_recording_size

_AT = re.compile(r"\$\.frames\[(\d+)\]")
_BYTE = re.compile(r"\(byte (\d+)\)")
# bodies parsed per flat decode: bounds the Python floats alive at once (~30 MB)
_BODIES_PER_CHUNK = 8192


class NotAzure(Exception):
    """The document is not in the Azure layout (raised only when the caller asked to
    try it first, see :func:`read_azure_arrays`)."""


class _Probe(msgspec.Struct):
    """The top-level keys that tell the JSON formats apart (values skipped, not parsed)."""

    joint_names: msgspec.Raw = None  # msgspec takes no union with Raw; None = absent
    joints: msgspec.Raw = None
    frames: msgspec.Raw = None


def open_bytes(path: Path):
    """The file's bytes as a read-only memory map (a long take is not copied into memory:
    its pages are the file's, which the kernel can drop) or ``b""`` for an empty file."""
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size == 0:
            return b""
        return mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)


def _strip_bom(data) -> memoryview:
    mv = memoryview(data)
    return mv[3:] if bytes(mv[:3]) == b"\xef\xbb\xbf" else mv


def json_error(path: Path, data, e: Exception) -> InputFormatError:
    """One-line InputFormatError for a msgspec failure: the line of malformed JSON, or the
    frame of a bad value."""
    msg = str(e)
    if isinstance(e, RecursionError):
        return InputFormatError(f"{path}: JSON nested too deeply")
    m = _BYTE.search(msg)
    if m and isinstance(e, msgspec.DecodeError):
        at = int(m.group(1))
        line = bytes(memoryview(data)[:at]).count(b"\n") + 1
        what = _BYTE.sub("", msg).replace("JSON is malformed: ", "").strip()
        return InputFormatError(f"{path}: line {line}: invalid JSON ({what})")
    f = _AT.search(msg)
    text = msg.split(" - at ", 1)[0]
    if f:
        return InputFormatError(f"{path}: frame {f.group(1)}: {text.lower()}")
    return InputFormatError(f"{path}: invalid JSON ({msg[:120]})")


def probe_keys(path: Path, data) -> set[str]:
    """Which of ``joint_names``, ``joints``, ``frames`` the top-level object has."""
    try:
        p = msgspec.json.decode(_strip_bom(data), type=_Probe)
    except msgspec.ValidationError:
        raise InputFormatError(f"{path}: the JSON document must be an object") from None
    except (msgspec.DecodeError, RecursionError) as e:
        raise json_error(path, data, e) from None
    return {k for k in ("joint_names", "joints", "frames") if getattr(p, k) is not None}


def load_json(path: Path, data) -> dict:
    """The whole document as Python objects (for the small, irregular generic format);
    LimitExceededError first when it holds more values than
    :data:`armature.limits.MAX_JSON_VALUES`."""
    check_json_size(_strip_bom(data), str(path))
    try:
        doc = msgspec.json.decode(_strip_bom(data))
    except msgspec.ValidationError as e:
        # a number beyond a double (1e400): msgspec does not say where; the standard
        # parser reads it as inf, and the reader's finite check then names the frame
        # (only on this error path, and after msgspec found the nesting within bounds)
        import json

        try:
            doc = json.loads(bytes(_strip_bom(data)))
        except (ValueError, RecursionError):
            raise json_error(path, data, e) from None
    except (msgspec.DecodeError, RecursionError) as e:
        raise json_error(path, data, e) from None
    if not isinstance(doc, dict):
        raise InputFormatError(f"{path}: the JSON document must be an object")
    return doc


# -- Azure Kinect Body Tracking: typed, positions as raw text ------------------------------
class _AzureBody(msgspec.Struct):
    joint_positions: msgspec.Raw
    body_id: Any = None
    joint_confidence: msgspec.Raw = None


class _AzureFrame(msgspec.Struct):
    bodies: list[_AzureBody] | None = None
    timestamp_usec: float | None = None


class _AzureDoc(msgspec.Struct):
    joint_names: list[str]
    frames: list[_AzureFrame]
    bone_list: list[list[str]] | None = None


_FLAT = bytes.maketrans(b"[]", b"  ")


def _flat_numbers(raws: list, per: int) -> np.ndarray | None:
    """The numbers of JSON arrays ``raws`` (each nested, ``per`` numbers) as one float
    array, parsed a chunk of arrays per msgspec call; None when an array does not hold
    exactly ``per`` plain numbers (nulls, strings, ragged): the caller takes the slow path
    that names the frame."""
    out = np.empty(len(raws) * per)
    for s in range(0, len(raws), _BODIES_PER_CHUNK):
        chunk = raws[s:s + _BODIES_PER_CHUNK]
        flat = b"[" + b",".join(chunk).translate(_FLAT) + b"]"
        try:
            vals = msgspec.json.decode(flat, type=list[float])
        except (msgspec.DecodeError, msgspec.ValidationError):
            return None
        if len(vals) != len(chunk) * per:
            return None
        out[s * per:(s + len(chunk)) * per] = vals
    return out


def read_azure_arrays(path: Path, data, strict: bool = True):
    """Azure JSON -> (joint names, bone pairs, positions (R, J, 3) as in the file (mm,
    +Y down), confidence (R, J) (inf when absent), times (R,) s, body ids (R,), frame
    index (R,)), one row per (frame, body), a frame with no body giving one NaN row with
    id -1. None when a value needs the exact, slower path (``_body_rows``); with
    ``strict`` False, :class:`NotAzure` when the top level is not Azure-shaped at all."""
    try:
        doc = msgspec.json.decode(_strip_bom(data), type=_AzureDoc)
    except msgspec.ValidationError as e:
        if not strict and ("`$.joint_names`" in str(e) or "`$.frames`" in str(e)
                           or "Object missing required field" in str(e)
                           or "Expected `object`" in str(e)):
            raise NotAzure(str(e)) from None
        return None  # a field of another type than the SDK writes: the slow path names it
    except (msgspec.DecodeError, RecursionError) as e:
        raise json_error(path, data, e) from None
    names = list(doc.joint_names)
    J = len(names)
    if J == 0:
        raise InputFormatError(f"{path}: no joint_names")
    rows = frames_to_rows(doc.frames, J, where=str(path))
    if rows is None:
        return None
    edges = [tuple(e) for e in doc.bone_list or [] if len(e) == 2]
    return (names, edges) + rows


def frames_to_rows(frames: list, J: int, first: int = 0, where: str = ""):
    """(positions (R, J, 3) as in the file, confidence (R, J) (inf when absent), times
    (R,) s, body ids (R,), frame index (R,)) of decoded :class:`_AzureFrame` s, the first
    being frame ``first`` of the take; None when a value needs the exact, slower path.
    LimitExceededError (naming ``where``) before the arrays exist when R × J is beyond
    :data:`armature.limits.MAX_RECORDING_CELLS`."""
    check_recording_size(sum(len(f.bodies) if f.bodies else 1 for f in frames), J, where)
    raws, craws, times, bodies, fidx = [], [], [], [], []
    empty = []
    for f, frame in enumerate(frames, first):
        t = f / 30.0 if frame.timestamp_usec is None else frame.timestamp_usec * 1e-6
        if not frame.bodies:
            empty.append(len(times))
            times.append(t)
            bodies.append(-1)
            fidx.append(f)
            continue
        for b, body in enumerate(frame.bodies):
            bid = body.body_id if body.body_id is not None else b
            if type(bid) is not int:
                return None
            raws.append(body.joint_positions)
            cr = body.joint_confidence
            craws.append(None if cr is None or bytes(cr).strip() == b"null" else cr)
            times.append(t)
            bodies.append(bid)
            fidx.append(f)
    R = len(times)
    have = np.ones(R, dtype=bool)
    have[empty] = False
    pos = np.full((R, J, 3), np.nan)
    conf = np.zeros((R, J))
    if raws:
        flat = _flat_numbers(raws, 3 * J)
        if flat is None:
            return None
        pos[have] = flat.reshape(-1, J, 3)
        if all(c is None for c in craws):
            conf[have] = np.inf
        elif any(c is None for c in craws):
            return None
        else:
            cf = _flat_numbers(craws, J)
            if cf is None:
                return None
            conf[have] = cf.reshape(-1, J)
    ids = np.array(bodies, dtype=object)
    if any(not (-1 <= int(i) < 2**63) for i in ids.tolist()):
        return None
    return (pos, conf, np.array(times, dtype=float), ids.astype(np.int64),
            np.array(fidx, dtype=np.int64))
