"""Bench: Kinect recording -> BVH motion, 10 minutes and 1 hour at 30 fps.

    OMP_NUM_THREADS=1 .venv/bin/python bench/motion.py [--minutes 10 60] [--repeat 3]
        [--formats json csv] [--no-stages] [--baseline REV] [--golden]

``--baseline REV`` (e.g. ``4d88239``, the main before issue 26) also runs that revision's
``armature motion`` (a temporary git worktree, :class:`bench.Baseline`) on the same take,
alternating with this tree's run by run, prints both and checks that the two BVH files
are the same bytes. ``--golden`` (with ``--baseline``) converts every real take of
../shared/data/kinect and ../shared/data/dev/kinect with both, and rewrites every BVH of
../shared/data with both (``armature bvh convert``, as read and in ZXY order), comparing
the outputs byte for byte.

Two takes per length: an Azure Kinect Body Tracking JSON (32 joints with orientations, in
the SDK sample's layout: the real 1,000-frame take of ../shared/data played back and forth,
80 MB for 10 minutes; a synthetic one without the shared data) and a Kinect v2 CSV (a
synthetic 25-joint skeleton driven by smooth random joint rotations, plus 5 mm sensor
noise and a few tracking drop-outs). Then, per take:

* end to end, as a user runs it: ``armature motion take.csv -o take.bvh`` in a fresh
  process (read + convert + write, process start and imports included), with the default
  One Euro filter and with ``--filter none``: wall time, CPU time (user + system) and
  peak resident memory of that process (``os.wait4``), best of ``--repeat`` runs (and
  the median times, the largest peak);
* the stages in this process, CPU time: for the Azure JSON take those of the block path
  ``armature motion`` takes (:func:`armature.motion.chunked.convert_azure_chunked`: read,
  track, rig, solve, write), then the whole-take ones (read, ``convert_recording``,
  ``write_bvh``).

Targets: 10 minutes (18,000 frames) converts in ≤ 2 s on one core (issue 3 for the CSV,
issue 14 for the Azure JSON, whole command); 1 hour in bounded memory. The machine is shared: CPU time (single-threaded BLAS) is
the figure to compare with the target; the load average printed first says how noisy it
is (CPU time also grows on a loaded machine: shared caches, page zeroing).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from armature.kinect import MISSING, TRACKED, Recording, read_recording  # noqa: E402
from armature.kinect.joints import KINECT_V2, KINECT_V2_PARENT, armature_name, parents_from_map  # noqa: E402
from armature.kinect.writers import write_recording  # noqa: E402
from armature.motion import convert_recording  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench import cached_bytecode  # noqa: E402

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


_CLI = "import sys; from armature.cli import main; sys.exit(main())"  # = the console script


def cli_run(args: list[str], base=None, check: bool = True) -> tuple[float, float, float]:
    """(wall s, CPU s, peak resident MB) of ``armature <args>`` in a fresh process (of the
    :class:`bench.Baseline` ``base``'s revision when given)."""
    t0 = time.perf_counter()
    # Linux counts the parent's resident size at fork into the child's ru_maxrss: this
    # process stays small (the take is generated in a child, the stages run last).
    if base is None:
        proc = subprocess.Popen([sys.executable, "-c", _CLI, *args], stdout=subprocess.DEVNULL)
    else:
        proc = subprocess.Popen([base.python, "-c", _CLI, *args], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, cwd=base.tree, env=base.env())
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0 and check:
        raise SystemExit(f"armature {' '.join(args)} failed with status {proc.returncode}")
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024.0


def _sha(path: Path) -> str | None:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None


def golden(base) -> bool:
    """Every real take converted and every shared BVH rewritten by this tree and by
    ``base``: True when all outputs are the same bytes (each difference is printed)."""
    from armature.shared_data import shared_data_dir

    data = shared_data_dir()
    if data is None:
        print("golden: shared data absent")
        return True
    jobs = []
    for d in (data / "kinect", data / "dev" / "kinect"):
        for p in sorted(d.glob("*/*")):
            if p.is_file() and p.suffix != ".md":
                jobs.append((p, lambda out, p=p: ["motion", str(p), "-o", str(out)]))
    for p in sorted(data.rglob("*.bvh")):
        jobs.append((p, lambda out, p=p: ["bvh", "convert", str(p), "-o", str(out)]))
        jobs.append((p, lambda out, p=p: ["bvh", "convert", str(p), "-o", str(out),
                                          "--order", "ZXY"]))
    same = differ = refused = 0
    with tempfile.TemporaryDirectory() as d:
        for i, (_path, args) in enumerate(jobs):
            a, b = Path(d) / f"{i}.new.bvh", Path(d) / f"{i}.old.bvh"
            cli_run(args(a), check=False)
            cli_run(args(b), base, check=False)
            ha, hb = _sha(a), _sha(b)
            if ha == hb:
                same += 1
                refused += ha is None
            else:
                differ += 1
                print(f"  DIFFERENT: {' '.join(args(Path('OUT')))}")
    print(f"golden: {same} of {len(jobs)} outputs identical to {base.rev}'s "
          f"({refused} refused by both), {differ} different")
    return differ == 0


def write_take(minutes: float, path: Path) -> None:
    if path.suffix == ".json":
        write_azure_take(int(round(minutes * 60 * 30)), path)
        return
    write_recording(synthetic_v2(int(round(minutes * 60 * 30))), path, "kinect-v2-csv")


def write_azure_take(frames: int, path: Path) -> None:
    """An Azure Kinect Body Tracking JSON take of ``frames`` frames in the SDK sample's
    layout, positions and orientations: the real 1,000-frame take of ../shared/data
    played forward and backward (timestamps continuing at 30 fps) when it is there, else
    the synthetic Kinect v2 take written as Azure JSON with identity orientations."""
    import json

    from armature.shared_data import shared_data_dir

    base = shared_data_dir()
    real = None if base is None else base / "kinect" / "azure_json" / "azure_dychair1.json"
    if real is not None and real.exists():
        doc = json.loads(real.read_text())
        src = doc["frames"]
    else:
        from armature.kinect.writers import format_recording

        doc = json.loads(format_recording(synthetic_v2(min(frames, 2000)), "azure-json"))
        src = doc["frames"]
        for fr in src:
            for b in fr["bodies"]:
                b["joint_orientations"] = [[1.0, 0.0, 0.0, 0.0]] * len(b["joint_positions"])
    doc["frames"] = []
    head = json.dumps(doc, separators=(", ", ": "))
    assert head.endswith('"frames": []}')
    n = 0
    k = 0
    with open(path, "w") as f:  # streamed frame by frame: an hour is 480 MB of JSON
        f.write(head[: -len("]}")])
        while n < frames:
            seq = src if k % 2 == 0 else src[::-1]
            for fr in seq[: frames - n]:
                g = dict(fr, frame_id=n, timestamp_usec=int(round(n * 1e6 / 30)))
                f.write((", " if n else "") + json.dumps(g, separators=(", ", ": ")))
                n += 1
            k += 1
        f.write("]}")


def run(minutes: float, repeat: int, stages: bool, fmt: str = "csv", base=None,
        rows: list | None = None) -> None:
    frames = int(round(minutes * 60 * 30))
    what = "Azure Kinect JSON, 32 joints" if fmt == "json" else f"Kinect v2 CSV, {len(KINECT_V2)} joints"
    print(f"\n{minutes:g} min: {frames} frames, {what}")
    with tempfile.TemporaryDirectory() as d:
        csv = Path(d) / f"take.{fmt}"
        out = Path(d) / "take.bvh"
        old = Path(d) / "take.old.bvh"
        subprocess.run([sys.executable, __file__, "--write-take", str(minutes), str(csv)], check=True)
        for filt in ("one-euro", "none") if repeat else ():
            who = [("this tree", None, out)] + ([(base.rev, base, old)] if base else [])
            runs: dict[str, list] = {w: [] for w, _, _ in who}
            for i in range(repeat):  # alternating, so both see the same machine
                for w, b, o in (who if i % 2 == 0 else who[::-1]):
                    runs[w].append(cli_run(["motion", str(csv), "-o", str(o), "--filter", filt], b))
            same = None if base is None else _sha(out) == _sha(old)
            for w, _, o in who:
                r = runs[w]
                wall, cpu, rss = (min(x[i] for x in r) for i in range(3))
                wall_med, cpu_med = (float(np.median([x[i] for x in r])) for i in range(2))
                rss_max = max(x[2] for x in r)
                print(f"  {w:10s} armature motion --filter {filt:8s} {wall:6.2f} s wall  "
                      f"{cpu:5.2f} s CPU  peak {rss:5.0f} MB   ({csv.stat().st_size / 1e6:.0f} MB "
                      f"{fmt.upper()} -> {o.stat().st_size / 1e6:.0f} MB BVH, best of {repeat}; "
                      f"median {wall_med:.2f} s wall {cpu_med:.2f} s CPU, peak RSS at most "
                      f"{rss_max:.0f} MB)")
                if rows is not None:
                    rows.append((f"{minutes:g} min {fmt.upper()} ({frames} frames), --filter "
                                 f"{filt}", w, wall, wall_med, cpu, rss_max, same))
            if same is not None:
                print(f"  output identical to {base.rev}'s: {'yes' if same else 'NO'}")
        if stages and fmt == "json":  # the path armature motion takes for a long Azure take
            from armature.motion.chunked import convert_azure_chunked

            cpu: dict = {}
            c0 = time.process_time()
            convert_azure_chunked(csv, out, cpu=cpu)
            print("  block stages (CPU, in this process): "
                  + ", ".join(f"{k} {v:.2f} s" for k, v in cpu.items())
                  + f"; total {time.process_time() - c0:.2f} s; peak so far {peak_mb():.0f} MB")
        if stages:  # in this process, last: it grows to the conversion's size
            from armature.bvh import write_bvh

            c0 = time.process_time()
            rec = read_recording(csv)
            c1 = time.process_time()
            motion, _ = convert_recording(rec)
            c2 = time.process_time()
            del rec
            write_bvh(motion, out)
            c3 = time.process_time()
            print(f"  stages (CPU, in this process): read {c1 - c0:.2f} s, convert {c2 - c1:.2f} s, "
                  f"write {c3 - c2:.2f} s ({motion.num_frames} frames, "
                  f"{motion.skeleton.num_joints} joints); peak so far {peak_mb():.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--minutes", type=float, nargs="+", default=[10, 60])
    ap.add_argument("--repeat", type=int, default=3, help="end-to-end runs per setting (best kept)")
    ap.add_argument("--no-stages", action="store_true", help="end to end only")
    ap.add_argument("--formats", nargs="+", default=["json", "csv"], choices=("json", "csv"),
                    help="take formats: Azure Kinect JSON and/or Kinect v2 CSV")
    ap.add_argument("--write-take", nargs=2, metavar=("MINUTES", "PATH"), help=argparse.SUPPRESS)
    ap.add_argument("--baseline", metavar="REV", help="also time this git revision's command "
                    "(e.g. 4d88239) and compare its output byte for byte")
    ap.add_argument("--golden", action="store_true", help="with --baseline: compare the outputs "
                    "of every real take and every shared BVH too")
    a = ap.parse_args()
    print(cached_bytecode())
    if a.write_take:
        write_take(float(a.write_take[0]), Path(a.write_take[1]))
        return
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} "
          f"cores; OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    base = None
    if a.baseline:
        from bench import Baseline

        base = Baseline(a.baseline)
        # its bytecode cached too, as a user's Python would have it
        subprocess.run([base.python, "-m", "compileall", "-q", str(base.tree / "armature")],
                       check=False, capture_output=True)
    rows: list = []
    ok = True
    try:
        for fmt in a.formats:
            for m in a.minutes:
                run(m, a.repeat, False, fmt, base, rows)
        if base is not None and a.golden:
            ok = golden(base)
    finally:
        if base is not None:
            base.close()
    if base is not None and rows:
        print(f"\nload average now {os.getloadavg()[0]:.1f}")
        print("| take | code | wall (best) | wall (median) | CPU (best) | peak RSS | same bytes |")
        print("|---|---|---|---|---|---|---|")
        for take, w, wall, wmed, cpu, rss, same in rows:
            print(f"| {take} | {w} | {wall:.2f} s | {wmed:.2f} s | {cpu:.2f} s | {rss:.0f} MB | "
                  f"{'yes' if same else 'NO'} |")
    if not ok:
        raise SystemExit(1)
    if not a.no_stages:
        print("\nstages, longest first (this process keeps its peak):")
        for fmt in a.formats:
            for m in sorted(a.minutes, reverse=True):
                run(m, 0, True, fmt)


if __name__ == "__main__":
    main()
