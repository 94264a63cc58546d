"""``GET /v1/clips``: the built-in motion clips (:mod:`armature.clips`), their BVH and their
licence file. ``motion=clip:NAME`` works wherever a motion job id does (``/v1/retarget``,
``/v1/skeletons/{id}/rigged.glb``, the viewer)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends
from fastapi import Path as PathParam
from fastapi.responses import FileResponse

from api_schemas.clips import ClipOut
from app.api.deps import api_key_dep
from app.problems import ProblemError, problem_responses

router = APIRouter(prefix="/v1", tags=["clips"], dependencies=[Depends(api_key_dep)])
NAME_PATTERN = r"^[a-z0-9_-]{1,31}$"


def _out(clip) -> ClipOut:
    info = clip.info()
    links = {"motion.bvh": f"/v1/clips/{clip.name}/motion.bvh"}
    if clip.licence is not None:
        links["licence"] = f"/v1/clips/{clip.name}/licence"
    return ClipOut(**info, links=links)


def clip_or_404(name: str):
    from armature.clips import UnknownClipError, find_clip

    try:
        return find_clip(name)
    except UnknownClipError as e:
        raise ProblemError(404, str(e)) from None


@router.get("/clips", response_model=list[ClipOut], summary="The built-in motion clips")
def list_clips() -> list[ClipOut]:
    from armature.clips import library

    return [_out(c) for c in library().values()]


@router.get("/clips/{name}", response_model=ClipOut, responses=problem_responses(404, 422))
def get_clip(name: Annotated[str, PathParam(pattern=NAME_PATTERN)]) -> ClipOut:
    return _out(clip_or_404(name))


@router.get("/clips/{name}/motion.bvh", response_class=FileResponse,
            responses={200: {"content": {"application/octet-stream": {
                "schema": {"type": "string", "format": "binary"}}}}, **problem_responses(404, 422)})
def clip_bvh(name: Annotated[str, PathParam(pattern=NAME_PATTERN)]):
    clip = clip_or_404(name)
    return FileResponse(clip.path, media_type="application/octet-stream",
                        filename=f"{clip.name}.bvh")


@router.get("/clips/{name}/licence", response_class=FileResponse,
            responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}},
                       **problem_responses(404, 422)})
def clip_licence(name: Annotated[str, PathParam(pattern=NAME_PATTERN)]):
    clip = clip_or_404(name)
    if clip.licence is None or not clip.licence.is_file():
        raise ProblemError(404, f"clip {name} has no licence file")
    return FileResponse(clip.licence, media_type="text/plain; charset=utf-8")
