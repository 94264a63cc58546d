"""The API process's pools of spawned child processes (``app.compute`` for retargets and
rigged GLBs, the live route's rig builders): how they start, and how they end with it.

A child of the API must not outlive it, however the API ends: SIGTERM through uvicorn's
supervisor, SIGKILL, or a crash. Two things see to that:

- every child watches the pid of the process that created it (passed in, not read in the
  child: a child still importing when its parent died would read pid 1 as its parent)
  and exits once it has been handed to another parent;
- :func:`stop_pool` at the API's shutdown cancels what waits, gives running work a
  moment, then terminates what is left and waits for it, so the service's stop does not
  return with its children still running.
"""

from __future__ import annotations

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
