"""The bad-input corpus (issue 9): hostile or broken files in every format we accept.

No tests here; ``tests/test_bad_input_cli.py`` and ``tests/test_bad_input_api.py`` feed
every entry to the command line and to the HTTP API. Each entry is built in memory
(nothing copied from ``../shared/data``) and names the words its one-line error must hold,
so a vague "something went wrong" does not pass.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

# A 25-joint Kinect v2 CSV row: timestamp, then (x, y, z, state) per joint, in metres.
_V2_JOINTS = 25


def _v2_row(t: int, rng: np.random.Generator, joints: int = _V2_JOINTS, state: int = 2) -> str:
    base = np.array([[0.0, -0.35, 2.7], [0.0, -0.05, 2.69], [0.0, 0.24, 2.67], [0.0, 0.38, 2.65],
                     [-0.18, 0.13, 2.66], [-0.24, -0.11, 2.66], [-0.23, -0.32, 2.59],
                     [-0.22, -0.38, 2.59], [0.16, 0.13, 2.67], [0.23, -0.13, 2.66],
                     [0.24, -0.33, 2.58], [0.22, -0.36, 2.57], [-0.07, -0.36, 2.66],
                     [-0.1, -0.66, 2.71], [-0.09, -1.0, 2.78], [-0.1, -1.07, 2.72],
                     [0.09, -0.36, 2.67], [0.12, -0.67, 2.72], [0.12, -1.01, 2.79],
                     [0.12, -1.07, 2.73], [0.0, 0.17, 2.67], [-0.22, -0.43, 2.58],
                     [-0.2, -0.38, 2.56], [0.22, -0.42, 2.56], [0.2, -0.37, 2.55]])
    p = base[:joints] + rng.normal(0, 0.002, (joints, 3))
    cells = [str(93798244098 + t * 333333)]
    for x, y, z in p:
        cells += [f"{x:.6f}", f"{y:.6f}", f"{z:.6f}", str(state)]
    return ",".join(cells)


def v2_csv(frames: int = 60, joints: int = _V2_JOINTS, state: int = 2) -> str:
    rng = np.random.default_rng(0)
    return "".join(_v2_row(t, rng, joints, state) + "\n" for t in range(frames))


TRI_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"

BVH_OK = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
0 90 0 0 0 0 0 0 0
1 90 0 5 0 0 10 0 0
"""


def _gltf_with_uri(uri: str) -> str:
    return json.dumps({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": uri, "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0})


def _zip_bytes() -> bytes:
    """A real ZIP archive holding an OBJ (trimesh would unpack it)."""
    import io
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("inner.obj", TRI_OBJ * 100)
    return buf.getvalue()


def _gzip_bytes() -> bytes:
    import gzip

    return gzip.compress(b"ply\nformat ascii 1.0\n" + b"0 " * 10000)


@dataclass(frozen=True)
class Bad:
    name: str        # file name (its suffix selects the reader)
    data: bytes
    words: tuple[str, ...]  # lower-case words the one-line error must contain (any of them)
    kind: str        # "mesh" | "recording" | "bvh"


def _b(s: str | bytes) -> bytes:
    return s.encode() if isinstance(s, str) else s


_PLY_HEAD = ("ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\n"
             "property float z\nelement face {m}\nproperty list uchar int vertex_indices\nend_header\n")

