"""``GET /v1/jobs``: all jobs, newest first, filtered by kind and status, paginated."""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlencode

from fastapi import APIRouter, Depends, Query
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from api_schemas.jobs import JobKind, JobPage, JobStatus
from app import jobs as J
from app.api.deps import api_key_dep, current_owner, session_dep
from app.db.models import Job
from app.problems import problem_responses

router = APIRouter(prefix="/v1", tags=["jobs"], dependencies=[Depends(api_key_dep)])


@router.get("/jobs", response_model=JobPage, responses=problem_responses(422))
def list_jobs(
    kind: Annotated[JobKind | None, Query()] = None,
    status: Annotated[JobStatus | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
    session: Session = Depends(session_dep),
):
    where = []
    if kind is not None:
        where.append(Job.kind == kind)
    if status is not None:
        where.append(Job.status == status)
    if (owner := current_owner.get()) is not None:
        where.append(Job.owner == owner)
    total = session.scalar(select(func.count()).select_from(Job).where(*where)) or 0
    rows = session.scalars(select(Job).where(*where).order_by(Job.created_at.desc(), Job.id)
                           .limit(limit).offset(offset)).all()
    nxt = None
    if offset + len(rows) < total:
        q = {k: v for k, v in (("kind", kind), ("status", status)) if v is not None}
        q.update(limit=limit, offset=offset + limit)
        nxt = "/v1/jobs?" + urlencode({k: str(v) for k, v in q.items()})
    return JobPage(items=[J.to_out(j) for j in rows], total=total, limit=limit, offset=offset,
                   next=nxt)
