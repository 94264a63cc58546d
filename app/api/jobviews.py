"""Handlers shared by the skeleton and motion job routes."""

from __future__ import annotations

import contextlib
import hashlib
import logging
from typing import Annotated
from urllib.parse import quote

from fastapi import Depends, Path, Request, Response, UploadFile
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from pydantic import BaseModel
from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from api_schemas.jobs import FINISHED, JobKind, JobOut, JobStatus, params_digest
from app import jobs as J
from app.api.deps import celery_dep, current_owner, session_dep, storage_dep
from app.api.uploads import ascii_name, display_name, extension, save_upload
from app.db.models import Job
from app.problems import ProblemError, problem_responses
from app.settings import Settings
from app.storage import Storage, iter_chunks

log = logging.getLogger("armature.api")
JobId = Annotated[str, Path(max_length=36, description="job id")]


def job_or_404(session: Session, kind: JobKind, job_id: str) -> Job:
    """The job, or 404 when it does not exist, is another kind, or (with API keys) belongs
    to another key."""
    return visible_or_404(session.get(Job, job_id) if len(job_id) <= 36 else None, kind, job_id)


def visible_or_404(job, kind: JobKind, job_id: str):
    """``job`` (a Job or a :class:`~app.db.read.JobRecord`) if the caller may see it as a
    ``kind`` job, else the 404 problem."""
    owner = current_owner.get()
    if job is None or job.kind != kind or (owner is not None and job.owner != owner):
        raise ProblemError(404, f"no {kind} job {job_id!r}")
    return job


async def read_job_or_404(request: Request, kind: JobKind, job_id: str):
    """:func:`job_or_404` without an ORM session or a threadpool hop where the database
    allows (:mod:`app.db.read`): a poll's and a download's lookup."""
    from app.api.deps import database_url
    from app.db.read import reader

    job = await reader.get(database_url(request), job_id) if len(job_id) <= 36 else None
    return visible_or_404(job, kind, job_id)


def submit(request: Request, *, kind: JobKind, upload: UploadFile, field: str,
           allowed: dict[str, str], params: BaseModel, force: bool, session: Session,
           settings: Settings, storage: Storage, celery) -> JSONResponse:
    name = display_name(upload.filename, f"{field}.bin")
    ext = extension(name, set(allowed))
    if ext is None:
        listed = ", ".join(f"{e} ({d})" for e, d in sorted(allowed.items()))
        raise ProblemError(415, f"{field} {name!r}: unsupported file type; supported: {listed}",
                           title="Unsupported Media Type", supported=sorted(allowed))
    stored = save_upload(upload, storage, settings.tmp_dir)
    if stored.size == 0:
        raise ProblemError(422, f"{field} {name!r} is empty", title="Invalid request")
    return submit_stored(request, kind=kind, stored=stored, name=name, ext=ext, params=params,
                         force=force, session=session, celery=celery)


def submit_stored(request: Request, *, kind: JobKind, stored, name: str, ext: str,
                  params: BaseModel, force: bool, session: Session, celery) -> JSONResponse:
    """Queue a ``kind`` job on an input already in storage (``stored``: its key, sha256 and
    size; ``name``/``ext`` as the client's upload was called): 202 and a new job, or 200
    and the job that already answers these bytes and parameters (unless ``force``)."""
    owner = current_owner.get()
    digest = params_digest(kind, stored.sha256, params)
    if owner is not None:  # identical uploads of two keys are two jobs
        digest = hashlib.sha256(f"{owner}\n{digest}".encode()).hexdigest()
    route = J.ROUTE_OF[kind]
    # SQLite has one writer: the key moves in the same statements that insert (nothing can
    # come between); a server database moves it after the insert (_take_dedupe_slot)
    serialized = session.get_bind().dialect.name == "sqlite"
    if not force:
        existing = session.query(Job).filter(Job.dedupe_key == digest).one_or_none()
        if existing is not None:
            return _job_response(existing, 200)
    elif serialized:
        session.execute(update(Job).where(Job.dedupe_key == digest).values(dedupe_key=None))
    now = J.utcnow()
    # enqueued_at is written with the row (the message goes out right after the commit),
    # so a submission is one write transaction; only a failed send clears it below
    job = Job(id=J.new_id(), kind=kind, status=JobStatus.queued, progress=0.0, stage="queued",
              created_at=now, enqueued_at=now, attempts=0, input_filename=name, input_ext=ext,
              input_size=stored.size, input_sha256=stored.sha256, input_key=stored.key,
              params=params.model_dump(mode="json"),
              dedupe_key=None if force and not serialized else digest,
              artifacts={}, owner=owner)
    session.add(job)
    try:
        if force and not serialized:
            session.flush()
            _take_dedupe_slot(session, job, digest)
        session.commit()
    except IntegrityError:  # a concurrent identical submission won the race
        session.rollback()
        existing = session.query(Job).filter(Job.dedupe_key == digest).one_or_none()
        if existing is not None:
            return _job_response(existing, 200)
        raise
    if not J.send(celery, job):  # broker down: the recovery sweep sends it at once
        session.execute(update(Job).where(Job.id == job.id).values(enqueued_at=None))
        session.commit()
    resp = _job_response(job, 202)
    resp.headers["Location"] = f"/v1/{route}/{job.id}"
    return resp


