"""The rigged GLB of every character in ../shared/data (issue 13): what the glTF
placement chose and what came out.

For each mesh (meshes/*.glb|gltf|obj and dev/raw/*.glb|gltf) the skeleton is built and the
rigged GLB written (`armature.rig.rig_file`), then read back: the detected up/forward,
the unit and scale applied, the GLB's height (metres, along +Y), its lowest point, the
hips' horizontal distance from the origin, materials and textures kept, and the Khronos
validator's error/warning counts. Characters the skeleton builder refuses are listed
with the reason.

    .venv/bin/python bench/gltf_outputs.py [--only NAME]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from armature.errors import ArmatureError
from armature.rig import rig_file
from armature.rig.validate import validate_glb, validator_available
from armature.shared_data import shared_data_dir


def inputs(root: Path) -> list[tuple[Path, str | None]]:
    out = [(root / "meshes" / "CesiumMan.glb", None), (root / "meshes" / "makehuman_base.obj", "body"),
           (root / "meshes" / "Quaternius_Adventurer.gltf", None)]
    raw = root / "dev" / "raw"
    if raw.is_dir():
        out += [(p, None) for p in sorted(raw.iterdir()) if p.suffix.lower() in (".glb", ".gltf")]
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", default=None)
    args = ap.parse_args()
    root = shared_data_dir()
    if root is None:
        print("no shared data folder")
        return 1
    import pygltflib

    print(f"{'character':42} {'up':>6} {'fwd':>6} {'unit':>5} {'scale':>8} {'height':>7} "
          f"{'min y':>8} {'hips xz':>8} {'mat':>4} {'tex':>4} {'err/warn':>8} {'s':>5}")
    for path, part in inputs(root):
        if args.only and args.only not in path.name:
            continue
        t0 = time.perf_counter()
        try:
            rig = rig_file(path, part=part)
            data = rig.glb_bytes()
        except ArmatureError as e:
            print(f"{path.name[:42]:42} refused: {str(e)[:90]}")
            continue
        g = pygltflib.GLTF2.load_from_bytes(data)
        blob = g.binary_blob()
        parts = []
        for prim in g.meshes[0].primitives:  # one per material
            a = g.accessors[prim.attributes.POSITION]
            bv = g.bufferViews[a.bufferView]
            parts.append(np.frombuffer(blob, np.float32, a.count * 3, bv.byteOffset).reshape(-1, 3))
        pos = np.concatenate(parts)
        hips = np.asarray(g.nodes[g.skins[0].joints[0]].translation)
        gl = rig.report["gltf"]
        if validator_available():
            with tempfile.NamedTemporaryFile(suffix=".glb") as f:
                f.write(data)
                f.flush()
                iss = validate_glb(f.name)["issues"]
            ev = f"{iss['numErrors']}/{iss['numWarnings']}"
        else:
            ev = "n/a"
        print(f"{path.name[:42]:42} {gl['up'][:6]:>6} {gl['forward'][:6]:>6} {str(gl['unit']):>5} "
              f"{gl['scale']:8.4g} {np.ptp(pos[:, 1]):7.3f} {pos[:, 1].min():8.1e} "
              f"{np.hypot(hips[0], hips[2]):8.1e} {len(g.materials):4d} {len(g.images):4d} "
              f"{ev:>8} {time.perf_counter() - t0:5.1f}")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
