"""Generic CSV reader: fast (numpy loadtxt) vs row-by-row path on a 10-minute take.

Run by hand: ``.venv/bin/python bench/generic_csv.py [--minutes 10]``. Writes a generic CSV
of MINUTES x 60 x 30 frames x 25 Kinect v2 joints (one body, parents, some missing joints
with empty coordinates, as ``armature.kinect.writers.format_generic_csv`` writes them) and
prints the best of 3 CPU times of ``read_generic_csv`` with the fast path and with it
turned off (the former reader), and checks both give the same recording.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from armature.kinect import readers
from armature.kinect.joints import KINECT_V2, KINECT_V2_PARENT


def make_csv(minutes: float, seed: int = 0) -> str:
    """Text of a generic CSV, F = minutes*1800 frames of 25 joints, mm, +z up."""
    rng = np.random.default_rng(seed)
    F, J = int(minutes * 1800), len(KINECT_V2)
    pos = rng.normal(0, 300, (F, J, 3)) + [0, 2500, 900]
    missing = rng.random((F, J)) < 0.02
    rows = ["# units: mm", "# up: +z", "# fps: 30", "frame,time,body,joint,parent,x,y,z,confidence"]
    par = [KINECT_V2_PARENT.get(n) or "" for n in KINECT_V2]
    for f in range(F):
        t = f"{f / 30:.6f}"
        for j, n in enumerate(KINECT_V2):
            if missing[f, j]:
                rows.append(f"{f},{t},0,{n},{par[j]},,,,0")
            else:
                x, y, z = pos[f, j]
                rows.append(f"{f},{t},0,{n},{par[j]},{x:.3f},{y:.3f},{z:.3f},1")
    return "\n".join(rows) + "\n"


def best_cpu(fn, n=3) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, default=10.0)
    args = ap.parse_args()
    text = make_csv(args.minutes)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "take.csv"
        path.write_text(text)
        rows = text.count("\n") - 4
        print(f"{rows} rows, {len(text) / 1e6:.1f} MB; load average {os.getloadavg()[0]:.2f}")
        fast = readers.read_generic_csv(path, text)
        t_fast = best_cpu(lambda: readers.read_generic_csv(path, text))
        keep = readers._generic_rows_fast
        readers._generic_rows_fast = lambda *a: None
        try:
            slow = readers.read_generic_csv(path, text)
            t_slow = best_cpu(lambda: readers.read_generic_csv(path, text))
        finally:
            readers._generic_rows_fast = keep
    same = all(np.array_equal(getattr(fast, k), getattr(slow, k), equal_nan=True)
               for k in ("positions", "confidence", "timestamps", "parents", "body_ids",
                         "frame_index")) and fast.joint_names == slow.joint_names
    print(f"read_generic_csv CPU s (best of 3): fast {t_fast:.3f}  row-by-row {t_slow:.3f}  "
          f"x{t_slow / t_fast:.1f}; identical: {same}")


if __name__ == "__main__":
    main()
