"""Retargeting speed and foot skating (issue 6).

1. Speed: the CMU 02_01 walk (31 joints, 120 fps) repeated to 10,000 frames, retargeted
   onto a 17-joint A-pose skeleton, timed inside the process (best of --repeat; file
   reading excluded). Target: <= 0.5 s without foot locking.
2. Foot skate: for every shared BVH motion and Kinect recording (converted by
   ``armature.motion.convert_file``), the mean horizontal ankle speed of the target
   during the source's foot contacts, in cm/frame, before and after ``feet="lock"``, and
   the change of the report's mean bone-direction error (degrees) the lock causes.

Targets are built from the artist joints of ../shared/data/cases/{makehuman,cesiumman}
(decimetres Y-up and metres Z-up) with ``skeleton_from_positions``, or from
``--skeleton S.bvh`` (then --units-per-cm must say its unit).

    .venv/bin/python bench/retarget.py [--frames 10000] [--repeat 3] [--skeleton S.bvh]
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings

# one BLAS thread: the 3x3 SVDs are batched, threads only contend on a shared 2-core box
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from armature.bvh import Motion, read_bvh, skeleton_from_positions  # noqa: E402
from armature.retarget import retarget  # noqa: E402
from armature.shared_data import shared_data_dir  # noqa: E402

CANON = ["Hips", "Spine", "Chest", "Neck", "Head", "LeftShoulder", "LeftElbow", "LeftWrist",
         "RightShoulder", "RightElbow", "RightWrist", "LeftHip", "LeftKnee", "LeftAnkle",
         "RightHip", "RightKnee", "RightAnkle"]
PARENT = {"Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
          "LeftShoulder": "Chest", "LeftElbow": "LeftShoulder", "LeftWrist": "LeftElbow",
          "RightShoulder": "Chest", "RightElbow": "RightShoulder", "RightWrist": "RightElbow",
          "LeftHip": "Hips", "LeftKnee": "LeftHip", "LeftAnkle": "LeftKnee",
          "RightHip": "Hips", "RightKnee": "RightHip", "RightAnkle": "RightKnee"}
GT_NAME = {"Hips": "Hip", "LeftShoulder": "LShoulder", "LeftElbow": "LElbow", "LeftWrist": "LWrist",
           "RightShoulder": "RShoulder", "RightElbow": "RElbow", "RightWrist": "RWrist",
           "LeftHip": "LHip", "LeftKnee": "LKnee", "LeftAnkle": "LAnkle", "RightHip": "RHip",
           "RightKnee": "RKnee", "RightAnkle": "RAnkle"}
UNITS_PER_CM = {"makehuman": 0.1, "cesiumman": 0.01}


def skeleton_from_case(case_dir):
    """A canonical skeleton on a case's artist joints, with End Sites (head top, hand tip,
    toe) guessed from the body's height, up and facing."""
    d = json.loads((case_dir / "gt.json").read_text())
    up = np.eye(3)["xyz".index(d["up"][1])] * (1 if d["up"][0] == "+" else -1)
    j = {c: np.asarray(d["joints"][GT_NAME.get(c, c)], float) for c in CANON}
    h = float(d["height"])
    right = j["RightHip"] - j["LeftHip"]
    right -= (right @ up) * up
    fwd = np.cross(up, right / np.linalg.norm(right))
    ends = {"Head": j["Head"] + 0.07 * h * up}
    for s in ("Left", "Right"):
        ends[s + "Wrist"] = j[s + "Wrist"] + 0.2 * (j[s + "Wrist"] - j[s + "Elbow"])
        ends[s + "Ankle"] = j[s + "Ankle"] + 0.08 * h * fwd - 0.035 * h * up
    parents = [-1 if c == "Hips" else CANON.index(PARENT[c]) for c in CANON]
    return skeleton_from_positions(CANON, parents, np.stack([j[c] for c in CANON]), end_sites=ends)


def tiled(motion: Motion, frames: int) -> Motion:
    """The motion repeated to ``frames`` frames, the root carrying on from each lap's end."""
    reps = -(-frames // motion.num_frames)
    rot = np.concatenate([motion.rotations] * reps)[:frames]
    tr = np.concatenate([motion.translations] * reps)[:frames].copy()
    lap = motion.translations[-1, 0] - motion.translations[0, 0]
    lap[1] = 0.0
    tr[:, 0] += (np.arange(frames) // motion.num_frames)[:, None] * lap
    return Motion(motion.skeleton, motion.frame_time, rot, tr)


def seg_delta(a: Motion, b: Motion, report_a: dict, report_b: dict) -> float:
    return report_b["mean_bone_error_deg"] - report_a["mean_bone_error_deg"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skeleton", default=None, help="target skeleton BVH instead of the cases")
    ap.add_argument("--units-per-cm", type=float, default=1.0)
    a = ap.parse_args()
    data = shared_data_dir()
    if data is None:
        raise SystemExit("needs ../shared/data")
    warnings.simplefilter("ignore")
    if a.skeleton:
        targets = {os.path.basename(a.skeleton): (read_bvh(a.skeleton).skeleton, a.units_per_cm)}
    else:
        targets = {c: (skeleton_from_case(data / "cases" / c), UNITS_PER_CM[c])
                   for c in ("makehuman", "cesiumman")}
    load = os.getloadavg()[0]
    walk = read_bvh(data / "bvh" / "cmu" / "cmu_02_01_walk_mb.bvh")
    long = tiled(walk, a.frames)
    print(f"load average {load:.2f} on {os.cpu_count()} cores")
    print(f"speed: {a.frames} frames, {walk.skeleton.num_joints} source joints")
    for name, (skel, _) in targets.items():
        for feet in (None, "lock"):
            best, cpu = float("inf"), float("inf")
            for _ in range(a.repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                retarget(skel, long, feet=feet)
                best = min(best, time.perf_counter() - t0)
                cpu = min(cpu, time.process_time() - c0)
            print(f"  {name:12s} feet={feet or 'none':5s} {best:6.3f} s wall, {cpu:6.3f} s CPU "
                  f"({a.frames / best:,.0f} frames/s)")
    print("foot skate (mean horizontal ankle speed in contact, cm/frame) and the change of "
          "the mean bone-direction error with --feet lock")
    print(f"  {'target':12s} {'motion':40s} {'contact':>8s} {'before':>8s} {'after':>8s} {'Δerr°':>7s}")
    motions = [(f.name, read_bvh(f)) for f in sorted((data / "bvh").glob("*/*.bvh"))
               if f.name != "tpose.bvh"]
    try:  # the Kinect recordings, through `armature motion`'s core
        from armature.errors import ArmatureError
        from armature.motion import convert_file

        for f in sorted((data / "kinect").glob("*/*")):
            try:
                motions.append((f.name, convert_file(f)[0]))
            except ArmatureError:
                pass  # e.g. MSR's all-zero a13_s09_e02
    except ImportError:
        pass
    for name, (skel, upc) in targets.items():
        for fname, src in motions:
            free, r0 = retarget(skel, src)
            locked, r1 = retarget(skel, src, feet="lock")
            n = sum(c["frames"] for c in r1["contacts"].values())
            before, after = r0["foot_skate"]["before"], r1["foot_skate"]["after"]
            if before is None or after is None:
                print(f"  {name:12s} {fname[:40]:40s} {n:8d}   (no contacts)")
                continue
            print(f"  {name:12s} {fname[:40]:40s} {n:8d} {before / upc:8.3f} {after / upc:8.3f} "
                  f"{seg_delta(free, locked, r0, r1):+7.2f}")


if __name__ == "__main__":
    main()
