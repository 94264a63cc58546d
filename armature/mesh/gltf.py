"""glTF 2.0 geometry reader (.gltf with embedded data URIs, .glb): triangles in one space.

Why our own reader and not trimesh's: trimesh applies every node's scene transform,
including to skinned meshes, whereas the glTF spec says a skinned mesh's node transform
is ignored (its vertices are in the bind-pose space). trimesh 5 also resolves external
URIs and unpacks archives. This reader only decodes what the geometry needs: POSITION and
indices of triangle primitives (modes 4, 5, 6), node hierarchy transforms, nothing else.

Rules: when every mesh node is skinned, the primitives keep their own positions (the
bind space; the spec ignores a skinned node's transform). Rigid nodes get their global
transform (a mirrored transform flips the winding); in a file that has rigid nodes,
skinned ones are posed at rest by their joints so all pieces share the scene space. Buffers must be the GLB
binary chunk or base64 ``data:`` URIs; any other URI is refused. Compressed geometry
(Draco, meshopt) is refused.
"""

from __future__ import annotations

import base64
import binascii
import json
import struct
from dataclasses import dataclass

import numpy as np

from armature.errors import InputFormatError, UnsupportedFormatError
from armature.limits import MAX_SKIN_JOINTS, check_count, check_json_size
from armature.mesh.validate import MAX_VERTICES, check_limits

_COMPONENT = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
#: Elements of an accessor that has no buffer view (zeros, perhaps with sparse values: the
#: only accessor whose size is not bounded by the bytes of the file): at most a vertex
#: attribute of the largest mesh read (:data:`armature.mesh.validate.MAX_VERTICES`).
ZERO_ACCESSOR_MAX = MAX_VERTICES
_UNSUPPORTED_EXT = {"KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression"}


@dataclass
class GltfPiece:
    """One triangle primitive placed in the file's scene space."""

    name: str
    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (m, 3) int64, local indices


def read_gltf(path: str, data: bytes, *, max_vertices=None, max_faces=None) -> list[GltfPiece]:
    """Decode the triangle primitives of a .gltf / .glb file held in ``data``."""
    doc, bin_chunk = _split_container(path, data)
    for ext in doc.get("extensionsRequired", []) or []:
        if ext in _UNSUPPORTED_EXT:
            raise UnsupportedFormatError(f"{path}: compressed glTF geometry ({ext}) is not supported")
    buffers = _load_buffers(path, doc, bin_chunk)
    reader = _AccessorReader(path, doc, buffers)
    meshes = doc.get("meshes", []) or []
    worlds: dict[int, np.ndarray] = {}
    instances = list(_mesh_instances(path, doc, worlds))
    # One coordinate space for every piece: when every mesh is skinned, the bind space
    # of the primitives' own positions (the glTF rule: a skinned node's transform is
    # ignored); when rigid pieces are present too (RobotExpressive: rigid parts and
    # skinned hands), the scene space, with the skinned pieces posed at rest by their
    # joints (linear blend skinning with the rest-pose joint matrices).
    all_skinned = all(skin is not None for _, _, skin, _ in instances)

    # Count before decoding: a hostile file must not make us allocate first.
    nv = nf = 0
    for mesh_index, _, _, _ in instances:
        for prim in _primitives(path, meshes, mesh_index):
            pos = prim["attributes"]["POSITION"]
            nv += reader.count(pos)
            idx = prim.get("indices")
            nf += (reader.count(idx) if idx is not None else reader.count(pos)) // 3
    check_limits(nv, nf, path, max_vertices=max_vertices, max_faces=max_faces)

    pieces: list[GltfPiece] = []
    for mesh_index, world, skin, node_name in instances:
        mesh = meshes[mesh_index]
        name = mesh.get("name") or node_name or f"mesh{mesh_index}"
        for prim in _primitives(path, meshes, mesh_index):
            v = reader.read(prim["attributes"]["POSITION"]).astype(np.float64)
            if v.ndim != 2 or v.shape[1] != 3:
                raise InputFormatError(f"{path}: mesh {mesh_index} POSITION is not VEC3")
            idx = prim.get("indices")
            ind = reader.read(idx).reshape(-1).astype(np.int64) if idx is not None else np.arange(len(v))
            f = _triangles(ind, prim.get("mode", 4))
            if skin is None:
                v, f = _apply(world, v, f)
            elif not all_skinned:
                v = _skin_at_rest(path, doc, reader, prim, skin, worlds, v)
            pieces.append(GltfPiece(name=name, vertices=v, faces=np.ascontiguousarray(f)))
    return pieces


