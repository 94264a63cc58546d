"""The recovery sweep: at worker start and every ``sweep_interval`` seconds, re-enqueue
jobs the broker may have lost (see :func:`app.jobs.orphans`)."""

from __future__ import annotations

import logging
import threading

from app import jobs as J
from app.db.session import session_scope
from workers.celery_app import message_counts

log = logging.getLogger("armature.sweep")


def sweep_once(celery_app) -> int:
    settings = celery_app.armature_settings
    counts = message_counts(celery_app)
    with session_scope(settings.resolved_database_url) as s:
        n = J.sweep(s, settings, celery_app, counts)
    if n:
        log.warning("recovery sweep re-enqueued %d job(s)", n)
    return n


class Sweeper(threading.Thread):
    def __init__(self, celery_app):
        super().__init__(daemon=True, name="armature-sweep")
        self.app = celery_app
        self.stop = threading.Event()

    def run(self) -> None:
        interval = self.app.armature_settings.sweep_interval
        while True:
            try:
                sweep_once(self.app)
            except Exception as e:  # database or broker briefly away: next round
                log.warning("recovery sweep failed: %s", e)
            if self.stop.wait(interval):
                return
