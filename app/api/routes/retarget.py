"""``GET /v1/retarget``: a finished motion on a finished skeleton, computed on demand and
cached by its inputs (content hashes of both BVHs + options) with a strong ETag."""

from __future__ import annotations

import asyncio
import hashlib
import logging
import math
import os
import sqlite3
import tempfile
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from api_schemas.jobs import JobKind, JobStatus
from app.api import jobviews
from app.api.deps import api_key_dep, current_owner, database_url, settings_dep, storage_dep
from app.db.models import Job, RetargetEntry
from app.db.read import SqliteReaders
from app.db.session import get_engine, session_scope
from app.jsonutil import to_plain
from app.problems import ProblemError, problem_responses
from armature.limits import MAX_FPS, MIN_FPS

log = logging.getLogger("armature.api")
router = APIRouter(prefix="/v1", tags=["retarget"], dependencies=[Depends(api_key_dep)])
RETARGET_VERSION = "1"  # bump when the core's retargeting changes its output
MAP_MAX_CHARS = 8192  # a 17-joint map is ~500 characters; 60-joint rigs stay well under
# The ``map`` query: a flat JSON object of joint name -> joint name or null (names without
# quotes or backslashes), so the schema itself says what is accepted.
_NAME = r'"[^"\\]*"'
MAP_PATTERN = (r"^\s*\{\s*(?:" + _NAME + r"\s*:\s*(?:" + _NAME + r"|null)\s*"
               r"(?:,\s*" + _NAME + r"\s*:\s*(?:" + _NAME + r"|null)\s*)*)?\}\s*$")


class _LRU:
    """A small thread-safe LRU (``get``/``put``), bounded by entry count and, when given
    ``weight``, by the summed weight of its values (bytes of cached bodies)."""

    def __init__(self, size: int, max_weight: float = math.inf, weight=None):
        self.size, self.max_weight, self.weight = size, max_weight, weight
        self.d, self.total, self.lock = OrderedDict(), 0, threading.Lock()

    def get(self, key):
        with self.lock:
            v = self.d.get(key)
            if v is not None:
                self.d.move_to_end(key)
            return v

    def put(self, key, value) -> None:
        w = self.weight(value) if self.weight else 0
        if w > self.max_weight:
            return
        with self.lock:
            old = self.d.pop(key, None)
            if old is not None and self.weight:
                self.total -= self.weight(old)
            self.d[key] = value
            self.total += w
            while len(self.d) > self.size or self.total > self.max_weight:
                _, old = self.d.popitem(last=False)
                if self.weight:
                    self.total -= self.weight(old)


@dataclass(frozen=True)
class _Hit:
    """What a cached retarget answer needs: where its bytes are and its headers."""

    storage_key: str
    sha256: str
    size: int
    headers: tuple[tuple[str, str], ...]  # ETag, Content-Disposition, Cache-Control


# Process-local: (database, skeleton id, motion id, options, owner) -> _Hit. Succeeded jobs
# never change their artifacts, so an entry stays right as long as both jobs still exist,
# are succeeded and (with API keys) belong to the caller; that is checked on every hit with
# one primary-key query (see _JobProbe), so a DELETE in any API process takes effect at once.
_hot = _LRU(512)
# storage key -> (sha256, bytes) of small results (BVH of a few hundred kB), 64 MiB in all:
# a hit then costs no file read and no thread hop. Retarget results are content-addressed
# by their inputs, so the bytes of a key never change while its entry is valid.
_bodies = _LRU(4096, 64 * 1024 * 1024, weight=lambda v: len(v[1]))
BODY_CACHE_MAX = 4 * 1024 * 1024  # larger results are streamed from storage each time


