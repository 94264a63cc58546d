"""Whole `armature skeleton` wall time per shared human (issue 5: <= 1.5 s for 15k vertices;
issue 12: <= 2 s for 30k vertices).

Runs the installed command as a subprocess (process start, imports, loading, curve
skeleton, recognition, placement, BVH writing: what a user waits for) on every human case
in ../shared/data/cases, three development characters and generated ~15k- and ~30k-vertex
mannequins, ``--repeat`` times each,
and prints the best and median wall times, the best CPU time of the child process (user +
system, from getrusage: the load-independent figure on a shared machine) and the per-stage
timings of the report. The load average (from /proc/loadavg) is printed before and after.
``--imports`` also runs the command once under ``python -X importtime`` on the first input
and prints the import time of each top-level package (what process start costs before any
work: numpy, scipy, ...; trimesh and embree should not appear since the numpy PLY reader,
sampling and ray cast replaced them on this path).

``--warm`` (issue 26) times the job as a worker runs it instead: one process, imports done
and compiled kernels loaded by a first job, then ``build_skeleton`` on every development
and issue character (``../shared/data/cases`` and ``dev/cases``) and the mannequins, with
wall and CPU seconds (``time.process_time``) and the stages of the best run. With
``--baseline REV`` a second warm process runs that revision's code (a temporary git
worktree, :class:`bench.Baseline`) beside this tree's, the two taking turns on each
character (so both see the same machine), and the table gives both best wall times, the
speed-up and whether the two BVHs are the same bytes.

usage: .venv/bin/python bench/skeleton.py [--repeat 3] [--imports] [--warm [--baseline REV]]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# a --warm --baseline child runs the baseline's tree (ARMATURE_BENCH_TREE) with this file
sys.path.insert(0, os.environ.get("ARMATURE_BENCH_TREE") or str(Path(__file__).resolve().parents[1]))

from armature.shared_data import shared_data_dir  # noqa: E402
from bench import armature_command, cached_bytecode  # noqa: E402

HUMANS = ["makehuman", "cesiumman", "quaternius_adventurer"]
DEV = ["rigify_sophia", "quaternius_witch_zup", "godot_platformer_robot"]


def load() -> str:
    try:
        return Path("/proc/loadavg").read_text().split()[0]
    except OSError:
        return "?"



def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--imports", action="store_true",
                    help="also print the import time per top-level package (one run)")
    ap.add_argument("--warm", action="store_true",
                    help="time build_skeleton in this process (a warm worker) on every "
                         "development character instead of the command")
    ap.add_argument("--baseline", metavar="REV",
                    help="with --warm: also time that git revision, turn about per character")
    ap.add_argument("--warm-child", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.warm_child:
        return warm_child()
    if a.warm:
        return warm(a.repeat, a.baseline)
    tmp = Path(tempfile.mkdtemp(prefix="bench_skeleton_"))
    print(cached_bytecode())
    inputs = []
    data = shared_data_dir()
    if data is not None:
        inputs += [(name, data / "cases" / name / "mesh.ply") for name in HUMANS]
        # the development characters by other artists: the largest (Sophia, 10k vertices,
        # 42 pieces) and two that the surface reading handles (robe, 960-vertex robot)
        inputs += [(name, data / "dev" / "cases" / name / "mesh.ply") for name in DEV
                   if (data / "dev" / "cases" / name / "mesh.ply").exists()]
    else:
        print("shared data absent: only the mannequins are measured")
    inputs += mannequins(tmp)  # issue 5: <= 1.5 s at 15k; issue 12: <= 2 s at 30k

    print(f"load average before: {load()}  (2 shared cores)")
    print(f"{'input':28s} {'verts':>6s} {'best s':>7s} {'median':>7s} {'cpu s':>6s}  "
          "stages of the best run (s)")
    for name, path in inputs:
        walls, cpus, best_rep = [], [], None
        for _ in range(a.repeat):
            out, rep = tmp / "out.bvh", tmp / "rep.json"
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            r = subprocess.run(armature_command() + ["skeleton", str(path), "-o", str(out),
                                            "--report", str(rep)],
                               capture_output=True, text=True)
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
            if r.returncode != 0:
                print(f"{name:28s} FAILED: {r.stderr.strip()[:120]}")
                break
            report = json.loads(rep.read_text())
            if not walls or wall < min(walls):
                best_rep = report
            walls.append(wall)
        if not walls:
            continue
        t = best_rep["timings"]
        stages = " ".join(f"{k[:-2]}={v:.2f}" for k, v in t.items() if k.endswith("_s"))
        print(f"{name:28s} {best_rep['mesh']['vertices']:6d} {min(walls):7.2f} "
              f"{statistics.median(walls):7.2f} {min(cpus):6.2f}  {stages}")
    if a.imports:
        print_imports(*inputs[0], tmp)
    print(f"load average after: {load()}")
    shutil.rmtree(tmp, ignore_errors=True)


def mannequins(tmp: Path) -> list[tuple[str, Path]]:
    """The generated ~15k- and ~30k-vertex mannequins, written to ``tmp`` as PLY."""
    from armature.synthetic.mannequin import make_mannequin

    out = []
    for n in (15000, 30000):
        m = make_mannequin("a", resolution=150 if n <= 15000 else 220, target_vertices=n)
        mq = tmp / f"mannequin_{n // 1000}k.ply"
        m.to_trimesh().export(mq)
        out.append((f"mannequin ({len(m.vertices)} v)", mq))
    return out


def warm_inputs(tmp: Path) -> list[tuple[str, Path]]:
    """Every character with ground truth, then the two generated mannequins."""
    inputs = []
    data = shared_data_dir()
    if data is not None:
        for folder in (data / "cases", data / "dev" / "cases"):
            for case in sorted(folder.iterdir()):
                if (case / "mesh.ply").exists():
                    inputs.append((case.name, case / "mesh.ply"))
    return inputs + mannequins(tmp)


def warm_child() -> None:
    """A warm worker on stdin: a mesh path per line, a JSON line back per job (wall and
    CPU seconds, the report's timings, whether it retried, the BVH's sha256, or the
    refusal). The first path only warms the process up."""
    import hashlib

    from armature.bvh import format_bvh
    from armature.skeleton import build_skeleton

    first = True
    for line in sys.stdin:
        path = line.strip()
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            res = build_skeleton(path)
        except Exception as e:  # noqa: BLE001 - a refusal (non-human) is a result too
            out = {"error": str(e)[:200]}
        else:
            rep = res.report
            out = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
                   "vertices": rep["mesh"]["vertices"], "timings": rep.get("timings", {}),
                   "retry": bool((rep.get("curve_skeleton") or {}).get("retry")),
                   "sha256": hashlib.sha256(format_bvh(res.motion).encode()).hexdigest()}
        if not first:
            print(json.dumps(out), flush=True)
        first = False


class _Warm:
    """A :func:`warm_child` process of this tree or of a :class:`bench.Baseline`."""

    def __init__(self, base=None):
        env = dict(os.environ)
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")  # as a worker runs its jobs (ARMATURE_WORKER_THREADS)
        python = sys.executable
        if base is not None:
            env = base.env(env)
            env["ARMATURE_BENCH_TREE"] = str(base.tree)
            python = base.python
        self.proc = subprocess.Popen([python, str(Path(__file__).resolve()), "--warm-child"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     env=env, cwd=str(base.tree) if base else None)
        self.warmed = False

    def run(self, path: Path) -> dict:
        if not self.warmed:  # a worker's first job: imports, compiled kernels
            self.proc.stdin.write(f"{path}\n")
            self.warmed = True
        self.proc.stdin.write(f"{path}\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the warm process ended (exit {self.proc.wait()})")
        return json.loads(line)

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def warm(repeat: int, baseline: str | None = None) -> None:
    """build_skeleton in one warm process on every character with ground truth (and in
    a second one of the ``baseline`` revision, taking turns)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_skeleton_warm_"))
    inputs = warm_inputs(tmp)
    base = None
    if baseline:
        from bench import Baseline

        base = Baseline(baseline)
    procs = {"this tree": _Warm()}
    if base is not None:
        procs[f"{base.rev} ({base.commit})"] = _Warm(base)
    try:
        for p in procs.values():
            p.run(inputs[-2][1])  # warm up on the smaller mannequin
        print(f"load average before: {load()}  (2 shared cores)")
        head = f"{'input':28s} {'verts':>6s} {'wall s':>7s} {'cpu s':>6s} {'retry':>5s}"
        if base is not None:
            head += f" {base.rev[:9]:>9s} {'x':>5s} {'same':>4s}"
        print(head + "  stages of this tree's best run (s)")
        for name, path in inputs:
            best: dict[str, dict] = {}
            for i in range(repeat):
                order = list(procs.items()) if i % 2 == 0 else list(procs.items())[::-1]
                for who, p in order:
                    r = p.run(path)
                    if "error" in r or who not in best or r["wall"] < best[who]["wall"]:
                        best[who] = r if who not in best or "error" not in best[who] else best[who]
            mine = best["this tree"]
            if "error" in mine:
                print(f"{name:28s} refused: {mine['error'][:80]}")
                continue
            t = mine["timings"]
            stages = " ".join(f"{k[:-2]}={v:.2f}" for k, v in t.items()
                              if k.endswith("_s") and k != "total_s")
            line = (f"{name:28s} {mine['vertices']:6d} {mine['wall']:7.2f} {mine['cpu']:6.2f} "
                    f"{'yes' if mine['retry'] else '':>5s}")
            if base is not None:
                other = best[f"{base.rev} ({base.commit})"]
                if "error" in other:
                    line += f" {'refused':>9s} {'':>5s} {'no':>4s}"
                else:
                    line += (f" {other['wall']:9.2f} {other['wall'] / mine['wall']:5.2f} "
                             f"{'yes' if other['sha256'] == mine['sha256'] else 'NO':>4s}")
            print(line + f"  {stages}", flush=True)
        print(f"load average after: {load()}")
    finally:
        for p in procs.values():
            p.close()
        if base is not None:
            base.close()
        shutil.rmtree(tmp, ignore_errors=True)


def print_imports(name: str, path: Path, tmp: Path) -> None:
    """Import time (s) per top-level package of one ``armature skeleton`` run, largest first
    (``-X importtime`` self times summed per package; they add up to the import total)."""
    exe = armature_command()[0]
    r = subprocess.run([sys.executable, "-X", "importtime", exe, "skeleton", str(path),
                        "-o", str(tmp / "imports.bvh")], capture_output=True, text=True)
    per: dict[str, float] = {}
    for line in r.stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        self_us, _, module = (x.strip() for x in line[len("import time:"):].split("|"))
        top = module.split(".")[0]
        per[top] = per.get(top, 0.0) + int(self_us) / 1e6
    total = sum(per.values())
    shown = sorted(per.items(), key=lambda kv: -kv[1])[:12]
    print(f"imports of one run on {name}: {total:.2f} s in all; " +
          ", ".join(f"{k} {v:.3f}" for k, v in shown))


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    main()
