"""Job lifecycle shared by the API and the workers; the SQL row is the source of truth.

queued --(claim by a worker)--> running --> succeeded | failed
   ^                               |
   +---- recovery sweep -----------+  (running with no heartbeat / queued with no message)
queued | running --(DELETE)--> canceled

A claim is a conditional UPDATE, so a duplicate message (re-sent by the sweep, redelivered
by Redis, retried by Celery after a lost worker) never runs a job twice at the same time;
``attempts`` counts claims, and a job claimed ``max_attempts`` times without finishing is
failed instead of looping on an input that kills its worker.
"""

from __future__ import annotations

import logging
import os
import socket
import uuid
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import func, or_, select, update
from sqlalchemy.orm import Session

from api_schemas.jobs import FINISHED, Artifact, InputInfo, JobOut, JobStatus
from app.db.models import Job
from app.problems import TYPE_BASE

log = logging.getLogger("armature.jobs")

QUEUE_OF = {"skeleton": "mesh", "motion": "motion"}
TASK_OF = {"skeleton": "armature.skeleton", "motion": "armature.motion"}
ROUTE_OF = {"skeleton": "skeletons", "motion": "motions"}

MEDIA = {
    ".bvh": "application/octet-stream",
    ".json": "application/json",
    ".ply": "application/octet-stream",
}


def utcnow() -> datetime:
    return datetime.now(UTC)


def aware(dt: datetime | None) -> datetime | None:
    """SQLite returns naive datetimes; everything we store is UTC."""
    if dt is not None and dt.tzinfo is None:
        return dt.replace(tzinfo=UTC)
    return dt


def new_id() -> str:
    return str(uuid.uuid4())


def hostname() -> str:
    return f"{socket.gethostname()}"


def to_out(job: Job, base: str = "/v1") -> JobOut:
    route = f"{base}/{ROUTE_OF[job.kind]}/{job.id}"
    arts = []
    for name, a in sorted((job.artifacts or {}).items()):
        arts.append(Artifact(name=name, href=f"{route}/{name}", media_type=a["media_type"],
                             size=a["size"], sha256=a["sha256"]))
    links = {"self": route}
    links.update({a.name: a.href for a in arts})
    if job.kind == "skeleton" and "skeleton.bvh" in (job.artifacts or {}):  # issue 8: rig + viewer
        links.update({"rigged.glb": f"{route}/rigged.glb", "viewer": f"{base}/view?skeleton={job.id}"})
    if job.kind == "skeleton":  # issue 24: the upload to mark, and the page to mark it on
        links.update({"mesh.glb": f"{route}/mesh.glb",
                      "markers": f"{base}/view?skeleton={job.id}&mode=markers"})
    return JobOut(
        id=job.id, kind=job.kind, status=job.status, progress=job.progress or 0.0,
        stage=job.stage, created_at=aware(job.created_at), started_at=aware(job.started_at),
        finished_at=aware(job.finished_at), attempts=job.attempts or 0,
        input=InputInfo(filename=job.input_filename, size=job.input_size,
                        sha256=job.input_sha256),
        parameters=job.params or {}, result=job.result, error=job.error, links=links,
        artifacts=arts,
    )


# -- enqueueing ------------------------------------------------------------------------

def send(celery_app, job: Job) -> bool:
    """Publish the job's message; False (logged) when the broker is unreachable — the job
    stays ``queued`` and the recovery sweep sends it later."""
    try:
        celery_app.send_task(TASK_OF[job.kind], args=[job.id], queue=QUEUE_OF[job.kind],
                             task_id=f"{job.id}", retries=0)
        return True
    except Exception as e:  # broker down: the record keeps the job
        log.warning("could not enqueue job %s: %s", job.id, e)
        return False


def mark_enqueued(session: Session, job_ids: list[str]) -> None:
    if job_ids:
        session.execute(update(Job).where(Job.id.in_(job_ids)).values(enqueued_at=utcnow()))


# -- claiming and finishing (workers) --------------------------------------------------

