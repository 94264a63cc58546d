"""Skin weights, warm (issue 22: 30k vertices <= 1 s), side by side with the bone heat they
replaced.

What it times: ``armature.rig.weights.bind_skin`` in one process after a first call has
compiled its kernels (as a worker runs it), on

- the generated mannequin at ~30k vertices (one closed piece),
- the same body with its head cut off at the neck (two open pieces) and 60 small separate
  plates on it (the open, multi-piece kind of game character), and
- with ``--dev``: every development character with artist weights (``skin.npz``).

Beside it, the bone-heat weights of the previous main (Baran & Popović on the mesh, or on
a closed envelope for open and multi-piece meshes), loaded from git (``--baseline REV``,
default 4d88239) so that nothing of it ships in the product. Prints wall and CPU seconds
(median of ``--repeat`` runs) and the load average (the machine is shared: CPU seconds are
the steadier figure).

usage: python bench/skin_weights.py [--dev] [--repeat 3] [--baseline REV] [--no-baseline]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from armature.rig.weights import bind_skin  # noqa: E402
from armature.synthetic.mannequin import make_mannequin  # noqa: E402
from tests.test_rig_weights import skeleton_of_mannequin  # noqa: E402


def baseline_module(rev: str):
    """The previous ``armature/rig/weights.py`` (bone heat) as a module, from git."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:armature/rig/weights.py"],
                         check=True, capture_output=True, text=True).stdout
    d = Path(tempfile.mkdtemp(prefix="heat-"))
    (d / "heat_weights.py").write_text(src)
    spec = importlib.util.spec_from_file_location("heat_weights", d / "heat_weights.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def pieces_character(m):
    """The mannequin with its head cut off at the neck (two open pieces) and 60 small
    plates (closed boxes) on its surface."""
    import trimesh

    v, f = m.vertices, m.faces
    c = v[f].mean(axis=1)
    neck = m.joints["Neck"]
    band = (np.abs(c[:, 1] - neck[1]) < 0.01) & (np.linalg.norm((c - neck)[:, [0, 2]], axis=1) < 0.15)
    f = f[~band]
    rng = np.random.default_rng(0)
    parts_v, parts_f, n = [v], [f], len(v)
    box = trimesh.creation.box([0.02, 0.02, 0.004])
    for i in rng.choice(len(v), 60, replace=False):
        parts_v.append(np.asarray(box.vertices) + v[i])
        parts_f.append(np.asarray(box.faces) + n)
        n += len(box.vertices)
    return np.vstack(parts_v), np.vstack(parts_f)


def timed(fn, repeat):
    walls, cpus, out = [], [], None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return float(np.median(walls)), float(np.median(cpus)), out


def dev_cases():
    data = Path(os.environ.get("ARMATURE_SHARED_DATA", ROOT.parent / "shared" / "data"))
    spec = importlib.util.spec_from_file_location("score_skin",
                                                  data.parent / "tools" / "score_skin.py")
    score = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(score)
    names = score.armature_names()
    for case in score.default_cases():
        gt, V, F, *_rest = score.load_case(case)
        _Wa, _has, present, ends = _rest
        _, _, skel = score.case_skeleton(gt, present, ends, names)
        yield case.name, V, F, skel


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dev", action="store_true", help="also every development character")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", default="4d88239", help="git revision of the bone heat")
    ap.add_argument("--no-baseline", action="store_true")
    a = ap.parse_args(argv)
    print("load average:", open("/proc/loadavg").read().split()[:3])
    heat = None if a.no_baseline else baseline_module(a.baseline)
    m = make_mannequin("a", target_vertices=30000, resolution=300)
    sk = skeleton_of_mannequin(m)
    cases = [("mannequin, closed", m.vertices, m.faces, sk),
             ("mannequin, neck cut, 60 plates", *pieces_character(m), sk)]
    if a.dev:
        cases += list(dev_cases())
    bind_skin(cases[0][1], cases[0][2], sk)  # compile the kernels (a worker's first job)
    print(f"{'character':30s} {'verts':>6s} {'pieces':>6s} | {'voxel binding':>20s} | "
          f"{'bone heat (' + a.baseline + ')':>22s}")
    print(f"{'':30s} {'':6s} {'':6s} | {'wall s':>9s} {'cpu s':>9s} | {'wall s':>10s} {'cpu s':>10s}")
    worst = 0.0
    for name, V, F, skel in cases:
        w, c, b = timed(lambda V=V, F=F, skel=skel: bind_skin(V, F, skel), a.repeat)
        if len(V) >= 25000:
            worst = max(worst, w)
        row = (f"{name:30s} {len(V):6d} {b.report['pieces']:6d} | {w:9.3f} {c:9.3f} |")
        if heat is not None:
            hw, hc, _ = timed(lambda V=V, F=F, skel=skel: heat.skin_weights(V, F, skel),
                              max(1, a.repeat // 2))
            row += f" {hw:10.3f} {hc:10.3f}"
        print(row, flush=True)
    print(f"30k vertices, warm: {worst:.3f} s wall (budget 1.0 s: "
          f"{'PASS' if worst <= 1.0 else 'FAIL'})")


if __name__ == "__main__":
    main()
