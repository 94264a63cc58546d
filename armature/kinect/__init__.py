"""Readers of Kinect-family skeleton recordings -> one normalized :class:`Recording`.

>>> rec = read_recording("take.csv")          # format detected from the content
>>> rec = read_recording("take.txt", format="msr-action3d")

Formats (:data:`FORMATS`): Kinect v2 CSV, Kinect v1 text (UTKinect), MSR Action3D
``skeleton3D.txt``, MSRC-12, KERAAL, Azure Kinect Body Tracking JSON, NTU RGB+D
``.skeleton``, and
Armature's generic CSV / JSON (``docs/recording-formats.md``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from armature.errors import InputFormatError, UnsupportedFormatError

if TYPE_CHECKING:
    from .recording import Recording

# The Recording class and flags load with numpy on first use (PEP 562), so ``armature
# --help`` and the CLI parser, which only need FORMATS, do not import numpy.
_LAZY = ("INFERRED", "MISSING", "TRACKED", "Recording")


def __getattr__(name: str):
    if name in _LAZY:
        from . import recording

        return getattr(recording, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["FORMATS", "INFERRED", "MISSING", "TRACKED", "Recording", "detect_format",
           "read_recording"]

FORMATS = ("kinect-v2-csv", "kinect-v1-text", "msr-action3d", "msrc-12", "keraal", "azure-json",
           "ntu-skeleton", "generic-csv", "generic-json")

_TEXT_READERS = {
    "kinect-v2-csv": "read_kinect_v2_csv", "kinect-v1-text": "read_kinect_v1_text",
    "msr-action3d": "read_msr_action3d", "ntu-skeleton": "read_ntu_skeleton",
    "msrc-12": "read_msrc12", "keraal": "read_keraal", "generic-csv": "read_generic_csv",
}
_JSON_READERS = {"azure-json": "read_azure_json", "generic-json": "read_generic_json"}


def _first_lines(text: str, n: int) -> list[str]:
    """The first ``n`` non-empty, non-comment lines, stripped (reads only the file's head:
    splitting all of an 80 MB take to look at three lines costs a second)."""
    size = 1 << 16
    while True:
        head = text[:size]
        out = []
        for line in head.splitlines()[:-1] if size < len(text) else head.splitlines():
            s = line.strip()
            if s and not s.startswith("#"):
                out.append(s)
                if len(out) == n:
                    return out
        if size >= len(text):
            return out
        size *= 4


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def detect_format(text: str, name: str = "", doc: dict | None = None) -> str | None:
    """The format of a recording from its content (the file name only breaks ties)."""
    head = text.lstrip()[:1]
    if head in ("{", "["):
        if doc is None:
            return None
        if isinstance(doc, dict) and "joint_names" in doc and "frames" in doc:
            return "azure-json"
        if isinstance(doc, dict) and "joints" in doc and "frames" in doc:
            return "generic-json"
        return None
    lines = _first_lines(text, 3)
    if not lines:
        return None
    first = lines[0]
    if "," in first:
        cells = [c.strip() for c in first.rstrip(",").split(",")]
        if {"frame", "joint", "x", "y", "z"} <= {c.lower() for c in cells}:
            return "generic-csv"
        if all(_is_number(c) for c in cells) and len(cells) >= 101 and (len(cells) - 1) % 4 == 0:
            return "kinect-v2-csv"
        return None
    toks = first.split()
    if not all(_is_number(t) for t in toks):
        return None
    widths = {len(ln.split()) for ln in lines}
    # whitespace tables with one frame (or joint) per line, told apart by their width:
    # 61 = frame + 20 × xyz (Kinect v1 text), 81 = timestamp + 20 × xyzw (MSRC-12),
    # 175 = 25 × (xyz + quaternion) (KERAAL), 4 = x y z confidence (MSR Action3D)
    table = {61: "kinect-v1-text", 81: "msrc-12", 175: "keraal", 4: "msr-action3d"}
    if len(toks) in table:
        return table[len(toks)] if widths == {len(toks)} else None
    if len(toks) == 1 and len(lines) >= 3 and lines[1].split()[0].isdigit() \
            and len(lines[2].split()) == 10:
        return "ntu-skeleton"
    if len(toks) == 1 and name.endswith(".skeleton"):
        return "ntu-skeleton"
    return None


def read_recording(path: str | os.PathLike, format: str = "auto") -> Recording:
    """Read a skeleton recording; ``format`` is ``"auto"`` or one of :data:`FORMATS`.

    Raises UnsupportedFormatError when the format cannot be recognised and
    InputFormatError (naming file and line or frame) when the file is malformed.
    """
    from . import readers

    path = Path(path)
    if format != "auto" and format not in FORMATS:
        raise UnsupportedFormatError(f"unknown recording format {format!r}; "
                                     f"supported: {', '.join(FORMATS)}")
    if format in _JSON_READERS or (format == "auto" and _looks_like_json(path)):
        return _read_json_recording(path, format)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise UnsupportedFormatError(f"{path}: not a text recording; supported: "
                                     f"{', '.join(FORMATS)}") from None
    fmt = detect_format(text, path.name) if format == "auto" else format
    if fmt is None:
        raise UnsupportedFormatError(f"{path}: not a recognised recording; supported: "
                                     f"{', '.join(FORMATS)} (use --format to force one)")
    if fmt in _JSON_READERS:
        raise InputFormatError(f"{path}: {fmt} needs a JSON document")
    return getattr(readers, _TEXT_READERS[fmt])(path, text)


def _looks_like_json(path: Path) -> bool:
    """The file's first non-blank character (after a UTF-8 BOM) opens a JSON value."""
    with open(path, "rb") as f:
        head = f.read(4096)
    if head.startswith(b"\xef\xbb\xbf"):
        head = head[3:]
    return head.lstrip()[:1] in (b"{", b"[")


def _read_json_recording(path: Path, format: str) -> Recording:
    """A JSON recording: the top-level keys tell the format (msgspec, :mod:`.jsonio`)."""
    from . import readers
    from .jsonio import NotAzure as _NotAzure
    from .jsonio import load_json, open_bytes, probe_keys

    data = open_bytes(path)
    if not data:
        raise InputFormatError(f"{path}: empty file")
    if format in ("auto", "azure-json") and b'"joint_names"' in data[:65536]:
        # the SDK writes joint_names first: decode as Azure straight away (the typed
        # decoder checks the layout; a document that is not Azure-shaped takes the probe)
        try:
            return readers.read_azure_json(path, data, strict=format == "azure-json")
        except _NotAzure:
            pass
    keys = probe_keys(path, data)
    fmt = format
    if format == "auto":
        fmt = detect_format("{", path.name, dict.fromkeys(keys))
        if fmt is None:
            raise UnsupportedFormatError(f"{path}: not a recognised recording; supported: "
                                         f"{', '.join(FORMATS)} (use --format to force one)")
    if fmt == "azure-json":
        return readers.read_azure_json(path, data)
    if fmt in _JSON_READERS:
        return getattr(readers, _JSON_READERS[fmt])(path, load_json(path, data))
    raise InputFormatError(f"{path}: {fmt} is a text format, this is a JSON document")
