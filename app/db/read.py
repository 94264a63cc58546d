"""One job record read cheaply, for the hot GET routes (a poll, an artifact download).

A poll through an ORM session costs ~0.5-1 ms of CPU (pool checkout, BEGIN, the identity
map, ROLLBACK on return) plus two thread hops of FastAPI's threadpool; under load that,
not the query, is most of a poll. Here:

* SQLite: one read-only ``sqlite3`` connection per database file and process, outside
  the SQLAlchemy pool, used on the event loop itself: a primary-key lookup of one row
  (tens of µs, the same whatever the input sizes). WAL readers never wait for the
  writer; the short busy timeout bounds the rare wait (WAL recovery), and then the caller
  is told to take the ordinary threadpool path.
* Other databases: a SQLAlchemy Core select, in the threadpool (a network round trip
  must not block the loop).

Either gives a :class:`JobRecord`: the ``jobs`` row with the ORM's Python types
(datetimes in UTC, JSON columns decoded), which :func:`app.jobs.to_out` takes like a
:class:`~app.db.models.Job`.
"""

from __future__ import annotations

import json
import sqlite3
import threading
from collections import OrderedDict
from datetime import UTC, datetime

from sqlalchemy import make_url, select
from starlette.concurrency import run_in_threadpool

from app.db.models import Job
from app.db.session import get_engine

COLUMNS = tuple(c.name for c in Job.__table__.columns)
_JSON = {"params", "result", "error", "artifacts"}
_DATETIME = {c.name for c in Job.__table__.columns if c.type.python_type is datetime}


class JobRecord:
    """A ``jobs`` row as plain attributes (the columns of :class:`~app.db.models.Job`)."""

    __slots__ = COLUMNS

    def __init__(self, values: dict):
        for k in COLUMNS:
            setattr(self, k, values.get(k))


def _sqlite_value(name: str, v):
    if v is None:
        return None
    if name in _JSON:
        return json.loads(v) if isinstance(v, str | bytes) else v
    if name in _DATETIME and isinstance(v, str):
        dt = datetime.fromisoformat(v)  # SQLAlchemy's SQLite format: "YYYY-MM-DD HH:MM:SS.ffffff"
        return dt.replace(tzinfo=UTC) if dt.tzinfo is None else dt
    return v


class SqliteReaders:
    """One read-only autocommit connection per SQLite database file (the newest
    ``max_databases``), outside the SQLAlchemy pool, for primary-key reads on the event
    loop; callers hold ``lock`` while using one."""

    def __init__(self, max_databases: int = 8):
        self.conns: OrderedDict[str, sqlite3.Connection] = OrderedDict()
        self.max_databases, self.lock = max_databases, threading.Lock()

    @staticmethod
    def inline(url: str) -> bool:
        return url.startswith("sqlite") and ":memory:" not in url

    def _conn(self, url: str) -> sqlite3.Connection:
        conn = self.conns.get(url)
        if conn is None:
            conn = sqlite3.connect(make_url(url).database, timeout=0.2,
                                   check_same_thread=False, isolation_level=None)
            conn.execute("PRAGMA query_only=1")  # this connection only ever reads
            self.conns[url] = conn
            while len(self.conns) > self.max_databases:
                self.conns.popitem(last=False)[1].close()
        return conn


class JobReader(SqliteReaders):
    """``await reader.get(url, job_id)`` -> :class:`JobRecord` or None (no such job)."""

    def __init__(self, max_databases: int = 8):
        super().__init__(max_databases)
        self._sql = f"SELECT {', '.join(COLUMNS)} FROM jobs WHERE id = ?"

    def sqlite_get(self, url: str, job_id: str) -> JobRecord | None:
        with self.lock:  # autocommit: each SELECT reads the newest committed state
            row = self._conn(url).execute(self._sql, (job_id,)).fetchone()
        if row is None:
            return None
        return JobRecord({k: _sqlite_value(k, v) for k, v in zip(COLUMNS, row, strict=True)})

    def core_get(self, url: str, job_id: str) -> JobRecord | None:
        with get_engine(url).connect() as conn:
            row = conn.execute(select(Job.__table__).where(Job.id == job_id)).mappings().first()
        if row is None:
            return None
        values = dict(row)
        for k in _DATETIME:
            if values.get(k) is not None and values[k].tzinfo is None:
                values[k] = values[k].replace(tzinfo=UTC)
        return JobRecord(values)

    async def get(self, url: str, job_id: str) -> JobRecord | None:
        if self.inline(url):
            try:
                return self.sqlite_get(url, job_id)
            except sqlite3.Error:
                pass  # e.g. busy past the timeout: the pooled path below waits properly
        return await run_in_threadpool(self.core_get, url, job_id)


reader = JobReader()
