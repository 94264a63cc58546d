"""BVH read / forward-kinematics / write throughput (issue 2).

Prints joint-frames per second for reading, FK, and both, on the largest shared BVH and
on a generated 100,000-frame, 60-joint motion (written to a temporary file with
``write_bvh`` first), then the write throughput (joint-frames and MB per second) of the
generated motion twice: with the Euler angles it was built from (written back as they
are, after the check that they still give the rotations) and as quaternions only (the
angles extracted and made continuous first, as for a converted or retargeted motion).
Target: read + FK of the generated motion in under 3 s.

Each figure is the best of ``--repeat`` runs, as wall-clock and as CPU time of this
process (the machine is shared; CPU time is the steadier one). The load average is
printed first. Reading 100k x 60 allocates ~0.7 GB and FK ~0.35 GB of fresh arrays, so a
busy machine's page-fault cost shows in the "read+FK" line more than in the other two.

    .venv/bin/python bench/bvh_io.py [--frames 100000] [--joints 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from armature.bvh import (
    forward_kinematics,
    motion_from_euler,
    read_bvh,
    skeleton_from_positions,
    write_bvh,
)
from armature.shared_data import shared_data_dir


def generated_motion(frames: int, joints: int, seed: int = 0):
    """A random tree of ``joints`` joints (all ZXY), with smooth sinusoidal angles and a
    walking root, at 120 fps."""
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(max(0, j - 4), j)) for j in range(1, joints)]
    pos = np.zeros((joints, 3))
    for j in range(1, joints):
        pos[j] = pos[parents[j]] + rng.normal(0.0, 10.0, 3)
    names = [f"joint{j:02d}" for j in range(joints)]
    skel = skeleton_from_positions(names, parents, pos, end_sites={joints - 1: pos[-1] + 5.0})
    t = np.arange(frames) / 120.0
    freq = rng.uniform(0.2, 2.0, (1, joints, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, joints, 3))
    amp = rng.uniform(5.0, 80.0, (1, joints, 3))
    angles = amp * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    root = np.stack([100 * np.sin(0.1 * t), 90 + 2 * np.sin(2 * t), 50 * t], axis=1)
    return motion_from_euler(skel, 1 / 120.0, angles, root_translation=root)


def best_of(fn, repeat: int) -> tuple[tuple[float, float], object]:
    """Best wall-clock and best CPU time over ``repeat`` runs (the machine is shared: CPU
    time is the steadier figure), and the last result."""
    wall = cpu = float("inf")
    out = None
    for _ in range(repeat):
        out = None
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return (wall, cpu), out


def measure(path: Path, repeat: int) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t_read, motion = best_of(lambda: read_bvh(path), repeat)
        t_fk, _ = best_of(lambda: forward_kinematics(motion), repeat)
        t_both, _ = best_of(lambda: forward_kinematics(read_bvh(path)), repeat)
    jf = motion.num_frames * motion.skeleton.num_joints
    size = path.stat().st_size / 1e6
    print(f"{path.name}: {motion.num_frames} frames x {motion.skeleton.num_joints} joints, {size:.1f} MB")
    for label, (wall, cpu) in (("read", t_read), ("FK", t_fk), ("read+FK", t_both)):
        print(
            f"  {label:8s} wall {wall:6.3f} s ({jf / wall / 1e6:6.2f} M joint-frames/s)"
            f"   cpu {cpu:6.3f} s ({jf / cpu / 1e6:6.2f} M joint-frames/s)"
        )


def measure_write(motion, path: Path, repeat: int) -> None:
    from armature.bvh import Motion

    fresh = Motion(motion.skeleton, motion.frame_time, motion.rotations, motion.translations)
    jf = motion.num_frames * motion.skeleton.num_joints
    print(f"write {motion.num_frames} frames x {motion.skeleton.num_joints} joints:")
    for label, m in (("angles kept", motion), ("from quats", fresh)):
        (wall, cpu), _ = best_of(lambda m=m: write_bvh(m, path), repeat)
        mb = path.stat().st_size / 1e6
        print(f"  {label:11s} wall {wall:6.3f} s   cpu {cpu:6.3f} s ({jf / cpu / 1e6:6.2f} M "
              f"joint-frames/s, {mb / cpu:5.0f} MB/s of {mb:.0f} MB)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--joints", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    data = shared_data_dir()
    if data is not None:
        files = sorted((data / "bvh").rglob("*.bvh"), key=lambda p: p.stat().st_size)
        if files:
            measure(files[-1], args.repeat)
    else:
        print("shared data absent: skipping the largest shared BVH")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"generated_{args.frames}x{args.joints}.bvh"
        motion = generated_motion(args.frames, args.joints)
        t0 = time.perf_counter()
        write_bvh(motion, path)
        print(f"(generated motion written in {time.perf_counter() - t0:.2f} s)")
        measure(path, args.repeat)
        measure_write(motion, path, args.repeat)
    print("target: read+FK of 100,000 frames x 60 joints under 3 s")


if __name__ == "__main__":
    main()
