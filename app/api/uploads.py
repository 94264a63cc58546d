"""Receiving uploads: size limit while streaming, content-addressed storage, safe names."""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import tempfile
import unicodedata
from pathlib import Path, PurePosixPath, PureWindowsPath

from fastapi import HTTPException, UploadFile
from starlette.types import ASGIApp, Receive, Scope, Send

from app.problems import PROBLEM_JSON
from app.storage import CHUNK, Storage, Stored


def _too_large(limit: int) -> dict:
    return {"type": "about:blank", "title": "Content Too Large", "status": 413,
            "detail": f"the request body is larger than the limit of {limit} bytes"}


class UploadLimitMiddleware:
    """413 problem+json for request bodies above ``limit`` bytes: at once when
    Content-Length says so, else as soon as the streamed (e.g. chunked) body passes it."""

    def __init__(self, app: ASGIApp, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("POST", "PUT", "PATCH"):
            return await self.app(scope, receive, send)
        for k, v in scope.get("headers", ()):
            if k == b"content-length" and v.isdigit() and int(v) > self.limit:
                import json

                body = json.dumps(_too_large(self.limit)).encode()
                await send({"type": "http.response.start", "status": 413,
                            "headers": [(b"content-type", PROBLEM_JSON.encode()),
                                        (b"content-length", str(len(body)).encode()),
                                        (b"connection", b"close")]})
                await send({"type": "http.response.body", "body": body})
                return
        total = 0

        async def limited():
            nonlocal total
            msg = await receive()
            if msg["type"] == "http.request":
                total += len(msg.get("body", b""))
                if total > self.limit:
                    raise HTTPException(413, _too_large(self.limit)["detail"])
            return msg

        await self.app(scope, limited, send)


_SAFE = re.compile(r"[^A-Za-z0-9._ ()+\-]")


def display_name(raw: str | None, fallback: str) -> str:
    """The client's filename reduced to a harmless display name (basename, printable,
    at most 200 chars). Only ever used in Content-Disposition and job records."""
    if not raw:
        return fallback
    name = PureWindowsPath(PurePosixPath(raw).name).name
    name = unicodedata.normalize("NFKC", name)
    name = "".join(ch for ch in name if ch.isprintable() and ch not in "\"\\/\r\n")
    name = name.strip(" .")
    if len(name) > 200:  # cut the stem, keep the type: "<190 chars>….bvh"
        suffix = PurePosixPath(name).suffix
        suffix = suffix if 1 < len(suffix) <= 16 else ""
        name = name[: 200 - len(suffix)].rstrip(" .") + suffix
    return name or fallback


def extension(name: str, allowed: set[str]) -> str | None:
    """The lower-case suffix of ``name`` (``.obj``) if it is one we read, else None."""
    suffix = PurePosixPath(name).suffix.lower()
    return suffix if suffix in allowed else None


def ascii_name(name: str) -> str:
    return _SAFE.sub("_", name) or "file"


def save_upload(upload: UploadFile, storage: Storage, tmp_dir: Path) -> Stored:
    """Stream ``upload`` to a temp file while hashing; store it as ``uploads/<sha256>``."""
    tmp_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="upload-", suffix=".part", dir=tmp_dir)
    try:
        h, n = hashlib.sha256(), 0
        with os.fdopen(fd, "wb") as out:
            upload.file.seek(0)
            while chunk := upload.file.read(CHUNK):
                h.update(chunk)
                n += len(chunk)
                out.write(chunk)
        digest = h.hexdigest()
        key = f"uploads/{digest[:2]}/{digest}"
        if not storage.exists(key):
            storage.put_file(key, Path(tmp))
        return Stored(key, digest, n)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
