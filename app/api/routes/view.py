"""The browser viewer, ``GET /v1/view?skeleton={id}&motion={id}`` (or ``?src=/path.glb``, or
``?skeleton={id}&live={motion id}``: the recording replayed through ``WS /v1/live``),
and the GLB it shows, ``GET /v1/skeletons/{id}/rigged.glb[?motion={id}]``.

A small three.js page (three.js from npm, served from this app — no CDN) that loads the
rigged GLB, plays its animation (play/pause, scrub, skeleton on/off, playback frame rate)
and exposes its state on ``window.armatureViewer`` for scripts and tests.

``?skeleton={id}`` first reads the job (waiting while it runs): when it failed, when its
``result.quality.verdict`` is ``check`` or ``unusable``, or with ``mode=markers``, the page
opens marker placement instead (``markers.js``: the upload, ``GET
/v1/skeletons/{id}/mesh.glb``, front-on; the markers picked on it are submitted as a new
skeleton job with ``mesh_from``).

The page and its scripts hold no data and need no API key; the GLB request does. Give
the key in the URL *fragment* (``/v1/view?skeleton=…#key=K``): browsers never send the
fragment to the server, and the page passes it as ``X-API-Key`` on its own request.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import threading
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi import Path as PathParam
from fastapi.responses import FileResponse, HTMLResponse
from sqlalchemy.orm import Session

from app.api.deps import api_key_dep, session_dep, settings_dep, storage_dep
from app.problems import ProblemError, problem_responses

page_router = APIRouter(prefix="/v1/view", tags=["viewer"])
rigged_router = APIRouter(prefix="/v1", tags=["skeletons"], dependencies=[Depends(api_key_dep)])

STATIC = Path(__file__).resolve().parents[2] / "static" / "viewer"
ASSETS = {"viewer.js": "text/javascript", "markers.js": "text/javascript", "viewer.css": "text/css"}
_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
# Only these parts of the three package are served (the ES modules the page imports).
_THREE_DIRS = ("build/", "examples/jsm/")


@lru_cache(maxsize=1)
def three_dir() -> Path | None:
    """node_modules/three (``$ARMATURE_NODE_MODULES`` or the repository's), or None."""
    env = os.environ.get("ARMATURE_NODE_MODULES")
    roots = [Path(env)] if env else []
    roots.append(Path(__file__).resolve().parents[3] / "node_modules")
    for r in roots:
        if (r / "three" / "build" / "three.module.js").is_file():
            return (r / "three").resolve()
    return None


ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
#: A motion: a job id or a built-in clip (``clip:walk``).
MOTION_PATTERN = r"^(?:clip:[a-z0-9_-]{1,31}|[A-Za-z0-9_-]{1,64})$"
_MOTION = re.compile(MOTION_PATTERN)
#: A path on this server: one leading slash, no backslash (no "//host" or "http://"). The
#: documented shape; what decides is :func:`same_origin_path`, which reads ``src`` as a
#: browser does (a tab or newline anywhere is dropped before parsing: "/\t/evil" is
#: "//evil", another host).
SRC_PATTERN = r"^/(?:[^/\\][^\\]*)?$"
#: Two unrelated origins: a reference that resolves against both to their own origin is a
#: same-origin path whatever the page's address (an absolute URL matches at most one).
_BASES = ("http://viewer.invalid/v1/view", "https://other.invalid:8443/v1/view")


def same_origin_path(src: str) -> str | None:
    """``src`` as the path (and query) a browser would request from this server, parsed
    by the WHATWG URL rules (ada-url: the parser of Node.js) against the page; None when it
    would go to another origin, or is no URL at all."""
    from ada_url import URL

    got = []
    for base in _BASES:
        try:
            url = URL(src, base)
        except ValueError:
            return None
        if url.origin != URL(base).origin:
            return None
        got.append(url.pathname + url.search)
    return got[0] if got[0] == got[1] else None


def glb_url(skeleton: str | None, motion: str | None, src: str | None) -> str | None:
    """The GLB the page loads: ``src`` (a same-origin path, as the browser will read it)
    or the service's rigged-GLB resource of ``skeleton`` (animated with ``motion`` when
    given); None when neither is given (the page then says how to open a model)."""
    if src is not None:
        path = same_origin_path(src) if re.match(SRC_PATTERN, src) else None
        if path is None:
            raise ProblemError(422, "src must be a path on this server, starting with a single "
                                    "/ (browsers drop tabs and newlines before they read it)")
        return path
    if skeleton is not None and not _ID.match(skeleton):
        raise ProblemError(422, "skeleton must be a job id (letters, digits, - and _)")
    if motion is not None and not _MOTION.match(motion):
        raise ProblemError(422, "motion must be a job id (letters, digits, - and _) or clip:NAME")
    if skeleton is None:
        return None
    url = f"/v1/skeletons/{skeleton}/rigged.glb"
    return url + (f"?motion={motion}" if motion else "")


PAGE = """<!doctype html>
<html lang="en" data-state="loading">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Armature viewer</title>
<link rel="icon" href="data:,">
<link rel="stylesheet" href="/v1/view/assets/viewer.css">
<script type="importmap">{importmap}</script>
<script type="application/json" id="armature-config">{config}</script>
</head>
<body>
<div id="stage"></div>
<div id="status">Loading…</div>
<div id="bar">
  <button id="play" type="button" disabled>Play</button>
  <input id="scrub" type="range" min="0" max="0" step="0.001" value="0" disabled aria-label="time">
  <span id="frame">no animation</span>
  <label><input id="skeleton" type="checkbox" checked> skeleton</label>
  <label><input id="follow" type="checkbox" checked> follow</label>
  <label>frame rate <select id="fps" disabled>
    <option value="0">native</option><option value="60">60</option><option value="30">30</option>
    <option value="24">24</option><option value="15">15</option><option value="10">10</option>
    <option value="5">5</option></select></label>
  <label id="motion-menu" hidden>motion <select id="motion" disabled></select></label>
  <span id="live"></span>
  <button id="markers-open" type="button" hidden>Markers…</button>
</div>
<div id="markers" hidden>
  <h2>Markers</h2>
  <p id="markers-why"></p>
  <p class="hint">Pick a marker, then click the mesh where that joint is (it lands in the
  middle of the limb); drag a marker to move it, Delete removes the selected one. Left and
  right are the character's own (its left is on your right). Right-drag turns the view,
  the wheel zooms.</p>
  <ul id="marker-list"></ul>
  <label><input id="symmetry" type="checkbox" checked> symmetry (mirror left ↔ right)</label>
  <div class="row"><label>up <select id="up-axis"></select></label>
    <label>facing <select id="facing-axis"></select></label></div>
  <div class="row"><button id="front" type="button">Front view</button>
    <button id="clear" type="button">Clear</button>
    <label><input id="show-skeleton" type="checkbox" checked> skeleton</label></div>
  <button id="submit" type="button" disabled>Make the skeleton with these markers</button>
  <p id="markers-status" role="status"></p>
</div>
<script type="module" src="/v1/view/assets/viewer.js"></script>
</body>
</html>
"""


def _json_for_html(obj) -> str:
    # Inside <script>, "</" could end the element: escape it (and & for good measure).
    return json.dumps(obj).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


@page_router.get("", response_class=HTMLResponse, summary="Browser viewer of a rigged, animated mesh",
                 responses=problem_responses(422, 503))
def view(
    skeleton: str | None = Query(None, pattern=ID_PATTERN,
                                 description="skeleton job id (its mesh is rigged)"),
    motion: str | None = Query(None, pattern=MOTION_PATTERN,
                               description="motion job id or clip:NAME, retargeted onto the "
                                           "skeleton"),
    src: str | None = Query(None, pattern=SRC_PATTERN,
                            description="instead of ids: a GLB path on this server"),
    up: Literal["y", "z"] = Query("y", description="a src GLB's up axis (z: shown rotated "
                                                   "upright); Armature's own GLBs are Y-up"),
    autoplay: bool = Query(True, description="start playing the animation"),
    live: str | None = Query(None, pattern=ID_PATTERN,
                             description="motion job id: replay its recording through "
                                         "WS /v1/live at its own rate, posing the skeleton's "
                                         "rig (with skeleton, instead of motion; ignored "
                                         "without skeleton or with src; docs/live.md)"),
    filter: Literal["one-euro", "none"] = Query("one-euro", description="live: the filter"),
    mode: Literal["auto", "play", "markers"] = Query(
        "auto", description="with skeleton: 'markers' opens marker placement (chin, groin, "
                            "wrists, elbows, knees on the mesh, front-on; submitted as a new "
                            "skeleton job); 'auto' opens it when the job failed or its "
                            "quality verdict is check or unusable, else plays"),
) -> HTMLResponse:
    if live is not None and (skeleton is None or src is not None):
        live = None  # as src wins over skeleton, live needs a skeleton's rig to pose
    url = glb_url(skeleton, None if live else motion, src)
    if three_dir() is None:
        raise ProblemError(503, "three.js is not installed on this server (run `make node-deps`)")
    importmap = {"imports": {"three": "/v1/view/vendor/three/build/three.module.js",
                             "three/addons/": "/v1/view/vendor/three/examples/jsm/"}}
    config = {"src": url, "up": up, "autoplay": autoplay, "skeleton": skeleton, "motion": motion,
              "live": live, "filter": filter,
              "mode": "play" if skeleton is None or src is not None or live else mode,
              "meshSrc": f"/v1/skeletons/{skeleton}/mesh.glb" if skeleton else None,
              "jobSrc": f"/v1/skeletons/{skeleton}" if skeleton else None}
    html = PAGE.replace("{importmap}", _json_for_html(importmap)).replace(
        "{config}", _json_for_html(config))
    return HTMLResponse(html, headers={"Cache-Control": "no-store",
                                       "Referrer-Policy": "no-referrer"})


@page_router.get("/assets/{name}", include_in_schema=False)
def asset(name: str):
    if name not in ASSETS:
        raise ProblemError(404, f"no viewer asset {name!r}")
    return FileResponse(STATIC / name, media_type=ASSETS[name])


@page_router.get("/vendor/three/{path:path}", include_in_schema=False)
def three(path: str):
    root = three_dir()
    if root is None:
        raise ProblemError(503, "three.js is not installed on this server (run `make node-deps`)")
    if not path.endswith(".js") or not path.startswith(_THREE_DIRS):
        raise ProblemError(404, "not a three.js module")
    target = (root / path).resolve()
    if not target.is_relative_to(root) or not target.is_file():
        raise ProblemError(404, "not a three.js module")
    return FileResponse(target, media_type="text/javascript",
                        headers={"Cache-Control": "public, max-age=86400"})


# -- the rigged GLB -------------------------------------------------------------------

RIG_VERSION = "3"  # bump when armature.rig changes its output (2: glTF frame, names;
#                   3: geodesic voxel binding weights, their report in the skin's extras)
_rig_locks: dict[str, threading.Lock] = {}
_rig_guard = threading.Lock()


def _succeeded(session: Session, kind, job_id: str, artifact: str):
    from api_schemas.jobs import JobStatus
    from app.api import jobviews

    job = jobviews.job_or_404(session, kind, job_id)
    if job.status != JobStatus.succeeded:
        raise ProblemError(409, f"{kind} job {job_id} is {job.status}; rigging needs it succeeded",
                           job_status=job.status)
    return job, job.artifacts[artifact]


@rigged_router.get(
    "/skeletons/{job_id}/rigged.glb", response_class=Response,
    summary="The mesh skinned to its skeleton (glTF binary), animated with a motion",
    responses={200: {"content": {"model/gltf-binary": {"schema": {"type": "string",
                                                                    "format": "binary"}}},
                     "description": "GLB: mesh, skin (geodesic voxel binding weights; how they were made in the skin's extras.armature_weights), optional animation",
                     "headers": {"ETag": {"schema": {"type": "string"}}}},
               304: {"description": "Not Modified (If-None-Match matched)"},
               **problem_responses(404, 409, 422)})
def rigged_glb(
    request: Request,
    job_id: Annotated[str, PathParam(max_length=36, description="a succeeded skeleton job id")],
    motion: Annotated[str | None, Query(
        max_length=36, description="a succeeded motion job id, or clip:NAME of the built-in "
                                   "clips (GET /v1/clips), to animate with")] = None,
    in_place: Annotated[bool, Query(description="retarget with no horizontal root travel")] = False,
    feet: Annotated[Literal["lock", "none"], Query(description="'lock' pins feet in contact")] = "none",
    height: Annotated[float | None, Query(
        ge=0.05, le=100,
        description="the character's height in metres (as `armature rig --height`); default: "
                    "the mesh's unit (m, dm, cm, mm, inch) is inferred from its size",
        openapi_examples={"1.75": {"summary": "a 1.75 m character", "value": 1.75}})] = None,
    session: Session = Depends(session_dep), settings=Depends(settings_dep),
    storage=Depends(storage_dep),
):
    """Computed on first request (skin weights on the uploaded mesh, the motion
    retargeted onto the skeleton), then served from storage; the ETag is derived from the
    inputs' content hashes. The file follows glTF: Y-up, metres, feet on the ground, hips
    above the origin, facing +Z; scene, mesh and skin are named after the uploaded file,
    the animation after the motion's."""
    return rigged_response(request, session, settings, storage, job_id, motion,
                           in_place=in_place, feet=feet, height=height)


def rigged_response(request: Request, session: Session, settings, storage, skeleton_id: str,
                    motion_id: str | None = None, *, in_place: bool = False,
                    feet: str = "none", mapping: dict | None = None, fps: float | None = None,
                    height: float | None = None) -> Response:
    """The rigged GLB of skeleton job ``skeleton_id`` (animated with motion job
    ``motion_id``) as a response: 404/409 problems for unknown or unfinished jobs, 304 on
    a matching If-None-Match. Shared by ``/v1/skeletons/{id}/rigged.glb`` and (for the
    service) ``/v1/retarget?...&format=glb``."""
    from api_schemas.jobs import JobKind

    job, skel_art = _succeeded(session, JobKind.skeleton, skeleton_id, "skeleton.bvh")
    mot_art, clip_name = None, None
    if motion_id and motion_id.startswith("clip:"):  # a built-in clip (GET /v1/clips)
        from app.api.routes.retarget import clip_artifact

        mot_art = clip_artifact(motion_id)
        clip_name = mot_art["clip"]
    elif motion_id:
        mot_job, mot_art = _succeeded(session, JobKind.motion, motion_id, "motion.bvh")
        clip_name = mot_job.input_filename
    part = (job.params or {}).get("part")
    opts = {"name": job.input_filename, "clip": clip_name,
            "map": mapping or None, "fps": fps, "height": height,
            "up": ((job.result or {}).get("up") or {}).get("vector"),
            "forward": ((job.result or {}).get("forward") or {}).get("vector")}
    key = hashlib.sha256(f"{RIG_VERSION}\n{job.input_sha256}\n{skel_art['sha256']}\n"
                         f"{mot_art['sha256'] if mot_art else ''}\n{part or ''}\n{int(in_place)}\n{feet}"
                         f"\n{json.dumps(opts, sort_keys=True)}".encode()).hexdigest()
    name = f"rigged-{skeleton_id[:8]}" + (f"-{motion_id[:8]}" if motion_id else "") + ".glb"
    return _stored_glb(request, storage, key, f"rigged/{key[:2]}/{key}.glb", name,
                       lambda storage_key: _compute_rig(storage, settings, storage_key, job,
                                                        skel_art, mot_art, part, in_place,
                                                        feet, opts))


def _stored_glb(request, storage, key: str, storage_key: str, name: str, compute_into):
    """A GLB kept in storage under its content ``key``: 304 for a client that has it,
    else computed once per key in this process (``compute_into(storage_key)`` stores it)
    and served with the key as its ETag."""
    from app.api import jobviews

    if request.headers.get("if-none-match", "").strip().strip('"') == key and storage.exists(storage_key):
        return Response(status_code=304, headers={"ETag": f'"{key}"'})
    if not storage.exists(storage_key):
        with _rig_guard:
            lock = _rig_locks.setdefault(key, threading.Lock())
        with lock:  # one computation per input set in this process
            if not storage.exists(storage_key):
                compute_into(storage_key)
    return jobviews.serve_blob(storage, storage_key, key, "model/gltf-binary", name)


def _compute_rig(storage, settings, storage_key, job, skel_art, mot_art, part, in_place=False,
                 feet="none", opts: dict | None = None) -> None:
    from pathlib import Path as FsPath

    from app import compute
    from armature.errors import ArmatureError

    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=settings.tmp_dir) as d:
        d = FsPath(d)
        mesh = d / f"input{job.input_ext or '.bin'}"
        storage.fetch(job.input_key, mesh)
        storage.fetch(skel_art["key"], d / "skeleton.bvh")
        motion_path = None
        if mot_art is not None:
            motion_path = d / "motion.bvh"
            from app.api.routes.retarget import fetch_artifact

            fetch_artifact(storage, mot_art, motion_path)
        out = d / "rigged.glb"
        try:  # grows with the mesh and the motion: in a child process (memory budget)
            compute.run(compute.rig_to_file, str(mesh), str(d / "skeleton.bvh"),
                        str(motion_path) if motion_path else None, str(out), part, in_place,
                        feet, opts or {})
        except ArmatureError as e:
            from app.problems import problem_from_core

            err = problem_from_core(e)  # a limit stays a 413
            raise ProblemError(err.status, f"could not rig this mesh: {e}", title=err.title,
                               type=err.type) from None
        storage.put_file(storage_key, out)


