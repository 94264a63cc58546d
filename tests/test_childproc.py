"""The API's child processes end with it: stopped at its shutdown, and on their own when
the API process is killed (no orphans left running after the service stops)."""

import os
import subprocess
import sys
import time

from app.childproc import new_pool, stop_pool
from tests.test_service_support import ROOT, still_running


def test_stop_pool_ends_busy_children_promptly():
    pool = new_pool(2, nice=0, memory_mb=0)
    pids = {pool.submit(os.getpid).result() for _ in range(4)}
    for _ in range(3):
        pool.submit(time.sleep, 120)
    time.sleep(0.3)
    t = time.monotonic()
    stop_pool(pool, grace_s=0.5)
    assert time.monotonic() - t < 8
    assert not still_running(pids, 2)


def test_children_exit_when_their_parent_is_killed():
    """The parent dies without any shutdown (os._exit, as after SIGKILL): its children
    notice they were handed to another parent and exit."""
    code = ("import os, time\n"
            "from app.childproc import new_pool\n"
            "p = new_pool(2, nice=0, memory_mb=0)\n"
            "fs = [p.submit(time.sleep, 0.5) for _ in range(2)]\n"
            "[f.result() for f in fs]\n"
            "print(' '.join(str(q) for q in p._processes), flush=True)\n"
            "p.submit(time.sleep, 120)\n"
            "time.sleep(0.3)\n"
            "os._exit(0)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    pids = [int(x) for x in r.stdout.split()]
    assert len(pids) == 2
    assert not still_running(pids, 10), "children left running after their parent died"
