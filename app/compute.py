"""The API's own heavy work in child processes: a retargeting or a rigged GLB computed on
a request (``GET /v1/retarget``, ``…/rigged.glb``) grows with the motion and the mesh
(the retarget route submits its own function through :func:`run_async`).

In a thread of the API process it would share the event loop's GIL (every other request
waits while its Python runs) and the API's memory (a hostile request near the limits
could take the server down). Here it runs in a spawned process of lower priority with an
address-space budget (``api_memory_limit_mb``, like a worker's): MemoryError there is a
503 problem, the server is untouched. Inputs and outputs are files in the request's
scratch directory; the route does the storage and database work.

Each function below is what the route used to call in its thread, taking and returning
plain data (picklable).
"""

from __future__ import annotations

import contextlib
import logging
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from app.childproc import LazyPool
from app.problems import ProblemError

log = logging.getLogger("armature.compute")

#: Child processes (two computations at once on a 2-core machine; more wait for one).
PROCESSES = 2
#: A child is replaced after this many computations (a safety net: what numpy and the
#: mesh libraries keep cached does not pile up). Measured: 500 retargets in one process
#: stay at 199 MB resident, 48 rigged GLBs of four characters at 280-300 MB, no growth.
#: It was 20: under bench/load.py (13 first-time retargets a second) a replacement every
#: ~1.5 s, each a spawned Python importing numpy and scipy again (~1 s of CPU), about
#: half the API side's CPU (2.0 -> 3.8 ms a request); the load's p99 1.96 -> 0.85 s.
TASKS_PER_CHILD = 500
#: Scheduling niceness of the children (the API's own requests come first).
NICE = 10

_pool = LazyPool(PROCESSES, nice=NICE, max_tasks_per_child=TASKS_PER_CHILD)


def configure(settings) -> None:
    """The children's memory budget (MiB) from the app's settings (``create_app``)."""
    _pool.memory_mb = int(settings.api_memory_limit_mb)


@contextlib.contextmanager
def _as_problems(pool: ProcessPoolExecutor, fn):
    """A child's MemoryError and a child that died become 503 problems (the broken pool
    is dropped, the next call starts a new one); its ArmatureError passes as is."""
    try:
        yield
    except MemoryError:
        raise ProblemError(503, "the computation needed more memory than the server's "
                                "budget allows (ARMATURE_API_MEMORY_LIMIT_MB)",
                           title="Out of memory") from None
    except BrokenProcessPool:
        _pool.drop(pool)
        log.warning("compute: a child process died running %s", getattr(fn, "__name__", fn))
        raise ProblemError(503, "the computation's process ended abruptly (out of memory?)",
                           title="Computation failed") from None


def run(fn, *args):
    """``fn(*args)`` in a child process; blocks the calling (threadpool) thread. The
    child's ArmatureError is raised as is; MemoryError and a child that died are 503
    problems."""
    pool = _pool.get()
    with _as_problems(pool, fn):
        return pool.submit(fn, *args).result()


async def run_async(fn, *args):
    """As :func:`run`, awaited on the event loop instead of blocking a thread."""
    import asyncio

    pool = _pool.get()
    with _as_problems(pool, fn):
        return await asyncio.wrap_future(pool.submit(fn, *args))


def shutdown() -> None:
    """End the children (the API's shutdown): see :func:`app.childproc.stop_pool`."""
    _pool.stop()


# -- the computations ------------------------------------------------------------------

def rig_to_file(mesh: str, skeleton: str, motion: str | None, out: str, part: str | None,
                in_place: bool, feet: str, opts: dict) -> None:
    """``armature rig`` with the service's options: writes the GLB ``out``."""
    from armature.rig import rig_file
    from armature.rig.pipeline import safe_name

    rig = rig_file(mesh, skeleton=skeleton, motion=motion, part=part, in_place=in_place,
                   feet=feet, mapping=opts.get("map"), fps=opts.get("fps"),
                   height=opts.get("height"), up=opts.get("up") or "auto",
                   forward=opts.get("forward") or "auto", name=opts.get("name"),
                   clip=safe_name(opts["clip"], "motion") if opts.get("clip") else None)
    rig.write_glb(out)


def replay_json(recording: str, fmt: str, body: int | None) -> bytes:
    """A recording as the live messages that replay it (``armature.live.replay``), encoded
    as JSON here: the document can be hundreds of MB of Python objects."""
    import msgspec

    from armature.live.replay import replay_messages

    return msgspec.json.encode(replay_messages(recording, format=fmt, body=body))


def surface_glb_to_file(mesh: str, out: str, part: str | None, name: str) -> None:
    """The uploaded mesh as a plain GLB in its own coordinates (the viewer's marker mode),
    with the surface's own reading of the frame in ``extras.armature.frame`` (up, forward,
    left unit vectors in mesh coordinates) for a job that has none (a failed one), and the
    mesh's height along that up."""
    from pathlib import Path

    import numpy as np

    from armature.mesh.io import load_mesh
    from armature.rig.gltf import build_surface_glb
    from armature.skeleton.frame import surface_frame
    from armature.skeleton.placement import sample_surface

    m = load_mesh(mesh, part=part)
    V, F = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
    fr = surface_frame(sample_surface(V, F, 20000, seed=1), vertices=V, faces=F)
    heights = V @ fr.up
    extras = {"frame": {"up": [float(x) for x in fr.up], "forward": [float(x) for x in fr.forward],
                        "left": [float(x) for x in fr.left], "up_axis": fr.up_axis,
                        "forward_axis": fr.forward_axis, "source": "surface cues",
                        "up_confidence": round(float(fr.up_confidence), 3),
                        "forward_confidence": round(float(fr.forward_confidence), 3)},
              "height": float(heights.max() - heights.min()),
              "vertices": int(len(V)), "faces": int(len(F))}
    tmp = Path(out).with_suffix(".part")
    tmp.write_bytes(build_surface_glb(V, F, name=name, extras=extras))
    tmp.replace(out)
