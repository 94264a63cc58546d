"""Writing a :class:`Recording` in any of the supported formats.

For exporting (the generic formats are the documented interchange of Armature) and for
round-trip tests: a recording written here and read back gives the same positions (to
the format's printed precision). Joints a format does not have are left out; joints it
has but the recording lacks are written as not tracked (zeros).
"""

from __future__ import annotations

import json
import os

import numpy as np

from armature.errors import ArmatureError
from armature.fileio import atomic_output

from .joints import (
    AZURE_BONES,
    AZURE_KINECT,
    KINECT_V1,
    KINECT_V2,
    MSR_ACTION3D,
    armature_name,
)
from .readers import UNIT_SCALE, _up_rotation
from .recording import INFERRED, MISSING, TRACKED, Recording


def _layout(rec: Recording, source_names: list[str], rename: dict[str, str] | None = None):
    """(positions (F, K, 3), confidence (F, K)) of the recording in a format's joint order."""
    idx = {n: i for i, n in enumerate(rec.joint_names)}
    F, K = rec.num_rows, len(source_names)
    pos = np.zeros((F, K, 3))
    conf = np.zeros((F, K), dtype=np.uint8)
    for k, n in enumerate(source_names):
        a = (rename or {}).get(n, armature_name(n))
        if a in idx:
            pos[:, k] = np.nan_to_num(rec.positions[:, idx[a]])
            conf[:, k] = rec.confidence[:, idx[a]]
    pos[conf == MISSING] = 0.0
    return pos, conf


def _rows(values: np.ndarray, fmt: str, sep: str) -> str:
    return "".join(sep.join(fmt % v for v in row) + "\n" for row in values.tolist())


def format_kinect_v2_csv(rec: Recording) -> str:
    pos, conf = _layout(rec, KINECT_V2)
    ticks = np.rint(rec.timestamps * 1e7).astype(np.int64)
    data = np.concatenate([pos, conf[..., None].astype(float)], axis=2).reshape(len(pos), -1)
    lines = []
    for t, row in zip(ticks.tolist(), data.tolist(), strict=True):
        vals = [f"{v:.6f}" if i % 4 != 3 else str(int(v)) for i, v in enumerate(row)]
        lines.append(f"{t}," + ",".join(vals) + ",\n")
    return "".join(lines)


def format_kinect_v1_text(rec: Recording) -> str:
    pos, _ = _layout(rec, KINECT_V1)
    fn = np.rint(rec.timestamps * 30.0).astype(np.int64) + 1
    return "".join(f"{f}  " + "  ".join(f"{v:.6f}" for v in row) + "\n"
                   for f, row in zip(fn.tolist(), pos.reshape(len(pos), -1).tolist(), strict=True))


def format_msr_action3d(rec: Recording) -> str:
    """20 lines per frame; the ``A`` joint of a pair is the left one (readers re-derive it)."""
    rename = {n: ("Left" if n.endswith("A") else "Right") + n[:-1]
              for n in MSR_ACTION3D if n[-1] in "AB"}
    pos, conf = _layout(rec, MSR_ACTION3D, rename)
    c = np.where(conf == TRACKED, 1.0, 0.0)
    data = np.concatenate([pos, c[..., None]], axis=2).reshape(-1, 4)
    return _rows(data, "%.6f", " ")


def format_msrc12(rec: Recording) -> str:
    """MSRC-12: microsecond timestamp, then x y z 1 per Kinect v1 joint, single spaces;
    a frame without a body is a row of zeros (as before tracking starts in the dataset)."""
    pos, conf = _layout(rec, KINECT_V1)
    us = np.rint(rec.timestamps * 1e6).astype(np.int64)
    w = np.where(np.any(conf != MISSING, axis=1, keepdims=True), 1.0, 0.0)
    data = np.concatenate([pos, np.broadcast_to(w[..., None], pos.shape[:2] + (1,))], axis=2)
    return "".join(f"{t} " + " ".join(f"{v:.6f}" for v in row) + "\n"
                   for t, row in zip(us.tolist(), data.reshape(len(pos), -1).tolist(), strict=True))


def format_keraal(rec: Recording) -> str:
    """KERAAL: x y z qx qy qz qw per Kinect v2 joint (identity quaternions: the reader does
    not use them), a space after the last value and CRLF, as in the dataset."""
    pos, _ = _layout(rec, KINECT_V2)
    q = np.zeros(pos.shape[:2] + (4,))
    q[..., 3] = 1.0
    data = np.concatenate([pos, q], axis=2).reshape(len(pos), -1)
    return "".join(" ".join(f"{v:.6f}" for v in row) + " \r\n" for row in data.tolist())