def _take_dedupe_slot(session: Session, job: Job, digest: str) -> None:
    """A forced job (already inserted, without a key) becomes the one that answers later
    identical submissions, when it can do so without waiting: the key moves to it inside
    a savepoint. A forced submission is always a new job (the README's promise); while a
    concurrent forced twin is moving the key (its row locked: PostgreSQL's ``SKIP
    LOCKED``), or takes it first (the unique index refuses the second), the twin answers
    and this job stays without a key.

    Before: the key was cleared *before* the insert, and the old row's lock was held
    through it; identical forced uploads queued on that row (PostgreSQL: ``UPDATE
    waiting``, holding pooled connections) and a third of them got the twin's job back
    with 200 (bench/load.py --setup servers). Not on SQLite: its single writer makes the
    savepoint's extra statements a longer turn for every upload (server p50 0.3 -> 1.5 s
    under bench/load.py --setup serve)."""
    holder = select(Job.id).where(Job.dedupe_key == digest)
    try:
        with session.begin_nested():
            old = session.scalars(holder.with_for_update(skip_locked=True)).all()
            if not old and session.scalars(holder).first() is not None:
                return  # a twin is moving the key right now
            if old:
                session.execute(update(Job).where(Job.id.in_(old)).values(dedupe_key=None))
            session.execute(update(Job).where(Job.id == job.id).values(dedupe_key=digest))
    except IntegrityError:
        return
    job.dedupe_key = digest


def _job_response(job: Job, status: int) -> JSONResponse:
    resp = job_json(job, status)
    resp.headers["Location"] = resp.headers["Content-Location"]
    return resp


def job_json(job, status: int = 200) -> Response:
    """The job; while it is unfinished, ``Retry-After`` tells pollers when to look again.
    Serialized by pydantic-core in one call (``model_dump_json``: a third of the CPU of
    ``JSONResponse(model_dump())``)."""
    out = J.to_out(job)
    headers = {"Content-Location": out.links["self"]}
    if job.status not in FINISHED:
        headers["Retry-After"] = "1"
    return Response(out.model_dump_json(), status_code=status, headers=headers,
                    media_type="application/json")


def artifact_meta(job, name: str) -> dict:
    """The record of artifact ``name`` of a succeeded job (409 unfinished, 404 absent)."""
    if job.status != JobStatus.succeeded:
        raise ProblemError(409, f"job {job.id} is {job.status}; artifacts exist once it has "
                                "succeeded", job_status=job.status)
    meta = (job.artifacts or {}).get(name)
    if meta is None:
        raise ProblemError(404, f"job {job.id} has no artifact {name!r}")
    return meta


def artifact(job: Job, name: str, storage: Storage, *, download_name: str) -> object:
    meta = artifact_meta(job, name)
    return serve_blob(storage, meta["key"], meta["sha256"], meta["media_type"], download_name)


def content_disposition(filename: str) -> str:
    return (f"attachment; filename=\"{ascii_name(filename)}\"; "
            f"filename*=UTF-8''{quote(filename, safe='')}")


SMALL_BLOB = 4 * 1024 * 1024
#: Artifacts up to this size are read on the event loop by the async download routes (a
#: page-cached read of a few kB takes microseconds, less than the thread hop it saves);
#: larger ones are read or streamed in the threadpool.
INLINE_BLOB = 256 * 1024


async def serve_blob_async(storage: Storage, key: str, sha256: str, media_type: str,
                           filename: str, size: int | None = None):
    """:func:`serve_blob` for async routes: a local artifact whose recorded ``size`` is at
    most :data:`INLINE_BLOB` is read right here, anything else in the threadpool (and
    streamed from there when large)."""
    from starlette.concurrency import run_in_threadpool

    path = storage.local_path(key)
    if path is not None and size is not None and size <= INLINE_BLOB:
        try:
            with open(path, "rb") as f:
                body = f.read(INLINE_BLOB + 1)
        except FileNotFoundError:
            raise ProblemError(404, "the artifact is missing from storage") from None
        if len(body) <= INLINE_BLOB:
            return Response(body, media_type=media_type, headers={
                "ETag": f'"{sha256}"', "Content-Disposition": content_disposition(filename),
                "Cache-Control": "private, max-age=0, must-revalidate"})
    return await run_in_threadpool(serve_blob, storage, key, sha256, media_type, filename)


