"""The API process's pools of spawned child processes (``app.compute`` for retargets and
rigged GLBs, the live route's rig builders): how they start, and how they end with it.

A child of the API must not outlive it, however the API ends: SIGTERM through uvicorn's
supervisor, SIGKILL, or a crash. Two things see to that:

- every child watches the pid of the process that created it (passed in, not read in the
  child: a child still importing when its parent died would read pid 1 as its parent)
  and exits once it has been handed to another parent (not ``PR_SET_PDEATHSIG``: it fires
  when the *thread* that spawned the child ends, and a request's threadpool thread or a
  test client's event-loop thread ends long before the API process);
- :func:`stop_pool` at the API's shutdown cancels what waits, gives running work a
  moment, then terminates what is left and waits for it, so the service's stop does not
  return with its children still running.
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor

#: How often a child looks at its parent (seconds).
WATCH_INTERVAL_S = 0.5


def _watch_parent(parent: int) -> None:
    def watch():
        while True:
            if os.getppid() != parent:
                os._exit(0)
            time.sleep(WATCH_INTERVAL_S)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _child_start(parent: int, nice: int, memory_mb: int, init, initargs) -> None:
    """Every child's initializer: the parent watch first (before any slow import), then
    its priority, its address-space budget and the pool's own initializer."""
    _watch_parent(parent)
    with contextlib.suppress(OSError, AttributeError):  # not on every platform
        os.nice(nice)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if memory_mb:
        from app.memory import apply_memory_limit, load_native_modules

        load_native_modules()
        apply_memory_limit(memory_mb)
    if init is not None:
        init(*initargs)


def new_pool(processes: int, *, nice: int, memory_mb: int, max_tasks_per_child=None,
             init=None, initargs=()) -> ProcessPoolExecutor:
    """A spawned pool (nothing of the server's threads or sockets inherited) of niced
    children with a memory budget that end with this process."""
    return ProcessPoolExecutor(max_workers=processes, initializer=_child_start,
                               initargs=(os.getpid(), nice, memory_mb, init, initargs),
                               mp_context=multiprocessing.get_context("spawn"),
                               max_tasks_per_child=max_tasks_per_child)


class LazyPool:
    """One pool made on first use (:func:`new_pool`), dropped when it broke so that the next
    use starts a new one, and stopped (:func:`stop_pool`; with ``stop_at_exit`` also at
    the process's exit). ``memory_mb`` may be set (from the app's settings) until the pool
    is made."""

    def __init__(self, processes: int, *, nice: int, max_tasks_per_child=None,
                 stop_at_exit: bool = False):
        self.processes, self.nice, self.max_tasks = processes, nice, max_tasks_per_child
        self.memory_mb = 0
        self._pool: ProcessPoolExecutor | None = None
        self._guard = threading.Lock()
        self._at_exit = stop_at_exit

    def get(self) -> ProcessPoolExecutor:
        with self._guard:
            if self._pool is None:
                self._pool = new_pool(self.processes, nice=self.nice, memory_mb=self.memory_mb,
                                      max_tasks_per_child=self.max_tasks)
                if self._at_exit:
                    atexit.register(self.stop)
                    self._at_exit = False
            return self._pool

    def drop(self, pool: ProcessPoolExecutor) -> None:
        """Forget ``pool`` (it broke) unless another one replaced it already."""
        with self._guard:
            if self._pool is pool:
                self._pool = None

    def stop(self) -> None:
        with self._guard:
            pool, self._pool = self._pool, None
        if pool is not None:
            stop_pool(pool)


def stop_pool(pool: ProcessPoolExecutor, grace_s: float = 2.0) -> None:
    """Cancel the pool's waiting work and end its children: running work has ``grace_s``
    to finish (the requests that wait for it are being closed anyway), then the children
    are terminated, then killed. Returns when none is left."""
    # ProcessPoolExecutor (Python 3.11) has no public way to end its children (3.14 adds
    # terminate_workers); _processes is the pid -> Process map it keeps for itself
    procs = [p for p in (getattr(pool, "_processes", None) or {}).values()]
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(2.0)
        if p.is_alive():
            p.kill()
            p.join(2.0)
