"""A recording file as the messages a capture client streams (``docs/live.md``): the
reader's Armature-space positions turned back into the format's own units and axes, the
confidence in the format's own numbers. Used by the viewer to replay an uploaded take
through ``WS /v1/live`` at its own rate, and by tests and ``bench/live.py``."""

from __future__ import annotations

import os

import numpy as np

from armature.kinect import read_recording
from armature.limits import MAX_LIVE_JOINT_FRAMES, check_count
from armature.motion.prepare import choose_body

from .layouts import UNIT_SCALE, layout_for

_CONF = {"kinect": (0, 1, 2), "azure": (0, 1, 2), "msr": (0, 0, 1), "generic": (0, 0.25, 1.0)}


def replay_messages(path: str | os.PathLike, format: str = "auto", body: int | None = None
                    ) -> dict:
    """``{"format", "start": {...}, "frames": [{"type": "frame", "t", "positions",
    "confidence"}, …]}`` for the body tracked longest (or ``body``)."""
    rec = read_recording(path, format=format)
    body_id, _ = choose_body(rec, body, str(path))
    rec = rec.select_body(body_id)
    # the messages are Python objects (~200 bytes a joint position): bounded as a live
    # take is, which is what they are replayed into
    check_count("frames × joints", rec.num_rows * rec.num_joints, MAX_LIVE_JOINT_FRAMES,
                str(path), "too long to replay as a live stream")
    fmt = rec.format
    generic = fmt in ("generic-json", "generic-csv")
    if generic:
        joints = [{"name": n, "parent": rec.joint_names[p] if p >= 0 else None}
                  for n, p in zip(rec.joint_names, rec.parents.tolist(), strict=True)]
        layout = layout_for(fmt, joints)
        start = {"type": "start", "joints": joints, "units": "m"}
    else:
        layout = layout_for(fmt)
        start = {"type": "start", "joints": list(layout.sensor_names), "units": layout.units}
    scale = 1.0 / UNIT_SCALE[layout.units]
    pos = rec.positions @ layout.rotation * scale  # p_sensor = Rᵀ p, as rows
    levels = np.array(_CONF[layout.confidence], dtype=float)[rec.confidence]
    t = rec.timestamps - (rec.timestamps[0] if rec.num_rows else 0.0)
    frames = []
    for f in range(rec.num_rows):
        ok = np.isfinite(pos[f]).all(axis=1)
        rows = np.round(pos[f], 6).tolist()
        frames.append({"type": "frame", "t": round(float(t[f]), 6),
                       "positions": [r if k else None for r, k in zip(rows, ok, strict=True)],
                       "confidence": levels[f].tolist()})
    return {"format": fmt, "fps": rec.nominal_fps, "start": start, "frames": frames}