class _JobProbe(SqliteReaders):
    """``{id: (kind, status, owner)}`` of a few jobs, as cheaply as the database allows.

    SQLite: one read-only connection per database file, outside the SQLAlchemy pool, used
    on the event loop itself: the primary-key lookup takes ~7 us, against ~220 us for a
    pooled ORM session (checkout, BEGIN, ROLLBACK on return) plus the two thread hops of a
    threadpool call. WAL readers never wait for the writer; the short busy timeout bounds
    the rare wait (WAL recovery), and then the caller takes the ordinary threadpool path.
    Other databases: a SQLAlchemy Core query in the threadpool (a network round trip must
    not block the loop)."""

    def sqlite_states(self, url: str, ids: tuple[str, str]) -> dict[str, tuple]:
        with self.lock:  # autocommit: each SELECT reads the newest committed state
            rows = self._conn(url).execute(
                "SELECT id, kind, status, owner FROM jobs WHERE id IN (?, ?)", ids).fetchall()
        return {r[0]: r[1:] for r in rows}

    def core_states(self, url: str, ids: tuple[str, str]) -> dict[str, tuple]:
        with get_engine(url).connect() as conn:
            rows = conn.execute(select(Job.id, Job.kind, Job.status, Job.owner).where(
                Job.id.in_(ids))).all()
        return {r[0]: tuple(r[1:]) for r in rows}

    async def still_valid(self, url: str, skeleton: str, motion: str, owner: str | None) -> bool:
        clip = motion.startswith("clip:")  # a built-in clip: only the skeleton job to check
        ids = (skeleton, skeleton if clip else motion)
        got = None
        if self.inline(url):
            try:
                got = self.sqlite_states(url, ids)
            except sqlite3.Error:
                got = None
        if got is None:
            got = await run_in_threadpool(self.core_states, url, ids)
        return (_succeeded(got.get(skeleton), JobKind.skeleton, owner)
                and (clip or _succeeded(got.get(motion), JobKind.motion, owner)))


def _succeeded(state: tuple | None, kind: JobKind, owner: str | None) -> bool:
    return (state is not None and state[0] == kind and state[1] == JobStatus.succeeded
            and (owner is None or state[2] == owner))


_probe = _JobProbe()


def _etag_matches(header: str | None, sha: str) -> bool:
    if not header:
        return False
    if header.strip() == "*":
        return True
    for tag in header.split(","):
        tag = tag.strip()
        if tag.startswith("W/"):
            tag = tag[2:]
        if tag.strip('"') == sha:
            return True
    return False


def _finished(session: Session, kind: JobKind, job_id: str, artifact: str) -> dict:
    if kind == JobKind.motion and job_id.startswith("clip:"):
        return clip_artifact(job_id)
    job = jobviews.job_or_404(session, kind, job_id)
    if job.status != JobStatus.succeeded:
        raise ProblemError(409, f"{kind} job {job_id} is {job.status}; retargeting needs it "
                                "succeeded", job_status=job.status)
    return job.artifacts[artifact]


@router.get("/retarget", summary="The motion retargeted onto the skeleton (BVH)",
            response_class=Response,
            responses={200: {"content": {"application/octet-stream": {
                "schema": {"type": "string", "format": "binary"}},
                "model/gltf-binary": {"schema": {"type": "string", "format": "binary"}}},
                "description": "the retargeted BVH", "headers": {"ETag": {
                    "schema": {"type": "string"}, "description": "strong, the content sha256"}}},
                304: {"description": "Not Modified (If-None-Match matched)"},
                **problem_responses(404, 409, 422)})
