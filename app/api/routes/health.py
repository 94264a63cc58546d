"""``/healthz`` (the process answers), ``/readyz`` (broker, database and storage reachable),
``/metrics`` (Prometheus text: jobs by state, durations, queue depth)."""

from __future__ import annotations

import time

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse
from sqlalchemy import func, select, text

from api_schemas.jobs import Check, Health, JobStatus, Readiness
from app.db.models import Job
from app.db.session import get_engine, session_scope
from armature import __version__

router = APIRouter(tags=["health"])

DURATION_BUCKETS = (0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600, 1800)


@router.get("/healthz", response_model=Health)
def healthz():
    return Health(version=__version__)


def _check(fn) -> Check:
    try:
        detail = fn()
        return Check(ok=True, detail=detail)
    except Exception as e:
        return Check(ok=False, detail=f"{type(e).__name__}: {e}"[:300])


@router.get("/readyz", response_model=Readiness,
            responses={503: {"model": Readiness, "description": "a dependency is unreachable"}})
def readyz(request: Request):
    st = request.app.state
    settings = st.settings

    def db():
        with get_engine(settings.resolved_database_url).connect() as c:
            c.execute(text("SELECT 1"))
        return get_engine(settings.resolved_database_url).dialect.name

    def broker():
        with st.celery.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=3)
            return conn.transport_cls if isinstance(conn.transport_cls, str) else None

    def storage():
        st.storage.ping()
        return settings.storage

    checks = {"database": _check(db), "broker": _check(broker), "storage": _check(storage)}
    ok = all(c.ok for c in checks.values())
    body = Readiness(status="ok" if ok else "unavailable", checks=checks)
    return JSONResponse(body.model_dump(mode="json"), status_code=200 if ok else 503)


def _esc(v: str) -> str:
    return v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")


@router.get("/metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                             "description": "Prometheus text exposition"}})
def metrics(request: Request):
    """Computed from the job records at scrape time, so every API replica reports the same
    numbers and nothing is lost on restart."""
    settings = request.app.state.settings
    lines: list[str] = []
    with session_scope(settings.resolved_database_url) as s:
        by_state = s.execute(select(Job.kind, Job.status, func.count()).group_by(
            Job.kind, Job.status)).all()
        finished = s.execute(select(Job.kind, Job.status, Job.started_at, Job.finished_at).where(
            Job.status.in_([JobStatus.succeeded, JobStatus.failed]),
            Job.started_at.is_not(None), Job.finished_at.is_not(None))).all()
    lines += ["# HELP armature_jobs Jobs by kind and state.", "# TYPE armature_jobs gauge"]
    seen = {(k, st): n for k, st, n in by_state}
    for kind in ("skeleton", "motion"):
        for st in JobStatus:
            lines.append(f'armature_jobs{{kind="{kind}",state="{st}"}} {seen.get((kind, st), 0)}')
    lines += ["# HELP armature_queue_depth Jobs waiting for a worker, by queue.",
              "# TYPE armature_queue_depth gauge"]
    for kind, queue in (("skeleton", "mesh"), ("motion", "motion")):
        lines.append(f'armature_queue_depth{{queue="{queue}"}} '
                     f'{seen.get((kind, JobStatus.queued), 0)}')
    lines += ["# HELP armature_job_duration_seconds Run time of finished jobs (start to end).",
              "# TYPE armature_job_duration_seconds histogram"]
    from app.jobs import aware

    groups: dict[tuple[str, str], list[float]] = {}
    for kind, st, a, b in finished:
        groups.setdefault((kind, st), []).append((aware(b) - aware(a)).total_seconds())
    import numpy as np

    for (kind, st), vals in sorted(groups.items()):
        arr = np.asarray(vals)
        lab = f'kind="{_esc(kind)}",status="{_esc(st)}"'
        for le in DURATION_BUCKETS:
            lines.append(f'armature_job_duration_seconds_bucket{{{lab},le="{le}"}} '
                         f'{int((arr <= le).sum())}')
        lines.append(f'armature_job_duration_seconds_bucket{{{lab},le="+Inf"}} {arr.size}')
        lines.append(f"armature_job_duration_seconds_sum{{{lab}}} {float(arr.sum()):.6f}")
        lines.append(f"armature_job_duration_seconds_count{{{lab}}} {arr.size}")
    lines += ["# HELP armature_scrape_timestamp_seconds When these figures were read.",
              "# TYPE armature_scrape_timestamp_seconds gauge",
              f"armature_scrape_timestamp_seconds {time.time():.3f}"]
    return Response("\n".join(lines) + "\n", media_type="text/plain; version=0.0.4; charset=utf-8")
