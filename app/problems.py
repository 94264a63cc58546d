"""RFC 9457 problem details (``application/problem+json``) for every error the API returns.

Also maps the core's :class:`armature.errors.ArmatureError` family to HTTP statuses, both
for errors raised while handling a request and for the ``error`` of a failed job.
"""

from __future__ import annotations

from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from armature import errors as core_errors

PROBLEM_JSON = "application/problem+json"
TYPE_BASE = "tag:armature,2026:problem:"


class ProblemResponse(JSONResponse):
    media_type = PROBLEM_JSON


class ProblemError(Exception):
    """Raise to answer with a problem object."""

    def __init__(self, status: int, detail: str | None = None, *, title: str | None = None,
                 type: str = "about:blank", headers: dict[str, str] | None = None, **extra: Any):
        super().__init__(detail or title)
        self.status = status
        self.detail = detail
        self.title = title or HTTPStatus(status).phrase
        self.type = type
        self.headers = headers
        self.extra = extra

    def body(self, instance: str | None = None) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.type, "title": self.title, "status": self.status}
        if self.detail is not None:
            out["detail"] = self.detail
        if instance:
            out["instance"] = instance
        out.update(self.extra)
        return out


def problem(status: int, detail: str | None = None, **kw) -> ProblemResponse:
    err = ProblemError(status, detail, **kw)
    return ProblemResponse(err.body(), status_code=status, headers=err.headers)


# core error class -> (status, slug, title); most specific first
_CORE = [
    (core_errors.UnusableSkeletonError, 422, "skeleton-unusable", "Skeleton unusable"),
    (core_errors.UnsupportedFormatError, 415, "unsupported-format", "Unsupported format"),
    (core_errors.LimitExceededError, 413, "limit-exceeded", "Input too large"),
    (core_errors.NotHumanError, 422, "not-human", "Not a human body"),
    (core_errors.InputFormatError, 422, "input-format", "Malformed input"),
    (core_errors.ArmatureError, 422, "bad-input", "Bad input"),
]


def problem_from_core(exc: core_errors.ArmatureError) -> ProblemError:
    """The problem for a core error; an unusable skeleton's carries its verdict
    (``quality``) and the ``markers`` that would settle it as extension members."""
    extra = {}
    if isinstance(exc, core_errors.UnusableSkeletonError):
        extra = {"quality": exc.quality, "markers": list(exc.quality.get("markers", []))}
    for cls, status, slug, title in _CORE:
        if isinstance(exc, cls):
            return ProblemError(status, str(exc), title=title, type=TYPE_BASE + slug, **extra)
    raise TypeError(exc)  # pragma: no cover - ArmatureError is the last entry


def _allowed_methods(request: Request) -> str:
    """Every documented method of the path (Starlette lists only the first matching
    route's, which is wrong when GET and DELETE are separate routes on one path)."""
    import re

    app = request.app
    table = getattr(app.state, "allow_table", None)
    if table is None:
        table = []
        for tmpl, ops in app.openapi().get("paths", {}).items():
            rx = re.compile("^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(tmpl)) + "$")
            table.append((rx, {m.upper() for m in ops if m in _METHODS}))
        app.state.allow_table = table
    methods: set[str] = set()
    for rx, ms in table:
        if rx.match(request.url.path):
            methods |= ms
    if "GET" in methods:
        methods.add("HEAD")
    return ", ".join(sorted(methods))


_METHODS = {"get", "put", "post", "delete", "patch", "head", "options", "trace"}


def install(app: FastAPI) -> None:
    """Register handlers so that no error leaves the app as anything but problem+json."""

    @app.exception_handler(ProblemError)
    async def _problem(request: Request, exc: ProblemError):
        return ProblemResponse(exc.body(request.url.path), status_code=exc.status,
                               headers=exc.headers)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        detail = exc.detail if isinstance(exc.detail, str) else None
        if detail == HTTPStatus(exc.status_code).phrase:
            detail = None
        if exc.status_code == 413:
            detail = detail or "the request body is larger than the configured limit"
        body = ProblemError(exc.status_code, detail).body(request.url.path)
        # keep headers such as Allow (405) and WWW-Authenticate (401)
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            headers["Allow"] = _allowed_methods(request) or headers.get("Allow", "")
        return ProblemResponse(body, status_code=exc.status_code, headers=headers or None)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        errs = []
        for e in exc.errors():
            errs.append({"loc": [str(p) for p in e.get("loc", ())], "msg": e.get("msg", ""),
                         "type": e.get("type", "")})
        first = errs[0] if errs else {"loc": [], "msg": "invalid request"}
        where = ".".join(first["loc"][1:] if len(first["loc"]) > 1 else first["loc"])
        detail = f"{where}: {first['msg']}" if where else first["msg"]
        body = ProblemError(422, detail, title="Invalid request",
                            type=TYPE_BASE + "validation", errors=errs).body(request.url.path)
        return ProblemResponse(body, status_code=422)

    @app.exception_handler(core_errors.ArmatureError)
    async def _core(request: Request, exc: core_errors.ArmatureError):
        err = problem_from_core(exc)
        return ProblemResponse(err.body(request.url.path), status_code=err.status)

    @app.exception_handler(MemoryError)
    async def _memory(request: Request, exc: MemoryError):
        import logging

        logging.getLogger("armature.api").warning("out of memory on %s", request.url.path)
        body = ProblemError(503, "the request needed more memory than the server's budget "
                                 "allows (ARMATURE_API_MEMORY_LIMIT_MB)", title="Out of memory",
                            type=TYPE_BASE + "out-of-memory").body(request.url.path)
        return ProblemResponse(body, status_code=503, headers={"Retry-After": "60"})

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception):
        import logging

        logging.getLogger("armature.api").exception("unhandled error on %s", request.url.path)
        body = ProblemError(500, "internal error; the server log has the details").body(
            request.url.path)
        return ProblemResponse(body, status_code=500)


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses=`` entries documenting problem+json bodies (schema ``Problem``,
    added to the components by ``app.main``)."""
    return {s: {"description": HTTPStatus(s).phrase,
                "content": {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}}}
            for s in statuses}