async def get_retarget(
    request: Request,
    skeleton: Annotated[str, Query(max_length=36, description="a succeeded skeleton job id")],
    motion: Annotated[str, Query(max_length=36, description="a succeeded motion job id, or "
                                 "clip:NAME of the built-in clips (GET /v1/clips)",
                                 openapi_examples={"clip": {"summary": "a built-in clip",
                                                            "value": "clip:walk"}})],
    in_place: Annotated[bool, Query(description="remove horizontal root travel")] = False,
    feet: Annotated[Literal["lock", "none"], Query(description="'lock' pins feet in contact")] = "none",
    format: Annotated[Literal["bvh", "glb"], Query(
        description="bvh, or glb: the skeleton's mesh skinned and playing the motion")] = "bvh",
    map: Annotated[str | None, Query(
        max_length=MAP_MAX_CHARS, pattern=MAP_PATTERN,
        description='joint pairs overriding the automatic mapping, as JSON: {"target joint": '
                    '"source joint" | null} (as `armature retarget --map MAP.json`)',
        openapi_examples={
            "cmu": {"summary": "CMU MotionBuilder thighs onto canonical hips",
                    "value": '{"LeftHip": "LeftUpLeg", "RightHip": "RightUpLeg"}'},
            "unmap": {"summary": "leave a target joint unmapped", "value": '{"Neck": null}'}})] = None,
    fps: Annotated[float | None, Query(
        ge=MIN_FPS, le=MAX_FPS, description="output frame rate in Hz (default: the motion's own)",
        openapi_examples={"30": {"summary": "30 frames per second", "value": 30}})] = None,
    height: Annotated[float | None, Query(
        ge=0.05, le=100, description="format=glb: the character's height in metres (default: "
                                     "the mesh's unit is inferred); a BVH keeps the "
                                     "skeleton's units, so format=bvh ignores it",
        openapi_examples={"1.75": {"summary": "a 1.75 m character", "value": 1.75}})] = None,
    settings=Depends(settings_dep), storage=Depends(storage_dep),
):
    # async (not a docstring: that would become the OpenAPI description): a cached answer,
    # the usual case, is served on the event loop with no thread hop (hot index + one ~7 us
    # SQLite lookup + bytes from memory); whatever needs the ORM, a storage read or the
    # computation itself runs in the threadpool.
    mapping = parse_map_query(map)
    if format == "glb":  # issue 8: rigged GLB, computed and cached by the viewer module
        return await run_in_threadpool(_glb, request, settings, storage, skeleton, motion,
                                       in_place, feet, mapping, fps, height)
    url = database_url(request)
    owner = current_owner.get()
    options = _options_key(mapping, fps)
    hot_key = (url, skeleton, motion, in_place, feet, options, owner)
    hit = _hot.get(hot_key)
    if hit is not None and not await _probe.still_valid(url, skeleton, motion, owner):
        hit = None
    if hit is None:
        hit = await _resolve(url, settings, storage, skeleton, motion, in_place, feet,
                             mapping, fps)
        _hot.put(hot_key, hit)
    if _etag_matches(request.headers.get("if-none-match"), hit.sha256):
        return Response(status_code=304, headers=dict(hit.headers[:1] + hit.headers[2:]))
    body_key = (str(getattr(storage, "root", id(storage))), hit.storage_key)
    cached = _bodies.get(body_key)
    if cached is not None and cached[0] == hit.sha256:
        return Response(cached[1], media_type="application/octet-stream",
                        headers=dict(hit.headers))
    if hit.size <= BODY_CACHE_MAX:
        body = await run_in_threadpool(_read_small, storage, hit.storage_key)
        _bodies.put(body_key, (hit.sha256, body))
        return Response(body, media_type="application/octet-stream", headers=dict(hit.headers))
    return await run_in_threadpool(
        jobviews.serve_blob, storage, hit.storage_key, hit.sha256, "application/octet-stream",
        f"retarget-{skeleton[:8]}-{motion[:8]}.bvh")


def _read_small(storage, key: str) -> bytes:
    try:
        f = storage.open(key)  # a file, or botocore's StreamingBody (S3)
    except FileNotFoundError:
        raise ProblemError(404, "the artifact is missing from storage") from None
    try:
        return f.read()
    finally:
        f.close()


def _glb(request, settings, storage, skeleton, motion, in_place, feet, mapping=None, fps=None,
         height=None):
    from app.api.routes.view import rigged_response

    with session_scope(database_url(request)) as session:
        return rigged_response(request, session, settings, storage, skeleton, motion,
                               in_place=in_place, feet=feet, mapping=mapping, fps=fps,
                               height=height)


