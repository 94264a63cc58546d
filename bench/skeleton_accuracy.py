"""Skeleton accuracy (issue 12) on every character with ground truth, as it is and as other
files and tools hand it over: the official scorer's figures per variant, case and joint.

Sets: ``issue`` is ../shared/data/cases and dev/cases (the issue's scorer command);
``fbx`` is dev/fbx/cases (six FBX characters the issue's command leaves out: a check on
characters the rules were not measured on). Variants are bench/skeleton_variants.py's
(mirrored, up-swapped, turned about up, scaled, subdivided, decimated). Each copy is
written as a case folder (mesh.ply, gt.json transformed with it), the installed
``armature skeleton MESH -o OUT --report R`` runs on it (``--jobs`` at a time) and
../shared/tools/score_skeleton.py's own ``score`` scores it.

Prints, per set and variant: characters scored, failures (a human refused, a non-human
given a skeleton), left/right swaps, the mean limb error (% of the height), how many
verdicts were check / unusable, how many characters over 4 % were marked good (silent),
and the worst character; with ``--per-case`` each character's limb error under every variant; and, on
the first variant, each limb joint group's mean |error| across, forward and up in the body
frame, with the mean limb error that removing each group's median offset would leave
(fitted on these same characters: the most a constant correction could gain).

usage: .venv/bin/python bench/skeleton_accuracy.py [--sets issue,fbx]
           [--variants as-is,mirrored,...] [--jobs 2] [--per-case] [--keep DIR] [NAME ...]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from armature.shared_data import shared_data_dir  # noqa: E402
from bench import armature_command, cached_bytecode  # noqa: E402
from bench.skeleton_variants import VARIANTS, axis_vector, make_variant  # noqa: E402

SETS = {"issue": ("cases", "dev/cases"), "fbx": ("dev/fbx/cases",)}
GROUPS = ("Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle")



def scorer(data: Path):
    """The official scorer module (../shared/tools/score_skeleton.py)."""
    tools = data.parent / "tools"
    if not (tools / "score_skeleton.py").is_file():
        sys.exit(f"error: {tools / 'score_skeleton.py'} not found")
    sys.path.insert(0, str(tools))
    import score_skeleton

    return score_skeleton


def write_case(dest: Path, V, F, gt) -> Path:
    import trimesh

    dest.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(V, F, process=False).export(dest / "mesh.ply")
    (dest / "gt.json").write_text(json.dumps(gt))
    return dest


def run_one(case: Path, out: Path) -> tuple[int, str, float]:
    t0 = time.perf_counter()
    r = subprocess.run(armature_command() + ["skeleton", str(case / "mesh.ply"), "-o",
                                    str(out / "out.bvh"), "--report", str(out / "report.json")],
                       capture_output=True, text=True)
    why = (r.stderr or r.stdout).strip().splitlines()
    return r.returncode, why[-1][:140] if why else "", time.perf_counter() - t0


def body_frame_errors(ss, gt: dict, out: Path) -> dict[str, np.ndarray]:
    """Limb joint -> (across outwards, forward, up) error in % of the height, in the
    ground truth's frame where it names one, else the report's."""
    rep = json.loads((out / "report.json").read_text())
    up = np.asarray(rep["up"]["vector"], float)
    fw = np.asarray(rep["forward"]["vector"], float)
    if gt.get("up") and gt.get("forward"):
        up, fw = axis_vector(gt["up"]), axis_vector(gt["forward"])
    left = np.cross(up, fw)
    m = ss.bvhfk.read(str(out / "out.bvh"))
    rest = m.rest_positions()
    errs = {}
    for k in ss.LIMBS:
        if k in gt["joints"]:
            d = 100 * (rest[m.index(ss.BVH_NAME[k])] - np.asarray(gt["joints"][k])) / gt["height"]
            side = 1.0 if k[0] == "L" else -1.0
            errs[k] = np.array([side * d @ left, d @ fw, d @ up])
    return errs


def _verdict(out: Path) -> str | None:
    """The run's verdict (``quality.verdict`` in its report; an unusable skeleton's report
    is written too), None without a report."""
    try:
        return json.loads((out / "report.json").read_text())["quality"]["verdict"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="only these case folders (default: all)")
    ap.add_argument("--sets", default="issue,fbx")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--per-case", action="store_true")
    ap.add_argument("--keep", type=Path, help="keep the copies and outputs in this folder")
    a = ap.parse_args()
    data = shared_data_dir()
    if data is None:
        sys.exit("error: the shared data (../shared/data or $ARMATURE_SHARED_DATA) is absent")
    ss = scorer(data)
    variants = [v for v in a.variants.split(",") if v]
    for v in variants:
        if v not in VARIANTS and not v.startswith("turned:"):
            sys.exit(f"error: unknown variant {v!r} (known: {', '.join(VARIANTS)}, turned:DEG)")
    work = a.keep or Path(tempfile.mkdtemp(prefix="bench_skel_acc_"))
    print(cached_bytecode())
    import trimesh

    jobs = []  # (set, variant, name, case dir, out dir)
    for set_name in a.sets.split(","):
        for sub in SETS[set_name]:
            for src in sorted((data / sub).glob("*/gt.json")):
                name = src.parent.name
                if a.names and name not in a.names:
                    continue
                gt = json.loads(src.read_text())
                mesh = trimesh.load(src.parent / "mesh.ply", process=False)
                for var in variants:
                    made = make_variant(var, mesh.vertices, mesh.faces, gt)
                    if made is None:
                        continue
                    dest = work / var.replace(":", "") / name
                    case = src.parent if var == "as-is" else write_case(dest, *made)
                    out = dest / "out"
                    out.mkdir(parents=True, exist_ok=True)
                    jobs.append((set_name, var, name, case, out))
    t0 = time.perf_counter()
    with cf.ThreadPoolExecutor(a.jobs) as ex:
        runs = list(ex.map(lambda j: run_one(j[3], j[4]), jobs))
    print(f"{len(jobs)} runs in {time.perf_counter() - t0:.0f} s ({a.jobs} at a time)")

    results = {}  # (set, variant) -> {name: dict}
    for (set_name, var, name, case, out), (rc, why, sec) in zip(jobs, runs, strict=True):
        gt = json.loads((case / "gt.json").read_text())
        row = {"sec": sec, "verdict": _verdict(out)}
        if gt.get("negative"):
            row["failed"] = "a skeleton was made for a non-human" if rc == 0 else None
        elif rc != 0:
            row["failed"] = why
        else:
            try:
                row.update(ss.score(case, out / "out.bvh"))
                row["failed"] = None
                if "limb" in row:
                    row["frame"] = body_frame_errors(ss, gt, out)
            except Exception as e:  # a failure is a result too
                row["failed"] = str(e)[:140]
        results.setdefault((set_name, var), {})[name] = row

    print(f"\n{'set':6s} {'variant':11s} {'scored':>6s} {'failed':>6s} {'swapped':>7s} "
          f"{'limb %':>7s} {'cd %':>6s} {'check':>5s} {'unus.':>5s} {'silent>4':>8s}  worst")
    for (set_name, var), rows in results.items():
        limbs = {n: r["limb"] for n, r in rows.items() if r.get("limb") is not None}
        cds = [r["cd"] for r in rows.values() if "cd" in r]
        failed = [n for n, r in rows.items() if r["failed"]]
        swapped = [n for n, r in rows.items() if r.get("lr_swapped")]
        worst = max(limbs, key=limbs.get) if limbs else "-"
        checks = sum(r.get("verdict") == "check" for r in rows.values())
        unusable = sum(r.get("verdict") == "unusable" for r in rows.values())
        # over 4 % of the height off and nobody told: what the verdict must never let by
        silent = [n for n, v in limbs.items() if v > 4.0 and rows[n].get("verdict") == "good"]
        print(f"{set_name:6s} {var:11s} {len(limbs):6d} {len(failed):6d} {len(swapped):7d} "
              f"{np.mean(list(limbs.values())) if limbs else float('nan'):7.2f} "
              f"{np.mean(cds) if cds else float('nan'):6.2f} {checks:5d} {unusable:5d} "
              f"{len(silent):8d}  "
              f"{worst} {limbs.get(worst, float('nan')):.2f}"
              + (f"; failed: {', '.join(failed)}" if failed else "")
              + (f"; swapped: {', '.join(swapped)}" if swapped else "")
              + (f"; silent: {', '.join(silent)}" if silent else ""))
        for n in failed:
            print(f"{'':19s}{n}: {rows[n]['failed']}")

    if a.per_case:
        for set_name in a.sets.split(","):
            names = sorted({n for (s, _), rows in results.items() if s == set_name for n in rows})
            print(f"\n{set_name}: limb % per case" + "".join(f" {v[:10]:>10s}" for v in variants))
            for n in names:
                cells = []
                for v in variants:
                    r = results.get((set_name, v), {}).get(n)
                    mark = {"check": "?", "unusable": "!"}.get(r.get("verdict"), "") \
                        if r is not None else ""
                    cells.append("-" if r is None else f"FAILED{mark}" if r["failed"] else
                                 f"{r['limb']:.2f}{'*' if r.get('lr_swapped') else ''}{mark}"
                                 if "limb" in r else f"cd {r['cd']:.2f}{mark}")
                print(f"  {n[:30]:30s}" + "".join(f" {c:>10s}" for c in cells))
            print("  (* left/right swapped, ? verdict check, ! verdict unusable)")

    first = variants[0]
    for set_name in a.sets.split(","):
        rows = results.get((set_name, first), {})
        frames = {n: r["frame"] for n, r in rows.items() if r.get("frame")}
        if not frames:
            continue
        print(f"\n{set_name}, {first}: mean |error| per joint group, % of the height "
              f"({len(frames)} characters)")
        print(f"  {'group':9s} {'across':>7s} {'forward':>8s} {'up':>6s} {'total':>6s} "
              f"{'median offset (across, fw, up)':>32s}")
        offsets = {}
        for g in GROUPS:
            e = np.array([v for f in frames.values() for k, v in f.items() if k[1:] == g])
            if not len(e):
                continue
            offsets[g] = np.median(e, axis=0)
            print(f"  {g:9s} {np.abs(e[:, 0]).mean():7.2f} {np.abs(e[:, 1]).mean():8.2f} "
                  f"{np.abs(e[:, 2]).mean():6.2f} {np.linalg.norm(e, axis=1).mean():6.2f} "
                  f"{'':>13s}" + " ".join(f"{x:6.2f}" for x in offsets[g]))
        asread = np.mean([np.mean([np.linalg.norm(v) for v in f.values()]) for f in frames.values()])
        fitted = np.mean([np.mean([np.linalg.norm(v - offsets[k[1:]]) for k, v in f.items()])
                          for f in frames.values()])
        print(f"  mean limb {asread:.3f} as read; {fitted:.3f} with each group's median "
              "offset removed (fitted on these characters)")
    if a.keep is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
