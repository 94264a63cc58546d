"""Peak memory of the work the input limits guard (issue 25), per unit of the limit.

Each operation runs on generated input of a known size; its peak resident size above the
process's size before it (Linux: ``VmHWM`` reset through ``/proc/self/clear_refs``) is
divided by the count the limit bounds (frames × joints, rows × joints, triangles, …), and
the figure at the limit is printed beside it. ``armature/limits.py`` sets its values from
these numbers against a budget of about 1 GB per request.

    .venv/bin/python bench/limits_memory.py            # all, ~2 minutes
    .venv/bin/python bench/limits_memory.py retarget   # one (convert, retarget, resample,
                                                       # parse, rig, obj, off, recording, live)
"""

from __future__ import annotations

import gc
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
warnings.simplefilter("ignore")


def _hwm_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def _malloc_trim() -> None:
    import ctypes

    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def peak(fn):
    """(result, peak MB above the resident size before, seconds) of ``fn()``."""
    gc.collect()
    _malloc_trim()  # freed heap handed back: the resident size is what is in use
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # resets VmHWM to the current resident size
    base = _rss_mb()
    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    return out, _hwm_mb() - base, dt


def report(name: str, units: float, unit: str, mb: float, dt: float, limit: float | None):
    per = mb * 2**20 / units
    at = f"  at the limit of {limit:,.0f}: {per * limit / 2**30:.2f} GiB" if limit else ""
    print(f"{name:34s} {units:>12,.0f} {unit:22s} {mb:8.1f} MB {per:8.1f} B"
          f" {dt:6.2f} s{at}")


def take(F: int):
    from tests.test_motion_synthetic import truth_recording

    rec, _ = truth_recording("v2", F=F)
    return rec


def bench_convert(F=40_000):
    from armature.limits import MAX_CONVERT_JOINT_FRAMES
    from armature.motion import convert_recording

    rec = take(F)
    (m, _), mb, dt = peak(lambda: convert_recording(rec))
    report("convert (whole take)", F * rec.num_joints, "grid frame × joint", mb, dt,
           MAX_CONVERT_JOINT_FRAMES)
    return m


def bench_retarget(F=40_000):
    from armature.bvh import parse_bvh
    from armature.limits import MAX_JOINT_FRAMES
    from armature.motion import convert_recording
    from armature.retarget import retarget
    from tests.live_support import generated_target_bvh

    m, _ = convert_recording(take(F))
    target = parse_bvh(generated_target_bvh()).skeleton
    J = m.skeleton.num_joints + target.num_joints
    _, mb, dt = peak(lambda: retarget(target, m, max_joint_frames=None))
    report(f"retarget ({m.skeleton.num_joints}+{target.num_joints} joints)", F * J,
           "frame × joint", mb, dt, MAX_JOINT_FRAMES)
    _, mb, dt = peak(lambda: retarget(target, m, feet="lock", in_place=True,
                                            max_joint_frames=None))
    report("retarget, feet lock + in place", F * J, "frame × joint", mb, dt, MAX_JOINT_FRAMES)


def bench_resample(F=20_000):
    from armature.bvh import resample
    from armature.limits import MAX_JOINT_FRAMES
    from armature.motion import convert_recording

    m, _ = convert_recording(take(F))
    out, mb, dt = peak(lambda: resample(m, 120.0, max_joint_frames=None))
    report("resample 30 -> 120 fps", out.num_frames * m.skeleton.num_joints,
           "output frame × joint", mb, dt, MAX_JOINT_FRAMES)


def bench_parse(F=40_000):
    from armature.bvh import format_bvh, parse_bvh
    from armature.motion import convert_recording

    m, _ = convert_recording(take(F))
    text, mb, dt = peak(lambda: format_bvh(m))
    report("format BVH", F * m.skeleton.num_joints, "frame × joint", mb, dt, None)
    _, mb, dt = peak(lambda: parse_bvh(text))
    report("parse BVH", F * m.skeleton.num_joints, "frame × joint", mb, dt, None)


