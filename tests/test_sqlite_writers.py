"""SQLite writers take turns (app.db.session): a blocked writer is woken when the turn is
given back, instead of sleeping through SQLite's busy-handler back-off (issue 26)."""

from __future__ import annotations

import multiprocessing
import threading
import time

from sqlalchemy import text

from app.db.session import get_engine, reset_engines


def _url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'w.db'}"


def _setup(url: str) -> None:
    with get_engine(url).begin() as c:
        c.execute(text("CREATE TABLE IF NOT EXISTS t (i INTEGER, who TEXT)"))


def test_a_second_writer_waits_for_the_first_to_commit_and_then_goes_at_once(tmp_path):
    url = _url(tmp_path)
    _setup(url)
    engine = get_engine(url)
    a = engine.connect()
    a.execute(text("INSERT INTO t VALUES (1, 'a')"))  # a's write transaction is open
    done = threading.Event()

    def writer_b():
        with engine.begin() as b:
            b.execute(text("INSERT INTO t VALUES (2, 'b')"))
        done.set()

    t = threading.Thread(target=writer_b)
    t.start()
    assert not done.wait(0.3)  # b waits for its turn
    t0 = time.monotonic()
    a.commit()
    assert done.wait(5)
    waited = time.monotonic() - t0
    a.close()
    t.join()
    assert waited < 0.2  # woken, not sleeping out a back-off step
    with engine.connect() as c:
        assert c.execute(text("SELECT i FROM t ORDER BY i")).scalars().all() == [1, 2]
    # a rollback gives the turn back too
    a = engine.connect()
    a.execute(text("INSERT INTO t VALUES (3, 'a')"))
    a.rollback()
    a.close()
    with engine.begin() as c:
        c.execute(text("INSERT INTO t VALUES (4, 'c')"))
    # and so does a connection given back to the pool with its transaction open
    a = engine.connect()
    a.execute(text("INSERT INTO t VALUES (5, 'a')"))
    a.close()
    with engine.begin() as c:
        c.execute(text("INSERT INTO t VALUES (6, 'c')"))
        assert c.execute(text("SELECT i FROM t ORDER BY i")).scalars().all() == [1, 2, 4, 6]


def _hammer(url: str, who: str, n: int, q, child: bool = False) -> None:
    if child:
        reset_engines()
    engine = get_engine(url)
    t0 = time.monotonic()
    for i in range(n):
        with engine.begin() as c:
            c.execute(text("INSERT INTO t VALUES (:i, :w)"), {"i": i, "w": who})
            c.execute(text("UPDATE t SET i = i WHERE who = :w AND i = :i"), {"i": i, "w": who})
    q.put(time.monotonic() - t0)


def test_processes_and_threads_writing_at_once_all_get_through(tmp_path):
    url = _url(tmp_path)
    _setup(url)
    ctx = multiprocessing.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_hammer, args=(url, f"p{k}", 150, q, True)) for k in range(3)]
    for p in procs:
        p.start()
    threads = [threading.Thread(target=_hammer, args=(url, f"t{k}", 150, q)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    times = [q.get(timeout=10) for _ in range(6)]
    with get_engine(url).connect() as c:
        counts = dict(c.execute(text("SELECT who, COUNT(*) FROM t GROUP BY who")).all())
    assert counts == {f"{k}{i}": 150 for k in "pt" for i in range(3)}
    assert max(times) < 60
