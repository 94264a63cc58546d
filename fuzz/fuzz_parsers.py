"""Coverage-guided fuzzing of Armature's parsers with atheris (libFuzzer).

    .venv/bin/python fuzz/fuzz_parsers.py TARGET [libFuzzer options] [CORPUS_DIR ...]

TARGET is one of: bvh, recording, mesh-obj, mesh-ply, mesh-off, mesh-stl, mesh-glb,
mesh-gltf. Each input either parses or raises ``armature.errors.ArmatureError`` with a
one-line message; any other exception (or a crash, hang, or out-of-memory) is a finding,
and libFuzzer writes the input to ``crash-<sha1>`` in the working directory. See
fuzz/README.md for seeds, time limits and replaying findings.
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

import atheris

with atheris.instrument_imports(include=["armature"]):
    from armature.bvh import parse_bvh
    from armature.errors import ArmatureError
    from armature.kinect import read_recording
    from armature.mesh import load_mesh

TARGETS = ("bvh", "recording", "mesh-obj", "mesh-ply", "mesh-off", "mesh-stl", "mesh-glb",
           "mesh-gltf")
# Readers take paths: inputs go through one scratch file (in RAM when /dev/shm exists).
_SCRATCH = Path(tempfile.mkdtemp(prefix="armature-fuzz-",
                                 dir="/dev/shm" if os.path.isdir("/dev/shm") else None))
# Small limits keep every input's work bounded (the limits themselves are tested elsewhere).
_LIMITS = {"max_vertices": 200_000, "max_faces": 200_000, "max_bytes": 8 * 1024 * 1024}


def _check(msg: str) -> None:
    if not msg or "\n" in msg:
        raise AssertionError(f"an error message must be one non-empty line: {msg!r}")


def make_target(target: str):
    if target == "bvh":
        def one(data: bytes) -> None:
            try:
                parse_bvh(data, source="fuzz.bvh")
            except ArmatureError as e:
                _check(str(e))
        return one
    if target == "recording":
        def one(data: bytes) -> None:
            fdp = atheris.FuzzedDataProvider(data)
            ext = fdp.PickValueInList([".csv", ".txt", ".json", ".skeleton"])
            p = _SCRATCH / f"rec{ext}"
            p.write_bytes(fdp.ConsumeBytes(fdp.remaining_bytes()))
            try:
                read_recording(p)
            except ArmatureError as e:
                _check(str(e))
        return one
    if target.startswith("mesh-"):
        p = _SCRATCH / f"mesh.{target[5:]}"

        def one(data: bytes) -> None:
            p.write_bytes(data)
            try:
                m = load_mesh(p, **_LIMITS)
            except ArmatureError as e:
                _check(str(e))
                return
            f = m.faces
            if len(f) and (f.min() < 0 or f.max() >= len(m.vertices)):
                raise AssertionError("face index out of range in a loaded mesh")
        return one
    raise SystemExit(f"unknown target {target!r}; choose one of {', '.join(TARGETS)}")


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in TARGETS:
        raise SystemExit(__doc__)
    target = sys.argv.pop(1)
    one = make_target(target)

    def test_one_input(data: bytes) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            one(data)

    atheris.Setup(sys.argv, test_one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
