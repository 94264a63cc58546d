"""The array sizes a binary FBX file declares, checked before the reader inflates them.

A binary FBX property array is stored as ``arrayLength, encoding, compressedLength`` and
its (usually deflated) bytes; a reader allocates ``arrayLength`` elements and inflates
into them. Deflate packs up to 1032 bytes into one, so a 2 MB file can declare gigabytes:
the ufbx reader (in its child process) then fails on its memory cap, after the
allocation. :func:`check_fbx_arrays` walks the node records (the header only: nothing is
inflated) and refuses the file before the reader runs.

Layout (Blender's and ufbx's documentation of the format): a 27-byte header
(``Kaydara FBX Binary  \\0\\x1a\\0`` and a uint32 version), then node records —
``endOffset, numProperties, propertyListLen`` (uint32, uint64 from version 7500 on), a
uint8 name length, the name, the properties, the nested records and a null record
closing them. Property type codes: ``Y C I F D L`` scalars of 2, 1, 4, 4, 8, 8 bytes;
``f d l i b`` arrays of 4, 8, 8, 4, 1-byte elements; ``S R`` uint32 length and bytes.
"""

from __future__ import annotations

import mmap
import struct
from pathlib import Path

from armature.errors import LimitExceededError
from armature.limits import MAX_FBX_ARRAY_BYTES, MAX_FBX_TOTAL_ARRAY_BYTES

MAGIC = b"Kaydara FBX Binary  \x00"
_SCALAR = {ord("Y"): 2, ord("C"): 1, ord("I"): 4, ord("F"): 4, ord("D"): 8, ord("L"): 8}
_ARRAY = {ord("f"): 4, ord("d"): 8, ord("l"): 8, ord("i"): 4, ord("b"): 1}
_BLOB = (ord("S"), ord("R"))


def check_fbx_arrays(path: str | Path, where: str | None = None, *,
                     max_array_bytes: int = MAX_FBX_ARRAY_BYTES,
                     max_total_bytes: int = MAX_FBX_TOTAL_ARRAY_BYTES) -> dict:
    """LimitExceededError (naming ``where``, the node and its byte offset) when a binary
    FBX file's arrays would inflate beyond ``max_array_bytes`` each or ``max_total_bytes``
    together. Returns ``{"arrays", "total_bytes", "largest_bytes"}``. An ASCII file, or a
    record structure that breaks off (left to the reader to report), stops the walk
    quietly: only the sizes are this function's business."""
    where = where or str(path)
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            return {"arrays": 0, "total_bytes": 0, "largest_bytes": 0}
        try:
            data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            return {"arrays": 0, "total_bytes": 0, "largest_bytes": 0}
    try:
        return _walk(data, where, max_array_bytes, max_total_bytes)
    finally:
        data.close()


def _walk(data, where: str, max_array: int, max_total: int) -> dict:
    n = len(data)
    if n < 27:
        return {"arrays": 0, "total_bytes": 0, "largest_bytes": 0}
    version = struct.unpack_from("<I", data, 23)[0]
    wide = version >= 7500
    head = struct.Struct("<QQQB" if wide else "<IIIB")
    count = total = largest = 0
    pos, ends = 27, []  # ends: the end offsets of the records whose children are walked
    while pos + head.size <= n:
        while ends and pos >= ends[-1]:  # a list without its closing null record
            pos = ends.pop()
        end, nprops, plen, nlen = head.unpack_from(data, pos)
        if end == 0:  # a null record closes the current list (or the top level)
            if not ends:
                break
            pos = ends.pop()
            continue
        name_at = pos + head.size
        if end <= pos or end > n or name_at + nlen + plen > end:
            break  # malformed: the reader names it
        name = bytes(data[name_at:name_at + nlen]).decode("ascii", "replace")
        p, props_end = name_at + nlen, name_at + nlen + plen
        for _ in range(min(nprops, plen)):
            if p >= props_end:
                break
            code = data[p]
            if code in _SCALAR:
                p += 1 + _SCALAR[code]
            elif code in _ARRAY:
                if p + 13 > props_end:
                    break
                length, encoding, stored = struct.unpack_from("<III", data, p + 1)
                size = length * _ARRAY[code]
                count += 1
                total += size
                largest = max(largest, size)
                if size > max_array:
                    raise LimitExceededError(
                        f"{where}: the array {name!r} at byte {pos} declares {length:,} "
                        f"elements ({size / 2**20:,.0f} MiB once inflated), more than the "
                        f"limit of {max_array / 2**20:,.0f} MiB for one array")
                if total > max_total:
                    raise LimitExceededError(
                        f"{where}: the arrays up to {name!r} at byte {pos} declare "
                        f"{total / 2**20:,.0f} MiB once inflated, more than the limit of "
                        f"{max_total / 2**20:,.0f} MiB in all")
                p += 13 + (stored if encoding else size)
            elif code in _BLOB:
                if p + 5 > props_end:
                    break
                p += 5 + struct.unpack_from("<I", data, p + 1)[0]
            else:
                break  # an unknown type code: the reader names it
        children = props_end
        if children < end:
            ends.append(end)
            pos = children
        else:
            pos = end
    return {"arrays": count, "total_bytes": total, "largest_bytes": largest}