def format_azure_json(rec: Recording) -> str:
    pos, conf = _layout(rec, AZURE_KINECT)
    pos = pos @ _up_rotation("-y").T * 1000.0  # Y up, m -> Y down, mm (a half turn)
    level = np.where(conf == TRACKED, 2, np.where(conf == INFERRED, 1, 0))
    frames: dict[int, dict] = {}
    for r in range(rec.num_rows):
        f = int(rec.frame_index[r])
        fr = frames.setdefault(f, {"frame_id": f, "timestamp_usec": int(round(
            rec.timestamps[r] * 1e6)), "num_bodies": 0, "bodies": []})
        if rec.body_ids[r] < 0:
            continue
        fr["bodies"].append({"body_id": int(rec.body_ids[r]),
                             "joint_positions": np.round(pos[r], 3).tolist(),
                             "joint_confidence": level[r].tolist()})
        fr["num_bodies"] = len(fr["bodies"])
    doc = {"k4abt_sdk_version": "armature export", "source_file": rec.source,
           "joint_names": AZURE_KINECT, "bone_list": [list(b) for b in AZURE_BONES],
           "frames": [frames[k] for k in sorted(frames)]}
    return json.dumps(doc)


def format_ntu_skeleton(rec: Recording) -> str:
    pos, conf = _layout(rec, KINECT_V2)
    frames = np.unique(rec.frame_index)
    out = [f"{len(frames)}\n"]
    for f in frames.tolist():
        rows = [r for r in np.flatnonzero(rec.frame_index == f).tolist() if rec.body_ids[r] >= 0]
        out.append(f"{len(rows)}\n")
        for r in rows:
            out.append(f"{int(rec.body_ids[r])} 0 0 0 0 0 0 0 0 2\n25\n")
            for k in range(25):
                x, y, z = pos[r, k]
                out.append(f"{x:.6f} {y:.6f} {z:.6f} 0 0 0 0 0 0 0 0 {int(conf[r, k])}\n")
    return "".join(out)


def _to_file_frame(pos: np.ndarray, units: str, up: str) -> np.ndarray:
    return pos @ _up_rotation(up) / UNIT_SCALE[units]  # inverse of the reader's transform


def format_generic_csv(rec: Recording, units: str = "m", up: str = "+y") -> str:
    pos = _to_file_frame(rec.positions, units, up)
    conf = {TRACKED: "1", INFERRED: "0.25", MISSING: "0"}
    lines = [f"# units: {units}\n", f"# up: {up}\n"]
    if rec.nominal_fps:
        lines.append(f"# fps: {rec.nominal_fps:g}\n")
    lines.append("frame,time,body,joint,parent,x,y,z,confidence\n")
    names = rec.joint_names
    for r in range(rec.num_rows):
        if rec.body_ids[r] < 0:
            continue
        for j, n in enumerate(names):
            par = names[rec.parents[j]] if rec.parents[j] >= 0 else ""
            x, y, z = ("", "", "") if rec.confidence[r, j] == MISSING else \
                (f"{v:.6f}" for v in pos[r, j])
            lines.append(f"{rec.frame_index[r]},{rec.timestamps[r]:.6f},{rec.body_ids[r]},{n},"
                         f"{par},{x},{y},{z},{conf[int(rec.confidence[r, j])]}\n")
    return "".join(lines)


def format_generic_json(rec: Recording, units: str = "m", up: str = "+y") -> str:
    pos = _to_file_frame(rec.positions, units, up)
    conf = {TRACKED: 1.0, INFERRED: 0.25, MISSING: 0.0}
    names = rec.joint_names
    frames: dict[int, dict] = {}
    for r in range(rec.num_rows):
        fr = frames.setdefault(int(rec.frame_index[r]), {
            "time": round(float(rec.timestamps[r]), 6), "bodies": []})
        if rec.body_ids[r] < 0:
            continue
        fr["bodies"].append({
            "id": int(rec.body_ids[r]),
            "positions": [None if rec.confidence[r, j] == MISSING else
                          np.round(pos[r, j], 6).tolist() for j in range(len(names))],
            "confidence": [conf[int(c)] for c in rec.confidence[r]]})
    doc = {"format": "armature-skeleton", "version": 1, "fps": rec.nominal_fps, "units": units,
           "up": up, "joints": [{"name": n, "parent": names[p] if p >= 0 else None}
                                for n, p in zip(names, rec.parents.tolist(), strict=True)],
           "frames": [frames[k] for k in sorted(frames)]}
    return json.dumps(doc)


WRITERS = {
    "kinect-v2-csv": format_kinect_v2_csv, "kinect-v1-text": format_kinect_v1_text,
    "msr-action3d": format_msr_action3d, "msrc-12": format_msrc12, "keraal": format_keraal,
    "azure-json": format_azure_json,
    "ntu-skeleton": format_ntu_skeleton, "generic-csv": format_generic_csv,
    "generic-json": format_generic_json,
}


def format_recording(rec: Recording, format: str, **kw) -> str:
    """The text of ``rec`` in ``format`` (one of :data:`armature.kinect.FORMATS`)."""
    if format not in WRITERS:
        raise ArmatureError(f"cannot write format {format!r}; one of {', '.join(WRITERS)}")
    return WRITERS[format](rec, **kw)


def write_recording(rec: Recording, path: str | os.PathLike, format: str, **kw) -> None:
    """Write ``rec`` to ``path`` in ``format``, atomically."""
    text = format_recording(rec, format, **kw)
    with atomic_output(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)
