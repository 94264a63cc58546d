"""Artifact storage: a local directory (default) or an S3-compatible bucket (boto3).

Keys are ``/``-separated relative paths that *we* build (content hashes, job ids, fixed
artifact names); a client's filename never becomes part of a key. Every write is atomic
(local: temp file + ``os.replace``; S3: a PUT is all-or-nothing) and returns the sha256
and size of what was stored.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Protocol

from armature.fileio import atomic_output

CHUNK = 1024 * 1024
_KEY = re.compile(r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)*$")


def check_key(key: str) -> str:
    if not _KEY.match(key) or any(part in (".", "..") for part in key.split("/")):
        raise ValueError(f"invalid storage key {key!r}")
    return key


def sha256_file(path: Path) -> tuple[str, int]:
    h, n = hashlib.sha256(), 0
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            h.update(chunk)
            n += len(chunk)
    return h.hexdigest(), n


@dataclass(frozen=True)
class Stored:
    key: str
    sha256: str
    size: int


class Storage(Protocol):
    def put_file(self, key: str, path: Path) -> Stored: ...
    def put_bytes(self, key: str, data: bytes) -> Stored: ...
    def exists(self, key: str) -> bool: ...
    def open(self, key: str) -> BinaryIO: ...
    def local_path(self, key: str) -> Path | None: ...
    def fetch(self, key: str, dest: Path) -> None: ...
    def delete(self, key: str) -> None: ...
    def delete_prefix(self, prefix: str) -> int: ...
    def ping(self) -> None: ...


class LocalStorage:
    """Files under ``root``; a key maps to ``root/key``."""

    def __init__(self, root: Path):
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    def _path(self, key: str) -> Path:
        return self.root / check_key(key)

    def put_file(self, key: str, path: Path) -> Stored:
        h, n = hashlib.sha256(), 0
        with atomic_output(self._path(key), "wb") as out, open(path, "rb") as src:
            while chunk := src.read(CHUNK):
                h.update(chunk)
                n += len(chunk)
                out.write(chunk)
        return Stored(key, h.hexdigest(), n)

    def put_bytes(self, key: str, data: bytes) -> Stored:
        with atomic_output(self._path(key), "wb") as out:
            out.write(data)
        return Stored(key, hashlib.sha256(data).hexdigest(), len(data))

    def exists(self, key: str) -> bool:
        return self._path(key).is_file()

    def open(self, key: str) -> BinaryIO:
        return open(self._path(key), "rb")

    def local_path(self, key: str) -> Path | None:
        return self._path(key)

    def fetch(self, key: str, dest: Path) -> None:
        shutil.copyfile(self._path(key), dest)

    def delete(self, key: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            self._path(key).unlink()

    def delete_prefix(self, prefix: str) -> int:
        base = self._path(prefix.rstrip("/"))
        if base.is_file():
            base.unlink()
            return 1
        if not base.is_dir():
            return 0
        n = sum(1 for p in base.rglob("*") if p.is_file())
        shutil.rmtree(base, ignore_errors=True)
        return n

    def ping(self) -> None:
        probe = self.root / ".ping"
        probe.write_bytes(b"ok")
        probe.unlink()


class S3Storage:
    """Objects in ``bucket`` under ``prefix`` on an S3-compatible endpoint (boto3)."""

    def __init__(self, bucket: str, prefix: str = "", endpoint_url: str | None = None,
                 region: str = "us-east-1", create_bucket: bool = False):
        import boto3
        from botocore.config import Config

        self.bucket = bucket
        self.prefix = prefix.strip("/") + "/" if prefix.strip("/") else ""
        self.client = boto3.client(
            "s3", endpoint_url=endpoint_url, region_name=region,
            config=Config(retries={"max_attempts": 3, "mode": "standard"},
                          connect_timeout=5, read_timeout=60),
        )
        if create_bucket:
            self._ensure_bucket(region)

    def _ensure_bucket(self, region: str) -> None:
        from botocore.exceptions import ClientError

        try:
            self.client.head_bucket(Bucket=self.bucket)
        except ClientError:
            kw = {} if region == "us-east-1" else {
                "CreateBucketConfiguration": {"LocationConstraint": region}}
            with contextlib.suppress(self.client.exceptions.BucketAlreadyOwnedByYou):
                self.client.create_bucket(Bucket=self.bucket, **kw)

    def _k(self, key: str) -> str:
        return self.prefix + check_key(key)

    def put_file(self, key: str, path: Path) -> Stored:
        digest, size = sha256_file(Path(path))
        self.client.upload_file(str(path), self.bucket, self._k(key),
                                ExtraArgs={"Metadata": {"sha256": digest}})
        return Stored(key, digest, size)

    def put_bytes(self, key: str, data: bytes) -> Stored:
        digest = hashlib.sha256(data).hexdigest()
        self.client.put_object(Bucket=self.bucket, Key=self._k(key), Body=data,
                               Metadata={"sha256": digest})
        return Stored(key, digest, len(data))

    def exists(self, key: str) -> bool:
        from botocore.exceptions import ClientError

        try:
            self.client.head_object(Bucket=self.bucket, Key=self._k(key))
            return True
        except ClientError as e:
            if e.response.get("Error", {}).get("Code") in ("404", "NoSuchKey", "NotFound"):
                return False
            raise

    def open(self, key: str) -> BinaryIO:
        return self.client.get_object(Bucket=self.bucket, Key=self._k(key))["Body"]

    def local_path(self, key: str) -> Path | None:
        return None

    def fetch(self, key: str, dest: Path) -> None:
        self.client.download_file(self.bucket, self._k(key), str(dest))

    def delete(self, key: str) -> None:
        self.client.delete_object(Bucket=self.bucket, Key=self._k(key))

    def delete_prefix(self, prefix: str) -> int:
        full = self.prefix + check_key(prefix.rstrip("/"))
        n = 0
        paginator = self.client.get_paginator("list_objects_v2")
        for page in paginator.paginate(Bucket=self.bucket, Prefix=full):
            objs = [{"Key": o["Key"]} for o in page.get("Contents", [])
                    if o["Key"] == full or o["Key"].startswith(full + "/")]
            if objs:
                self.client.delete_objects(Bucket=self.bucket, Delete={"Objects": objs})
                n += len(objs)
        return n

    def ping(self) -> None:
        self.client.head_bucket(Bucket=self.bucket)


def iter_chunks(f: BinaryIO) -> Iterator[bytes]:
    try:
        while chunk := f.read(CHUNK):
            yield chunk
    finally:
        f.close()


_cache: dict[tuple, Storage] = {}


def get_storage(settings) -> Storage:
    """The storage backend the settings describe (one instance per configuration)."""
    if settings.storage == "s3":
        key = ("s3", settings.s3_bucket, settings.s3_prefix, settings.s3_endpoint_url, os.getpid())
        if key not in _cache:
            _cache[key] = S3Storage(settings.s3_bucket, settings.s3_prefix,
                                    settings.s3_endpoint_url, settings.s3_region,
                                    settings.s3_create_bucket)
        return _cache[key]
    key = ("local", str(settings.resolved_storage_dir))
    if key not in _cache:
        _cache[key] = LocalStorage(settings.resolved_storage_dir)
    return _cache[key]
