"""The library of built-in motion clips: ``clip:NAME`` works wherever a motion file or a
motion job id does (``armature retarget --motion clip:walk``, ``armature rig --motion
clip:walk``, ``GET /v1/retarget?motion=clip:walk``, the rigged GLB and the viewer).

A library is a folder of BVH files with an optional ``clips.json`` manifest beside them::

    {"clips": [{"name": "walk", "file": "02_01.bvh", "title": "Walk",
                "source": "CMU Graphics Lab Motion Capture Database, subject 2 trial 1",
                "licence": "LICENSE-CMU.txt", "tags": ["locomotion"]}]}

Without a manifest every ``*.bvh`` in the folder is a clip named after its file (lower
case). The folders searched, in order: the product's own ``armature/clips/data`` and those
listed in ``$ARMATURE_CLIPS`` (``os.pathsep``-separated; a later folder's clip replaces an
earlier one of the same name). Each clip's licence file travels beside it (the manifest's
``licence``, else a ``LICENSE*``/``README*`` file of its folder) and is reported with it.

Names are 1–31 characters of ``a-z 0-9 _ -`` (so ``clip:NAME`` fits a 36-character job id
field).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from armature.errors import ArmatureError, InputFormatError

PREFIX = "clip:"
NAME = re.compile(r"^[a-z0-9_-]{1,31}$")
BUILTIN = Path(__file__).resolve().parent / "data"
MAX_CLIP_BYTES = 64 * 1024 * 1024


class UnknownClipError(ArmatureError):
    """``clip:NAME`` names no clip of the library."""


@dataclass(frozen=True)
class Clip:
    """One clip: ``name`` (``clip:name``), ``path`` of its BVH, display facts and where its
    licence is (a file path, or None when the folder has none)."""

    name: str
    path: Path
    title: str
    source: str
    licence: Path | None
    tags: tuple[str, ...] = ()

    def info(self) -> dict:
        """JSON-ready description (frames, fps and duration read from the file's header)."""
        frames, frame_time = _header(self.path)
        return {"name": self.name, "ref": PREFIX + self.name, "title": self.title,
                "source": self.source, "tags": list(self.tags), "frames": frames,
                "fps": round(1.0 / frame_time, 6) if frame_time else None,
                "duration_s": round(frames * frame_time, 6) if frame_time else None,
                "licence": self.licence.name if self.licence else None,
                "sha256": sha256(self.path)}


def is_clip_ref(text) -> bool:
    return isinstance(text, str) and text.startswith(PREFIX)


def _folders() -> list[Path]:
    extra = [Path(p) for p in os.environ.get("ARMATURE_CLIPS", "").split(os.pathsep) if p]
    return [BUILTIN, *extra]


def _licence_of(folder: Path) -> Path | None:
    for pattern in ("LICENSE*", "LICENCE*", "*README*", "*licen[cs]e*"):
        found = sorted(folder.glob(pattern))
        if found:
            return found[0]
    return None


def _read_folder(folder: Path) -> dict[str, Clip]:
    if not folder.is_dir():
        return {}
    manifest = folder / "clips.json"
    clips: dict[str, Clip] = {}
    if manifest.is_file():
        try:
            entries = json.loads(manifest.read_text(encoding="utf-8")).get("clips", [])
        except (json.JSONDecodeError, AttributeError, UnicodeDecodeError) as e:
            raise InputFormatError(f"{manifest}: not a clip manifest ({e})") from None
        for e in entries:
            name, file = str(e.get("name", "")), str(e.get("file", ""))
            path = (folder / file).resolve()
            if not NAME.match(name) or not path.is_relative_to(folder.resolve()):
                raise InputFormatError(f"{manifest}: bad clip entry {e!r}")
            lic = folder / e["licence"] if e.get("licence") else _licence_of(folder)
            clips[name] = Clip(name, path, str(e.get("title") or name), str(e.get("source") or ""),
                               lic, tuple(e.get("tags") or ()))
        return clips
    lic = _licence_of(folder)
    for path in sorted(folder.glob("*.bvh")):
        name = re.sub(r"[^a-z0-9_-]", "_", path.stem.lower())[:31]
        clips[name] = Clip(name, path.resolve(), path.stem, "", lic)
    return clips


def library() -> dict[str, Clip]:
    """name → :class:`Clip` of every library folder (see the module docstring)."""
    out: dict[str, Clip] = {}
    for folder in _folders():
        out.update(_read_folder(folder))
    return dict(sorted(out.items()))


def find_clip(ref: str) -> Clip:
    """The clip ``clip:NAME`` (or ``NAME``) refers to; UnknownClipError lists the names."""
    name = ref[len(PREFIX):] if is_clip_ref(ref) else ref
    clips = library()
    if name not in clips:
        have = ", ".join(clips) or "none installed"
        raise UnknownClipError(f"no built-in clip {name!r} (clips: {have})")
    return clips[name]


def load_clip(ref: str):
    """The :class:`armature.bvh.Motion` of ``clip:NAME``."""
    from armature.bvh import read_bvh

    clip = find_clip(ref)
    if clip.path.stat().st_size > MAX_CLIP_BYTES:
        raise InputFormatError(f"clip {clip.name}: file larger than {MAX_CLIP_BYTES} bytes")
    return read_bvh(clip.path)


def read_motion_source(spec):
    """A BVH Motion from a ``clip:NAME``, a BVH path, or an FBX take (the file's first
    take: skeleton animation, with or without skin)."""
    if is_clip_ref(str(spec)):
        return load_clip(str(spec))
    if str(spec).lower().endswith(".fbx"):
        from armature.fbx import read_fbx_motion

        return read_fbx_motion(spec)[0]
    from armature.bvh import read_bvh

    return read_bvh(spec)


@lru_cache(maxsize=256)
def _sha256_cached(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def sha256(path: Path) -> str:
    st = path.stat()
    return _sha256_cached(str(path), st.st_size, st.st_mtime_ns)


def _header(path: Path) -> tuple[int, float]:
    """(frames, frame time) from the BVH's MOTION header, without parsing the frames."""
    frames, frame_time = 0, 0.0
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            low = line.strip().lower()
            if low.startswith("frames:"):
                frames = int(float(low.split(":", 1)[1]))
            elif low.startswith("frame time:"):
                frame_time = float(low.split(":", 1)[1])
                break
    return frames, frame_time