def clip_artifact(ref: str) -> dict:
    """A built-in clip (``clip:NAME``) in the shape of a job artifact: ``sha256`` and
    ``path`` (a local file, read in place of a storage key); 404 for an unknown name."""
    from app.api.routes.clips import clip_or_404

    clip = clip_or_404(ref.removeprefix("clip:"))
    from armature.clips import sha256

    return {"sha256": sha256(clip.path), "path": str(clip.path), "clip": clip.name}


def fetch_artifact(storage, art: dict, dest) -> None:
    """Copy a job artifact (from storage) or a clip (from its file) to ``dest``."""
    if "path" in art:
        import shutil

        from armature.clips import read_clip_file

        read_clip_file(art["path"], art["clip"])  # refused by name, never by what it holds
        shutil.copyfile(art["path"], dest)
    else:
        storage.fetch(art["key"], dest)


def parse_map_query(text: str | None) -> dict | None:
    """The ``map`` query parameter (JSON text) as a joint map, or None; 422 problems for
    text that is not JSON or not an object of joint name → joint name | null."""
    if text is None or not text.strip():
        return None
    import json

    from armature.errors import InputFormatError
    from armature.retarget import check_map

    try:
        data = json.loads(text, strict=False)  # the pattern lets control characters through
    except json.JSONDecodeError as e:
        raise ProblemError(422, f"map: not valid JSON ({e.msg} at character {e.pos})") from None
    try:
        return check_map(data, "map") or None
    except InputFormatError as e:
        raise ProblemError(422, str(e)) from None


def _options_key(mapping: dict | None, fps: float | None) -> str:
    """The retarget options beyond in_place/feet as cache-key text ('' for the defaults,
    so results cached before these options existed keep their keys)."""
    import json

    if not mapping and fps is None:
        return ""
    return "\n" + json.dumps({"map": mapping or {}, "fps": fps}, sort_keys=True)


def _lookup(url, skeleton, motion, in_place, feet, mapping, fps):
    """(threadpool) The 404/409 checks through the ORM, the cache key, both artifacts and
    the cached entry's (storage key, sha256, size), None when it is not computed yet."""
    with session_scope(url) as session:
        skel_art = _finished(session, JobKind.skeleton, skeleton, "skeleton.bvh")
        mot_art = _finished(session, JobKind.motion, motion, "motion.bvh")
        key = hashlib.sha256(f"{RETARGET_VERSION}\n{skel_art['sha256']}\n{mot_art['sha256']}\n"
                             f"{int(in_place)}\n{feet}{_options_key(mapping, fps)}"
                             .encode()).hexdigest()
        entry = session.get(RetargetEntry, key)
        found = None if entry is None else (entry.storage_key, entry.sha256, entry.size)
        return key, skel_art, mot_art, found


def _record(url, key, skeleton_id, motion_id, stored: tuple) -> tuple[str, str, int]:
    """(threadpool) The computed result's cache entry; the one another API process stored
    first when it won the race."""
    skey, sha, size, report = stored
    with session_scope(url) as session:
        session.add(RetargetEntry(key=key, skeleton_job=skeleton_id, motion_job=motion_id,
                                  storage_key=skey, sha256=sha, size=size, report=report))
        try:
            session.commit()
        except IntegrityError:
            session.rollback()
            entry = session.get(RetargetEntry, key)
            return entry.storage_key, entry.sha256, entry.size
    return skey, sha, size


# cache key -> the computation under way in this process (one per input set)
_inflight: dict[str, asyncio.Future] = {}


