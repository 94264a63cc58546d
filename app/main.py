"""The FastAPI app factory: ``create_app(settings)``; ``uvicorn --factory app.main:create_app``."""

from __future__ import annotations

import time
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from api_schemas.jobs import Problem
from app import problems
from app.api.routes import health, jobs, live, motions, retarget, skeletons
from app.api.uploads import UploadLimitMiddleware
from app.db.session import init_db
from app.queue import make_celery
from app.settings import Settings, get_settings
from app.storage import get_storage
from armature import __version__

DESCRIPTION = """Upload a human mesh to get a 17-joint BVH skeleton, upload a Kinect recording
(or a BVH) to get a BVH motion, then download the motion retargeted onto the skeleton.
Jobs run on Celery workers; poll the job until `status` is `succeeded`. Every error is an
RFC 9457 `application/problem+json` object."""


def create_app(settings: Settings | None = None, *, migrate: bool = True) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if settings.live_warm:
            app.state.live_warm = live.warm_in_background()
        yield
        from app import compute

        compute.shutdown()

    app = FastAPI(title="Armature", version=__version__, description=DESCRIPTION,
                  lifespan=lifespan)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    if migrate:
        init_db(settings.resolved_database_url)
    app.state.settings = settings
    live.configure(settings)
    from app import compute

    compute.configure(settings)
    app.state.storage = get_storage(settings)
    app.state.celery = make_celery(settings)  # producer only: tasks go by name
    problems.install(app)
    from app.api.deps import RateLimiter

    app.state.rate_limiter = (RateLimiter(settings.rate_limit, settings.rate_burst)
                              if settings.rate_limit > 0 else None)
    app.add_middleware(UploadLimitMiddleware, limit=settings.max_upload_bytes)
    app.add_middleware(HeadAsGetMiddleware)
    app.add_middleware(ServerTimingMiddleware)
    if settings.cors_origins:  # off by default: browsers keep their same-origin rule
        from starlette.middleware.cors import CORSMiddleware

        app.add_middleware(  # outermost, so errors (401, 413, 429) carry the headers too
            CORSMiddleware, allow_origins=settings.cors_origins,
            allow_methods=["GET", "HEAD", "POST", "DELETE"],
            allow_headers=["X-API-Key", "Authorization", "If-None-Match", "Content-Type"],
            expose_headers=["Location", "Content-Location", "Retry-After", "ETag",
                            "Content-Disposition", "Server-Timing"],
            allow_credentials=False, max_age=600)
    for module in (skeletons, motions, retarget, jobs, health):
        app.include_router(module.router)
    app.include_router(live.router)
    app.include_router(live.http_router)
    app.include_router(__import__("app.api.routes.view", fromlist=["router"]).router)  # viewer + rigged.glb (issue 8)
    app.include_router(__import__("app.api.routes.clips", fromlist=["router"]).router)  # built-in clips (issue 13)
    _install_openapi(app)
    return app


class ServerTimingMiddleware:
    """``Server-Timing: app;dur=<ms>``: time from request arrival to response start, as the
    server saw it (lets clients tell network/scheduling delay from our own work)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        t0 = time.perf_counter()

        async def timed(message):
            if message["type"] == "http.response.start":
                dur = (time.perf_counter() - t0) * 1000.0
                message = {**message, "headers": [*message.get("headers", []),
                                                  (b"server-timing", f"app;dur={dur:.2f}".encode())]}
            await send(message)

        await self.app(scope, receive, timed)


class HeadAsGetMiddleware:
    """Answer HEAD like GET without the body (RFC 9110), for every GET route; clients use
    it to read an artifact's ETag and size cheaply."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] != "HEAD":
            return await self.app(scope, receive, send)

        async def send_headers_only(message):
            if message["type"] == "http.response.body":
                if not message.get("more_body", False):
                    await send({"type": "http.response.body", "body": b""})
                return
            await send(message)

        await self.app({**scope, "method": "GET"}, receive, send_headers_only)


def _install_openapi(app: FastAPI) -> None:
    def openapi():
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, description=app.description,
                             routes=app.routes)
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        comps["Problem"] = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
        # FastAPI documents its own 422 as application/json HTTPValidationError; ours is
        # problem+json, so say that instead.
        for path in schema.get("paths", {}).values():
            for op in path.values():
                if not isinstance(op, dict):
                    continue
                r = op.get("responses", {})
                if "422" in r:
                    r["422"] = {"description": "Invalid request", "content": {
                        problems.PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}}}
        comps.pop("HTTPValidationError", None)
        comps.pop("ValidationError", None)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi
