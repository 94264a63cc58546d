"""Request dependencies: settings, database session, storage, Celery, API-key hook."""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Iterator
from contextvars import ContextVar

from fastapi import Request
from sqlalchemy.orm import Session

from app.db.session import get_sessionmaker
from app.problems import ProblemError
from app.settings import Settings
from app.storage import Storage


def settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def session_dep(request: Request) -> Iterator[Session]:
    session = get_sessionmaker(request.app.state.settings.resolved_database_url)()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def storage_dep(request: Request) -> Storage:
    return request.app.state.storage


def celery_dep(request: Request):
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
    keys = request.app.state.settings.api_keys
    if not keys:
        current_owner.set(None)
        return None
    given = request.headers.get("x-api-key")
    auth = request.headers.get("authorization", "")
    if not given and auth.lower().startswith("bearer "):
        given = auth[7:].strip()
    if given:
        digest = key_digest(given)
        for k in keys:
            ok = (hmac.compare_digest(k[7:].lower(), digest) if k.startswith("sha256:")
                  else hmac.compare_digest(given, k))
            if ok:
                owner = digest[:32]
                current_owner.set(owner)
                request.state.owner = owner
                return owner
    raise ProblemError(401, "a valid API key is required (X-API-Key or Authorization: Bearer)",
                       headers={"WWW-Authenticate": "Bearer"})
