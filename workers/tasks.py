"""Celery tasks: claim the job record, run the core, store artifacts, record the outcome.

One task per job kind, argument = job id only (the record holds everything else). While a
job runs, a heartbeat thread refreshes ``heartbeat_at`` and watches for cancellation; a
canceled job is interrupted by raising :class:`JobCanceled` in the running thread.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import shutil
import tempfile
import threading
import time
from pathlib import Path

from celery import signals
from celery.exceptions import SoftTimeLimitExceeded
from sqlalchemy import update

from api_schemas.jobs import JobStatus
from app import jobs as J
from app.db.models import Job
from app.db.session import init_db, reset_engines, session_scope
from app.memory import NATIVE_MODULES, address_space_bytes, apply_memory_limit, load_native_modules
from app.problems import TYPE_BASE, ProblemError, problem_from_core
from app.storage import get_storage
from armature.errors import ArmatureError, UnusableSkeletonError
from workers.celery_app import get_celery

log = logging.getLogger("armature.worker")
celery_app = get_celery()


class JobCanceled(BaseException):
    """Raised inside a running job when its record was canceled."""


def _raise_in(thread_id: int, exc: type[BaseException]) -> None:
    # No public API interrupts another thread; this is CPython's documented C call
    # (it fires at the next bytecode boundary, i.e. between numpy calls).
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(exc))


def _clear_async(thread_id: int) -> None:
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), None)


class Heartbeat(threading.Thread):
    """Refresh the job's heartbeat; interrupt the job thread when the record is canceled."""

    def __init__(self, settings, job_id: str, pid: int, target_thread: int):
        super().__init__(daemon=True, name=f"heartbeat-{job_id[:8]}")
        self.settings = settings
        self.job_id, self.pid, self.target = job_id, pid, target_thread
        self.stop = threading.Event()
        self.lost = False

    def run(self) -> None:
        while not self.stop.wait(self.settings.heartbeat_interval):
            try:
                with session_scope(self.settings.resolved_database_url) as s:
                    ok = J.heartbeat(s, self.job_id, self.pid)
            except Exception as e:  # database hiccup: try again next beat
                log.warning("heartbeat for %s failed: %s", self.job_id, e)
                continue
            if not ok and not self.stop.is_set():
                self.lost = True
                _raise_in(self.target, JobCanceled)
                return


class ProgressWriter:
    """``progress(stage, fraction)`` for the core, writing stage and fraction to the record
    at most every :attr:`INTERVAL` seconds, the first time :attr:`INTERVAL` after the claim
    (which wrote the record): a job done sooner (a BVH validated and stored, a short take)
    writes only its claim and its end. Each write also tells whether the job was canceled.

    Why not on every stage change: under load one worker runs tens of such jobs a second,
    and every write is a database transaction the API's requests wait behind (SQLite has
    one writer); what a poller sees of a job of a few tens of milliseconds is its end."""

    INTERVAL = 0.2

    def __init__(self, settings, job_id: str, pid: int):
        self.url = settings.resolved_database_url
        self.job_id, self.pid = job_id, pid
        self.last_t = time.monotonic()

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.monotonic()
        if now - self.last_t < self.INTERVAL:
            return
        self.last_t = now
        with session_scope(self.url) as s:
            if not J.heartbeat(s, self.job_id, self.pid, stage=stage, progress=fraction):
                raise JobCanceled()