MESH_GLB_VERSION = "1"  # bump when compute.surface_glb_to_file changes its output


@rigged_router.get(
    "/skeletons/{job_id}/mesh.glb", response_class=Response,
    summary="The uploaded mesh as a plain GLB in its own coordinates (marker placement)",
    responses={200: {"content": {"model/gltf-binary": {"schema": {"type": "string",
                                                                    "format": "binary"}}},
                     "description": "GLB: the job's mesh (its part, if one was chosen) in the "
                                    "mesh's own coordinates and units, no skin; the surface's "
                                    "reading of up/forward in the scene's extras.armature",
                     "headers": {"ETag": {"schema": {"type": "string"}}}},
               304: {"description": "Not Modified (If-None-Match matched)"},
               **problem_responses(404, 422)})
def get_skeleton_mesh(
    request: Request,
    job_id: Annotated[str, PathParam(max_length=36, description="a skeleton job id, in any "
                                                                "state (a failed one too)")],
    session: Session = Depends(session_dep), settings=Depends(settings_dep),
    storage=Depends(storage_dep),
):
    """What the viewer's marker mode shows: a point picked on this mesh is a point in the
    coordinates ``markers`` takes (``POST /v1/skeletons`` with ``mesh_from``). Served for
    a job in any state, so that a job whose skeleton failed can still be marked. Computed
    on first request, then served from storage (keyed by the upload's content and part)."""
    from api_schemas.jobs import JobKind
    from app import compute
    from app.api import jobviews
    from armature.errors import ArmatureError

    job = jobviews.job_or_404(session, JobKind.skeleton, job_id)
    part = (job.params or {}).get("part")
    key = hashlib.sha256(f"{MESH_GLB_VERSION}\n{job.input_sha256}\n{job.input_ext}\n"
                         f"{part or ''}".encode()).hexdigest()

    def compute_into(storage_key: str) -> None:
        settings.tmp_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=settings.tmp_dir) as d:
            mesh = Path(d) / f"input{job.input_ext or '.bin'}"
            storage.fetch(job.input_key, mesh)
            out = Path(d) / "mesh.glb"
            try:
                compute.run(compute.surface_glb_to_file, str(mesh), str(out), part,
                            job.input_filename.rsplit(".", 1)[0] or "mesh")
            except ArmatureError as e:
                from app.problems import problem_from_core

                err = problem_from_core(e)
                detail = str(e).replace(str(mesh), job.input_filename)
                raise ProblemError(err.status, f"could not read this mesh: {detail}",
                                   title=err.title, type=err.type) from None
            storage.put_file(storage_key, out)

    return _stored_glb(request, storage, key, f"meshglb/{key[:2]}/{key}.glb",
                       f"mesh-{job_id[:8]}.glb", compute_into)


#: What the app includes: the viewer page and its assets (public), and the rigged GLB
#: (behind the API key like every /v1 resource).
router = APIRouter()
router.include_router(page_router)
router.include_router(rigged_router)
