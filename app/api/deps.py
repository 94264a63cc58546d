"""Request dependencies: settings, database session, storage, Celery, API-key hook."""

from __future__ import annotations

import hashlib
import hmac
import math
import threading
import time
from collections.abc import Iterator
from contextvars import ContextVar

from fastapi import Request
from sqlalchemy.orm import Session

from app.db.session import get_sessionmaker, session_scope
from app.problems import ProblemError
from app.settings import Settings
from app.storage import Storage


# settings_dep and storage_dep are async on purpose: FastAPI runs a plain ``def``
# dependency in the threadpool, and each such hop (two thread wake-ups) costs more than
# these attribute reads; on a loaded machine every hop is another chance to wait for a CPU.
async def settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def database_url(request: Request) -> str:
    """The resolved database URL, computed once per app (``resolved_database_url`` calls
    ``Path.resolve()``, a few syscalls, on every access)."""
    state = request.app.state
    url = getattr(state, "database_url", None)
    if url is None:
        url = state.database_url = state.settings.resolved_database_url
    return url


def session_dep(request: Request) -> Iterator[Session]:
    session = get_sessionmaker(database_url(request))()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


async def in_session(request: Request, fn):
    """``fn(session)`` in one threadpool hop with its own session (committed after it,
    rolled back on an error, closed): what a ``def`` route with :func:`session_dep` does in
    three (the dependency's enter, the route, the dependency's exit). Under load each hop
    waits for the event loop's next turn; an upload spent ~300 ms (p50) before its route
    began (bench/load.py, 100 clients)."""
    from starlette.concurrency import run_in_threadpool

    def run():
        with session_scope(database_url(request)) as session:
            return fn(session)

    return await run_in_threadpool(run)


async def storage_dep(request: Request) -> Storage:
    return request.app.state.storage


async def celery_dep(request: Request):  # async: see settings_dep
    return request.app.state.celery


current_owner: ContextVar[str | None] = ContextVar("armature_owner", default=None)


def key_digest(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


async def api_key_dep(request: Request) -> str | None:
    """When ``ARMATURE_API_KEYS`` is set, every /v1 call needs one of them (``X-API-Key: K``
    or ``Authorization: Bearer K``); entries may be given as ``sha256:<hex digest>`` so that
    no key is stored in clear. Returns the caller's owner id (a digest prefix of the key)
    and scopes every job lookup to it (:data:`current_owner`), so a key sees only its own
    jobs. ``None`` when the service is open.

    Async on purpose: the context variable it sets must be visible to the (threadpool)
    route that follows, which runs in a copy of this task's context."""
    settings = request.app.state.settings
    keys = settings.api_keys
    if not keys:
        current_owner.set(None)
        _rate_check(request, "addr:" + (request.client.host if request.client else "?"))
        return None
    owner = owner_of_key(keys, given_key(request))
    if owner is not None:
        current_owner.set(owner)
        request.state.owner = owner
        _rate_check(request, "key:" + owner)
        return owner
    raise ProblemError(401, "a valid API key is required (X-API-Key or Authorization: Bearer)",
                       headers={"WWW-Authenticate": "Bearer"})


def given_key(conn) -> str | None:
    """The key a request (or WebSocket handshake) carries: X-API-Key or Bearer."""
    given = conn.headers.get("x-api-key")
    auth = conn.headers.get("authorization", "")
    if not given and auth.lower().startswith("bearer "):
        given = auth[7:].strip()
    return given or None


def owner_of_key(keys: list[str], given: str | None) -> str | None:
    """The owner id (a digest prefix) of ``given`` when it is one of ``keys``, else None."""
    if not given:
        return None
    digest = key_digest(given)
    for k in keys:
        ok = (hmac.compare_digest(k[7:].lower(), digest) if k.startswith("sha256:")
              else hmac.compare_digest(given, k))
        if ok:
            return digest[:32]
    return None


class RateLimiter:
    """Token buckets, one per caller (API key digest, or client address when the service is
    open): ``rate`` requests per second sustained, ``burst`` at once. In memory, per API
    process: behind N API processes a caller gets up to N times the rate (documented)."""

    def __init__(self, rate: float, burst: int, max_callers: int = 100_000):
        self.rate, self.burst, self.max_callers = float(rate), float(burst), max_callers
        self.buckets: dict[str, tuple[float, float]] = {}  # caller -> (tokens, monotonic t)
        self.lock = threading.Lock()

    def take(self, caller: str, now: float | None = None) -> float:
        """0.0 when the request may go ahead, else the seconds until it may."""
        now = time.monotonic() if now is None else now
        with self.lock:
            tokens, t = self.buckets.get(caller, (self.burst, now))
            tokens = min(self.burst, tokens + (now - t) * self.rate)
            if tokens >= 1.0:
                self.buckets[caller] = (tokens - 1.0, now)
                wait = 0.0
            else:
                self.buckets[caller] = (tokens, now)
                wait = (1.0 - tokens) / self.rate
            if len(self.buckets) > self.max_callers:
                # a full bucket is the same as none: forget those (or the oldest caller)
                idle = [k for k, (tk, tt) in self.buckets.items()
                        if tk + (now - tt) * self.rate >= self.burst]
                for k in idle or [next(iter(self.buckets))]:
                    del self.buckets[k]
            return wait


def _rate_check(request: Request, caller: str) -> None:
    limiter: RateLimiter | None = getattr(request.app.state, "rate_limiter", None)
    if limiter is None:
        return
    wait = limiter.take(caller)
    if wait > 0:
        s = request.app.state.settings
        raise ProblemError(429, f"rate limit of {s.rate_limit:g} requests/s (burst {s.rate_burst}) "
                                f"exceeded; retry in {wait:.1f} s", title="Too Many Requests",
                           type="tag:armature,2026:problem:rate-limit",
                           headers={"Retry-After": str(max(1, math.ceil(wait)))})
