"""``/v1/skeletons``: mesh upload -> skeleton job -> BVH, curve skeleton, report, PLY."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, File, Form, Query, Request, UploadFile
from sqlalchemy.orm import Session

from api_schemas.jobs import Axis, JobKind, JobOut, SkeletonParams
from app.api import jobviews
from app.api.deps import api_key_dep, celery_dep, in_session, settings_dep, storage_dep
from app.problems import ProblemError, problem_responses

router = APIRouter(prefix="/v1/skeletons", tags=["skeletons"], dependencies=[Depends(api_key_dep)])

MESH_TYPES = {".obj": "Wavefront OBJ", ".ply": "PLY", ".off": "OFF", ".stl": "STL",
              ".glb": "glTF binary", ".gltf": "glTF (embedded buffers)",
              ".fbx": "FBX 7.x (binary or ASCII; a skinned mesh in its bind pose)"}
ARTIFACTS = {"skeleton.bvh": "skeleton", "curve_skeleton.json": "curve_skeleton",
             "report.json": "report", "contracted.ply": "contracted"}


@router.post("", status_code=202, response_model=JobOut,
             summary="Upload a mesh and queue a skeleton job",
             responses={200: {"model": JobOut, "description": "the same input and parameters "
                                                             "were already submitted"},
                        **problem_responses(400, 404, 413, 415, 422)})
async def create_skeleton(
    request: Request,
    mesh: Annotated[UploadFile | None, File(
        description="the mesh: " + ", ".join(MESH_TYPES) + " (or mesh_from)")] = None,
    mesh_from: Annotated[str | None, Form(
        max_length=36, pattern=r"^[A-Za-z0-9_-]{1,36}$",
        description="instead of mesh: the id of a skeleton job of yours whose uploaded mesh "
                    "to use again (e.g. with markers placed in the viewer)")] = None,
    up: Annotated[Axis, Form()] = "auto",
    forward: Annotated[Axis, Form()] = "auto",
    part: Annotated[str | None, Form(max_length=200)] = None,
    target_vertices: Annotated[int, Form(ge=500, le=200_000)] = 5000,
    naming: Annotated[Literal["biovision", "mixamo"], Form()] = "biovision",
    markers: Annotated[str | None, Form(
        max_length=8192,
        description="optional hints, JSON {name: [x, y, z]} in mesh coordinates: chin, "
                    "groin, left_wrist, right_wrist, left_elbow, right_elbow, left_knee, "
                    "right_knee or any canonical joint name; the marked joints snap to them",
        examples=['{"chin": [0, 1.52, 0.05], "left_wrist": [0.71, 1.38, 0], '
                  '"right_wrist": [-0.71, 1.38, 0]}'])] = None,
    force: Annotated[bool, Query(description="queue a new job even if an identical one exists")] = False,
    settings=Depends(settings_dep), storage=Depends(storage_dep), celery=Depends(celery_dep),
):
    params = SkeletonParams(up=up, forward=forward, part=part or None,
                            target_vertices=target_vertices, naming=naming,
                            markers=_markers(markers))
    if mesh is not None and mesh_from is not None:
        raise ProblemError(422, "give either mesh (a file) or mesh_from (a skeleton job id), "
                                "not both", title="Invalid request")
    if mesh is None and mesh_from is None:
        raise ProblemError(422, "mesh is required: a mesh file, or mesh_from (the id of a "
                                "skeleton job whose mesh to use again)", title="Invalid request")
    if mesh_from is not None:
        return await in_session(request, lambda session: _resubmit(
            request, mesh_from, params, force, session, celery))
    return await in_session(request, lambda session: jobviews.submit(
        request, kind=JobKind.skeleton, upload=mesh, field="mesh", allowed=MESH_TYPES,
        params=params, force=force, session=session, settings=settings, storage=storage,
        celery=celery))


def _resubmit(request: Request, source_id: str, params: SkeletonParams, force: bool,
              session: Session, celery):
    """A new skeleton job on the stored upload of skeleton job ``source_id`` (any state:
    a failed job's mesh can be marked and tried again). The source must be visible to the
    caller: with API keys another key's job is a 404, as for an unknown id."""
    from app.storage import Stored

    src = jobviews.job_or_404(session, JobKind.skeleton, source_id)
    stored = Stored(src.input_key, src.input_sha256, src.input_size)
    return jobviews.submit_stored(request, kind=JobKind.skeleton, stored=stored,
                                  name=src.input_filename, ext=src.input_ext, params=params,
                                  force=force, session=session, celery=celery)


def _markers(text: str | None) -> dict[str, list[float]] | None:
    """The ``markers`` form field, checked like the CLI's --markers file (422 otherwise)."""
    if not text or not text.strip():
        return None
    import json

    from armature.errors import ArmatureError
    from armature.skeleton.markers import parse_markers

    try:
        parsed = parse_markers(json.loads(text), "markers")
    except (ValueError, RecursionError):  # JSONDecodeError is a ValueError
        raise ProblemError(422, "markers: not valid JSON", title="Invalid request") from None
    except ArmatureError as e:
        raise ProblemError(422, str(e), title="Invalid request") from None
    return {name: [float(x) for x in p] for name, p in parsed.values()}


jobviews.add_job_routes(router, JobKind.skeleton, ARTIFACTS, default_stem="mesh")
