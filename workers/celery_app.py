"""The Celery application: queues ``mesh`` (skeleton jobs) and ``motion`` (motion jobs).

Delivery guarantees come from the job record, not the broker: ``acks_late`` + prefetch 1,
bounded retry when a pool process dies (``task_retry_on_worker_lost`` + ``max_retries``),
and a recovery sweep (``workers.sweep``) for what a broker can lose (kombu's filesystem
transport drops a message whose worker was SIGKILLed). No result backend: clients read
the job record.
"""

from __future__ import annotations

from celery import Celery

from app import queue as producer
from app.queue import QUEUES, broker_options  # noqa: F401  (re-exported)
from app.settings import Settings, get_settings


def make_celery(settings: Settings | None = None) -> Celery:
    """The worker's Celery app: the API's configuration (:mod:`app.queue`) plus the tasks."""
    return producer.make_celery(settings, include=["workers.tasks"])


_apps: dict[int, Celery] = {}


def get_celery(settings: Settings | None = None) -> Celery:
    """One Celery app per settings object (the API creates it on startup)."""
    settings = settings or get_settings()
    if id(settings) not in _apps:
        _apps[id(settings)] = make_celery(settings)
    return _apps[id(settings)]


def message_counts(celery_app: Celery) -> dict[str, int | None]:
    """Messages waiting in each queue (None when the broker cannot tell)."""
    out: dict[str, int | None] = {}
    try:
        with celery_app.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=5)
            ch = conn.default_channel
            for q in QUEUES:
                try:
                    out[q] = ch.queue_declare(queue=q, passive=True).message_count
                except Exception:
                    out[q] = 0 if settings_is_fs(celery_app) else None
    except Exception:
        return {q: None for q in QUEUES}
    return out


def settings_is_fs(celery_app: Celery) -> bool:
    s = getattr(celery_app, "armature_settings", None)
    return bool(s and s.is_filesystem_broker)


def __getattr__(name):  # pragma: no cover - for the celery command line
    if name == "celery":
        return get_celery()
    raise AttributeError(name)
