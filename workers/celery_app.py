"""The Celery application: queues ``mesh`` (skeleton jobs) and ``motion`` (motion jobs).

Delivery guarantees come from the job record, not the broker: ``acks_late`` + prefetch 1,
bounded retry when a pool process dies (``task_retry_on_worker_lost`` + ``max_retries``),
and a recovery sweep (``workers.sweep``) for what a broker can lose (kombu's filesystem
transport drops a message whose worker was SIGKILLed). No result backend: clients read
the job record.
"""

from __future__ import annotations

from celery import Celery
from kombu import Queue

from app.settings import Settings, get_settings

QUEUES = ("mesh", "motion")


def broker_options(settings: Settings) -> dict:
    if settings.is_filesystem_broker:
        d = settings.broker_dir
        for sub in ("queue", "processed", "control"):
            (d / sub).mkdir(parents=True, exist_ok=True)
        return {"data_folder_in": str(d / "queue"), "data_folder_out": str(d / "queue"),
                "processed_folder": str(d / "processed"), "store_processed": False,
                "control_folder": str(d / "control"),
                "polling_interval": settings.broker_polling_interval}
    if settings.resolved_broker_url.startswith(("redis://", "rediss://")):
        return {"visibility_timeout": settings.redis_visibility_timeout}
    return {}


def make_celery(settings: Settings | None = None) -> Celery:
    settings = settings or get_settings()
    app = Celery("armature", broker=settings.resolved_broker_url, include=["workers.tasks"])
    app.conf.update(
        broker_transport_options=broker_options(settings),
        broker_connection_retry_on_startup=True,
        broker_connection_timeout=5,
        task_queues=[Queue(q, routing_key=q) for q in QUEUES],
        task_default_queue="motion",
        task_routes={"armature.skeleton": {"queue": "mesh"},
                     "armature.motion": {"queue": "motion"}},
        task_acks_late=True,
        task_reject_on_worker_lost=False,
        task_retry_on_worker_lost=True,
        task_default_retry_delay=1,
        task_soft_time_limit=settings.soft_time_limit,
        task_time_limit=settings.hard_time_limit,
        task_ignore_result=True,
        task_store_errors_even_if_ignored=False,
        result_backend=None,
        worker_prefetch_multiplier=1,
        worker_hijack_root_logger=False,
        worker_send_task_events=False,
        worker_enable_remote_control=True,
        task_serializer="json",
        accept_content=["json"],
        timezone="UTC",
    )
    app.armature_settings = settings
    return app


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
