"""Curve-skeleton benchmark: armature vs skeletor vs CGAL, side by side (run by hand).

    .venv/bin/python bench/curve_skeleton.py                 # all meshes, all methods
    .venv/bin/python bench/curve_skeleton.py --meshes makehuman elephant_x2
    .venv/bin/python bench/curve_skeleton.py --solvers       # contraction solver timings

Each (method, mesh) runs in its own subprocess so the peak memory (ru_maxrss, which
includes the interpreter and imports) belongs to that run alone; the time is the
computation only (mesh already loaded); for armature "time" is a cold first call in a
fresh process (imports included, as for one CLI run) and "warm" a second call (as in
the long-running service). Leaves and components are counted on the
result as a graph (CGAL's polylines are welded at shared end points).

Baselines, only in the ``bench`` extra and imported only here: skeletor
(``pre.contract`` + ``skeletonize.by_vertex_clusters``) and CGAL's mean-curvature-flow
skeleton (``compas_cgal.skeletonization.mesh_skeleton``). A baseline that is not
installed or fails is reported as such. Timings on this machine are noisy: it has 2
cores shared with other processes; the load average is printed with the table, and
the CPU time of the measured process (``time.process_time``; all methods run single-
threaded here) is shown beside the wall time as the load-independent figure.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

MESHES = [
    "makehuman",
    "quaternius_gltf",
    "makehuman_obj_all",
    "cesiumman",
    "quaternius_adventurer",
    "elephant",
    "mannequin_t",
    "makehuman_x1",
    "elephant_x2",
]
METHODS = ["armature", "skeletor", "cgal"]


def build_mesh(name: str):
    """(vertices, faces, description) of a named benchmark mesh."""
    import numpy as np

    from armature.mesh import load_mesh
    from armature.shared_data import shared_data_dir

    if name.startswith("mannequin"):
        from armature.synthetic import make_mannequin

        m = make_mannequin(name.split("_")[1])
        return m.vertices, m.faces, "synthetic"
    d = shared_data_dir()
    if d is None:
        raise SystemExit("shared data folder is absent")
    if name == "quaternius_gltf":  # 70 open pieces as stored in the glTF
        m = load_mesh(d / "meshes" / "Quaternius_Adventurer.gltf")
        return m.vertices, m.faces, f"{m.pieces} pieces"
    if name == "makehuman_obj_all":  # the skin plus every helper group (154 pieces)
        m = load_mesh(d / "meshes" / "makehuman_base.obj")
        return m.vertices, m.faces, f"{m.pieces} groups"
    base, _, times = name.partition("_x")
    m = load_mesh(d / "cases" / base / "mesh.ply")
    v, f = m.vertices, m.faces
    if times:
        import trimesh

        for _ in range(int(times)):
            v, f = trimesh.remesh.subdivide(v, f)  # midpoint: 4x faces, closed stays closed
        return np.asarray(v), np.asarray(f), f"{base} subdivided x{times}"
    return v, f, "shared case"


def graph_stats(nodes, edges) -> dict:
    import numpy as np
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(nodes)
    if n == 0:
        return {"nodes": 0, "leaves": 0, "components": 0, "cycles": 0}
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    g = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    c = int(connected_components(g, directed=False)[0])
    deg = np.bincount(edges.reshape(-1), minlength=n)
    return {"nodes": n, "leaves": int((deg == 1).sum()), "components": c, "cycles": int(len(edges) - n + c)}


def run_armature(v, f):
    from armature.curve_skeleton import compute_curve_skeleton
    from armature.mesh import mesh_from_arrays

    mesh = mesh_from_arrays(v, f)
    t = time.perf_counter()
    c = time.process_time()
    s = compute_curve_skeleton(mesh)  # again, warm: imports and first-call costs paid
    out = graph_stats(s.nodes, s.edges)
    out["stages"] = {k: round(x, 3) for k, x in s.stats["seconds"].items()}
    out["warm_seconds"] = time.perf_counter() - t
    out["warm_cpu"] = time.process_time() - c
    return out


def run_skeletor(v, f):
    import numpy as np
    import skeletor as sk
    import trimesh

    mesh = trimesh.Trimesh(v, f, process=True)
    diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    cont = sk.pre.contract(mesh, epsilon=1e-4, iter_lim=10, progress=False)
    skel = sk.skeletonize.by_vertex_clusters(cont, sampling_dist=0.02 * diag, progress=False)
    return graph_stats(skel.vertices, skel.edges)


def run_cgal(v, f):
    import numpy as np
    from compas_cgal.skeletonization import mesh_skeleton

    lines = mesh_skeleton((np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)))
    pts = np.array([p for seg in lines for p in seg], dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return graph_stats([], [])
    key = np.round(pts / (1e-9 + np.abs(pts).max()) * 1e7).astype(np.int64)
    _, idx = np.unique(key, axis=0, return_inverse=True)
    e = idx.reshape(-1, 2)
    e = np.unique(np.sort(e[e[:, 0] != e[:, 1]], axis=1), axis=0)
    return graph_stats(np.zeros((int(idx.max()) + 1, 3)), e)


def worker(method: str, mesh: str) -> None:
    v, f, _ = build_mesh(mesh)
    fn = {"armature": run_armature, "skeletor": run_skeletor, "cgal": run_cgal}[method]
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    c = time.process_time()
    try:
        if method == "armature":  # cold run first: includes the imports, like a CLI call
            from armature.curve_skeleton import compute_curve_skeleton
            from armature.mesh import mesh_from_arrays

            compute_curve_skeleton(mesh_from_arrays(v, f))
            cold, cold_cpu = time.perf_counter() - t, time.process_time() - c
        out = fn(v, f)
        out["seconds"] = cold if method == "armature" else time.perf_counter() - t
        out["cpu"] = cold_cpu if method == "armature" else time.process_time() - c
    except ImportError as e:
        out = {"error": f"not installed ({e.name})"}
    except Exception as e:  # a baseline failing is a result, not a crash
        out = {"error": f"{type(e).__name__}: {str(e).splitlines()[0][:80] if str(e) else ''}"}
    out["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["mesh_mb"] = rss0 / 1024
    out["vertices"] = len(v)
    print(json.dumps(out))


def solver_bench() -> None:
    """Per-iteration cost of the Laplacian and of each solver on the MakeHuman proxy."""
    import numpy as np
    import scipy.sparse as sp

    from armature.contraction import contract
    from armature.contraction.iterate import _SPDSolver
    from armature.contraction.laplacian import cotangent_laplacian, robust_laplacian
    from armature.mesh import mesh_from_arrays, prepare_proxy

    v, f, _ = build_mesh("makehuman")
    p = prepare_proxy(mesh_from_arrays(v, f))
    print(f"MakeHuman proxy: {len(p.vertices)} vertices; load average {os.getloadavg()[0]:.1f}")
    V = (p.vertices - p.vertices.mean(0)) / np.sqrt(0.5 * np.linalg.norm(
        np.cross(p.vertices[p.faces[:, 1]] - p.vertices[p.faces[:, 0]],
                 p.vertices[p.faces[:, 2]] - p.vertices[p.faces[:, 0]]), axis=1).sum())  # fmt: skip
    def best(fn, n=5):
        """Minimum CPU time of n calls, ms (the load-independent figure)."""
        out = []
        for _ in range(n):
            c = time.process_time()
            fn()
            out.append(time.process_time() - c)
        return 1000 * min(out)

    print("  (CPU ms, best of 5)")
    for name, lap in (("cotangent", cotangent_laplacian), ("robust", robust_laplacian)):
        print(f"  laplacian {name:9s}: {best(lambda lap=lap: lap(V, p.faces)):6.1f} ms")
    wl = 0.25 * np.sqrt(len(p.faces))
    L = robust_laplacian(V, p.faces).tocsc()
    A = (wl * wl * (L.T @ L) + sp.eye(len(V), format="csc")).tocsc()
    for kind in ("qdldl", "superlu", "pcg"):
        first = best(lambda kind=kind: _SPDSolver(kind).solve(A, V, V), 3 if kind == "pcg" else 5)
        s = _SPDSolver(kind)
        s.solve(A, V, V)
        again = best(lambda s=s: s.solve(A * 1.01, V, V), 3 if kind == "pcg" else 5)
        print(f"  solve {kind:8s} (3 right-hand sides): fresh {first:7.1f} ms, same pattern again {again:7.1f} ms")
    for lapname in ("robust", "cotangent"):
        r = contract(p.vertices, p.faces, laplacian=lapname)
        ratios = ", ".join(f"{h['area_ratio']:.2g}" for h in r.history)
        print(f"  contract laplacian={lapname}: {r.seconds:.2f} s, {r.iterations} it, {r.stop_reason}; area {ratios}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--meshes", nargs="*", default=MESHES)
    ap.add_argument("--methods", nargs="*", default=METHODS)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--solvers", action="store_true", help="time the contraction solvers instead")
    ap.add_argument("--worker", nargs=2, metavar=("METHOD", "MESH"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(*args.worker)
        return
    if args.solvers:
        solver_bench()
        return
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    print(f"load average at start: {os.getloadavg()[0]:.1f} (2 cores)")
    print("| mesh | vertices | method | time s | cpu s | warm s | warm cpu s | peak MB | leaves | components | cycles | note |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for mesh in args.meshes:
        for method in args.methods:
            try:
                p = subprocess.run(
                    [sys.executable, __file__, "--worker", method, mesh],
                    capture_output=True, text=True, timeout=args.timeout, env=env,
                )  # fmt: skip
                lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
                r = json.loads(lines[-1]) if lines else {"error": (p.stderr.strip().splitlines() or ["crashed"])[-1][:80]}
            except subprocess.TimeoutExpired:
                r = {"error": f"timeout {args.timeout:.0f} s"}
            note = r.get("error", "")
            if "stages" in r:
                note = " ".join(f"{k}={x}" for k, x in r["stages"].items() if k != "total")
            t = f"{r['seconds']:.2f}" if "seconds" in r else "-"
            warm = f"{r['warm_seconds']:.2f}" if "warm_seconds" in r else "-"
            cpu = f"{r['cpu']:.2f}" if "cpu" in r else "-"
            wcpu = f"{r['warm_cpu']:.2f}" if "warm_cpu" in r else "-"
            mb = f"{r['peak_mb']:.0f}" if "peak_mb" in r else "-"
            print(
                f"| {mesh} | {r.get('vertices', '-')} | {method} | {t} | {cpu} | {warm} | {wcpu} | {mb} | {r.get('leaves', '-')} "
                f"| {r.get('components', '-')} | {r.get('cycles', '-')} | {note} |",
                flush=True,
            )
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
