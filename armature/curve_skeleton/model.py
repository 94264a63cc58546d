"""The curve skeleton result and its file formats (JSON of CONVENTIONS.md, OBJ, PLY)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from armature.fileio import atomic_output


@dataclass
class CurveSkeleton:
    """A 1D curve skeleton in the input mesh's coordinates and units.

    nodes (N, 3) float64; edges (E, 2) int64 node pairs (i < j); radius (N,) mean
    distance from each node to the input vertices mapped to it; vertex_node (V,) int64,
    the node of every INPUT mesh vertex; stats: timings per stage (s), iterations,
    counts. contracted_vertices (P, 3) the contracted proxy (same faces as the proxy);
    proxy_vertices (P, 3) / proxy_faces (Q, 3): the closed working surface.
    """

    nodes: np.ndarray
    edges: np.ndarray
    radius: np.ndarray
    vertex_node: np.ndarray
    stats: dict = field(default_factory=dict)
    contracted_vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    proxy_vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    proxy_faces: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    #: what the proxy was decimated from (:class:`armature.mesh.proxy.ProxyBase`; None
    #: when read from a file), for a curve skeleton of the same mesh at another resolution
    proxy_base: object = field(default=None, repr=False, compare=False)

    def degree(self) -> np.ndarray:
        """(N,) number of edges at each node."""
        return np.bincount(self.edges.reshape(-1), minlength=len(self.nodes))

    def leaves(self) -> np.ndarray:
        """Indices of the nodes of degree 1 (the extremities), ascending."""
        return np.flatnonzero(self.degree() == 1)

    def junctions(self) -> np.ndarray:
        """Indices of the nodes of degree >= 3."""
        return np.flatnonzero(self.degree() >= 3)

    def n_cycles(self) -> int:
        """Independent cycles of the graph (0 for a tree)."""
        from armature.curve_skeleton.graph import n_cycles

        return n_cycles(len(self.nodes), self.edges)

    def to_json(self) -> dict:
        """The CONVENTIONS.md layout: nodes, edges, radius, vertex_node, stats."""
        return {
            "nodes": np.round(self.nodes, 9).tolist(),
            "edges": self.edges.astype(int).tolist(),
            "radius": np.round(self.radius, 9).tolist(),
            "vertex_node": self.vertex_node.astype(int).tolist(),
            "stats": _jsonable(self.stats),
        }

    @classmethod
    def from_json(cls, doc: dict) -> CurveSkeleton:
        """Rebuild from :meth:`to_json` output (no contracted/proxy arrays)."""
        return cls(
            nodes=np.asarray(doc["nodes"], dtype=np.float64).reshape(-1, 3),
            edges=np.asarray(doc["edges"], dtype=np.int64).reshape(-1, 2),
            radius=np.asarray(doc["radius"], dtype=np.float64),
            vertex_node=np.asarray(doc["vertex_node"], dtype=np.int64),
            stats=dict(doc.get("stats", {})),
        )


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(skeleton: CurveSkeleton, path: str | os.PathLike) -> None:
    """Write the CONVENTIONS.md JSON atomically."""
    with atomic_output(path) as f:
        json.dump(skeleton.to_json(), f, separators=(",", ":"))


def write_obj(skeleton: CurveSkeleton, path: str | os.PathLike) -> None:
    """Write the skeleton as OBJ polylines (``v`` nodes, ``l`` edges) for Blender/MeshLab."""
    with atomic_output(path) as f:
        f.write("# armature curve skeleton: nodes as v, edges as l\n")
        f.write("".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in skeleton.nodes))
        f.write("".join(f"l {a + 1} {b + 1}\n" for a, b in skeleton.edges))


def write_contracted_ply(skeleton: CurveSkeleton, path: str | os.PathLike) -> None:
    """Write the contracted proxy mesh (binary little-endian PLY) for debugging."""
    v = np.ascontiguousarray(skeleton.contracted_vertices, dtype="<f4")
    f = np.ascontiguousarray(skeleton.proxy_faces, dtype="<i4")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment armature contracted proxy\n"
        f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode("ascii")
    rec = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rec["n"] = 3
    rec["i"] = f
    with atomic_output(path, "wb") as out:
        out.write(header)
        out.write(v.tobytes())
        out.write(rec.tobytes())
