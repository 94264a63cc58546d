"""The browser viewer: ``GET /v1/view?skeleton={id}&motion={id}`` (or ``?src=/path.glb``).

A small three.js page (three.js from npm, served from this app — no CDN) that loads the
rigged GLB, plays its animation (play/pause, scrub, skeleton on/off, playback frame rate)
and exposes its state on ``window.armatureViewer`` for scripts and tests.

The page and its scripts hold no data and need no API key; the GLB request does. Give
the key in the URL *fragment* (``/v1/view?skeleton=…#key=K``): browsers never send the
fragment to the server, and the page passes it as ``X-API-Key`` on its own request.
"""

from __future__ import annotations

import json
import os
import re
from functools import lru_cache
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, Query
from fastapi.responses import FileResponse, HTMLResponse

from app.problems import ProblemError

router = APIRouter(prefix="/v1/view", tags=["viewer"])

STATIC = Path(__file__).resolve().parents[2] / "static" / "viewer"
ASSETS = {"viewer.js": "text/javascript", "viewer.css": "text/css"}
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


def glb_url(skeleton: str | None, motion: str | None, src: str | None) -> str:
    """The GLB the page loads: ``src`` (a same-origin path) or the service's rigged-GLB
    resource of ``skeleton`` (animated with ``motion`` when given)."""
    if src is not None:
        if not src.startswith("/") or src.startswith("//") or "\\" in src:
            raise ProblemError(422, "src must be a path on this server, starting with a single /")
        return src
    if skeleton is None:
        raise ProblemError(422, "give skeleton (a skeleton job id) or src (a GLB path)")
    for name, value in (("skeleton", skeleton), ("motion", motion)):
        if value is not None and not _ID.match(value):
            raise ProblemError(422, f"{name} must be a job id (letters, digits, - and _)")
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
</div>
<script type="module" src="/v1/view/assets/viewer.js"></script>
</body>
</html>
"""


def _json_for_html(obj) -> str:
    # Inside <script>, "</" could end the element: escape it (and & for good measure).
    return json.dumps(obj).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


@router.get("", response_class=HTMLResponse, summary="Browser viewer of a rigged, animated mesh")
def view(
    skeleton: str | None = Query(None, description="skeleton job id (its mesh is rigged)"),
    motion: str | None = Query(None, description="motion job id, retargeted onto the skeleton"),
    src: str | None = Query(None, description="instead of ids: a GLB path on this server"),
    up: Literal["y", "z"] = Query("y", description="the mesh's up axis (z: shown rotated upright)"),
    autoplay: bool = Query(True, description="start playing the animation"),
) -> HTMLResponse:
    url = glb_url(skeleton, motion, src)
    if three_dir() is None:
        raise ProblemError(503, "three.js is not installed on this server (run `make node-deps`)")
    importmap = {"imports": {"three": "/v1/view/vendor/three/build/three.module.js",
                             "three/addons/": "/v1/view/vendor/three/examples/jsm/"}}
    config = {"src": url, "up": up, "autoplay": autoplay, "skeleton": skeleton, "motion": motion}
    html = PAGE.replace("{importmap}", _json_for_html(importmap)).replace(
        "{config}", _json_for_html(config))
    return HTMLResponse(html, headers={"Cache-Control": "no-store",
                                       "Referrer-Policy": "no-referrer"})


@router.get("/assets/{name}", include_in_schema=False)
def asset(name: str):
    if name not in ASSETS:
        raise ProblemError(404, f"no viewer asset {name!r}")
    return FileResponse(STATIC / name, media_type=ASSETS[name])


@router.get("/vendor/three/{path:path}", include_in_schema=False)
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