def _apply(matrix: np.ndarray, v: np.ndarray, f: np.ndarray):
    v = v @ matrix[:3, :3].T + matrix[:3, 3]
    if np.linalg.det(matrix[:3, :3]) < 0:
        f = f[:, ::-1]
    return v, f


def _skin_at_rest(path, doc, reader, prim, skin: int, worlds: dict, v: np.ndarray) -> np.ndarray:
    """Vertices posed by their joints at rest: sum_k w_k (G_j(k) IBM_j(k)) v."""
    skins = doc.get("skins", []) or []
    if not 0 <= skin < len(skins):
        raise InputFormatError(f"{path}: a node refers to a missing skin {skin}")
    sk = skins[skin]
    joints = sk.get("joints", []) or []
    attrs = prim.get("attributes", {})
    if "JOINTS_0" not in attrs or "WEIGHTS_0" not in attrs or not joints:
        return v
    # every count checked before its array exists: an accessor without a buffer view is
    # zeros of its declared count (2^30 matrices would be 64 GiB)
    check_count("skin joints", len(joints), MAX_SKIN_JOINTS, f"{path}: skin {skin}")
    for name in ("JOINTS_0", "WEIGHTS_0"):
        if reader.count(attrs[name]) != len(v):
            raise InputFormatError(f"{path}: skin {skin}: {name} has {reader.count(attrs[name]):,} "
                                   f"elements for {len(v):,} vertices")
    if "inverseBindMatrices" in sk:
        check_count("inverse bind matrices", reader.count(sk["inverseBindMatrices"]),
                    MAX_SKIN_JOINTS, f"{path}: skin {skin}")
        ibm = reader.read(sk["inverseBindMatrices"]).astype(np.float64).reshape(-1, 4, 4)
        ibm = np.transpose(ibm, (0, 2, 1))  # column-major
    else:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    if len(ibm) < len(joints):
        raise InputFormatError(f"{path}: skin {skin} has fewer inverse bind matrices than joints")
    mats = np.stack([worlds.get(j, np.eye(4)) @ ibm[k] for k, j in enumerate(joints)])
    jidx = reader.read(attrs["JOINTS_0"], len(v)).astype(np.int64)
    w = reader.read(attrs["WEIGHTS_0"], len(v)).astype(np.float64)
    if jidx.shape != (len(v), 4) or w.shape != (len(v), 4) or jidx.max() >= len(joints) or jidx.min() < 0:
        raise InputFormatError(f"{path}: skin {skin} has malformed JOINTS_0 / WEIGHTS_0")
    w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    vh = np.concatenate([v, np.ones((len(v), 1))], axis=1)
    out = np.zeros_like(v)
    for k in range(4):
        m = mats[jidx[:, k]]  # (n, 4, 4)
        out += w[:, k : k + 1] * np.einsum("nij,nj->ni", m, vh)[:, :3]
    return out


def _split_container(path: str, data: bytes) -> tuple[dict, bytes | None]:
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise InputFormatError(f"{path}: truncated GLB header")
        _, version, length = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise UnsupportedFormatError(f"{path}: GLB version {version} (only glTF 2.0 is read)")
        if length > len(data):
            raise InputFormatError(f"{path}: GLB header says {length} bytes, file has {len(data)}")
        offset, doc, binary = 12, None, None
        while offset + 8 <= length:
            clen, ctype = struct.unpack_from("<II", data, offset)
            chunk = data[offset + 8 : offset + 8 + clen]
            if len(chunk) != clen:
                raise InputFormatError(f"{path}: GLB chunk at byte {offset} is truncated")
            if ctype == 0x4E4F534A and doc is None:  # "JSON"
                doc = _parse_json(path, chunk)
            elif ctype == 0x004E4942 and binary is None:  # "BIN\0"
                binary = chunk
            offset += 8 + clen + (-clen % 4)
        if doc is None:
            raise InputFormatError(f"{path}: GLB has no JSON chunk")
        return doc, binary
    return _parse_json(path, data), None