async def _resolve(url, settings, storage, skeleton, motion, in_place, feet, mapping=None,
                   fps=None) -> _Hit:
    """The slow path: the checks and the cache entry (threadpool), else the retargeting
    computed (:func:`_offload`: awaited here, so no thread waits for it) and stored."""
    key, skel_art, mot_art, found = await run_in_threadpool(
        _lookup, url, skeleton, motion, in_place, feet, mapping, fps)
    if found is None:
        fut = _inflight.get(key)
        if fut is None:
            fut = asyncio.ensure_future(_compute(url, settings, storage, key, skeleton, motion,
                                                 skel_art, mot_art, in_place, feet, mapping,
                                                 fps))
            _inflight[key] = fut
            fut.add_done_callback(lambda _f: _inflight.pop(key, None))
        found = await asyncio.shield(fut)  # a client that leaves does not cancel it
    headers = (("ETag", f'"{found[1]}"'),
               ("Content-Disposition", jobviews.content_disposition(
                   f"retarget-{skeleton[:8]}-{motion[:8]}.bvh")),
               ("Cache-Control", "private, max-age=0, must-revalidate"))
    return _Hit(found[0], found[1], found[2], headers)


async def _compute(url, settings, storage, key, skeleton_id, motion_id, skel_art, mot_art,
                   in_place, feet, mapping, fps) -> tuple[str, str, int]:
    from app.storage import get_storage

    args = (settings, key, skel_art, mot_art, in_place, feet, mapping, fps)
    # the retarget process rebuilds the storage from the settings: only the configured one
    # can go there (a test's own storage object is used in the threadpool)
    if storage is get_storage(settings):
        stored = await _offload(_retarget_in_process, _storage_env(), *args)
    else:
        stored = await run_in_threadpool(retarget_to_storage, *args, storage=storage)
    return await run_in_threadpool(_record, url, key, skeleton_id, motion_id, stored)


def _storage_env() -> dict[str, str]:
    """The environment an S3 storage client reads (credentials, region, profile)."""
    return {k: v for k, v in os.environ.items() if k.startswith("AWS_")}


def _retarget_in_process(env: dict[str, str], *args) -> tuple[str, str, int, dict]:
    """:func:`retarget_to_storage` in the retarget process, with the API process's storage
    environment of the moment (the process was spawned earlier: its own may be older)."""
    if env != _storage_env():
        from app import storage as st

        for k in set(_storage_env()) - set(env):
            os.environ.pop(k, None)
        os.environ.update(env)
        st._cache.clear()  # clients made with the old credentials
    return retarget_to_storage(*args)


def retarget_to_storage(settings, key, skel_art, mot_art, in_place, feet, mapping=None,
                        fps=None, storage=None) -> tuple[str, str, int, dict]:
    """Fetch both BVHs, retarget, store the result as ``retarget/<key>.bvh``; returns
    (storage key, sha256, size, report). Runs in the retarget process (:func:`_offload`)."""
    from app.storage import get_storage
    from armature.bvh import read_bvh, write_bvh
    from armature.retarget import retarget

    storage = storage or get_storage(settings)
    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=settings.tmp_dir) as d:
        d = FsPath(d)
        storage.fetch(skel_art["key"], d / "skeleton.bvh")
        fetch_artifact(storage, mot_art, d / "motion.bvh")
        target = read_bvh(d / "skeleton.bvh").skeleton
        source = read_bvh(d / "motion.bvh")
        out, report = retarget(target, source, in_place=in_place,
                               feet="lock" if feet == "lock" else None, mapping=mapping, fps=fps)
        write_bvh(out, d / "out.bvh")
        stored = storage.put_file(f"retarget/{key[:2]}/{key}.bvh", d / "out.bvh")
    return stored.key, stored.sha256, stored.size, to_plain(report)


async def _offload(fn, *args):
    """``fn(*args)`` in one of the API's compute processes (:mod:`app.compute`: a memory
    budget, lower priority), awaited on the event loop.

    Why a process: a first-time retarget is 0.05-0.5 s of CPU, much of it Python, and it
    grows with the motion. Run in a thread it holds the interpreter lock for most of that,
    and every request of this process -- polls answered in a fraction of a millisecond --
    waits behind it (under load, retarget and poll latencies rose together); a hostile
    motion near the limits would share the API's memory. Awaited here, no threadpool
    thread is held while it works."""
    from app import compute

    return await compute.run_async(fn, *args)
