"""An FBX file as plain arrays: settings, node hierarchy, meshes, bind matrices, sampled take.

:func:`read_fbx` runs the ufbx reader in a child process (:mod:`armature.fbx._extract`
says why) and returns an :class:`FbxScene`. Every failure — an unreadable or truncated
file, a reader crash, a limit — is one line naming the file (an ``ArmatureError``).

Matrices are 4x4 float64 acting on column vectors (``p_world = M @ [x, y, z, 1]``), in the
FBX scene's own axes and units (``settings``): nothing is converted here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armature.errors import InputFormatError, LimitExceededError, UnsupportedFormatError
from armature.limits import MAX_JOINT_FRAMES

#: Memory the reader process may map (bytes): a small FBX can declare huge compressed
#: arrays; the cap turns that into a clear error instead of exhausting the machine.
MAX_READER_MEMORY = 3 << 30
#: Seconds the reader may take.
READER_TIMEOUT = 120.0
_ARCHIVE_MAGIC = (b"PK\x03\x04", b"PK\x05\x06", b"\x1f\x8b", b"7z\xbc\xaf", b"Rar!", b"BZh")


@dataclass(frozen=True)
class FbxSettings:
    """The file's global settings, as written (nothing applied).

    unit_meters: length of one scene unit in metres (UnitScaleFactor / 100: 0.01 = cm).
    right / up / front: the scene's axes as ``"+x"`` … ``"-z"``.
    original_up, original_unit_meters: the authoring tool's (OriginalUpAxis, …).
    fps: the scene's frame rate; creator, version, ascii: what wrote the file.
    """

    unit_meters: float
    right: str
    up: str
    front: str
    original_up: str
    original_unit_meters: float
    fps: float
    creator: str
    version: int
    ascii: bool

    def as_report(self) -> dict:
        return {"unit_meters": self.unit_meters, "axes": {"right": self.right, "up": self.up,
                                                          "front": self.front},
                "original_up": self.original_up,
                "original_unit_meters": self.original_unit_meters, "fps": self.fps,
                "creator": self.creator, "version": self.version, "ascii": self.ascii}

    def to_metres_y_up(self) -> np.ndarray:
        """4x4 from scene coordinates to metres, +Y up, +Z front, +X right (glTF's frame)."""
        m = np.eye(4)
        m[:3, :3] = self.unit_meters * axes_matrix(self.right, self.up, self.front)
        return m


def axes_matrix(right: str, up: str, front: str) -> np.ndarray:
    """3x3 rotation taking a frame's (right, up, front) axes to (+X, +Y, +Z)."""
    rows = []
    for a in (right, up, front):
        if a not in ("+x", "-x", "+y", "-y", "+z", "-z"):
            return np.eye(3)
        v = np.zeros(3)
        v["xyz".index(a[1])] = 1.0 if a[0] == "+" else -1.0
        rows.append(v)
    m = np.array(rows)
    return m if abs(abs(np.linalg.det(m)) - 1) < 1e-9 else np.eye(3)


@dataclass(frozen=True)
class FbxMesh:
    """One mesh of the file.

    vertices: (V, 3) the Geometry's ``Vertices`` exactly as stored (its own space).
    faces: (F, 3) triangles (polygons fan-triangulated), indices into ``vertices``.
    geometry_to_world: (4, 4) geometry -> scene at the node rest pose.
    bind: (4, 4) geometry -> scene at bind time (from its skin), or None if unskinned.
    """

    name: str
    node: str
    vertices: np.ndarray
    faces: np.ndarray
    geometry_to_world: np.ndarray
    bind: np.ndarray | None

    @property
    def skinned(self) -> bool:
        return self.bind is not None


@dataclass(frozen=True)
class FbxScene:
    """What :func:`read_fbx` returns (arrays copied out of the reader).

    node_names / node_parents (N,) / node_is_bone (N,): the node tree (node 0 is the root);
    node_rest_world (N, 4, 4): node -> scene at the rest pose (Lcl properties);
    node_bind_world (N, 4, 4): the bone's bind matrix (a skin cluster's TransformLink),
    NaN for nodes without one; takes: [{"name", "begin", "end"}] in seconds;
    take_world (T, N, 4, 4) with ``sampled`` {"take", "fps", "begin", "frames"} when a take
    was sampled; keyed_curves: how many animation curves have keys.
    """

    source: str
    settings: FbxSettings
    node_names: list[str]
    node_parents: np.ndarray
    node_is_bone: np.ndarray
    node_rest_world: np.ndarray
    node_bind_world: np.ndarray
    meshes: list[FbxMesh]
    takes: list[dict]
    take_world: np.ndarray | None = None
    sampled: dict = field(default_factory=dict)
    keyed_curves: int = 0


def read_fbx(
    path: str | os.PathLike,
    *,
    geometry: bool = True,
    animation: bool = True,
    sample: bool = False,
    take: str | None = None,
    fps: float | None = None,
    max_vertices: int | None = None,
    max_faces: int | None = None,
    max_frames: int | None = None,
    max_bytes: int | None = None,
    max_memory: int | None = MAX_READER_MEMORY,
    max_node_frames: int | None = MAX_JOINT_FRAMES,
    timeout: float = READER_TIMEOUT,
) -> FbxScene:
    """Read ``path`` (binary or ASCII FBX 6.1–7.7).

    sample: evaluate the take (``take``, default the first) at ``fps`` (default the
    scene's) from its first to its last key into ``take_world``. Limits are checked
    before the arrays are copied (vertices, triangles, frames), the sizes a binary file's
    arrays declare before the reader inflates them (:mod:`armature.fbx.arrays`), and the
    reader runs under ``max_memory``; a sampled take's frames × nodes stay within
    ``max_node_frames`` (:data:`armature.limits.MAX_JOINT_FRAMES`). Raises
    InputFormatError, LimitExceededError, UnsupportedFormatError (one line naming the
    file) and OSError when the file cannot be read.
    """
    where = str(path)
    p = Path(path)
    size = p.stat().st_size
    if max_bytes is not None and size > max_bytes:
        raise LimitExceededError(f"{where}: {size:,} bytes exceed the limit of {max_bytes:,}")
    with open(p, "rb") as fh:
        head = fh.read(32)
    if head.startswith(_ARCHIVE_MAGIC):
        raise UnsupportedFormatError(f"{where}: archives are not read; give the FBX file itself")
    if not (head.startswith(b"Kaydara FBX Binary") or _looks_ascii_fbx(p)):
        raise InputFormatError(f"{where}: not an FBX file (neither the binary 'Kaydara FBX "
                               "Binary' header nor ASCII FBX records)")
    if head.startswith(b"Kaydara FBX Binary"):
        from armature.fbx.arrays import check_fbx_arrays

        check_fbx_arrays(p, where)  # declared array sizes, before the reader inflates them
    opts = {"geometry": geometry, "animation": animation, "sample": sample, "take": take,
            "fps": fps, "max_vertices": max_vertices, "max_faces": max_faces,
            "max_frames": max_frames, "max_memory": max_memory,
            "max_node_frames": max_node_frames}
    with tempfile.TemporaryDirectory(prefix="armature-fbx-") as tmp:
        out = Path(tmp) / "scene.npz"
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        try:
            r = subprocess.run(
                [sys.executable, "-m", "armature.fbx._extract", str(p.resolve()), str(out),
                 json.dumps(opts)],
                capture_output=True, timeout=timeout, env=env, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise LimitExceededError(f"{where}: reading the FBX file took more than "
                                     f"{timeout:g} s") from None
        if r.returncode != 0 or not out.exists():
            how = (f"signal {-r.returncode}" if r.returncode < 0 else f"exit {r.returncode}")
            last = r.stderr.decode("utf-8", "replace").strip().splitlines()[-1:]
            detail = f": {last[0][:120]}" if last and r.returncode > 0 else ""
            raise InputFormatError(f"{where}: the FBX reader failed on this file ({how}"
                                   f"{detail})")
        with np.load(out, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    if "error" in data:
        err = json.loads(data["error"].tobytes())
        cls = LimitExceededError if err["kind"] == "limit" else InputFormatError
        raise cls(f"{where}: {err['message']}")
    return _scene(where, data)


def _looks_ascii_fbx(p: Path) -> bool:
    with open(p, "rb") as fh:
        text = fh.read(4096)
    if b"\0" in text:
        return False
    t = text.decode("utf-8", "replace")
    return "FBXHeaderExtension" in t or t.lstrip().startswith("; FBX")


def _scene(where: str, data: dict[str, np.ndarray]) -> FbxScene:
    meta = json.loads(data["meta"].tobytes())
    s = meta["settings"]
    settings = FbxSettings(unit_meters=s["unit_meters"], right=s["right"], up=s["up"],
                           front=s["front"], original_up=s["original_up"],
                           original_unit_meters=s["original_unit_meters"], fps=s["fps"],
                           creator=s["creator"], version=s["version"], ascii=s["ascii"])
    meshes = []
    for k, m in enumerate(meta["meshes"]):
        v = data[f"mesh{k}_vertices"]
        tri = _triangulate(where, m["name"], data[f"mesh{k}_faces"], data[f"mesh{k}_indices"],
                           len(v))
        meshes.append(FbxMesh(name=m["name"], node=m["node"], vertices=v, faces=tri,
                              geometry_to_world=data[f"mesh{k}_geometry_to_world"],
                              bind=data.get(f"mesh{k}_bind")))
    return FbxScene(source=where, settings=settings, node_names=meta["nodes"]["names"],
                    node_parents=data["node_parents"], node_is_bone=data["node_is_bone"],
                    node_rest_world=data["node_rest_world"],
                    node_bind_world=data["node_bind_world"], meshes=meshes,
                    takes=meta["takes"], take_world=data.get("take_world"),
                    sampled=meta.get("sampled", {}),
                    keyed_curves=int(meta.get("keyed_curves", 0)))


def _triangulate(where: str, name: str, faces: np.ndarray, indices: np.ndarray,
                 n_vertices: int) -> np.ndarray:
    """Fan triangles of ufbx's polygons ((F, 2) index_begin, num_indices into ``indices``);
    points and lines (fewer than 3 corners) are dropped."""
    begin, count = faces[:, 0], faces[:, 1]
    keep = count >= 3
    begin, count = begin[keep], count[keep]
    if len(begin) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if (begin + count).max() > len(indices):
        raise InputFormatError(f"{where}: mesh {name!r}: a polygon runs past the index list")
    ntri = count - 2
    poly = np.repeat(np.arange(len(begin)), ntri)
    k = np.arange(len(poly)) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    b = begin[poly]
    tri = np.stack([indices[b], indices[b + k + 1], indices[b + k + 2]], axis=1)
    if len(tri) and (tri.min() < 0 or tri.max() >= n_vertices):
        raise InputFormatError(f"{where}: mesh {name!r}: a polygon refers to a vertex past "
                               f"its {n_vertices} vertices")
    return tri.astype(np.int64)
