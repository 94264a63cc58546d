"""``/v1/motions``: recording (Kinect family, or a BVH kept as is) -> motion job -> BVH."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, File, Form, Path, Query, Request, Response, UploadFile
from sqlalchemy.orm import Session

from api_schemas.jobs import JobKind, JobOut, MotionParams
from app.api import jobviews
from app.api.deps import api_key_dep, celery_dep, session_dep, settings_dep, storage_dep
from app.problems import ProblemError, problem_responses

router = APIRouter(prefix="/v1/motions", tags=["motions"], dependencies=[Depends(api_key_dep)])

RECORDING_TYPES = {".csv": "Kinect v2 CSV, MSRC-12", ".txt": "Kinect v1 / MSR Action3D / KERAAL text",
                   ".json": "Azure Kinect body-tracking JSON", ".skeleton": "NTU RGB+D",
                   ".bvh": "BVH (validated, stored as is)"}
ARTIFACTS = {"motion.bvh": "motion", "report.json": "report"}
JobId = Annotated[str, Path(max_length=36, description="job id")]


def known_formats() -> list[str]:
    try:
        from armature.kinect import FORMATS
    except ImportError:  # the readers' registry is not installed
        return []
    return sorted(FORMATS)


@router.post("", status_code=202, response_model=JobOut,
             summary="Upload a recording and queue a motion job",
             responses={200: {"model": JobOut, "description": "the same input and parameters "
                                                             "were already submitted"},
                        **problem_responses(400, 413, 415, 422)})
def create_motion(
    request: Request,
    recording: Annotated[UploadFile, File(description="the recording: " + ", ".join(RECORDING_TYPES))],
    format: Annotated[str, Form(max_length=40, description="reader name or 'auto'")] = "auto",
    body: Annotated[int | None, Form(ge=0, le=2**63 - 1)] = None,
    filter: Annotated[Literal["one-euro", "none"], Form()] = "one-euro",
    fps: Annotated[float | None, Form(gt=0, le=1000)] = None,
    units: Annotated[Literal["cm", "m", "mm"], Form(description="length unit of the BVH",
                                                    examples=["cm"])] = "cm",
    origin: Annotated[Literal["floor", "keep"], Form(
        description="floor: at frame 0 the root stands above the origin on the floor, facing "
                    "+Z; keep: the sensor's own placement", examples=["floor"])] = "floor",
    force: Annotated[bool, Query(description="queue a new job even if an identical one exists")] = False,
    session: Session = Depends(session_dep), settings=Depends(settings_dep),
    storage=Depends(storage_dep), celery=Depends(celery_dep),
):
    formats = known_formats()
    if format != "auto" and formats and format not in formats:
        raise ProblemError(422, f"format: unknown {format!r}; choose auto or one of "
                                f"{', '.join(formats)}", title="Invalid request")
    params = MotionParams(format=format, body=body, filter=filter, fps=fps, units=units,
                          origin=origin)
    return jobviews.submit(request, kind=JobKind.motion, upload=recording, field="recording",
                           allowed=RECORDING_TYPES, params=params, force=force,
                           session=session, settings=settings, storage=storage, celery=celery)


@router.get("/{job_id}", response_model=JobOut, responses=problem_responses(404))
def get_motion(job_id: JobId, session: Session = Depends(session_dep)):
    return jobviews.job_json(jobviews.job_or_404(session, JobKind.motion, job_id))


@router.delete("/{job_id}", status_code=204, responses=problem_responses(404),
               summary="Cancel the job (if unfinished) and delete its artifacts")
def delete_motion(job_id: JobId, session: Session = Depends(session_dep),
                  storage=Depends(storage_dep), celery=Depends(celery_dep)):
    jobviews.delete(session, storage, celery, jobviews.job_or_404(session, JobKind.motion, job_id))
    return Response(status_code=204)


def _artifact_route(name: str):
    def download(job_id: JobId, session: Session = Depends(session_dep),
                 storage=Depends(storage_dep)):
        job = jobviews.job_or_404(session, JobKind.motion, job_id)
        stem = job.input_filename.rsplit(".", 1)[0] or "recording"
        return jobviews.artifact(job, name, storage, download_name=f"{stem}.{name}")

    download.__name__ = f"get_motion_{ARTIFACTS[name]}"
    media = "application/json" if name.endswith(".json") else "application/octet-stream"
    router.add_api_route(
        f"/{{job_id}}/{name}", download, methods=["GET"], summary=f"Download {name}",
        response_class=Response,
        responses={200: {"content": {media: {"schema": {"type": "string", "format": "binary"}
                                             if media != "application/json" else {"type": "object"}}},
                         "description": name},
                   **problem_responses(404, 409)})


for _name in ARTIFACTS:
    _artifact_route(_name)