def bench_rig(F=10_000):
    from armature.limits import MAX_JOINT_FRAMES
    from armature.motion import convert_recording
    from armature.rig import rig_arrays
    from armature.synthetic.mannequin import make_mannequin
    from tests.test_rig_weights import skeleton_of_mannequin

    m, _ = convert_recording(take(F))
    man = make_mannequin("t")
    sk = skeleton_of_mannequin(man)
    _, mb, dt = peak(lambda: rig_arrays(man.vertices, man.faces, sk, motion=m).glb_bytes())
    report(f"rig GLB with a motion ({len(man.vertices)} v)",
           F * (m.skeleton.num_joints + sk.num_joints), "frame × joint", mb, dt,
           MAX_JOINT_FRAMES)


def bench_recording(F=60_000):
    import tempfile

    from armature.kinect import read_recording
    from armature.kinect.writers import format_recording
    from armature.limits import MAX_RECORDING_CELLS

    rec = take(F)
    with tempfile.TemporaryDirectory() as d:
        for fmt, name in (("kinect-v2-csv", "t.csv"), ("generic-json", "t.json"),
                          ("azure-json", "a.json")):
            src = rec
            if fmt == "azure-json":
                from tests.test_motion_synthetic import truth_recording

                src, _ = truth_recording("azure", F=F)
            p = Path(d) / name
            p.write_text(format_recording(src, fmt))
            r, mb, dt = peak(lambda p=p: read_recording(p))
            report(f"read {fmt} ({p.stat().st_size >> 20} MB)", r.num_rows * r.num_joints,
                   "row × joint", mb, dt, MAX_RECORDING_CELLS)
            _, mb, dt = peak(lambda r=r: r.select_body(int(r.body_ids[0])))
            report("  select_body", r.num_rows * r.num_joints, "row × joint", mb, dt,
                   MAX_RECORDING_CELLS)


def bench_obj(faces=400_000):
    import tempfile

    from armature.mesh import load_mesh
    from armature.mesh.validate import MAX_FACES

    n = int(np.sqrt(faces / 2)) + 1
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "grid.obj"
        with open(p, "w") as f:
            for i in range(n):
                f.write("".join(f"v {i} {j} 0\n" for j in range(n)))
            for i in range(n - 1):
                f.write("".join(f"f {i * n + j + 1} {i * n + j + 2} {(i + 1) * n + j + 2} "
                                f"{(i + 1) * n + j + 1}\n" for j in range(n - 1)))
        m, mb, dt = peak(lambda: load_mesh(p))
        report(f"OBJ quads ({p.stat().st_size >> 20} MB)", len(m.faces), "triangle", mb, dt,
               MAX_FACES)
        q = Path(d) / "grid.off"
        with open(q, "w") as f:
            f.write(f"OFF\n{n * n} {(n - 1) ** 2} 0\n")
            for i in range(n):
                f.write("".join(f"{i} {j} 0\n" for j in range(n)))
            for i in range(n - 1):
                f.write("".join(f"4 {i * n + j} {i * n + j + 1} {(i + 1) * n + j + 1} "
                                f"{(i + 1) * n + j}\n" for j in range(n - 1)))
        m, mb, dt = peak(lambda: load_mesh(q))
        report(f"OFF quads ({q.stat().st_size >> 20} MB)", len(m.faces), "triangle", mb, dt,
               MAX_FACES)


def bench_live(F=9_000):
    from armature.bvh import parse_bvh
    from armature.live import LiveTake
    from tests.live_support import generated_take, generated_target_bvh

    start, frames = generated_take(frames=F)
    target = parse_bvh(generated_target_bvh()).skeleton
    from armature.live import layout_for

    def run():
        t = LiveTake(target, layout_for("kinect-v2-csv", start["joints"]), units=start["units"])
        for f in frames:
            t.push(f["t"], f["positions"], f["confidence"])
        return t

    t, mb, dt = peak(run)
    report("live take, frames held", F * t.layout.num_joints, "frame × joint", mb, dt, None)
    _, mb, dt = peak(t.finish)
    report("live take, finish", F * (t.layout.num_joints + 8 + target.num_joints),
           "frame × joint", mb, dt, None)


BENCHES = {"convert": bench_convert, "retarget": bench_retarget, "resample": bench_resample,
           "parse": bench_parse, "rig": bench_rig, "recording": bench_recording,
           "obj": bench_obj, "live": bench_live}

if __name__ == "__main__":
    names = sys.argv[1:] or list(BENCHES)
    print(f"{'operation':34s} {'units':>12s} {'':22s} {'peak':>11s} {'per unit':>11s}")
    for n in names:
        BENCHES[n]()