MESHES = [
    *(Bad(f"empty.{e}", b"", ("no vertices", "not a", "not valid", "empty"), "mesh")
      for e in ("obj", "ply", "stl", "off", "glb", "gltf")),
    Bad("garbage.obj", bytes(np.random.default_rng(1).integers(0, 256, 3000, dtype=np.uint8)),
        ("no vertices", "bad vertex", "bad face"), "mesh"),
    Bad("garbage.ply", b"ply\n" + bytes(range(256)) * 4, ("not a ply", "not a readable"), "mesh"),
    Bad("garbage.stl", bytes(np.random.default_rng(2).integers(0, 256, 700, dtype=np.uint8)),
        ("stl",), "mesh"),
    Bad("garbage.off", b"OFF\nhello world\n", ("off",), "mesh"),
    Bad("garbage.glb", b"glTF" + bytes(range(100)), ("glb", "gltf"), "mesh"),
    Bad("garbage.gltf", b"{not json", ("json",), "mesh"),
    Bad("truncated.ply", _b(_PLY_HEAD.format(n=4, m=2) + "0 0 0\n1 0 0\n"), ("truncated", "announces"), "mesh"),
    Bad("truncated.obj", _b("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2"), ("face",), "mesh"),
    Bad("truncated.stl", b"\0" * 80 + struct.pack("<I", 1000) + b"\0" * 100, ("size", "triangles"), "mesh"),
    Bad("truncated.off", b"OFF\n4 2 0\n0 0 0\n1 0 0\n", ("off", "truncated", "announces"), "mesh"),
    Bad("two_billion.ply", _b(_PLY_HEAD.format(n=2_000_000_000, m=1) + "0 0 0\n"), ("limit",), "mesh"),
    Bad("index_far.obj", _b(TRI_OBJ + "f 1 2 999999999999\n"), ("999999999999", "vertices"), "mesh"),
    Bad("index_past.obj", _b(TRI_OBJ + "f 1 2 4\n"), ("vertex 4", "3 vertices"), "mesh"),
    Bad("index_zero.obj", _b(TRI_OBJ + "f 0 1 2\n"), ("index 0",), "mesh"),
    Bad("index_past.ply", _b(_PLY_HEAD.format(n=3, m=1) + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"),
        ("index", "vertex", "face", "refers"), "mesh"),
    Bad("nan.obj", _b("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), ("non-finite",), "mesh"),
    Bad("inf.obj", _b("v 1 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n"), ("non-finite",), "mesh"),
    Bad("nan.ply", _b(_PLY_HEAD.format(n=3, m=1) + "nan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
        ("non-finite",), "mesh"),
    Bad("zero_area.obj", _b("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n"), ("coincide", "zero", "degenerate"), "mesh"),
    Bad("flat_line.obj", _b("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"), ("zero", "degenerate", "area", "human", "flat"), "mesh"),
    Bad("nonmanifold.obj", _b("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 2 5\n"),
        ("human", "manifold", "extremities"), "mesh"),
    Bad("archive.obj", _zip_bytes(), ("archive",), "mesh"),
    Bad("archive.ply", _gzip_bytes(), ("archive",), "mesh"),
    Bad("archive.glb", _zip_bytes(), ("archive",), "mesh"),
    Bad("uri_parent.gltf", _b(_gltf_with_uri("../secret.bin")), ("external", "uri"), "mesh"),
    Bad("uri_absolute.gltf", _b(_gltf_with_uri("/etc/passwd")), ("external", "uri"), "mesh"),
    Bad("uri_file.gltf", _b(_gltf_with_uri("file:///etc/passwd")), ("external", "uri"), "mesh"),
    Bad("uri_http.gltf", _b(_gltf_with_uri("http://127.0.0.1:9/x.bin")), ("external", "uri"), "mesh"),
]

RECORDINGS = [
    *(Bad(f"empty.{e}", b"", ("empty", "not a recognised", "no frames"), "recording")
      for e in ("csv", "txt", "json", "skeleton")),
    Bad("garbage.csv", bytes(np.random.default_rng(3).integers(0, 256, 1000, dtype=np.uint8)),
        ("not a text", "not a recognised"), "recording"),
    Bad("garbage.json", b'{"frames": [1, 2', ("json",), "recording"),
    Bad("garbage.txt", bytes(range(256)) * 2, ("not a text", "not a recognised"), "recording"),
    Bad("garbage.skeleton", b"12\n1\nx y\n", ("line", "frame"), "recording"),
    Bad("truncated.csv", _b(v2_csv(30) + v2_csv(1)[:50] + "\n"), ("line 31", "expected"), "recording"),
    Bad("no_body.csv", _b(v2_csv(60, state=0)), ("no tracked body", "not tracked", "body"), "recording"),
    Bad("no_body.json", _b(json.dumps({"frames": [{"bodies": []}] * 30})),
        ("body", "not a recognised", "no frames"), "recording"),
    Bad("wrong_joints.csv", _b(v2_csv(60, joints=10)), ("joint", "not a recognised", "values"), "recording"),
    Bad("nan.csv", _b(v2_csv(60).replace("0.2", "nan", 50)), ("non-finite", "nan", "not a recognised"),
        "recording"),
]

BVHS = [
    Bad("empty.bvh", b"", ("empty", "hierarchy"), "bvh"),
    Bad("garbage.bvh", bytes(range(256)) * 3, ("hierarchy", "line"), "bvh"),
    Bad("unclosed.bvh", _b(BVH_OK.replace("    }\n  }\n}\n", "    }\n  }\n")), ("brace", "unclosed", "'}'", "line"), "bvh"),
    Bad("extra_brace.bvh", _b(BVH_OK.replace("}\nMOTION", "}\n}\nMOTION")), ("'}'", "line"), "bvh"),
    Bad("short_row.bvh", _b(BVH_OK.replace("1 90 0 5 0 0 10 0 0", "1 90 0 5 0 0")), ("line", "values", "channels"), "bvh"),
    Bad("long_row.bvh", _b(BVH_OK.replace("1 90 0 5 0 0 10 0 0", "1 90 0 5 0 0 10 0 0 7 7")), ("line", "values", "channels"), "bvh"),
    Bad("bad_channels.bvh", _b(BVH_OK.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 4 Zrotation Xrotation Yrotation")),
        ("line", "channel"), "bvh"),
    Bad("nan.bvh", _b(BVH_OK.replace("1 90 0 5", "1 nan 0 5")), ("line", "finite", "nan", "number"), "bvh"),
    Bad("no_motion.bvh", _b(BVH_OK.split("MOTION")[0]), ("motion",), "bvh"),
    Bad("truncated.bvh", _b(BVH_OK[: BVH_OK.index("JOINT Spine") + 30]), ("line", "end of file", "unclosed", "truncated"), "bvh"),
]


def ids(cases: list[Bad]) -> list[str]:
    return [c.name for c in cases]


# -- round 3 (issue 25): sizes derived from the input, joint trees, frame times -------------
# Small files whose header or layout declares work far beyond the limits; each must be
# refused before the memory it declares is allocated (the tests measure the peak).

def _generic_json(joints, frames) -> bytes:
    return json.dumps({"fps": 30, "joints": joints, "frames": frames}).encode()


def _chain(n: int) -> list[dict]:
    return [{"name": "J0", "parent": None}] + [{"name": f"J{i}", "parent": f"J{i - 1}"}
                                               for i in range(1, n)]


def _gltf_skinned(ibm_count: int, joints_count: int | None = None) -> bytes:
    """A rigid triangle plus a skinned one whose inverse bind matrices (and JOINTS_0, when
    ``joints_count``) are accessors with no buffer view declaring that many elements."""
    import base64

    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    uri = "data:application/octet-stream;base64," + base64.b64encode(tri).decode()
    doc = {"asset": {"version": "2.0"},
           "buffers": [{"uri": uri, "byteLength": 36}],
           "bufferViews": [{"buffer": 0, "byteLength": 36}],
           "accessors": [
               {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                "min": [0, 0, 0], "max": [1, 1, 0]},
               {"componentType": 5126, "count": ibm_count, "type": "MAT4"},
               {"componentType": 5121, "count": joints_count or 3, "type": "VEC4"},
               {"componentType": 5126, "count": 3, "type": "VEC4"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]},
                      {"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 2,
                                                      "WEIGHTS_0": 3}}]}],
           "skins": [{"joints": [2], "inverseBindMatrices": 1}],
           "nodes": [{"mesh": 0}, {"mesh": 1, "skin": 0}, {"name": "bone"}],
           "scenes": [{"nodes": [0, 1, 2]}], "scene": 0}
    return json.dumps(doc).encode()


def _fan_obj(faces: int, corners: int) -> bytes:
    head = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
    return (head + ("f" + " 1 2 3" * (corners // 3) + "\n") * faces).encode()


def _ntu_empty(frames: int) -> bytes:
    return (f"{frames}\n" + "0\n" * frames).encode()


def _bvh_frame_time(value: str, rows: int = 3) -> bytes:
    return BVH_OK.replace("Frames: 2\nFrame Time: 0.033333", f"Frames: {rows}\nFrame Time: {value}") \
        .encode()


def _v2_gaps() -> bytes:
    """Three Kinect v2 rows 8,000 s apart (100-ns ticks)."""
    rows = v2_csv(3).splitlines()
    out = []
    for k, r in enumerate(rows):
        out.append(str(93798244098 + k * 8000 * 10_000_000) + r[r.index(","):])
    return ("\n".join(out) + "\n").encode()


def _fbx_bomb() -> bytes:
    from tests.fbx_binary import fbx_binary, lying_array, triangle_fbx

    return fbx_binary(triangle_fbx(lying_array(b"d", 320_000_000)))  # 2.4 GiB declared


#: Rough resident-size budget (MB above the process before the input is handled) of a
#: refusal: it happens before the declared allocation, so it costs what reading the small
#: file does.
REFUSAL_MB = 150

MESHES3 = [
    Bad("fan.obj", _fan_obj(5_000, 999), ("triangles", "limit"), "mesh"),
    Bad("skin_ibm.gltf", _gltf_skinned(2**30), ("inverse bind matrices", "limit"), "mesh"),
    Bad("skin_joints0.gltf", _gltf_skinned(1, 2**30), ("joints_0", "elements"), "mesh"),
    Bad("inflate.fbx", _fbx_bomb(), ("inflated", "mib", "limit"), "mesh"),
]

RECORDINGS3 = [
    Bad("gaps.json", _generic_json(["Hips", "Spine"], [
        {"time": t, "positions": [[0, 1, 2], [0, 1.2, 2]]} for t in (0, 8000, 16000)]),
        ("made-up", "8000 s"), "recording"),
    Bad("gaps.csv", _v2_gaps(), ("made-up", "8000 s"), "recording"),
    Bad("gaps_nofps.json", json.dumps({"joints": ["Hips", "Spine"], "frames": [
        {"time": t, "positions": [[0, 1, 2], [0, 1.2, 2]]} for t in (0, 8000, 16000)]}).encode(),
        ("8000 s apart",), "recording"),
    Bad("rootless.json", _generic_json([{"name": "A", "parent": "C"}, {"name": "B", "parent": "A"},
                                        {"name": "C", "parent": "B"}],
                                       [{"positions": [[0, 1, 2], [0, 1.2, 2], [0, 1.4, 2]]}] * 5),
        ("own ancestor", "root"), "recording"),
    Bad("self_parent.json", _generic_json([{"name": "A", "parent": "A"}, {"name": "B", "parent": "A"}],
                                          [{"positions": [[0, 1, 2], [0, 1.2, 2]]}] * 5),
        ("own parent", "root"), "recording"),
    Bad("rootless.csv", ("frame,time,joint,parent,x,y,z\n" + "".join(
        f"{f},{f / 30:.4f},{j},{p},0,{1 + k * 0.2},2\n" for f in range(5)
        for k, (j, p) in enumerate((("A", "B"), ("B", "A"))))).encode(),
        ("own ancestor", "root"), "recording"),
    Bad("many_joints.json", _generic_json(_chain(300), [{"positions": [[0, 1, 2]] * 300}]),
        ("joints", "limit"), "recording"),
    Bad("empty_frames.json", _generic_json(_chain(200), [{}] * 60_000), ("limit",), "recording"),
    Bad("empty_frames.skeleton", _ntu_empty(2_000_000), ("limit",), "recording"),
    Bad("sparse.csv", ("frame,time,joint,x,y,z\n" + "".join(
        f"{f},{f / 30:.4f},J{f % 250},0,1,2\n" for f in range(60_000))).encode(),
        ("limit",), "recording"),
    Bad("azure_joints.json", json.dumps({"joint_names": [f"J{i}" for i in range(100_000)],
                                         "frames": [{}] * 200}).encode(),
        ("joints", "limit"), "recording"),
    Bad("values.json", b'{"joints": ["Hips"], "extras": [' + b"0," * 16_500_000 + b'0], "frames": []}',
        ("json values", "limit"), "recording"),
]

BVHS3 = [
    Bad("frame_time_huge.bvh", _bvh_frame_time("1e300"), ("frame time", "line 19"), "bvh"),
    Bad("frame_time_tiny.bvh", _bvh_frame_time("1e-320"), ("frame time", "line 19"), "bvh"),
    Bad("frame_time_long.bvh", _bvh_frame_time("150"), ("frame time", "60"), "bvh"),
]


def slow_bvh(frame_time: float = 60.0, rows: int = 3) -> str:
    """A valid humanoid BVH (hips, legs, spine, neck, arms) of ``rows`` frames
    ``frame_time`` seconds apart: resampled to 1000 fps it is 120,001 frames."""
    from tests.live_support import generated_target_bvh

    text = generated_target_bvh()
    head, _, rest = text.partition("MOTION")
    row = rest.strip().splitlines()[-1]
    return f"{head}MOTION\nFrames: {rows}\nFrame Time: {frame_time:g}\n" + (row + "\n") * rows


# -- round 3 (issue 25 class 5): clip folders that read outside themselves -----------------
# Each builds a clip library folder (for $ARMATURE_CLIPS) beside a secret file; using it must
# be refused with one line naming the folder, and no message may carry the secret (the
# first line of a file it read).

SECRET = "TOPSECRET-5f3a-do-not-print"


@dataclass(frozen=True)
class BadClipFolder:
    name: str
    build: object            # callable(folder: Path) -> None, the secret is at ../secret.*
    words: tuple[str, ...]   # lower-case words the one-line error must contain (any)
    use: str = "list"        # "list": listing the library fails; "header": listing fails at the
    #                          clip's header; "load": the clip is listed, reading it fails


def _secret_beside(folder) -> None:
    for ext in ("txt", "bvh"):
        (folder.parent / f"secret.{ext}").write_text(SECRET + "\nroot:x:0:0\n")


def _manifest(folder, **entry) -> None:
    import json as _json

    (folder / "clips.json").write_text(_json.dumps({"clips": [{"name": "walk", **entry}]}))


def _clip_ok(folder, name="ok.bvh") -> None:
    (folder / name).write_text(BVH_OK)


def _licence_dotdot(d):
    _clip_ok(d)
    _manifest(d, file="ok.bvh", licence="../secret.txt")


def _licence_absolute(d):
    _clip_ok(d)
    _manifest(d, file="ok.bvh", licence=str(d.parent / "secret.txt"))


def _licence_symlink(d):
    _clip_ok(d)
    (d / "LICENSE.txt").symlink_to(d.parent / "secret.txt")
    _manifest(d, file="ok.bvh", licence="LICENSE.txt")


def _auto_licence_symlink(d):  # no manifest: the folder's LICENSE* is found by name
    _clip_ok(d)
    (d / "LICENSE").symlink_to(d.parent / "secret.txt")


def _file_dotdot(d):
    _manifest(d, file="../secret.bvh")


def _file_symlink_manifest(d):
    (d / "walk.bvh").symlink_to(d.parent / "secret.bvh")
    _manifest(d, file="walk.bvh")


def _file_symlink_glob(d):  # no manifest: every *.bvh of the folder is a clip
    (d / "walk.bvh").symlink_to(d.parent / "secret.bvh")


def _dir_symlink(d):  # a link to a folder outside, then a file inside that
    (d / "sub").symlink_to(d.parent, target_is_directory=True)
    _manifest(d, file="sub/secret.bvh")


def _not_bvh_inside(d):  # inside the folder, but its first line is a secret
    (d / "walk.bvh").write_text(SECRET + "\nHIERARCHY\n")
    _manifest(d, file="walk.bvh")


def _frames_line_secret(d):  # a header whose Frames: line holds text
    (d / "walk.bvh").write_text(BVH_OK.replace("Frames: 2", f"Frames: {SECRET}"))
    _manifest(d, file="walk.bvh")


def _manifest_not_json(d):
    (d / "clips.json").write_text(SECRET + " {")


def _manifest_entry_not_object(d):
    import json as _json

    (d / "clips.json").write_text(_json.dumps({"clips": [SECRET]}))


def _manifest_bad_name(d):
    _clip_ok(d)
    _manifest(d, file="ok.bvh")
    (d / "clips.json").write_text((d / "clips.json").read_text().replace('"walk"', f'"{SECRET}"'))


CLIP_FOLDERS = [
    BadClipFolder("licence_dotdot", _licence_dotdot, ("outside",)),
    BadClipFolder("licence_absolute", _licence_absolute, ("outside",)),
    BadClipFolder("licence_symlink_out", _licence_symlink, ("outside",)),
    BadClipFolder("auto_licence_symlink_out", _auto_licence_symlink, ("outside",)),
    BadClipFolder("file_dotdot", _file_dotdot, ("outside",)),
    BadClipFolder("file_symlink_out", _file_symlink_manifest, ("outside",)),
    BadClipFolder("file_symlink_out_no_manifest", _file_symlink_glob, ("outside",)),
    BadClipFolder("dir_symlink_out", _dir_symlink, ("outside",)),
    BadClipFolder("not_bvh_inside", _not_bvh_inside, ("not a readable bvh",), use="load"),
    BadClipFolder("frames_line_text", _frames_line_secret, ("frame count", "not a readable bvh"),
                  use="header"),
    BadClipFolder("manifest_not_json", _manifest_not_json, ("not a clip manifest",)),
    BadClipFolder("manifest_entry_not_object", _manifest_entry_not_object, ("not a clip manifest",)),
    BadClipFolder("manifest_bad_name", _manifest_bad_name, ("name",)),
]


def clip_folder(tmp_path, case: BadClipFolder):
    """The folder of ``case`` (named ``clips-<case>``), built beside the secret files."""
    d = tmp_path / f"clips-{case.name}"
    d.mkdir()
    _secret_beside(d)
    case.build(d)
    return d
