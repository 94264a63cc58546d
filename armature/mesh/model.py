"""The triangle mesh every geometry stage takes: plain (V, 3) / (F, 3) numpy arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SourceFrame:
    """The file's own statement of the mesh's axes and units (nothing is applied).

    to_metres_y_up: (4, 4) from the mesh's coordinates (as stored) to metres with +Y up,
    +Z front, +X right — glTF's frame — composed from the file's bind or node matrix and
    its unit and axis settings. up: the mesh-space axis that maps to +Y (``"+z"`` …);
    unit_meters: metres per mesh unit. report: the file's settings as written (JSON-able).
    """

    to_metres_y_up: np.ndarray
    up: str
    unit_meters: float
    report: dict = field(default_factory=dict)

    def as_report(self) -> dict:
        return {"up": self.up, "unit_meters": self.unit_meters,
                "to_metres_y_up": np.round(self.to_metres_y_up, 9).tolist(), **self.report}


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
    frame: what the file says about its axes and units (FBX), for writers that must apply
    them (glTF: metres, Y up); None when the format says nothing.
    """

    vertices: np.ndarray
    faces: np.ndarray
    parts: dict[str, np.ndarray] = field(default_factory=dict)
    source: str = ""
    pieces: int = 1
    frame: SourceFrame | None = None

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
