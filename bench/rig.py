"""Skin weights + GLB for a ~15k-vertex mesh with a 1,000-frame motion (issue 8: <= 3 s).

Mesh: the synthetic mannequin at ~15k vertices (closed: diffused on itself) and, second,
the same body cut in two open pieces at the neck (through the envelope proxy). Motion: 1,000 frames of
smooth joint waves at 30 fps. Prints wall times per stage (the one-time import of the
geometry libraries is printed apart); the machine is shared, so run it a few times and
note the load (printed from /proc/loadavg).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from armature.bvh.model import Motion  # noqa: E402
from armature.rig.gltf import export_glb  # noqa: E402
from armature.rig.weights import skin_weights  # noqa: E402
from armature.synthetic.mannequin import make_mannequin  # noqa: E402
from tests.test_rig_weights import skeleton_of_mannequin  # noqa: E402


def wave(sk, frames=1000, fps=30.0):
    t = np.arange(frames) / fps
    ang = 35 * np.sin(2 * np.pi * (t[:, None] * 0.5 + 0.07 * np.arange(sk.num_joints)))
    eul = np.stack([ang, 0.5 * ang, 0.3 * ang], axis=2).reshape(-1, 3)
    rot = Rotation.from_euler("ZXY", eul, degrees=True).as_quat().reshape(frames, -1, 4)
    tr = np.tile(sk.offsets, (frames, 1, 1))
    tr[:, 0, 2] += 0.8 * t
    return Motion(sk, 1 / fps, rot, tr)


def run(label, v, f, sk, motion, out):
    t0 = time.perf_counter()
    idx, w = skin_weights(v, f, sk)
    t1 = time.perf_counter()
    export_glb(out, v, f, sk, idx, w, motion=motion)
    t2 = time.perf_counter()
    size = os.path.getsize(out) / 1e6
    print(f"{label:28s} V={len(v):6d} F={len(f):6d} frames={motion.num_frames}: "
          f"weights {t1 - t0:5.2f} s  glb {t2 - t1:5.2f} s  total {t2 - t0:5.2f} s  "
          f"({size:.1f} MB)")
    return t2 - t0


def main():
    print("load average:", open("/proc/loadavg").read().split()[:3])
    t = time.perf_counter()
    import pygltflib  # noqa: F401
    import qdldl  # noqa: F401
    import robust_laplacian  # noqa: F401
    import trimesh  # noqa: F401

    print(f"imports (trimesh, embree, robust_laplacian, qdldl, pygltflib; once per process): "
          f"{time.perf_counter() - t:.2f} s — not counted below")
    m = make_mannequin("a", target_vertices=15000, resolution=220)
    sk = skeleton_of_mannequin(m)
    motion = wave(sk)
    with tempfile.TemporaryDirectory() as d:
        total = run("closed mannequin", m.vertices, m.faces, sk, motion, Path(d) / "a.glb")
        neck = m.joints["Neck"][1]
        fy = m.vertices[m.faces][:, :, 1]
        keep = ~((fy > neck - 0.01) & (fy < neck + 0.01)).any(axis=1)  # a gap: two open pieces
        run("open (neck cut), via proxy", m.vertices, m.faces[keep], sk, motion, Path(d) / "b.glb")
    print(f"budget 3.0 s: {'PASS' if total <= 3.0 else 'FAIL'} ({total:.2f} s)")


if __name__ == "__main__":
    main()
