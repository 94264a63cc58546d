"""The Celery *producer* the API publishes jobs with: queues ``mesh`` (skeleton jobs) and
``motion`` (motion jobs), tasks sent by name (:data:`app.jobs.TASK_OF`).

The API never imports ``workers/``: the worker shell builds its Celery app from
:func:`make_celery` with ``include=["workers.tasks"]``, so the dependency goes one way
(workers -> app). Delivery guarantees come from the job record, not the broker: see
``workers.celery_app``.
"""

from __future__ import annotations

import os
import tempfile

from celery import Celery
from kombu import Queue
from kombu.transport import TRANSPORT_ALIASES
from kombu.transport import filesystem as _fs
from kombu.utils.encoding import str_to_bytes
from kombu.utils.json import dumps

from app.settings import Settings, get_settings

QUEUES = ("mesh", "motion")


class _AtomicChannel(_fs.Channel):
    """kombu's filesystem channel with messages that appear whole.

    kombu 5.x creates a message file under its final name, then locks and writes it; the
    consumer does not lock, it moves and reads any file with the queue's suffix. A poll
    between the producer's ``open`` and ``write`` read an empty message, and the worker
    stopped with "Unrecoverable error: JSONDecodeError" (kombu issue 1551; seen here with
    two API processes submitting ~40 jobs a second): every later job then waited for a
    worker that was gone. Here the message is written under a temporary name the
    consumer ignores (it takes only ``*.<queue>.msg``) and renamed into place, which a
    reader sees whole or not at all."""

    def _put(self, queue, payload, **kwargs):
        name = f"{int(round(_fs.monotonic() * 1000))}_{_fs.uuid.uuid4()}.{queue}.msg"
        try:
            fd, tmp = tempfile.mkstemp(prefix=".put-", suffix=".part", dir=self.data_folder_out)
            try:
                with os.fdopen(fd, "wb", buffering=0) as f:
                    f.write(str_to_bytes(dumps(payload)))
                os.replace(tmp, os.path.join(self.data_folder_out, name))
            except BaseException:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
                raise
        except OSError as exc:
            raise _fs.ChannelError(f"Cannot add file {name!r} to directory") from exc


class AtomicFilesystemTransport(_fs.Transport):
    Channel = _AtomicChannel


# "filesystem://" names this transport in the API and the workers alike (both import this
# module before making their Celery app)
TRANSPORT_ALIASES["filesystem"] = f"{__name__}:AtomicFilesystemTransport"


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


def make_celery(settings: Settings | None = None, include: list[str] | None = None) -> Celery:
    """A Celery app on the configured broker; ``include`` lists task modules (the worker
    passes its own; the API, which only sends tasks by name, passes none)."""
    settings = settings or get_settings()
    app = Celery("armature", broker=settings.resolved_broker_url, include=include or [])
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
