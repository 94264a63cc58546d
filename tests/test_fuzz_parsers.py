"""Property tests for every parser (issue 9, item 3): whatever bytes arrive, a reader
either returns a well-formed result or raises an ``ArmatureError`` with a one-line
message naming the file; nothing else escapes (no IndexError, no numpy warning turned
error, no hang). Inputs are valid seed files mutated by hypothesis (byte flips, cuts,
splices, duplicated lines, number swaps) plus raw random bytes.

Bounded for the normal suite: ``ARMATURE_FUZZ_EXAMPLES`` (default 120) examples per
parser, no deadline. Longer coverage-guided runs are the atheris harnesses in ``fuzz/``.
"""

from __future__ import annotations

import base64
import json
import os
import re
import struct
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armature.errors import ArmatureError
from tests.test_bad_input_corpus import BVH_OK, v2_csv

EXAMPLES = int(os.environ.get("ARMATURE_FUZZ_EXAMPLES", "120"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])

_NUM = re.compile(rb"-?\d+(\.\d+)?(e[-+]?\d+)?")
_WEIRD_NUMBERS = [b"nan", b"inf", b"-inf", b"1e309", b"-0", b"99999999999999999999", b"",
                  b"0x10", b"1,5", b"4294967296", b"-1", b"3.4e38"]


@st.composite
def mutated(draw, seed: bytes) -> bytes:
    """``seed`` after a few structure-aware and blind mutations."""
    data = bytearray(seed)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "dup_line", "drop_line", "number",
                                   "truncate", "splice"]))
        n = len(data)
        if op == "flip" and n:
            i = draw(st.integers(0, n - 1))
            data[i] = draw(st.integers(0, 255))
        elif op == "cut" and n:
            i = draw(st.integers(0, n - 1))
            del data[i:i + draw(st.integers(1, 64))]
        elif op == "insert":
            i = draw(st.integers(0, n))
            data[i:i] = draw(st.binary(min_size=1, max_size=32))
        elif op in ("dup_line", "drop_line"):
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            if op == "dup_line":
                lines[k:k] = [lines[k]] * draw(st.integers(1, 3))
            else:
                del lines[k]
            data = bytearray(b"\n".join(lines))
        elif op == "number":
            spans = [m.span() for m in _NUM.finditer(bytes(data[:4096]))]
            if spans:
                a, b = draw(st.sampled_from(spans))
                data[a:b] = draw(st.sampled_from(_WEIRD_NUMBERS))
        elif op == "truncate" and n:
            del data[draw(st.integers(0, n - 1)):]
        elif op == "splice" and n:
            a = draw(st.integers(0, n - 1))
            chunk = bytes(data[a:a + draw(st.integers(1, 200))])
            i = draw(st.integers(0, len(data)))
            data[i:i] = chunk
    return bytes(data)


def inputs(seed: bytes):
    return st.one_of(mutated(seed), st.binary(max_size=512))


