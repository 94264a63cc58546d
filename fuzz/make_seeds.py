"""Write small valid seed inputs for every fuzz target under fuzz/seeds/<target>/.

    .venv/bin/python fuzz/make_seeds.py [OUT_DIR]

Generated (no shared data is copied): a two-joint BVH, a Kinect v2 CSV and its conversion
to every other recording format, and an icosphere in every mesh format.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main() -> None:
    from tests.test_bad_input_corpus import BVH_OK, v2_csv
    from tests.test_fuzz_parsers import _mesh_seeds, _recording_seeds

    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "fuzz" / "seeds"
    (out / "bvh").mkdir(parents=True, exist_ok=True)
    (out / "bvh" / "two_joints.bvh").write_text(BVH_OK)
    rec = out / "recording"
    rec.mkdir(exist_ok=True)
    (rec / "kinect-v2.csv").write_text(v2_csv(12))
    for fmt, (ext, data) in _recording_seeds().items():
        (rec / f"{fmt}{ext}").write_bytes(data)
    for kind, data in _mesh_seeds().items():
        d = out / f"mesh-{kind.split('_')[0]}"
        d.mkdir(exist_ok=True)
        (d / f"icosphere-{kind}.{kind.split('_')[0]}").write_bytes(data)
    print(f"seeds in {out}")


if __name__ == "__main__":
    main()
