"""``WS /v1/live``: a capture client streams skeleton frames and gets back, frame by frame,
the pose of a generated skeleton (issue 15; protocol in ``docs/live.md``). Then
``GET /v1/live/{id}/motion.bvh`` / ``retarget.bvh`` / ``report.json`` return the take.

The shell only speaks the protocol: parsing and validating messages, the drop policy and
storing the results; the processing is :mod:`armature.live` (causal, one frame at a time).

Drop policy: every frame received is recorded, filtered and kept for the saved BVH, in
order, whatever the load. Poses are computed newest first: while a pose is being computed
or sent, frames that arrive are recorded but only the newest of them is posed next; the
others are never queued behind it. The next pose lists the skipped frame numbers in
``skipped``, so a client knows which frames will get no pose. One exception, at the start:
the frames that arrive while the first rig is built (tens of ms, from the first frame that
shows a body) are posed in order once it is ready, the last ``RECENT_FRAMES`` of them at
most (a first build slowed by many streams starting at once skips none).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
import time
import uuid
from datetime import UTC, datetime
from typing import Annotated

import msgspec
from fastapi import APIRouter, Depends, Path, Query, Request, Response, WebSocket
from starlette.concurrency import run_in_threadpool
from starlette.websockets import WebSocketDisconnect, WebSocketState

from api_schemas.jobs import JobKind, JobStatus
from app.api import jobviews
from app.api.deps import (
    api_key_dep,
    current_owner,
    database_url,
    given_key,
    owner_of_key,
    session_dep,
    storage_dep,
)
from app.childproc import LazyPool
from app.db.session import get_sessionmaker
from app.problems import ProblemError, problem_responses
from armature.limits import MAX_LIVE_MESSAGE_BYTES

log = logging.getLogger("armature.live")

router = APIRouter(prefix="/v1/live", tags=["live"])
http_router = APIRouter(prefix="/v1/live", tags=["live"], dependencies=[Depends(api_key_dep)])

ARTIFACTS = {"motion.bvh": "application/octet-stream",
             "retarget.bvh": "application/octet-stream", "report.json": "application/json"}
SessionId = Annotated[str, Path(max_length=36, description="live session id")]

#: RFC 6455 close codes used.
CLOSE_NORMAL, CLOSE_UNSUPPORTED, CLOSE_POLICY, CLOSE_TOO_BIG, CLOSE_ERROR = \
    1000, 1003, 1008, 1009, 1011
START_TIMEOUT_S = 30.0  # the start message must come within this
IDLE_TIMEOUT_S = 60.0  # and then a frame (or the end) at least this often

_kernel_ready = False
_kernel_guard = threading.Lock()  # one warm-up: the service's start-up or the first stream


class _FrameBucket:
    """A token bucket: ``rate`` frames a second sustained, ``burst`` at once (a replay sent
    as fast as the socket goes). A session beyond it is refused: its frames would take the
    event loop from the other streams."""

    def __init__(self, rate: float, burst: int):
        self.rate, self.burst = float(rate), float(burst)
        self.tokens, self.at = float(burst), None

    def take(self, now: float) -> bool:
        if self.at is not None:
            self.tokens = min(self.burst, self.tokens + (now - self.at) * self.rate)
        self.at = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class Refused(Exception):
    """Close the socket with an error message and a close code."""

    def __init__(self, detail: str, code: int = CLOSE_POLICY):
        super().__init__(detail)
        self.detail, self.code = detail, code


def _warm_kernel() -> None:
    """Load (compile on a cold cache) the compiled live solve and start the rig-builder
    processes, off the event loop. Called at the service's start (``live_warm``) and by
    every stream before its first frame; the streams that come during the start-up's
    warm-up wait for it, not for a second one."""
    global _kernel_ready
    with _kernel_guard:
        if _kernel_ready:
            return
        import sys

        from armature.live.selftest import warm

        warm()
        try:  # the builder processes, warm too (each spawned by a task submitted at once)
            for f in [_builders.get().submit(warm) for _ in range(BUILDERS)]:
                f.result(timeout=300)
        except Exception as e:  # no subprocesses here: builds run in threads (slower)
            log.warning("live: builder process not available (%s)", e)
        # A rig rebuild or a take's final conversion runs in the threadpool for tens of ms
        # of Python; with CPython's default 5 ms GIL switch interval every frame arriving
        # meanwhile waits up to 5 ms for the event loop. 1 ms keeps live poses prompt.
        sys.setswitchinterval(min(sys.getswitchinterval(), 0.001))
        _kernel_ready = True


def warm_in_background() -> threading.Thread:
    """Start :func:`_warm_kernel` in a daemon thread (the service's start-up: ten streams
    opening at once on a fresh server would otherwise all wait for it, a second or more of
    every first pose). A failure is logged; the first stream then tries again."""
    def run():
        try:
            _warm_kernel()
        except Exception:
            log.exception("live: warm-up at start-up failed")

    t = threading.Thread(target=run, name="live-warm", daemon=True)
    t.start()
    return t


#: Rig-builder processes: ten sessions starting together wait for ten first builds of
#: ~20 ms each (their first frames' poses wait with them); two halve the wait on 2 cores.
BUILDERS = 2
#: Scheduling niceness of the builder processes: ten sessions rebuilding together (at the
#: same frame counts) keep both cores busy for a second; at the server's own priority the
#: event loop then waits for the CPU and every stream's poses lag (bench/live.py: round
#: trip p99 up to 19 ms after the first 2 s). Niced, a build takes the CPU the poses leave.
BUILDER_NICE = 10


#: BUILDERS worker processes for rig builds (and the final conversion of a take): a build
#: is tens of ms of Python, and in a thread it would share the GIL with the event loop
#: (sessions started together rebuild together: hundreds of ms of every stream's poses
#: held back). Spawned, niced, with a memory budget (:mod:`app.childproc`). One pool per
#: process, shared by the apps it serves (a test process makes many): stopped at the
#: process's exit, and each child exits by itself once the process is gone.
_builders = LazyPool(BUILDERS, nice=BUILDER_NICE, stop_at_exit=True)


def configure(settings) -> None:
    """Take the builder processes' memory budget (MiB, ``api_memory_limit_mb``) from the
    app's settings (``create_app``): a take's conversion beyond it fails with MemoryError
    there, the session is refused, and the server is untouched."""
    _builders.memory_mb = int(settings.api_memory_limit_mb)


async def _in_builder(name: str, args: tuple, *, fallback: bool = True):
    """``armature.live.take.<name>(*args)`` in the builder process (in a thread if that
    process is not available and ``fallback``): rig builds and a take's final conversion.
    Without ``fallback`` a builder that died doing it (killed for its memory, say) is an
    ArmatureError: the work is not tried again inside the server."""
    from concurrent.futures.process import BrokenProcessPool

    from armature.errors import ArmatureError
    from armature.live import take as core

    fn = getattr(core, name)
    pool = None
    try:
        pool = _builders.get()
        return await asyncio.get_running_loop().run_in_executor(pool, fn, *args)
    except (BrokenProcessPool, OSError, RuntimeError) as e:
        if pool is not None:
            _builders.drop(pool)
        if not fallback and isinstance(e, BrokenProcessPool):
            log.warning("live: the builder process died running %s", name)
            raise ArmatureError("the converter process ended abruptly") from None
        log.warning("live: builder process unavailable; running %s in a thread", name)
        return await run_in_threadpool(fn, *args)


async def _build(args):
    return await _in_builder("build_poser", args)


def _load_skeleton(ws: WebSocket, skeleton_id: str):
    from armature.bvh import parse_bvh

    storage = ws.app.state.storage
    session = get_sessionmaker(database_url(ws))()
    try:
        try:
            job = jobviews.job_or_404(session, JobKind.skeleton, skeleton_id)
        except ProblemError as e:
            raise Refused(e.detail) from None
        if job.status != JobStatus.succeeded:
            raise Refused(f"skeleton job {skeleton_id} is {job.status}; a live stream needs "
                          "it succeeded")
        art = (job.artifacts or {}).get("skeleton.bvh")
        if art is None:
            raise Refused(f"skeleton job {skeleton_id} has no skeleton.bvh")
        with storage.open(art["key"]) as f:
            data = f.read()
    finally:
        session.close()
    return parse_bvh(data, source=f"skeleton {skeleton_id}").skeleton


# msgspec (already the JSON reader of the recordings): a pose message encodes in ~13 us
# instead of the standard library's ~90 us, and a frame decodes several times faster; at
# 10 streams x 30 fps that is the server's per-frame tail
_ENCODER = msgspec.json.Encoder()
_DECODER = msgspec.json.Decoder()


async def _send(ws: WebSocket, msg: dict) -> None:
    await ws.send_text(_ENCODER.encode(msg).decode())


async def _refuse(ws: WebSocket, detail: str, code: int) -> None:
    with contextlib.suppress(Exception):
        if ws.application_state == WebSocketState.CONNECTED:
            await _send(ws, {"type": "error", "detail": detail})
            await ws.close(code=code, reason=detail[:120])


async def _receive(ws: WebSocket, timeout: float) -> dict:
    try:
        msg = await asyncio.wait_for(ws.receive(), timeout)
    except TimeoutError:
        raise Refused(f"no message for {timeout:g} s") from None
    if msg["type"] == "websocket.disconnect":
        raise WebSocketDisconnect(msg.get("code", 1000))
    text = msg.get("text")
    if text is None:
        raise Refused("messages are JSON text; binary messages are not accepted",
                      CLOSE_UNSUPPORTED)
    if len(text) > MAX_LIVE_MESSAGE_BYTES:  # a server other than `armature serve` let it in
        raise Refused(f"a message of {len(text):,} characters is larger than the limit of "
                      f"{MAX_LIVE_MESSAGE_BYTES:,}", CLOSE_TOO_BIG)
    try:
        doc = _DECODER.decode(text)
    except (msgspec.DecodeError, RecursionError):  # nesting past msgspec's limit included
        raise Refused("a message is not valid JSON") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("type"), str):
        raise Refused('a message must be a JSON object with a "type"')
    return doc


@router.websocket("")
async def live(ws: WebSocket, skeleton: str = Query(..., max_length=64),
               format: str = Query(..., max_length=40), filter: str = Query("one-euro"),
               feet: str = Query("none")):
    await ws.accept()
    try:
        await _session(ws, skeleton, format, filter, feet)
    except Refused as e:
        await _refuse(ws, e.detail, e.code)
    except WebSocketDisconnect:
        pass
    except Exception:  # a bug: say so, with a reason, rather than drop the connection
        log.exception("live session failed")
        await _refuse(ws, "internal error", CLOSE_ERROR)


async def _session(ws: WebSocket, skeleton_id: str, fmt: str, filter_name: str, feet: str):
    from armature.errors import ArmatureError
    from armature.kinect import FORMATS
    from armature.live import LiveInputError, LiveTake, layout_for
    from armature.live.take import RECENT_FRAMES

    settings = ws.app.state.settings
    keys = settings.api_keys
    owner = owner_of_key(keys, given_key(ws)) if keys else None
    if fmt not in FORMATS:
        raise Refused(f"format: unknown {fmt!r}; one of {', '.join(FORMATS)}")
    if filter_name not in ("one-euro", "none"):
        raise Refused(f"filter: unknown {filter_name!r} (one-euro or none)")
    if feet not in ("lock", "none"):
        raise Refused(f"feet: unknown {feet!r} (lock or none)")
    start = await _receive(ws, START_TIMEOUT_S)
    if start["type"] != "start":
        raise Refused(f'the first message must be {{"type": "start"}}, got {start["type"]!r}')
    if keys and owner is None:  # browsers cannot set headers on a WebSocket: "key" in start
        owner = owner_of_key(keys, start.get("key") if isinstance(start.get("key"), str) else None)
        if owner is None:
            raise Refused("a valid API key is required (X-API-Key or Authorization: Bearer "
                          'on the handshake, or "key" in the start message)')
    current_owner.set(owner)
    target = await run_in_threadpool(_load_skeleton, ws, skeleton_id)
    units = start.get("units")
    if units is not None and not isinstance(units, str):
        raise Refused("start: units must be m, cm or mm")
    try:
        layout = layout_for(fmt, start.get("joints"), up=str(start.get("up", "+y")),
                            handedness=str(start.get("handedness", "right")))
        take = LiveTake(target, layout, units=units, filter=filter_name, feet=feet)
    except LiveInputError as e:
        raise Refused(str(e)) from None
    await run_in_threadpool(_warm_kernel)

    arrived: dict[int, float] = {}
    wake = asyncio.Event()
    state = {"newest": -1, "posed": -1, "done": False, "skipped": 0, "error": None,
             "building": False}

    rebuilds: list[asyncio.Task] = []

    async def rebuild(inputs):
        try:
            poser, _ = await _build(take.poser_args(inputs))
            if poser is not None:  # else keep the current one
                take.adopt(poser)
        finally:
            state["building"] = False

    async def poser():
        while True:
            await wake.wait()
            wake.clear()
            if not state["building"] and (inputs := take.poser_inputs()) is not None:
                # tens of ms of setup, off the loop so the other streams keep their pace; a
                # rebuild runs beside the poses (the current rig keeps posing meanwhile)
                if take.poser is None:
                    try:
                        take.adopt(*await _build(take.poser_args(inputs)))
                    except ArmatureError as e:
                        state["error"] = str(e)
                        return
                    # the frames that arrived while the first rig was built: posed in order
                    state["catch_up"] = True
                else:
                    state["building"] = True
                    rebuilds.append(asyncio.create_task(rebuild(inputs)))
            newest = state["newest"]
            if state.pop("catch_up", False):
                todo = list(range(max(state["posed"] + 1, newest + 1 - RECENT_FRAMES),
                                  newest + 1))
            else:
                todo = [newest] if newest > state["posed"] else []
            for n in todo:
                if not take.keeps(n):  # newer frames pushed it out while others were sent
                    continue
                skipped = list(range(state["posed"] + 1, n))
                try:  # never a rig build here: that is the builder process's work
                    msg = take.pose_message(n, build=False)
                except ArmatureError as e:
                    state["error"] = str(e)
                    return
                if skipped:
                    msg["skipped"] = skipped
                    state["skipped"] += len(skipped)
                msg["server_ms"] = round((time.perf_counter() - arrived.pop(n)) * 1000.0, 3)
                for k in skipped:
                    arrived.pop(k, None)
                state["posed"] = n
                await _send(ws, msg)
            if state["done"] and state["posed"] >= state["newest"]:
                return

    task = asyncio.create_task(poser())
    bucket = _FrameBucket(settings.live_max_frame_rate, settings.live_max_frame_burst)
    try:
        while True:
            if task.done():
                if state["error"]:
                    raise Refused(state["error"])
                task.result()
            msg = await _receive(ws, IDLE_TIMEOUT_S)
            kind = msg["type"]
            if kind == "frame":
                t_in = time.perf_counter()
                if not bucket.take(t_in):
                    raise Refused(f"frames arrive faster than {bucket.rate:g} a second (after "
                                  f"a burst of {bucket.burst:,.0f})")
                try:
                    n = take.push(msg.get("t"), msg.get("positions"), msg.get("confidence"))
                except LiveInputError as e:
                    raise Refused(f"frame {take.num_frames}: {e}") from None
                arrived[n] = t_in
                state["newest"] = n
                wake.set()
                await asyncio.sleep(0)  # let the poser take it at once when it is idle
            elif kind == "end":
                break
            else:
                raise Refused(f"unknown message type {kind!r} (frame or end)")
        state["done"] = True
        wake.set()
        await task
        if state["error"]:
            raise Refused(state["error"])
    finally:
        if not task.done():
            task.cancel()
        for r in rebuilds:
            if not r.done():
                r.cancel()
    if take.num_frames == 0:
        raise Refused("the take has no frames")
    sid = str(uuid.uuid4())
    # the whole take's conversion grows with it: in a builder process (its own memory
    # budget, its own GIL), the copies it needs made in a thread, never on the loop
    try:
        args = await run_in_threadpool(take.finish_args)
        files = await _in_builder("finish_files", args, fallback=False)
    except ArmatureError as e:
        raise Refused(f"the take could not be converted: {e}") from None
    except MemoryError:
        raise Refused("the take could not be converted: it needs more memory than the "
                      "server's budget allows", CLOSE_ERROR) from None
    summary = await run_in_threadpool(_store_take, ws, files, take.num_frames, sid, owner,
                                      skeleton_id, fmt, filter_name, feet)
    base = f"/v1/live/{sid}"
    await _send(ws, {"type": "end", "session": sid,
                     "links": {name: f"{base}/{name}" for name in ARTIFACTS},
                     "frames": take.num_frames, "posed": take.num_frames - state["skipped"],
                     "skipped": state["skipped"], **summary})
    await ws.close(code=CLOSE_NORMAL)


def _store_take(ws: WebSocket, files: tuple, frames: int, sid: str, owner: str | None,
               skeleton_id: str, fmt: str, filter_name: str, feet: str) -> dict:
    """Store the files of :func:`armature.live.take.finish_files` and the session's meta."""
    from app.jsonutil import to_plain

    storage = ws.app.state.storage
    motion_bvh, report, retarget_bvh, rt_report = files
    blobs = {"motion.bvh": motion_bvh, "retarget.bvh": retarget_bvh,
             "report.json": json.dumps(to_plain({"motion": report, "retarget": rt_report}),
                                       indent=1).encode()}
    arts = {}
    for name, data in blobs.items():
        stored = storage.put_bytes(f"live/{sid}/{name}", data)
        arts[name] = {"key": stored.key, "sha256": stored.sha256, "size": stored.size,
                      "media_type": ARTIFACTS[name]}
    meta = {"id": sid, "owner": owner, "skeleton": skeleton_id, "format": fmt,
            "filter": filter_name, "feet": feet, "frames": frames,
            "created_at": datetime.now(UTC).isoformat(), "artifacts": arts}
    storage.put_bytes(f"live/{sid}/meta.json", json.dumps(meta).encode())
    return {"duration_s": report.get("duration_s"), "fps": report.get("fps")}