def expect_clean(fn, path: Path):
    """Run ``fn()``: a result, or an ArmatureError whose message is one line naming the file."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return fn()
        except ArmatureError as e:
            msg = str(e)
            assert msg and "\n" not in msg, repr(msg)
            assert path.name in msg or "format" in msg.lower(), msg
            return None


# -- BVH --------------------------------------------------------------------------------

@FUZZ
@given(data=inputs(BVH_OK.encode()))
def test_bvh_parser(tmp_path, data):
    from armature.bvh import read_bvh

    p = tmp_path / "f.bvh"
    p.write_bytes(data)
    m = expect_clean(lambda: read_bvh(p), p)
    if m is not None:
        names = m.skeleton.names
        assert len(names) == len(set(names)) >= 1
        assert m.frame_time > 0 and np.isfinite(m.frame_time)
        assert m.num_frames >= 1


# -- recordings: every reader, seeded with a valid file of its own format ----------------

@lru_cache
def _recording_seeds() -> dict[str, tuple[str, bytes]]:
    import tempfile

    from armature.kinect import read_recording
    from armature.kinect.writers import format_recording

    d = Path(tempfile.mkdtemp(prefix="fuzz-seed-"))
    src = d / "seed.csv"
    src.write_text(v2_csv(12))
    rec = read_recording(src)
    ext = {"kinect-v2-csv": ".csv", "kinect-v1-text": ".txt", "msr-action3d": ".txt",
           "azure-json": ".json", "ntu-skeleton": ".skeleton", "generic-csv": ".csv",
           "generic-json": ".json"}
    out = {}
    for fmt, e in ext.items():
        try:
            out[fmt] = (e, format_recording(rec, fmt).encode())
        except ArmatureError:  # a writer that cannot hold this recording's joints
            continue
    return out


RECORDING_FORMATS = ["kinect-v2-csv", "kinect-v1-text", "msr-action3d", "azure-json",
                     "ntu-skeleton", "generic-csv", "generic-json"]


@pytest.mark.parametrize("fmt", RECORDING_FORMATS)
def test_recording_readers(tmp_path, fmt):
    from armature.kinect import read_recording

    seeds = _recording_seeds()
    if fmt not in seeds:
        pytest.skip(f"no writer for {fmt}")
    ext, seed = seeds[fmt]

    @FUZZ
    @given(data=inputs(seed), forced=st.booleans())
    def run(data, forced):
        p = tmp_path / f"rec{ext}"
        p.write_bytes(data)
        rec = expect_clean(lambda: read_recording(p, format=fmt if forced else "auto"), p)
        if rec is not None:
            F, J = rec.positions.shape[:2]
            assert rec.positions.shape[2] == 3 and rec.confidence.shape[:2] == (F, J)
            assert len(rec.parents) == J and len(rec.timestamps) == F
            assert np.all(rec.parents < J)

    run()


def test_motion_conversion_of_mutated_recordings(tmp_path):
    """The whole motion path (reader + solver), not only the reader."""
    from armature.motion import convert_file

    ext, seed = _recording_seeds()["kinect-v2-csv"]

    @settings(max_examples=max(10, EXAMPLES // 6), deadline=None, derandomize=True, database=None)
    @given(data=mutated(seed))
    def run(data):
        p = tmp_path / f"rec{ext}"
        p.write_bytes(data)
        got = expect_clean(lambda: convert_file(p), p)
        if got is not None:
            motion, report = got
            assert np.isfinite(motion.rotations).all() and np.isfinite(motion.translations).all()
            assert motion.num_frames >= 1

    run()


# -- meshes --------------------------------------------------------------------------------

@lru_cache
def _mesh_seeds() -> dict[str, bytes]:
    import io

    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1)
    out = {}
    for e in ("obj", "ply", "off", "stl", "glb"):
        buf = io.BytesIO()
        kw = {"encoding": "ascii"} if e == "ply" else {}
        m.export(buf, file_type=e, **kw)
        out[e] = buf.getvalue()
    out["stl_ascii"] = trimesh.exchange.stl.export_stl_ascii(m).encode()
    out["gltf"] = _glb_to_gltf(out["glb"])
    return out


def _glb_to_gltf(glb: bytes) -> bytes:
    """A .gltf with its buffer embedded as a data: URI, from a GLB."""
    (jlen,) = struct.unpack_from("<I", glb, 12)
    doc = json.loads(glb[20:20 + jlen])
    off = 20 + jlen
    (blen,) = struct.unpack_from("<I", glb, off)
    binary = glb[off + 8:off + 8 + blen]
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(binary).decode()
    return json.dumps(doc).encode()


@pytest.mark.parametrize("kind", ["obj", "ply", "off", "stl", "stl_ascii", "glb", "gltf"])
def test_mesh_readers(tmp_path, kind):
    from armature.mesh import load_mesh

    seed = _mesh_seeds()[kind]
    ext = kind.split("_")[0]

    @FUZZ
    @given(data=inputs(seed))
    def run(data):
        p = tmp_path / f"m.{ext}"
        p.write_bytes(data)
        mesh = expect_clean(lambda: load_mesh(p, max_vertices=100_000, max_faces=100_000), p)
        if mesh is not None:
            v, f = mesh.vertices, mesh.faces
            assert v.ndim == 2 and v.shape[1] == 3 and np.isfinite(v).all()
            assert f.ndim == 2 and f.shape[1] == 3 and len(f) >= 1
            assert f.min() >= 0 and f.max() < len(v)

    run()


def test_gltf_index_out_of_range(tmp_path):
    from armature.mesh import load_mesh

    doc = json.loads(_mesh_seeds()["gltf"])
    prim = doc["meshes"][0]["primitives"][0]
    view = doc["bufferViews"][doc["accessors"][prim["indices"]]["bufferView"]]
    uri = doc["buffers"][0]["uri"]
    head, b64 = uri.split(",", 1)
    raw = bytearray(base64.b64decode(b64))
    start = view.get("byteOffset", 0)
    raw[start:start + 4] = b"\xff\xff\x00\x00"  # first index far past the vertex count
    doc["buffers"][0]["uri"] = head + "," + base64.b64encode(bytes(raw)).decode()
    p = tmp_path / "bad_index.gltf"
    p.write_text(json.dumps(doc))
    with pytest.raises(ArmatureError) as e:
        load_mesh(p)
    assert "bad_index.gltf" in str(e.value)


@FUZZ
@given(v=st.lists(st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=32)] * 3),
                  min_size=0, max_size=12),
       f=st.lists(st.tuples(*[st.integers(-3, 15)] * 3), min_size=0, max_size=12))
def test_mesh_from_arrays(v, f):
    from armature.mesh import mesh_from_arrays

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            m = mesh_from_arrays(np.array(v, dtype=np.float64).reshape(-1, 3),
                                 np.array(f, dtype=np.int64).reshape(-1, 3), source="arrays")
        except ArmatureError as e:
            assert "\n" not in str(e)
            return
    assert np.isfinite(m.vertices).all() and m.faces.min() >= 0 and m.faces.max() < len(m.vertices)


# -- the service's own parsing of client-controlled strings ----------------------------------

@FUZZ
@given(raw=st.one_of(st.text(max_size=300), st.binary(max_size=300).map(lambda b: b.decode("latin-1"))))
def test_upload_names_are_harmless(raw):
    from app.api.uploads import ascii_name, display_name

    name = display_name(raw, "fallback.bin")
    assert 0 < len(name) <= 200
    assert "/" not in name and "\\" not in name and "\r" not in name and "\n" not in name
    assert name not in (".", "..") and not name.startswith(".")
    assert all(ch.isprintable() for ch in name)
    assert re.fullmatch(r"[A-Za-z0-9._ ()+\-]+", ascii_name(name))


def test_gltf_scene_index_out_of_range(tmp_path):
    """Found by fuzz/fuzz_parsers.py mesh-gltf (an IndexError escaped)."""
    from armature.mesh import load_mesh

    doc = json.loads(_mesh_seeds()["gltf"])
    for bad in (5, -1, True, "0"):
        p = tmp_path / "bad_scene.gltf"
        p.write_text(json.dumps({**doc, "scene": bad}))
        with pytest.raises(ArmatureError, match="bad_scene.gltf: 'scene'"):
            load_mesh(p)
    p.write_text(json.dumps({**doc, "scene": None}))
    assert len(load_mesh(p).faces) == 80


@pytest.mark.parametrize("what", ["mesh", "motion"])
def test_fbx_reader(tmp_path, what):
    """ufbx runs in a child process: whatever the bytes, a result or one clean line."""
    from armature.fbx import read_fbx_motion
    from armature.mesh import load_mesh
    from tests.fbx_gen import fbx_text

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    seed = fbx_text(v, f, bones=(("Hips", None, (0, 1, 0)), ("Spine", "Hips", (0, 1, 0))),
                    spin=("Spine", 30)).encode()

    @settings(FUZZ, max_examples=max(5, EXAMPLES // 8))  # a child process per example
    @given(data=inputs(seed))
    def run(data):
        p = tmp_path / "x.fbx"
        p.write_bytes(data)
        if what == "mesh":
            mesh = expect_clean(lambda: load_mesh(p, max_vertices=100_000, max_faces=100_000), p)
            if mesh is not None:
                assert mesh.faces.min() >= 0 and mesh.faces.max() < len(mesh.vertices)
        else:
            got = expect_clean(lambda: read_fbx_motion(p, max_frames=10_000), p)
            if got is not None:
                assert np.isfinite(got[0].rotations).all()

    run()
