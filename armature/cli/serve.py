"""``armature serve`` (API + one worker on the embedded defaults) and ``armature worker``.

The CLI only wires processes together; the service lives in ``app/`` and ``workers/``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys


def register(sub) -> None:
    p = sub.add_parser("serve", help="run the HTTP API and one worker (embedded defaults)",
                       description="Start uvicorn and one prefork worker process; Ctrl-C or "
                                   "SIGTERM stops both. Settings come from ARMATURE_* variables.")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--concurrency", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--workers", type=int, default=None,
                   help="HTTP API processes (default ARMATURE_API_WORKERS, else one per CPU core, "
                        "at most 8; see the README on sizing)")
    p.add_argument("--no-worker", action="store_true", help="run the API only")
    p.add_argument("--keep-alive", type=float, default=75.0,
                   help="seconds an idle HTTP connection stays open (default 75: longer than "
                        "common client and proxy pools, so they close first)")
    p.add_argument("--log-level", default="info")
    p.set_defaults(func=run_serve)

    w = sub.add_parser("worker", help="run job workers for a shared broker",
                       description="A Celery prefork worker for the mesh and/or motion queues.")
    w.add_argument("--queues", default="mesh,motion", help="comma-separated: mesh,motion")
    w.add_argument("--concurrency", type=int, default=1)
    w.add_argument("--log-level", default="info")
    w.add_argument("--hostname", default=None, help="Celery node name")
    w.add_argument("--nice", type=int, default=None,
                   help="CPU priority 0-19 of the worker processes (default ARMATURE_WORKER_NICE, "
                        "10: jobs yield the cores to the API's requests)")
    w.set_defaults(func=run_worker)


def _stop(proc: subprocess.Popen, timeout: float = 20.0) -> None:
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)  # Celery warm shutdown: finish or requeue the job
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        pass
    # the worker leads its own session: whatever of it is left (a prefork child the master
    # did not wait for, or the master itself after the timeout) goes with the group
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def run_serve(args) -> int:
    import uvicorn

    from app.db.session import init_db
    from app.settings import get_settings
    from armature.limits import MAX_LIVE_MESSAGE_BYTES

    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    init_db(settings.resolved_database_url)
    workers = args.workers if args.workers is not None else settings.resolved_api_workers
    if workers < 1:
        from armature.errors import ArmatureError

        raise ArmatureError(f"--workers must be at least 1, got {workers}")
    worker = None
    if not args.no_worker:
        cmd = [sys.executable, "-c", "import sys; from armature.cli import main; "
               "sys.exit(main(sys.argv[1:]))", "worker", "--concurrency",
               str(args.concurrency), "--log-level", args.log_level]
        # own session: Ctrl-C reaches us only, and we stop the worker in order
        worker = subprocess.Popen(cmd, start_new_session=True)
    # the API process's memory budget (after the worker started: it sets its own)
    from app.memory import apply_memory_limit

    # (its heavy work runs in child processes with their own budget; the API's own
    # imports are lazy, and the headroom leaves them room)
    apply_memory_limit(settings.api_memory_limit_mb, headroom_mb=1536)
    url = settings.public_url or f"http://{args.host}:{args.port}"
    config = uvicorn.Config("app.main:create_app", factory=True, host=args.host, port=args.port,
                            log_level=args.log_level, proxy_headers=True,
                            timeout_keep_alive=args.keep_alive, workers=workers,
                            # live streams (WS /v1/live) send small JSON messages 30 times a
                            # second: deflate would cost more CPU than the bytes it saves
                            ws_per_message_deflate=False,
                            # a bigger live message is refused before it is buffered (1009)
                            ws_max_size=MAX_LIVE_MESSAGE_BYTES)
    print(f"Armature API on {url}  ({workers} process{'es' if workers > 1 else ''}; docs "
          f"{url}/docs; data in {settings.data_dir.resolve()})", flush=True)
    try:
        if workers > 1:
            _serve_processes(config)
        else:
            server = uvicorn.Server(config)

            def _term(signum, frame):
                server.should_exit = True

            signal.signal(signal.SIGTERM, _term)
            server.run()
    finally:
        if worker is not None:
            _stop(worker)
    return 0


def _serve_processes(config) -> None:
    """uvicorn's supervisor: ``config.workers`` API processes accepting on one listening
    socket (the kernel spreads the connections), each its own Python (a request's CPU
    work is bound by one interpreter's lock: one process uses one core). SIGTERM / SIGINT
    stop them all; a process that dies is replaced."""
    from uvicorn.supervisors import Multiprocess

    sock = config.bind_socket()
    try:
        Multiprocess(config, sockets=[sock]).run()
    finally:
        sock.close()


def run_worker(args) -> int:
    import workers  # noqa: F401  (pins BLAS threads before numpy loads)
    from workers.celery_app import QUEUES
    from workers.sweep import Sweeper

    queues = [q.strip() for q in args.queues.split(",") if q.strip()]
    bad = [q for q in queues if q not in QUEUES]
    if bad or not queues:
        from armature.errors import ArmatureError

        raise ArmatureError(f"--queues: unknown queue {', '.join(bad) or '(none)'}; "
                            f"choose from {', '.join(QUEUES)}")
    from celery import signals

    from workers import tasks

    nice = args.nice if args.nice is not None else tasks.celery_app.armature_settings.worker_nice
    if not 0 <= nice <= 19:
        from armature.errors import ArmatureError

        raise ArmatureError(f"--nice must be between 0 and 19, got {nice}")
    if hasattr(os, "nice") and os.nice(0) < nice:
        # the main process and the pool children it forks (they inherit it): jobs are
        # batch work, an API request is someone waiting
        os.nice(nice - os.nice(0))

    tasks.prepare()
    sweeper = Sweeper(tasks.celery_app)

    @signals.worker_ready.connect(weak=False)
    def _ready(**_):
        sweeper.start()

    argv = ["worker", "--pool", "prefork", "--concurrency", str(args.concurrency),
            "--queues", ",".join(queues), "--loglevel", args.log_level.upper(),
            "--without-gossip", "--without-mingle", "-O", "fair"]
    if args.hostname:
        argv += ["--hostname", args.hostname]
    tasks.celery_app.worker_main(argv)
    sweeper.stop.set()
    return 0
