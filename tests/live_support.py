"""Helpers of the live tests: a real uvicorn server on an ephemeral port (in a thread), job
rows for stored skeleton BVHs, a generated standing-and-waving take."""

from __future__ import annotations

import contextlib
import socket
import sys
import threading
import time

import numpy as np

from app import jobs as J
from app.api.deps import key_digest
from app.db.models import Job
from app.db.session import session_scope

KEY1, KEY2 = "live-key-one-0123456789", "live-key-two-0123456789"


class Server:
    """``create_app(settings)`` served by uvicorn on 127.0.0.1:<ephemeral>."""

    def __init__(self, app):
        import uvicorn

        self.app = app
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on",
                                                    ws_per_message_deflate=False))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]},
                                       daemon=True)

    def __enter__(self):
        self.thread.start()
        for _ in range(200):
            if self.server.started:
                break
            time.sleep(0.05)
        return self

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(10)
        with contextlib.suppress(OSError):
            self.sock.close()

    @property
    def http(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def ws(self) -> str:
        return f"ws://127.0.0.1:{self.port}"


def add_skeleton_job(app, settings, job_id: str, bvh_text: str, owner_key: str | None) -> None:
    """A succeeded skeleton job whose skeleton.bvh is ``bvh_text``."""
    stored = app.state.storage.put_bytes(f"jobs/{job_id}/skeleton.bvh", bvh_text.encode())
    owner = key_digest(owner_key)[:32] if owner_key else None
    with session_scope(settings.resolved_database_url) as s:
        s.add(Job(id=job_id, kind="skeleton", status="succeeded", progress=1.0,
                  created_at=J.utcnow(), attempts=1, input_filename="mesh.ply",
                  input_ext=".ply", input_size=1, input_sha256="0" * 64,
                  input_key="uploads/none", params={}, owner=owner,
                  artifacts={"skeleton.bvh": {"key": stored.key, "sha256": stored.sha256,
                                              "media_type": "application/octet-stream",
                                              "size": stored.size}}))


def generated_target_bvh() -> str:
    """A 17-joint canonical skeleton (cm) made from a generated standing body."""
    from armature.bvh import format_bvh
    from armature.bvh.model import Motion, Skeleton
    from armature.kinect.joints import CANONICAL
    from armature.live import layout_for
    from armature.live.poser import JOINT_CHANNELS, ROOT_CHANNELS
    from armature.live.selftest import standing_frame

    lay = layout_for("kinect-v2-csv")
    pos = standing_frame(lay.names, lay.parents) * 100.0
    parent_of = {"Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
                 "LeftShoulder": "Chest", "RightShoulder": "Chest", "LeftHip": "Hips",
                 "RightHip": "Hips"}
    for s in ("Left", "Right"):
        parent_of.update({f"{s}Elbow": f"{s}Shoulder", f"{s}Wrist": f"{s}Elbow",
                          f"{s}Knee": f"{s}Hip", f"{s}Ankle": f"{s}Knee"})
    names = list(CANONICAL)
    parents = np.array([names.index(parent_of[n]) if n in parent_of else -1 for n in names])
    at = np.array([pos[lay.names.index(n)] for n in names])
    off = at - np.where((parents >= 0)[:, None], at[np.maximum(parents, 0)], 0.0)
    ends = {names.index(n): np.array(v) for n, v in
            (("Head", [0, 15, 0]), ("LeftWrist", [10, 0, 0]), ("RightWrist", [-10, 0, 0]),
             ("LeftAnkle", [0, -5, 12]), ("RightAnkle", [0, -5, 12]))}
    skel = Skeleton(names, parents, off, [ROOT_CHANNELS] + [JOINT_CHANNELS] * 16, ends)
    q = np.zeros((1, 17, 4))
    q[..., 3] = 1.0
    return format_bvh(Motion(skel, 1 / 30, q, np.broadcast_to(off, (1, 17, 3)).copy()))


def generated_take(fmt: str = "kinect-v2-csv", frames: int = 90, fps: float = 30.0,
                   seed: int = 0, drift: float = 0.3, noise: float = 0.003
                   ) -> tuple[dict, list[dict]]:
    """(start message, frame messages): a generated body standing, waving its right arm and
    bending its left knee, drifting sideways at ``drift`` m/s, with sensor noise (``noise``
    metres), in the format's own units and axes."""
    from armature.live import layout_for
    from armature.live.layouts import UNIT_SCALE
    from armature.live.selftest import standing_frame

    lay = layout_for(fmt)
    rng = np.random.default_rng(seed)
    base = standing_frame(lay.names, lay.parents)
    idx = {n: i for i, n in enumerate(lay.names)}
    out = []
    for f in range(frames):
        t = f / fps
        pos = base.copy()
        a = 0.9 * np.sin(2 * np.pi * 0.7 * t)  # right forearm swings up and down
        e, w = idx["RightElbow"], idx["RightWrist"]
        arm = pos[w] - pos[e]
        rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        for j in range(len(pos)):  # everything below the elbow turns with the forearm
            k = j
            while k >= 0 and k != e:
                k = int(lay.parents[k])
            if k == e and j != e:
                pos[j] = pos[e] + rot @ (pos[j] - pos[e])
        del arm
        b = 0.4 * (1 - np.cos(2 * np.pi * 0.5 * t))  # left knee bends forward
        kn = idx["LeftKnee"]
        rotk = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
        for n in ("LeftAnkle", "LeftFoot"):
            if n in idx:
                pos[idx[n]] = pos[kn] + rotk @ (pos[idx[n]] - pos[kn])
        pos = pos + rng.normal(0, noise, pos.shape) + [drift * t, 0.0, 2.0]
        sensor = pos @ lay.rotation / UNIT_SCALE[lay.units]
        out.append({"type": "frame", "t": round(t, 6), "positions": np.round(sensor, 6).tolist(),
                    "confidence": [2] * len(pos)})
    start = {"type": "start", "joints": list(lay.sensor_names), "units": lay.units}
    return start, out


_PROBE = """
import sys, time, threading, httpx
url, period = sys.argv[1], float(sys.argv[2])
stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
times = []
with httpx.Client(timeout=60) as c:
    c.get(url)
    print("ready", flush=True)
    while not stop.is_set():
        t0 = time.perf_counter()
        r = c.get(url)
        times.append(time.perf_counter() - t0 if r.status_code == 200 else 1e9)
        stop.wait(period)
print(" ".join(f"{t:.6f}" for t in times), flush=True)
"""


class HealthProbe:
    """``GET /healthz`` every ``period`` s from another process while a hostile request
    runs (``with HealthProbe(url) as probe: ...``; its own interpreter, so the test's
    threads do not delay it); ``probe.times`` the answers' times (s), ``probe.worst`` the
    slowest. One connection kept alive, so only the server's own delay shows."""

    def __init__(self, base: str, period: float = 0.02):
        self.argv = [sys.executable, "-c", _PROBE, base + "/healthz", str(period)]
        self.times: list[float] = []

    def __enter__(self):
        import subprocess

        self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True)
        assert self.proc.stdout.readline().strip() == "ready"
        return self

    def __exit__(self, *exc):
        out, _ = self.proc.communicate("", timeout=120)
        self.times = [float(x) for x in out.split()]

    @property
    def worst(self) -> float:
        return max(self.times, default=0.0)

    @property
    def n(self) -> int:
        return len(self.times)


