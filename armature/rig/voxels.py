"""The solid of a character as voxels, for distances measured through its inside.

Any triangle soup: open (a robe open at the hem, a head open at the neck), multi-piece
(clothes, armour, eyes), self-intersecting. Three sets of cells make the solid:

1. the shell: every cell a surface sample falls in (samples at half a cell on every
   triangle, so no cell a triangle crosses is missed);
2. the enclosed cells: those the empty space around the character (flood-filled from the
   grid's border through face-adjacent cells) does not reach;
3. the cells inside by the generalized winding number (> 0.5, :mod:`armature.mesh.winding`),
   evaluated at every ``WINDING_STRIDE``-th cell of the empty space: the inside of a piece
   with an opening, which the flood fill enters (a robe's inside is otherwise hollow and
   distances would run along its cloth). Each evaluation decides its block of
   stride³ cells; the shell keeps the fine detail near the surface.

No closing (dilate then erode) is applied: it would bridge the gap between legs or between
an arm and the torso that are less than two cells apart, which is the leak the solid is
there to prevent.

The grid is centred on the bounding box, so a mirror image of the character about a
plane through its box centre maps cells onto cells and gives mirrored distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armature.errors import ArmatureError

#: Winding numbers are evaluated on every WINDING_STRIDE-th cell of the empty space.
WINDING_STRIDE = 3
#: Cells of the grid, at most (a 96-cell character in T-pose needs ~0.4 M).
MAX_CELLS = 8_000_000


@dataclass(frozen=True)
class VoxelSolid:
    """solid, shell: bool grids; origin (3,): the grid's corner; cell: the edge of a cell
    (input units). Cell (i, j, k) spans origin + [i, i+1) * cell, and so on."""

    solid: np.ndarray
    shell: np.ndarray
    origin: np.ndarray
    cell: float

    def centres(self, ijk: np.ndarray) -> np.ndarray:
        """(N, 3) centres of the cells ``ijk`` (N, 3) int."""
        return self.origin + (np.asarray(ijk) + 0.5) * self.cell


def open_piece_faces(faces: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(F,) bool: the faces of the pieces (``labels``: piece of each vertex) that have a
    boundary edge (an edge used by one face only): the pieces a flood fill can enter."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    lo, hi = np.minimum(e[:, 0], e[:, 1]), np.maximum(e[:, 0], e[:, 1])
    _, inv, count = np.unique(lo * (int(faces.max()) + 1) + hi, return_inverse=True,
                              return_counts=True)
    boundary = count[inv.reshape(-1)] == 1
    is_open = np.zeros(int(labels.max()) + 1, dtype=bool)
    is_open[labels[lo[boundary]]] = True
    return is_open[labels[faces[:, 0]]]


def voxel_solid(vertices: np.ndarray, faces: np.ndarray, cell: float,
                open_faces: np.ndarray | None = None, labels: np.ndarray | None = None
                ) -> VoxelSolid:
    """The solid of (vertices, faces) in cells of ``cell`` (see the module docstring).

    open_faces: (F,) bool, the faces of open pieces with ``labels`` the piece of each
    vertex (:func:`open_piece_faces`): the winding numbers are then summed over the open
    pieces only and evaluated only within their bounding boxes — the flood fill is exact
    for closed ones (their inside is never reached from outside). None: every face.
    """
    from scipy import ndimage

    from armature.mesh.proxy import surface_samples
    from armature.mesh.winding import WindingField

    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    pad = 2
    n = np.ceil((hi - lo) / cell).astype(np.int64) + 2 * pad
    if float(np.prod(n.astype(np.float64))) > MAX_CELLS:
        raise ArmatureError(f"skin weights: a voxel grid of {n.tolist()} cells is too large")
    origin = (lo + hi) / 2.0 - n * cell / 2.0
    pts = surface_samples(vertices, faces, 0.5 * cell)
    ijk = np.clip(np.floor((pts - origin) / cell).astype(np.int64), 0, n - 1)
    shell = np.zeros(tuple(n), dtype=bool)
    shell[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    face_adjacent = ndimage.generate_binary_structure(3, 1)
    empty, _ = ndimage.label(~shell, structure=face_adjacent)
    outside = empty == empty[0, 0, 0]  # the padding keeps the border empty
    s = WINDING_STRIDE
    if open_faces is None:
        open_faces = np.ones(len(faces), dtype=bool)
    region = np.zeros_like(shell)
    if open_faces.any():
        of = faces[open_faces]
        if labels is None:
            boxes = [(vertices[of].reshape(-1, 3).min(axis=0), vertices[of].reshape(-1, 3).max(axis=0))]
        else:
            boxes = []
            for p in np.unique(labels[of[:, 0]]):
                pv = vertices[labels == p]
                boxes.append((pv.min(axis=0), pv.max(axis=0)))
        for blo, bhi in boxes:
            i0 = np.clip(np.floor((blo - origin) / cell).astype(np.int64), 0, n - 1)
            i1 = np.clip(np.floor((bhi - origin) / cell).astype(np.int64) + 1, 0, n)
            region[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]] = True
    probe = (outside & region)[s // 2::s, s // 2::s, s // 2::s]
    blocks = np.argwhere(probe)
    if len(blocks):
        w = WindingField(vertices, faces[open_faces])(origin + (blocks * s + s // 2 + 0.5) * cell)
        blocks = blocks[np.abs(w) > 0.5]
    inside = np.zeros_like(shell)
    if len(blocks):
        coarse = np.zeros(probe.shape, dtype=bool)
        coarse[tuple(blocks.T)] = True
        # block b covers cells b*s ... b*s + s - 1 (its probe is the middle one)
        up = coarse.repeat(s, 0).repeat(s, 1).repeat(s, 2)[: n[0], : n[1], : n[2]]
        inside[: up.shape[0], : up.shape[1], : up.shape[2]] = up
    solid = shell | ~outside | (inside & outside)
    return VoxelSolid(solid=solid, shell=shell, origin=origin, cell=float(cell))