def _meta(storage, sid: str) -> dict:
    try:
        uuid.UUID(sid)
        with storage.open(f"live/{sid}/meta.json") as f:
            meta = json.loads(f.read())
    except (ValueError, FileNotFoundError, OSError):
        raise ProblemError(404, f"no live session {sid!r}") from None
    except Exception:  # S3: a missing object
        raise ProblemError(404, f"no live session {sid!r}") from None
    owner = current_owner.get()
    if owner is not None and meta.get("owner") != owner:
        raise ProblemError(404, f"no live session {sid!r}")
    return meta


def _artifact_route(name: str, media: str) -> None:
    def download(session_id: SessionId, storage=Depends(storage_dep)):
        meta = _meta(storage, session_id)
        a = meta["artifacts"][name]
        return jobviews.serve_blob(storage, a["key"], a["sha256"], media,
                                   f"live-{session_id[:8]}-{name}")

    http_router.add_api_route(
        f"/{{session_id}}/{name}", download, methods=["GET"], summary=f"Download {name}",
        name=f"get_live_{name.replace('.', '_')}", response_class=Response,
        responses=jobviews.download_responses(name, media, 404))


for _name, _media in ARTIFACTS.items():
    _artifact_route(_name, _media)


@http_router.get("/frames", summary="A motion job's recording as live frames (for replay)",
                 responses=problem_responses(404, 409, 413, 422))
