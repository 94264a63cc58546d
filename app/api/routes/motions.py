"""``/v1/motions``: recording (Kinect family, or a BVH kept as is) -> motion job -> BVH."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, File, Form, Query, Request, UploadFile

from api_schemas.jobs import JobKind, JobOut, MotionParams
from app.api import jobviews
from app.api.deps import api_key_dep, celery_dep, in_session, settings_dep, storage_dep
from app.problems import ProblemError, problem_responses
from armature.limits import MAX_FPS, MIN_FPS

router = APIRouter(prefix="/v1/motions", tags=["motions"], dependencies=[Depends(api_key_dep)])

RECORDING_TYPES = {".csv": "Kinect v2 CSV, MSRC-12", ".txt": "Kinect v1 / MSR Action3D / KERAAL text",
                   ".json": "Azure Kinect body-tracking JSON", ".skeleton": "NTU RGB+D",
                   ".bvh": "BVH (validated, stored as is)",
                   ".fbx": "FBX animation take (with or without skin, e.g. a Mixamo clip)"}
ARTIFACTS = {"motion.bvh": "motion", "report.json": "report"}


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
async def create_motion(
    request: Request,
    recording: Annotated[UploadFile, File(description="the recording: " + ", ".join(RECORDING_TYPES))],
    format: Annotated[str, Form(max_length=40, description="reader name or 'auto'")] = "auto",
    body: Annotated[int | None, Form(ge=0, le=2**63 - 1)] = None,
    filter: Annotated[Literal["one-euro", "none"], Form()] = "one-euro",
    fps: Annotated[float | None, Form(ge=MIN_FPS, le=MAX_FPS)] = None,
    units: Annotated[Literal["cm", "m", "mm"], Form(description="length unit of the BVH",
                                                    examples=["cm"])] = "cm",
    origin: Annotated[Literal["floor", "keep"], Form(
        description="floor: at frame 0 the root stands above the origin on the floor, facing "
                    "+Z; keep: the sensor's own placement", examples=["floor"])] = "floor",
    force: Annotated[bool, Query(description="queue a new job even if an identical one exists")] = False,
    settings=Depends(settings_dep), storage=Depends(storage_dep), celery=Depends(celery_dep),
):
    formats = known_formats()
    if format != "auto" and formats and format not in formats:
        raise ProblemError(422, f"format: unknown {format!r}; choose auto or one of "
                                f"{', '.join(formats)}", title="Invalid request")
    params = MotionParams(format=format, body=body, filter=filter, fps=fps, units=units,
                          origin=origin)
    return await in_session(request, lambda session: jobviews.submit(
        request, kind=JobKind.motion, upload=recording, field="recording",
        allowed=RECORDING_TYPES, params=params, force=force, session=session,
        settings=settings, storage=storage, celery=celery))


jobviews.add_job_routes(router, JobKind.motion, ARTIFACTS, default_stem="recording")
