"""``GET /v1/retarget``: a finished motion on a finished skeleton, computed on demand and
cached by its inputs (content hashes of both BVHs + options) with a strong ETag."""

from __future__ import annotations

import hashlib
import tempfile
import threading
from collections import OrderedDict
from pathlib import Path as FsPath
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from api_schemas.jobs import JobKind, JobStatus
from app.api import jobviews
from app.api.deps import api_key_dep, current_owner, session_dep, settings_dep, storage_dep
from app.db.models import Job, RetargetEntry
from app.jsonutil import to_plain
from app.problems import ProblemError, problem_responses

router = APIRouter(prefix="/v1", tags=["retarget"], dependencies=[Depends(api_key_dep)])
RETARGET_VERSION = "1"  # bump when the core's retargeting changes its output
_locks: dict[str, threading.Lock] = {}
_locks_guard = threading.Lock()


class _Hot:
    """Process-local LRU: (skeleton id, motion id, options) -> (storage key, sha256).

    Succeeded jobs never change their artifacts, so an entry stays right as long as both
    jobs still exist and are succeeded; that is checked on every hit with one narrow
    query (no JSON columns), which keeps the cached path to about a millisecond."""

    def __init__(self, size: int = 512):
        self.size, self.d, self.lock = size, OrderedDict(), threading.Lock()

    def get(self, key):
        with self.lock:
            v = self.d.get(key)
            if v is not None:
                self.d.move_to_end(key)
            return v

    def put(self, key, value) -> None:
        with self.lock:
            self.d[key] = value
            while len(self.d) > self.size:
                self.d.popitem(last=False)


_hot = _Hot()


def _still_valid(session: Session, skeleton: str, motion: str, owner: str | None) -> bool:
    rows = session.execute(select(Job.id, Job.kind, Job.status, Job.owner).where(
        Job.id.in_((skeleton, motion)))).all()
    got = {r.id: (r.kind, r.status) for r in rows if owner is None or r.owner == owner}
    return (got.get(skeleton) == (JobKind.skeleton, JobStatus.succeeded)
            and got.get(motion) == (JobKind.motion, JobStatus.succeeded))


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
def get_retarget(
    request: Request,
    skeleton: Annotated[str, Query(max_length=36, description="a succeeded skeleton job id")],
    motion: Annotated[str, Query(max_length=36, description="a succeeded motion job id")],
    in_place: Annotated[bool, Query(description="remove horizontal root travel")] = False,
    feet: Annotated[Literal["lock", "none"], Query(description="'lock' pins feet in contact")] = "none",
    format: Annotated[Literal["bvh", "glb"], Query(
        description="bvh, or glb: the skeleton's mesh skinned and playing the motion")] = "bvh",
    session: Session = Depends(session_dep), settings=Depends(settings_dep),
    storage=Depends(storage_dep),
):
    if format == "glb":  # issue 8: rigged GLB, computed and cached by the viewer module
        from app.api.routes.view import rigged_response

        return rigged_response(request, session, settings, storage, skeleton, motion,
                               in_place=in_place, feet=feet)
    owner = current_owner.get()
    hot_key = (skeleton, motion, in_place, feet, owner)
    hit = _hot.get(hot_key)
    if hit is None or not _still_valid(session, skeleton, motion, owner):
        skel_art = _finished(session, JobKind.skeleton, skeleton, "skeleton.bvh")
        mot_art = _finished(session, JobKind.motion, motion, "motion.bvh")
        key = hashlib.sha256(f"{RETARGET_VERSION}\n{skel_art['sha256']}\n{mot_art['sha256']}\n"
                             f"{int(in_place)}\n{feet}".encode()).hexdigest()
        entry = session.get(RetargetEntry, key)
        if entry is None:
            entry = _compute(session, storage, settings, key, skeleton, motion, skel_art,
                             mot_art, in_place, feet)
        hit = (entry.storage_key, entry.sha256)
        _hot.put(hot_key, hit)
    storage_key, sha = hit
    if _etag_matches(request.headers.get("if-none-match"), sha):
        return Response(status_code=304, headers={"ETag": f'"{sha}"'})
    return jobviews.serve_blob(storage, storage_key, sha, "application/octet-stream",
                               f"retarget-{skeleton[:8]}-{motion[:8]}.bvh")


def _compute(session, storage, settings, key, skeleton_id, motion_id, skel_art, mot_art,
             in_place, feet) -> RetargetEntry:
    with _locks_guard:
        lock = _locks.setdefault(key, threading.Lock())
    with lock:  # one computation per input set in this process
        entry = session.get(RetargetEntry, key)
        if entry is not None:
            return entry
        from armature.bvh import read_bvh, write_bvh
        from armature.retarget import retarget

        settings.tmp_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=settings.tmp_dir) as d:
            d = FsPath(d)
            storage.fetch(skel_art["key"], d / "skeleton.bvh")
            storage.fetch(mot_art["key"], d / "motion.bvh")
            target = read_bvh(d / "skeleton.bvh").skeleton
            source = read_bvh(d / "motion.bvh")
            out, report = retarget(target, source, in_place=in_place,
                                   feet="lock" if feet == "lock" else None)
            write_bvh(out, d / "out.bvh")
            stored = storage.put_file(f"retarget/{key[:2]}/{key}.bvh", d / "out.bvh")
        entry = RetargetEntry(key=key, skeleton_job=skeleton_id, motion_job=motion_id,
                              storage_key=stored.key, sha256=stored.sha256, size=stored.size,
                              report=to_plain(report))
        session.add(entry)
        try:
            session.commit()
        except IntegrityError:  # another API process stored it first
            session.rollback()
            entry = session.get(RetargetEntry, key)
        return entry