def replay_frames(request: Request, motion: str = Query(..., max_length=36,
                                                        description="a motion job id"),
                  session=Depends(session_dep), storage=Depends(storage_dep)):
    """The uploaded recording of motion job ``motion`` as the messages a capture client
    would send (``start`` fields and ``frames``, in the format's own units and axes), for
    the viewer's replay through ``WS /v1/live``."""
    from app import compute
    from armature.errors import ArmatureError

    job = jobviews.job_or_404(session, JobKind.motion, motion)
    if job.status != JobStatus.succeeded:
        raise ProblemError(409, f"motion job {motion} is {job.status}", job_status=job.status)
    fmt = (job.result or {}).get("format") or (job.params or {}).get("format")
    if job.input_ext == ".bvh":
        raise ProblemError(422, f"motion job {motion} was a BVH upload, not a recording")
    import tempfile
    from pathlib import Path as FsPath

    settings = request.app.state.settings
    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=settings.tmp_dir) as d:
        path = FsPath(d) / f"input{job.input_ext}"
        storage.fetch(job.input_key, path)
        try:  # reads the whole recording: in a child process (its memory budget)
            doc = compute.run(compute.replay_json, str(path),
                              fmt if fmt and fmt != "auto" else "auto",
                              (job.params or {}).get("body"))
        except ArmatureError as e:
            from app.problems import problem_from_core

            err = problem_from_core(e)
            raise ProblemError(err.status, f"motion job {motion}: {e}", title=err.title,
                               type=err.type) from None
    return Response(doc, media_type="application/json")