class ServeProcess:
    """``armature serve --no-worker`` in its own process on an ephemeral port (the API as
    deployed: its own interpreter and GIL, its memory budget, uvicorn's ws_max_size), on
    ``settings.data_dir``; ``peak_mb()`` / ``reset_peak()`` read and reset its peak
    resident size (Linux ``/proc/PID/status`` VmHWM)."""

    def __init__(self, settings, env: dict | None = None, cwd: str | None = None):
        import os
        import sys

        self.settings, self.cwd = settings, cwd
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        self.port = s.getsockname()[1]
        s.close()
        self.env = {**os.environ, "ARMATURE_DATA_DIR": str(settings.data_dir),
                    "ARMATURE_LIVE_WARM": "1", **(env or {})}
        self.argv = [sys.executable, "-c", "import sys; from armature.cli import main; "
                     "sys.exit(main(sys.argv[1:]))", "serve", "--no-worker", "--port",
                     str(self.port), "--log-level", "warning"]

    def __enter__(self):
        import subprocess

        import httpx

        self.proc = subprocess.Popen(self.argv, env=self.env, stdin=subprocess.DEVNULL,
                                     cwd=self.cwd)
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(self.http + "/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert self.proc.poll() is None, "armature serve exited"
            assert time.monotonic() < deadline, "armature serve did not start"
            time.sleep(0.2)
        return self

    def __exit__(self, *exc):
        self.proc.terminate()
        try:
            self.proc.wait(30)
        except Exception:
            self.proc.kill()
            self.proc.wait()

    @property
    def http(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def ws(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def reset_peak(self) -> float:
        with open(f"/proc/{self.proc.pid}/clear_refs", "w") as f:
            f.write("5")
        return self._status("VmRSS")

    def peak_mb(self) -> float:
        return self._status("VmHWM")

    def _status(self, field: str) -> float:
        with open(f"/proc/{self.proc.pid}/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0
        return 0.0
