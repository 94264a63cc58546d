"""Engine and sessions: SQLite in WAL mode by default, PostgreSQL (psycopg 3) by URL.

Each process (API, every prefork worker child) gets its own engine; call
:func:`reset_engines` after a fork. The schema is created/upgraded by Alembic
(:func:`init_db`), serialized across processes by a PostgreSQL advisory lock or SQLite's
write lock.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from pathlib import Path

from sqlalchemy import create_engine, event, text
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

_lock = threading.Lock()
_engines: dict[str, tuple[Engine, sessionmaker]] = {}


def _make_engine(url: str) -> Engine:
    if url.startswith("sqlite"):
        path = url.split("///", 1)[-1]
        if path and path != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        # as many pooled connections as the threadpool has threads (anyio's 40): beyond
        # the pool, each request would open a new connection (and run the PRAGMAs below)
        # and close it again, which under load was a few % of the API's CPU
        engine = create_engine(url, connect_args={"timeout": 30, "check_same_thread": False},
                               pool_size=40, max_overflow=16)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record):  # WAL: readers never block the writer
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()

        if path and path != ":memory:":
            _queue_sqlite_writers(engine, Path(path))
        return engine
    # up to 32 connections a process: the threadpool's 40 threads then seldom queue for
    # one (polls, downloads and uploads all run there on a server database), and two API
    # processes plus workers stay within PostgreSQL's default max_connections of 100
    return create_engine(url, pool_pre_ping=True, pool_size=16, max_overflow=16)


def _queue_sqlite_writers(engine: Engine, db_path: Path) -> None:
    """Writers to one SQLite file take turns: a transaction takes its turn at its first
    INSERT/UPDATE/DELETE and gives it back at its commit or rollback -- the span SQLite
    holds its own write lock anyway. Threads of a process queue on a lock, processes on
    an advisory ``flock`` of ``<db>.writers``.

    Why: SQLite has one writer, and a writer that finds the database locked retries by
    *sleeping* (1, 2, 5, 10 ... 100 ms, under ``busy_timeout``), whatever the holder does
    meanwhile. With two API processes and a worker each committing tens of times a
    second, uploads spent a second and more asleep there (server p50 1.3 s for a few ms
    of work). A thread waiting on the lock is woken the moment it is free; the process's
    turn (one thread at a time asks) is polled at most every millisecond. Readers (WAL)
    never take a turn. Whatever cannot take its turn within ``busy_timeout`` (a thread
    writing on two connections at once) goes ahead and meets SQLite's own lock as
    before. A process that dies releases its ``flock`` with its files."""
    import fcntl
    import os
    import time

    lock_path = str(db_path) + ".writers"
    turn = threading.Lock()  # this process's turn, held by one connection at a time
    state: dict = {"owner": None, "fd": None}

    def _take(raw_id: int) -> None:
        if state["owner"] == raw_id or not turn.acquire(timeout=30.0):
            return
        if state["fd"] is None:
            state["fd"] = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        deadline, pause = time.monotonic() + 30.0, 0.0001
        while True:
            try:
                fcntl.flock(state["fd"], fcntl.LOCK_EX | fcntl.LOCK_NB)
                state["owner"] = raw_id
                return
            except BlockingIOError:
                if time.monotonic() > deadline:  # go ahead: SQLite's busy_timeout decides
                    state["owner"] = ("unlocked", raw_id)
                    return
                time.sleep(pause)
                pause = min(0.001, pause * 2)

    def _release(raw_id: int) -> None:
        owner = state["owner"]
        if owner == raw_id:
            fcntl.flock(state["fd"], fcntl.LOCK_UN)
        elif owner != ("unlocked", raw_id):
            return
        state["owner"] = None
        turn.release()

    @event.listens_for(engine, "before_cursor_execute")
    def _take_turn(conn, cursor, statement, parameters, context, executemany):
        if statement.lstrip()[:6].upper() in ("INSERT", "UPDATE", "DELETE"):
            _take(id(conn.connection.dbapi_connection))

    @event.listens_for(engine, "close")
    def _closed(dbapi_conn, _record):
        _release(id(dbapi_conn))

    dialect = engine.dialect
    do_commit, do_rollback = dialect.do_commit, dialect.do_rollback

    def commit_then_release(dbapi_conn):
        try:
            do_commit(dbapi_conn)
        finally:
            _release(id(getattr(dbapi_conn, "dbapi_connection", dbapi_conn)))

    def rollback_then_release(dbapi_conn):
        try:
            do_rollback(dbapi_conn)
        finally:
            _release(id(getattr(dbapi_conn, "dbapi_connection", dbapi_conn)))

    dialect.do_commit, dialect.do_rollback = commit_then_release, rollback_then_release


def get_engine(url: str) -> Engine:
    with _lock:
        if url not in _engines:
            engine = _make_engine(url)
            _engines[url] = (engine, sessionmaker(engine, expire_on_commit=False))
        return _engines[url][0]


def get_sessionmaker(url: str) -> sessionmaker:
    get_engine(url)
    return _engines[url][1]


@contextlib.contextmanager
def session_scope(url: str) -> Iterator[Session]:
    """A session that commits on success and rolls back on error."""
    session = get_sessionmaker(url)()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def reset_engines() -> None:
    """Forget engines inherited through fork (their sockets belong to the parent).

    Called first thing in a forked child: a fresh lock, since another thread of the
    parent may have held the old one at the moment of the fork."""
    global _lock
    _lock = threading.Lock()
    for engine, _ in _engines.values():
        engine.dispose(close=False)
    _engines.clear()


def init_db(url: str) -> None:
    """Create or upgrade the schema to the newest Alembic revision (safe to call concurrently)."""
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(Path(__file__).resolve().parent.parent / "migrations"))
    engine = get_engine(url)
    with engine.connect() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_lock(74201)"))
        elif engine.dialect.name == "sqlite":
            conn.exec_driver_sql("BEGIN IMMEDIATE")  # one migrator at a time
        try:
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, "head")
            conn.commit()
        finally:
            if engine.dialect.name == "postgresql":
                conn.execute(text("SELECT pg_advisory_unlock(74201)"))
                conn.commit()
