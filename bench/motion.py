"""Bench: Kinect v2 recording -> BVH motion, 10 minutes and 1 hour at 30 fps, 25 joints.

    OMP_NUM_THREADS=1 .venv/bin/python bench/motion.py [--minutes 10 60] [--no-files]

Generates a synthetic take (a 25-joint Kinect v2 skeleton driven by smooth random joint
rotations, plus 5 mm sensor noise and a few tracking drop-outs), then times, per length:
reading the CSV file, ``convert_recording`` (the vectorized core: gap filling, One Euro,
bone lengths, rest pose, rotation solve), ``write_bvh``, and reports the peak resident
memory of the process. Target (issue 3): 10 minutes (18,000 frames) converts in ≤ 2 s on
one core; 1 hour without running out of memory. The machine is shared: the CPU time
(``time.process_time``, single-threaded BLAS) is the figure to compare with the target,
the wall time depends on the load printed first.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from armature.kinect import MISSING, TRACKED, Recording, read_recording  # noqa: E402
from armature.kinect.joints import KINECT_V2, KINECT_V2_PARENT, armature_name, parents_from_map  # noqa: E402
from armature.kinect.writers import write_recording  # noqa: E402
from armature.motion import convert_recording  # noqa: E402

# rest offsets (m) of the Kinect v2 joints from their parents, left side (right mirrors x)
_OFF = {"SpineMid": (0, .25, 0), "SpineShoulder": (0, .25, 0), "Neck": (0, .08, 0),
        "Head": (0, .15, 0), "ShoulderLeft": (.17, -.05, 0), "ElbowLeft": (.28, 0, 0),
        "WristLeft": (.25, 0, 0), "HandLeft": (.08, 0, 0), "HandTipLeft": (.07, 0, 0),
        "ThumbLeft": (.03, 0, .03), "HipLeft": (.09, -.06, 0), "KneeLeft": (0, -.42, 0),
        "AnkleLeft": (0, -.4, 0), "FootLeft": (0, -.03, .13)}
for _k, _v in list(_OFF.items()):
    if _k.endswith("Left"):
        _OFF[_k[:-4] + "Right"] = (-_v[0], _v[1], _v[2])


def synthetic_v2(frames: int, seed: int = 0) -> Recording:
    rng = np.random.default_rng(seed)
    parents = parents_from_map(KINECT_V2, KINECT_V2_PARENT)
    t = np.arange(frames) / 30.0
    J = len(KINECT_V2)
    order = [0]
    for j in order:
        order += [int(c) for c in np.flatnonzero(parents == j)]
    glob = [None] * J
    pos = np.empty((frames, J, 3), dtype=np.float64)
    for j in order:
        w = rng.uniform(0.05, 0.6, 3)
        rv = 0.5 * np.sin(2 * np.pi * w * t[:, None] + rng.uniform(0, 6.3, 3))
        local = Rotation.from_rotvec(rv)
        if parents[j] < 0:
            glob[j] = Rotation.from_euler("y", (np.pi + 0.8 * np.sin(0.05 * t))[:, None]) * local
            pos[:, j] = np.stack([np.sin(0.02 * t), 0.1 + 0 * t, 2.5 + 0.5 * np.cos(0.03 * t)], 1)
        else:
            p = parents[j]
            glob[j] = glob[p] * local
            pos[:, j] = pos[:, p] + glob[p].apply(_OFF[KINECT_V2[j]])
    glob = None
    pos += rng.normal(0, 0.005, pos.shape)
    conf = np.full((frames, J), TRACKED, dtype=np.uint8)
    drop = rng.integers(0, frames, frames // 100)
    conf[drop, rng.integers(0, J, len(drop))] = MISSING
    return Recording(pos, conf, t, [armature_name(n) for n in KINECT_V2], parents,
                     np.zeros(frames), np.arange(frames), "kinect-v2-csv", "synthetic", 30.0,
                     list(KINECT_V2))


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(minutes: float, files: bool) -> None:
    frames = int(round(minutes * 60 * 30))
    rec = synthetic_v2(frames)
    print(f"\n{minutes:g} min: {frames} frames × {rec.num_joints} joints")
    with tempfile.TemporaryDirectory() as d:
        if files:
            csv = Path(d) / "take.csv"
            write_recording(rec, csv, "kinect-v2-csv")
            t0 = time.perf_counter()
            rec = read_recording(csv)
            print(f"  read CSV ({csv.stat().st_size / 1e6:.0f} MB)      {time.perf_counter() - t0:6.2f} s")
        for filt in ("none", "one-euro"):
            t0, c0 = time.perf_counter(), time.process_time()
            motion, report = convert_recording(rec, filter=filt)
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            print(f"  convert_recording filter={filt:8s} {dt:6.2f} s wall, {dc:5.2f} s CPU "
                  f"({frames / dc / 1000:.0f}k frames per CPU-s, {motion.num_frames} frames "
                  f"out, {len(motion.skeleton.names)} joints)")
        if files:
            from armature.bvh import write_bvh

            out = Path(d) / "take.bvh"
            t0 = time.perf_counter()
            write_bvh(motion, out)
            print(f"  write_bvh ({out.stat().st_size / 1e6:.0f} MB)       {time.perf_counter() - t0:6.2f} s")
    print(f"  peak resident memory so far      {peak_mb():6.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, nargs="+", default=[10, 60])
    ap.add_argument("--no-files", action="store_true", help="time the core only")
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
          f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    for m in a.minutes:
        run(m, not a.no_files)


if __name__ == "__main__":
    main()
