"""The library of built-in motion clips: ``clip:NAME`` works wherever a motion file or a
motion job id does (``armature retarget --motion clip:walk``, ``armature rig --motion
clip:walk``, ``GET /v1/retarget?motion=clip:walk``, the rigged GLB and the viewer).

The product ships real CMU motion capture (``armature/clips/data``, built from the takes by
:mod:`armature.clips.build`): walk, run and a second walk with their seamless loops and
in-place loops, two jumps, a dance, a kick, a wave, a crouched idle and a sit-down.

A library is a folder of BVH files with an optional ``clips.json`` manifest beside them::

    {"clips": [{"name": "walk_loop", "file": "walk_loop.bvh", "title": "Walk loop",
                "description": "...", "source": "CMU Graphics Lab Motion Capture Database",
                "cmu_trial": "16_15", "licence": "LICENSE-CMU.txt", "tags": ["locomotion"],
                "loop": true, "in_place": false, "of": "walk",
                "variants": {"loop": "walk_loop", "in_place": "walk_loop_inplace"}}]}

Every path a manifest names (``file``, ``licence``) must stay inside its folder once links
are resolved, and so must every ``*.bvh`` and licence file found by name; a folder that
breaks this is refused as a whole (:class:`ClipFolderError`), and no error quotes what a
file holds.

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
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from armature.errors import ArmatureError, InputFormatError

PREFIX = "clip:"
NAME = re.compile(r"^[a-z0-9_-]{1,31}$")
BUILTIN = Path(__file__).resolve().parent / "data"
MAX_CLIP_BYTES = 64 * 1024 * 1024


class UnknownClipError(ArmatureError):
    """``clip:NAME`` names no clip of the library."""


#: Manifest keys a clip entry may describe itself with (passed through to ``info()``),
#: with the JSON type each must have.
META_TYPES = {"description": str, "cmu_trial": str, "cmu_description": str, "loop": bool,
              "in_place": bool, "of": str, "variants": dict, "loop_info": dict,
              "cleaning": dict, "notes": dict}
META_KEYS = tuple(META_TYPES)


@dataclass(frozen=True)
class Clip:
    """One clip: ``name`` (``clip:name``), ``path`` of its BVH, display facts, where its
    licence is (a file of the clip's folder, or None when the folder has none) and the
    manifest's other facts (``meta``: description, CMU trial, loop, in-place variant...)."""

    name: str
    path: Path
    title: str
    source: str
    licence: Path | None
    tags: tuple[str, ...] = ()
    meta: dict = field(default_factory=dict, compare=False, hash=False)

    def info(self) -> dict:
        """JSON-ready description: frames, fps and duration read from the file's header
        (duration = frames x frame time, what a player loops over), ``loop`` and
        ``in_place`` (False unless the manifest says so), the licence file's name."""
        frames, frame_time = _header(self.path)
        meta = {k: self.meta[k] for k in META_KEYS if k in self.meta}
        return {"name": self.name, "ref": PREFIX + self.name, "title": self.title,
                "description": meta.pop("description", ""),
                "source": self.source, "tags": list(self.tags), "frames": frames,
                "fps": round(1.0 / frame_time, 6) if frame_time else None,
                "duration_s": round(frames * frame_time, 6) if frame_time else None,
                "loop": bool(meta.pop("loop", False)), "in_place": bool(meta.pop("in_place", False)),
                **meta,
                "licence": self.licence.name if self.licence else None,
                "sha256": sha256(self.path)}


def is_clip_ref(text) -> bool:
    return isinstance(text, str) and text.startswith(PREFIX)


def _folders() -> list[Path]:
    extra = [Path(p) for p in os.environ.get("ARMATURE_CLIPS", "").split(os.pathsep) if p]
    return [BUILTIN, *extra]


class ClipFolderError(InputFormatError):
    """A library folder's manifest or files are unusable or reach outside the folder. The
    message names the folder's manifest and the entry, never the files' contents."""


MAX_MANIFEST_BYTES = 1024 * 1024


def _confined(folder: Path, rel: str, what: str, where: str) -> Path:
    """``folder / rel`` with every link resolved, refused unless it stays inside ``folder``
    (``folder`` is already resolved): ``../x``, an absolute path or a symlink leading out."""
    if not rel or "\0" in rel:
        raise ClipFolderError(f"{where}: {what} is empty or not a path")
    path = (folder / rel).resolve()
    if not path.is_relative_to(folder):
        raise ClipFolderError(f"{where}: {what} leads outside the clip folder (refused)")
    if not path.is_file():
        raise ClipFolderError(f"{where}: {what} is not a file of the clip folder")
    return path


def _licence_of(folder: Path) -> Path | None:
    for pattern in ("LICENSE*", "LICENCE*", "*README*", "*licen[cs]e*"):
        found = sorted(p for p in folder.glob(pattern) if p.is_file() or p.is_symlink())
        if found:
            return _confined(folder, found[0].name, "licence file", f"{folder.name}/{found[0].name}")
    return None


def _manifest_entries(manifest: Path) -> list[dict]:
    where = f"{manifest.parent.name}/{manifest.name}"  # not the server's whole path
    if manifest.stat().st_size > MAX_MANIFEST_BYTES:
        raise ClipFolderError(f"{where}: clip manifest larger than {MAX_MANIFEST_BYTES} bytes")
    try:
        doc = json.loads(manifest.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise ClipFolderError(f"{where}: not a clip manifest (not UTF-8 text)") from None
    except json.JSONDecodeError as e:  # its message gives line and column, no content
        raise ClipFolderError(f"{where}: not a clip manifest (JSON: line {e.lineno} "
                              f"column {e.colno})") from None
    entries = doc.get("clips") if isinstance(doc, dict) else None
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise ClipFolderError(f'{where}: not a clip manifest (expected {{"clips": [{{...}}, ...]}})')
    return entries


def _read_folder(folder: Path) -> dict[str, Clip]:
    if not folder.is_dir():
        return {}
    folder = folder.resolve()
    manifest = folder / "clips.json"
    clips: dict[str, Clip] = {}
    if manifest.is_file():
        if not manifest.resolve().is_relative_to(folder):
            raise ClipFolderError(f"{folder.name}/clips.json: the manifest leads outside the clip folder (refused)")
        for i, e in enumerate(_manifest_entries(manifest), start=1):
            where = f"{folder.name}/clips.json: clip entry {i}"
            name = e.get("name")
            if not isinstance(name, str) or not NAME.match(name):
                raise ClipFolderError(f"{where}: bad clip entry (name must be 1-31 of a-z 0-9 _ -)")
            if not isinstance(e.get("file"), str):
                raise ClipFolderError(f"{where} ({name}): bad clip entry (no file)")
            path = _confined(folder, e["file"], "file", f"{where} ({name})")
            lic = e.get("licence")
            if lic is not None and not isinstance(lic, str):
                raise ClipFolderError(f"{where} ({name}): licence must be a file name")
            lic = _confined(folder, lic, "licence", f"{where} ({name})") if lic else _licence_of(folder)
            for k, t in META_TYPES.items():
                if k in e and not isinstance(e[k], t):
                    raise ClipFolderError(f"{where} ({name}): {k} must be a JSON {t.__name__}")
            if not all(isinstance(v, str) for v in e.get("variants", {}).values()):
                raise ClipFolderError(f"{where} ({name}): variants must name clips")
            tags = e.get("tags") or []
            if not isinstance(tags, list) or not all(isinstance(t, str) for t in tags):
                raise ClipFolderError(f"{where} ({name}): tags must be a list of words")
            clips[name] = Clip(name, path, str(e.get("title") or name), str(e.get("source") or ""),
                               lic, tuple(tags), {k: e[k] for k in META_KEYS if k in e})
        return clips
    lic = _licence_of(folder)
    for path in sorted(folder.glob("*.bvh")):
        name = re.sub(r"[^a-z0-9_-]", "_", path.stem.lower())[:31]
        clips[name] = Clip(name, _confined(folder, path.name, "clip file", f"{folder.name}/{path.name}"),
                           path.stem, "", lic)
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
    clip = find_clip(ref)
    return read_clip_file(clip.path, clip.name)


def read_clip_file(path: str | os.PathLike, name: str):
    """The Motion of clip ``name``'s BVH at ``path``. A file that does not parse is refused
    with the clip's name, its file name and the line, never with what the file holds (the
    parser quotes what it found) nor the folder's path."""
    from armature.bvh import read_bvh

    path = Path(path)
    if path.stat().st_size > MAX_CLIP_BYTES:
        raise InputFormatError(f"clip {name}: file larger than {MAX_CLIP_BYTES} bytes")
    try:
        return read_bvh(path)
    except InputFormatError as e:
        line = re.search(r": line (\d+):", str(e))
        at = f" (line {line.group(1)})" if line else ""
        raise InputFormatError(f"clip {name}: {path.name} is not a readable BVH file{at}") from None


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
        for n, line in enumerate(f, start=1):
            low = line.strip().lower()
            try:
                if low.startswith("frames:"):
                    frames = int(low.split(":", 1)[1])
                elif low.startswith("frame time:"):
                    frame_time = float(low.split(":", 1)[1])
                    break
            except ValueError:  # say where, not what was there
                raise InputFormatError(f"{path.name}: line {n}: not a BVH frame count or "
                                       "frame time") from None
    if not (frames >= 0 and np.isfinite(frame_time) and frame_time >= 0):
        raise InputFormatError(f"{path.name}: bad BVH frame count or frame time")
    return frames, frame_time
