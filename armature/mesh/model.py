"""The triangle mesh every geometry stage takes: plain (V, 3) / (F, 3) numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in the input file's own coordinates and units.

    vertices: (V, 3) float64, in the file's axes and units (nothing is re-oriented).
    faces: (F, 3) int64 vertex indices (counter-clockwise is the front side when the file
    says so; nothing downstream relies on the orientation).
    parts: name -> (k,) int64 indices into ``faces`` of each selectable part (OBJ groups,
    glTF meshes); empty when the file has no parts.
    source: where the mesh came from (a file path) for error messages; may be empty.
    pieces: how many pieces the file held (glTF primitives, OBJ groups) before merging.
    """

    vertices: np.ndarray
    faces: np.ndarray
    parts: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = ""
    pieces: int = 1

    @property
    def n_vertices(self) -> int:
        return int(len(self.vertices))

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) corners of the axis-aligned bounding box, input units."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def diagonal(self) -> float:
        """Length of the bounding-box diagonal, input units (> 0 for a validated mesh)."""
        lo, hi = self.bounding_box()
        return float(np.linalg.norm(hi - lo))