def _parse_json(path: str, raw: bytes) -> dict:
    check_json_size(raw, path)
    try:
        doc = json.loads(raw.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        line = getattr(e, "lineno", None)
        where = f" line {line}:" if line else ""
        raise InputFormatError(f"{path}:{where} not valid glTF JSON ({type(e).__name__})") from None
    if not isinstance(doc, dict) or "asset" not in doc:
        raise InputFormatError(f"{path}: not a glTF document (no 'asset')")
    return doc


def _load_buffers(path: str, doc: dict, bin_chunk: bytes | None) -> list[bytes]:
    out = []
    for i, b in enumerate(doc.get("buffers", []) or []):
        uri = b.get("uri")
        if uri is None:
            if bin_chunk is None:
                raise InputFormatError(f"{path}: buffer {i} has no URI and there is no GLB binary chunk")
            out.append(bin_chunk)
            continue
        if not uri.startswith("data:"):
            raise UnsupportedFormatError(
                f"{path}: buffer {i} refers to an external file ({uri[:60]!r}); "
                "only embedded buffers (GLB or data: URIs) are read"
            )
        comma = uri.find(",")
        if comma < 0 or ";base64" not in uri[:comma]:
            raise InputFormatError(f"{path}: buffer {i} data URI is not base64")
        try:
            out.append(base64.b64decode(uri[comma + 1 :], validate=False))
        except (binascii.Error, ValueError):
            raise InputFormatError(f"{path}: buffer {i} has invalid base64 data") from None
    return out


class _AccessorReader:
    def __init__(self, path: str, doc: dict, buffers: list[bytes]):
        self.path, self.doc, self.buffers = path, doc, buffers
        self.accessors = doc.get("accessors", []) or []
        self.views = doc.get("bufferViews", []) or []

    def _acc(self, i) -> dict:
        if not isinstance(i, int) or not 0 <= i < len(self.accessors):
            raise InputFormatError(f"{self.path}: accessor {i!r} does not exist")
        return self.accessors[i]

    def count(self, i) -> int:
        c = self._acc(i).get("count", 0)
        if not isinstance(c, int) or c < 0:
            raise InputFormatError(f"{self.path}: accessor {i} has an invalid count")
        return c

    def read(self, i: int, count: int | None = None) -> np.ndarray:
        """Accessor ``i`` as a (count, width) array; ``count``: the number of elements it
        must have (an attribute: its primitive's vertices). An accessor with a buffer view
        is bounded by the bytes present; one without (zeros, maybe sparse) by
        :data:`ZERO_ACCESSOR_MAX` — both checked before the array exists."""
        a = self._acc(i)
        dtype = _COMPONENT.get(a.get("componentType"))
        width = _WIDTH.get(a.get("type"))
        if dtype is None or width is None:
            raise InputFormatError(f"{self.path}: accessor {i} has an unknown type")
        if count is not None and self.count(i) != count:
            raise InputFormatError(f"{self.path}: accessor {i} has {self.count(i):,} elements, "
                                   f"expected {count:,}")
        count = self.count(i)
        if "bufferView" not in a:
            check_count("elements", count, ZERO_ACCESSOR_MAX,
                        f"{self.path}: accessor {i} (no buffer view: zeros)")
        item = np.dtype(dtype).itemsize * width
        if "bufferView" in a:
            view = self._view(a["bufferView"], i)
            stride = self.views[a["bufferView"]].get("byteStride") or item
            off = a.get("byteOffset", 0)
            need = off + (count - 1) * stride + item if count else 0
            if need > len(view) or off < 0 or stride < item:
                raise InputFormatError(f"{self.path}: accessor {i} runs past its buffer view")
            if count == 0:
                arr = np.zeros((0, width), dtype=dtype)
            else:
                arr = np.ndarray(
                    (count, width), dtype=np.dtype(dtype).newbyteorder("<"), buffer=view,
                    offset=off, strides=(stride, np.dtype(dtype).itemsize),
                ).copy()  # fmt: skip
        else:
            arr = np.zeros((count, width), dtype=dtype)
        sparse = a.get("sparse")
        if sparse:
            n = sparse.get("count", 0)
            ind = self._sparse_part(sparse.get("indices", {}), n, 1, i).reshape(-1).astype(np.int64)
            val = self._sparse_part(sparse.get("values", {}), n, width, i, dtype)
            if len(ind) and (ind.min() < 0 or ind.max() >= count):
                raise InputFormatError(f"{self.path}: accessor {i} sparse index out of range")
            arr[ind] = val
        if a.get("normalized") and np.issubdtype(arr.dtype, np.integer):
            arr = arr.astype(np.float64) / np.iinfo(arr.dtype).max
        return arr

    def _sparse_part(self, part: dict, n: int, width: int, i: int, dtype=None) -> np.ndarray:
        dtype = dtype or _COMPONENT.get(part.get("componentType"))
        if dtype is None:
            raise InputFormatError(f"{self.path}: accessor {i} sparse part has an unknown type")
        view = self._view(part.get("bufferView"), i)
        off = part.get("byteOffset", 0)
        size = n * width * np.dtype(dtype).itemsize
        if off < 0 or off + size > len(view):
            raise InputFormatError(f"{self.path}: accessor {i} sparse data runs past its view")
        return np.frombuffer(view, dtype=dtype, count=n * width, offset=off).reshape(n, width)

    def _view(self, v, i) -> memoryview:
        if not isinstance(v, int) or not 0 <= v < len(self.views):
            raise InputFormatError(f"{self.path}: accessor {i} uses a missing buffer view {v!r}")
        bv = self.views[v]
        b = bv.get("buffer", -1)
        if not isinstance(b, int) or not 0 <= b < len(self.buffers):
            raise InputFormatError(f"{self.path}: buffer view {v} uses a missing buffer {b!r}")
        off, length = bv.get("byteOffset", 0), bv.get("byteLength", 0)
        buf = self.buffers[b]
        if off < 0 or length < 0 or off + length > len(buf):
            raise InputFormatError(f"{self.path}: buffer view {v} runs past buffer {b}")
        return memoryview(buf)[off : off + length]


def _primitives(path: str, meshes: list, mesh_index: int):
    for prim in meshes[mesh_index].get("primitives", []) or []:
        if prim.get("mode", 4) not in (4, 5, 6):
            continue  # points and lines carry no surface
        if "POSITION" not in (prim.get("attributes") or {}):
            raise InputFormatError(f"{path}: mesh {mesh_index} has a primitive without POSITION")
        yield prim


def _triangles(ind: np.ndarray, mode: int) -> np.ndarray:
    if mode == 4:
        return ind[: len(ind) // 3 * 3].reshape(-1, 3)
    n = len(ind) - 2
    if n <= 0:
        return np.zeros((0, 3), dtype=np.int64)
    k = np.arange(n)
    if mode == 5:  # strip: alternate the winding
        tri = np.stack([ind[k], ind[k + 1], ind[k + 2]], axis=1)
        odd = k % 2 == 1
        tri[odd] = tri[odd][:, [1, 0, 2]]
        return tri
    return np.stack([np.full(n, ind[0]), ind[k + 1], ind[k + 2]], axis=1)  # fan


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    r = node.get("rotation")
    rot = Rotation.from_quat(r).as_matrix() if r is not None else np.eye(3)  # (x, y, z, w)
    s = np.asarray(node.get("scale", [1.0, 1.0, 1.0]), dtype=np.float64)
    m[:3, :3] = rot * s
    m[:3, 3] = node.get("translation", [0.0, 0.0, 0.0])
    return m


def _mesh_instances(path: str, doc: dict, worlds: dict | None = None):
    """Yield (mesh index, 4x4 global matrix, skin index or None, node name).

    ``worlds`` (optional) receives every visited node's global matrix.
    """
    nodes = doc.get("nodes", []) or []
    meshes = doc.get("meshes", []) or []
    scenes = doc.get("scenes", []) or []
    if scenes:
        k = doc.get("scene")
        k = 0 if k is None else k
        if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k < len(scenes):
            raise InputFormatError(f"{path}: 'scene' {k!r} is not one of the {len(scenes)} scenes")
        roots = scenes[k]
        roots = roots.get("nodes", []) if isinstance(roots, dict) else []
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    stack = [(r, np.eye(4)) for r in roots]
    seen: set[int] = set()
    while stack:
        i, parent = stack.pop()
        if not isinstance(i, int) or not 0 <= i < len(nodes):
            raise InputFormatError(f"{path}: scene refers to a missing node {i!r}")
        if i in seen:
            raise InputFormatError(f"{path}: node {i} appears twice in the scene hierarchy")
        seen.add(i)
        node = nodes[i]
        try:
            world = parent @ _node_matrix(node)
        except (ValueError, TypeError):
            raise InputFormatError(f"{path}: node {i} has a malformed transform") from None
        if worlds is not None:
            worlds[i] = world
        if "mesh" in node:
            m = node["mesh"]
            if not isinstance(m, int) or not 0 <= m < len(meshes):
                raise InputFormatError(f"{path}: node {i} refers to a missing mesh {m!r}")
            skin = node.get("skin")
            yield m, world, (skin if isinstance(skin, int) else None), node.get("name", f"node{i}")
        stack.extend((c, world) for c in reversed(node.get("children", []) or []))
