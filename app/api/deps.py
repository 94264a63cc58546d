"""Request dependencies: settings, database session, storage, Celery, API-key hook."""

from __future__ import annotations

import hmac
from collections.abc import Iterator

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


def api_key_dep(request: Request) -> str | None:
    """Issue 9 hook: when ``ARMATURE_API_KEYS`` is set, every /v1 call needs one of them
    (``X-API-Key: K`` or ``Authorization: Bearer K``). Returns the key (for rate limits)."""
    keys = request.app.state.settings.api_keys
    if not keys:
        return None
    given = request.headers.get("x-api-key")
    auth = request.headers.get("authorization", "")
    if not given and auth.lower().startswith("bearer "):
        given = auth[7:].strip()
    if given and any(hmac.compare_digest(given, k) for k in keys):
        return given
    raise ProblemError(401, "a valid API key is required (X-API-Key or Authorization: Bearer)",
                       headers={"WWW-Authenticate": "Bearer"})