def serve_blob(storage: Storage, key: str, sha256: str, media_type: str, filename: str,
               extra_headers: dict | None = None):
    headers = {"ETag": f'"{sha256}"', "Content-Disposition": content_disposition(filename),
               "Cache-Control": "private, max-age=0, must-revalidate"}
    headers.update(extra_headers or {})
    path = storage.local_path(key)
    if path is not None:
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            raise ProblemError(404, "the artifact is missing from storage") from None
        if size <= SMALL_BLOB:
            # we run in a worker thread already: one read beats FileResponse's per-chunk
            # thread hops for the typical BVH of a few hundred kB
            return Response(path.read_bytes(), media_type=media_type, headers=headers)
        # FileResponse would compute a weak ETag of its own; ours (set above) wins
        return FileResponse(path, media_type=media_type, headers=headers)
    return StreamingResponse(iter_chunks(storage.open(key)), media_type=media_type,
                             headers=headers)


def delete(session: Session, storage: Storage, celery, job: Job) -> None:
    """Cancel a queued/running job (record kept as ``canceled``) or forget a finished one;
    artifacts are removed either way. The upload itself stays (content-addressed, shared)."""
    if job.status not in FINISHED:
        session.execute(update(Job).where(Job.id == job.id).values(
            status=JobStatus.canceled, finished_at=J.utcnow(), dedupe_key=None,
            stage="canceled"))
        session.commit()  # a running job's heartbeat thread sees this and interrupts it
    else:
        session.delete(job)
        session.commit()
    from app.db.models import RetargetEntry

    for entry in session.query(RetargetEntry).filter(
            (RetargetEntry.skeleton_job == job.id) | (RetargetEntry.motion_job == job.id)):
        with contextlib.suppress(Exception):
            storage.delete(entry.storage_key)
        session.delete(entry)
    session.commit()
    with contextlib.suppress(Exception):
        storage.delete_prefix(f"jobs/{job.id}")


def add_job_routes(router, kind: JobKind, artifacts: dict[str, str], default_stem: str) -> None:
    """Register ``GET /{job_id}``, ``DELETE /{job_id}`` and ``GET /{job_id}/<artifact>``
    for a job kind on ``router`` (operation ids ``get_<kind>``, ``delete_<kind>``,
    ``get_<kind>_<artifact key>``). ``artifacts`` maps a file name to its key;
    ``default_stem`` names downloads of an upload without a name."""
    async def get_job(request: Request, job_id: JobId):
        return job_json(await read_job_or_404(request, kind, job_id))

    def delete_job(job_id: JobId, session: Session = Depends(session_dep),
                   storage=Depends(storage_dep), celery=Depends(celery_dep)):
        delete(session, storage, celery, job_or_404(session, kind, job_id))
        return Response(status_code=204)

    router.add_api_route("/{job_id}", get_job, methods=["GET"], name=f"get_{kind}",
                         response_model=JobOut, responses=problem_responses(404))
    router.add_api_route("/{job_id}", delete_job, methods=["DELETE"], name=f"delete_{kind}",
                         status_code=204, responses=problem_responses(404),
                         summary="Cancel the job (if unfinished) and delete its artifacts")
    for name, key in artifacts.items():
        _add_artifact_route(router, kind, name, key, default_stem)


def _add_artifact_route(router, kind: JobKind, name: str, key: str, default_stem: str) -> None:
    async def download(request: Request, job_id: JobId, storage=Depends(storage_dep)):
        job = await read_job_or_404(request, kind, job_id)
        stem = job.input_filename.rsplit(".", 1)[0] or default_stem
        meta = artifact_meta(job, name)
        return await serve_blob_async(storage, meta["key"], meta["sha256"], meta["media_type"],
                                      f"{stem}.{name}", meta.get("size"))

    media = "application/json" if name.endswith(".json") else "application/octet-stream"
    router.add_api_route(
        f"/{{job_id}}/{name}", download, methods=["GET"], name=f"get_{kind}_{key}",
        summary=f"Download {name}", response_class=Response,
        responses=download_responses(name, media, 404, 409))


def download_responses(name: str, media: str, *problems: int) -> dict:
    """OpenAPI responses of a file download: 200 with ``media`` (a JSON object or a
    binary string) and the problem+json ``problems``."""
    schema = {"type": "object"} if media == "application/json" else {"type": "string",
                                                                     "format": "binary"}
    return {200: {"content": {media: {"schema": schema}}, "description": name},
            **problem_responses(*problems)}