@contextlib.contextmanager
def soft_deadline(seconds: float):
    """Raise SoftTimeLimitExceeded in this (main) thread after ``seconds``.

    Celery's own soft limit is checked by the pool's timeout thread about once a second,
    so a short limit could pass unnoticed; a real-time timer here is exact. Does nothing
    off the main thread (signals are delivered there only), e.g. under the threads pool."""
    import signal

    if (seconds <= 0 or not hasattr(signal, "setitimer")
            or threading.current_thread() is not threading.main_thread()):
        yield
        return

    def _expired(signum, frame):
        raise SoftTimeLimitExceeded()

    previous = signal.signal(signal.SIGALRM, _expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def limits_for(kind: str, settings) -> dict:
    """The core's size limits for a job of ``kind`` (keyword arguments of its runner)."""
    if kind == "skeleton":
        return {"max_vertices": settings.max_mesh_vertices, "max_faces": settings.max_mesh_faces}
    return {"max_frames": settings.max_motion_frames}


# the memory cap lives in app.memory (the API's own processes use it too)
_NATIVE_MODULES = NATIVE_MODULES
_address_space_bytes = address_space_bytes


def _ext(job: Job) -> str:
    return job.input_ext if job.input_ext else ".bin"


def execute(job_id: str, settings=None) -> str:
    """Run one job to its end state; returns the final status (for logs and tests).

    ``settings`` defaults to the worker's (environment) settings."""
    from workers.runners import RUNNERS

    settings = settings or celery_app.armature_settings
    pid = os.getpid()
    url = settings.resolved_database_url
    with session_scope(url) as s:
        verdict, job = J.claim(s, job_id, settings, pid)
        if verdict != "run":
            return job.status if job is not None else "missing"
        kind, params, input_key, ext = job.kind, dict(job.params), job.input_key, _ext(job)
        attempt, client_name = job.attempts, job.input_filename or f"input{ext}"
    params["_limits"] = limits_for(kind, settings)
    # each attempt writes under its own prefix: a runner presumed dead that wakes up late
    # can only ever remove its own files, never those of the attempt that replaced it
    prefix = f"jobs/{job_id}/a{attempt}"
    log.info("job %s (%s): running, attempt %s", job_id, kind, attempt)
    storage = get_storage(settings)
    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"job-{job_id[:8]}-", dir=settings.tmp_dir))
    beat = Heartbeat(settings, job_id, pid, threading.get_ident())
    beat.start()
    status, result, error, artifacts = JobStatus.failed, None, None, {}
    try:
        try:
            input_path = work / f"input{ext}"  # our name: the client's filename is never a path
            storage.fetch(input_key, input_path)
            progress = ProgressWriter(settings, job_id, pid)
            progress("loading", 0.02)
            with soft_deadline(settings.soft_time_limit):
                result, files = RUNNERS[kind](input_path, params, work, progress)
            progress("storing", 0.99)
            for name, path in files.items():
                stored = storage.put_file(f"{prefix}/{name}", path)
                artifacts[name] = {"key": stored.key, "sha256": stored.sha256,
                                   "size": stored.size,
                                   "media_type": J.MEDIA.get(Path(name).suffix, "application/octet-stream")}
            status = JobStatus.succeeded
        finally:
            # no interrupt may outlive this block: stop the thread, then withdraw one it
            # may have scheduled but the interpreter has not delivered yet
            beat.stop.set()
            beat.join()
            if beat.lost:
                _clear_async(beat.target)
    except JobCanceled:
        log.info("job %s: canceled while running", job_id)
        with contextlib.suppress(Exception):
            storage.delete_prefix(prefix)
        shutil.rmtree(work, ignore_errors=True)
        return JobStatus.canceled
    except ArmatureError as e:
        problem = problem_from_core(e)
        if problem.detail:  # the client knows its file by its name, not by our scratch path
            problem.detail = problem.detail.replace(str(input_path), client_name).replace(
                str(work) + os.sep, "")
        error = problem.body()
        if isinstance(e, UnusableSkeletonError):  # the verdict, where a pipeline reads it
            result = {"quality": e.quality}
    except SoftTimeLimitExceeded:
        error = ProblemError(500, f"the job ran longer than {settings.soft_time_limit:g} s",
                             title="Time limit exceeded", type=TYPE_BASE + "time-limit").body()
    except MemoryError:
        error = ProblemError(500, "the job ran out of memory", title="Out of memory",
                             type=TYPE_BASE + "out-of-memory").body()
    except Exception as e:
        log.exception("job %s: internal error", job_id)
        error = ProblemError(500, f"internal error ({type(e).__name__}); the worker log has "
                                  "the details", type=TYPE_BASE + "internal").body()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    with session_scope(url) as s:
        ok = J.finish(s, job_id, pid, status=status, result=result, error=error,
                      artifacts=artifacts)
    if not ok:  # canceled (or taken over) meanwhile: drop what this attempt stored
        with contextlib.suppress(Exception):
            storage.delete_prefix(prefix)
        return "canceled"
    log.info("job %s: %s", job_id, status)
    return status


_opts = dict(acks_late=True, max_retries=celery_app.armature_settings.max_attempts, retry_on_worker_lost=True,
             ignore_result=True)


@celery_app.task(name="armature.skeleton", **_opts)
def skeleton_task(job_id: str) -> str:
    return execute(job_id)


@celery_app.task(name="armature.motion", **_opts)
def motion_task(job_id: str) -> str:
    return execute(job_id)


@signals.worker_process_init.connect
def _child_init(**_):
    reset_engines()  # never share the parent's database sockets
    limit = celery_app.armature_settings.memory_limit_mb
    if limit:
        # Load the native libraries the core uses lazily *before* capping the address
        # space: under the cap a late dlopen fails and trimesh, for one, then reports a
        # missing module ("No module named 'rtree'") instead of running out of memory.
        load_native_modules()
    # only pool children: the main process (broker, sweep) keeps no limit
    apply_memory_limit(limit)


@signals.task_failure.connect
def _worker_lost(sender=None, task_id=None, exception=None, args=None, **_):
    """In the main process: the pool child died (crash, after Celery's bounded retries) or
    was killed at the hard time limit -> the job is failed with the reason."""
    from billiard.exceptions import WorkerLostError
    from celery.exceptions import TimeLimitExceeded

    if not isinstance(exception, WorkerLostError | TimeLimitExceeded) or not args:
        return
    settings = celery_app.armature_settings
    job_id = args[0]
    with session_scope(settings.resolved_database_url) as s:
        job = s.get(Job, job_id)
        if job is None or job.status != JobStatus.running or J._pid_alive(job.worker_pid):
            return
        if isinstance(exception, TimeLimitExceeded):
            error = ProblemError(500, f"the job ran longer than {settings.hard_time_limit:g} s "
                                      "and was stopped", title="Time limit exceeded",
                                 type=TYPE_BASE + "time-limit").body()
        elif job.attempts < settings.max_attempts:
            return  # Celery re-sent it (retry_on_worker_lost); the next claim runs it again
        else:
            error = J.crash_problem(job.attempts)
        s.execute(update(Job).where(Job.id == job_id, Job.status == JobStatus.running)
                  .values(status=JobStatus.failed, finished_at=J.utcnow(), dedupe_key=None,
                          error=error))


def prepare() -> None:
    init_db(celery_app.armature_settings.resolved_database_url)