def _pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def claim(session: Session, job_id: str, settings, pid: int) -> tuple[str, Job | None]:
    """Try to take ``job_id`` for this process.

    Returns ``("run", job)`` when we own it now, ``("skip", job)`` when it is finished,
    canceled or running elsewhere, ``("failed", job)`` when its attempts are used up.
    """
    now = utcnow()
    job = session.get(Job, job_id)
    if job is None:
        return "skip", None
    if job.status in FINISHED:
        return "skip", job
    me = hostname()
    if job.status == JobStatus.running:
        stale = aware(job.heartbeat_at) is None or aware(job.heartbeat_at) < now - timedelta(
            seconds=settings.heartbeat_timeout)
        dead_here = job.worker == me and job.worker_pid != pid and not _pid_alive(job.worker_pid)
        if not (stale or dead_here):
            return "skip", job
    expected_status, expected_attempts = job.status, job.attempts
    if job.attempts >= settings.max_attempts:
        res = session.execute(
            update(Job).where(Job.id == job_id, Job.status == expected_status,
                              Job.attempts == expected_attempts)
            .values(status=JobStatus.failed, finished_at=now, dedupe_key=None,
                    error=crash_problem(job.attempts)))
        session.commit()
        session.refresh(job)
        return ("failed" if res.rowcount else "skip"), job
    res = session.execute(
        update(Job).where(Job.id == job_id, Job.status == expected_status,
                          Job.attempts == expected_attempts)
        .values(status=JobStatus.running, attempts=Job.attempts + 1, worker=me, worker_pid=pid,
                heartbeat_at=now, started_at=func.coalesce(Job.started_at, now),
                stage="starting", progress=0.0))
    session.commit()
    session.refresh(job)
    return ("run" if res.rowcount else "skip"), job


def crash_problem(attempts: int) -> dict[str, Any]:
    return {"type": TYPE_BASE + "worker-crashed", "title": "Worker crashed", "status": 500,
            "detail": f"the worker process died while processing this input ({attempts} "
                      f"attempt{'s' if attempts != 1 else ''}); it is not retried again"}


def owned(session: Session, job_id: str, pid: int):
    """Condition: the row is still running under this process (not canceled or re-claimed)."""
    return (Job.id == job_id) & (Job.status == JobStatus.running) & (Job.worker_pid == pid) & (
        Job.worker == hostname())


def heartbeat(session: Session, job_id: str, pid: int, stage: str | None = None,
              progress: float | None = None) -> bool:
    """Refresh the heartbeat (and progress); False when the job is no longer ours."""
    values: dict[str, Any] = {"heartbeat_at": utcnow()}
    if stage is not None:
        values["stage"] = stage[:64]
    if progress is not None:
        values["progress"] = max(0.0, min(1.0, float(progress)))
    res = session.execute(update(Job).where(owned(session, job_id, pid)).values(**values))
    session.commit()
    return bool(res.rowcount)


def finish(session: Session, job_id: str, pid: int, *, status: JobStatus,
           result: dict | None = None, error: dict | None = None,
           artifacts: dict | None = None) -> bool:
    values: dict[str, Any] = {"status": status, "finished_at": utcnow(), "heartbeat_at": utcnow()}
    if status == JobStatus.succeeded:
        values.update(progress=1.0, stage="done", result=result, artifacts=artifacts or {},
                      error=None)
    else:
        values.update(error=error, dedupe_key=None, stage="failed")
        if result is not None:
            values["result"] = result
    res = session.execute(update(Job).where(owned(session, job_id, pid)).values(**values))
    session.commit()
    return bool(res.rowcount)


# -- recovery sweep --------------------------------------------------------------------

def orphans(session: Session, settings, message_counts: dict[str, int | None]) -> list[Job]:
    """Jobs to re-send: ``running`` with a dead heartbeat, and ``queued`` ones older than
    ``queued_grace`` when their queue holds fewer messages than queued jobs (so some
    message is missing; which one we cannot tell, and a duplicate is harmless)."""
    now = utcnow()
    stale_before = now - timedelta(seconds=settings.heartbeat_timeout)
    grace_before = now - timedelta(seconds=settings.queued_grace)
    out = list(session.scalars(select(Job).where(
        Job.status == JobStatus.running,
        or_(Job.heartbeat_at.is_(None), Job.heartbeat_at < stale_before))))
    for kind, queue in QUEUE_OF.items():
        queued = session.scalar(select(func.count()).select_from(Job).where(
            Job.status == JobStatus.queued, Job.kind == kind)) or 0
        count = message_counts.get(queue)
        if queued and (count is None or count < queued):
            out += list(session.scalars(select(Job).where(
                Job.status == JobStatus.queued, Job.kind == kind,
                or_(Job.enqueued_at.is_(None), Job.enqueued_at < grace_before))))
    return out


def sweep(session: Session, settings, celery_app, message_counts: dict[str, int | None]) -> int:
    """Re-enqueue orphaned jobs; returns how many messages were sent."""
    sent = []
    for job in orphans(session, settings, message_counts):
        if job.status == JobStatus.running:
            # back to queued so the claim condition is simple; attempts keep counting
            res = session.execute(update(Job).where(
                Job.id == job.id, Job.status == JobStatus.running,
                Job.heartbeat_at == job.heartbeat_at).values(status=JobStatus.queued,
                                                             stage="requeued"))
            session.commit()
            if not res.rowcount:
                continue
            log.warning("job %s: worker %s stopped sending heartbeats; re-enqueued",
                        job.id, job.worker)
        if send(celery_app, job):
            sent.append(job.id)
    mark_enqueued(session, sent)
    session.commit()
    return len(sent)
