"""The BVH data model: a :class:`Skeleton` (hierarchy + rest offsets + channel layout) and a
:class:`Motion` (per-frame local transforms on a skeleton).

Conventions (BVH semantics, CONVENTIONS.md):
- A joint's local transform is ``T(t) · R`` where ``t`` is its OFFSET, or the values of its
  position channels when it has them, and ``R`` is the product of its rotation channels in
  the listed order (``Zrotation Xrotation Yrotation`` → ``R = Rz · Rx · Ry``, i.e. scipy's
  *intrinsic* ``from_euler("ZXY", [z, x, y], degrees=True)``).
- Joints are stored in file (depth-first) order, so ``parents[j] < j`` for every non-root.
- Quaternions are scipy's scalar-last ``(x, y, z, w)``; angles in BVH files are degrees.
- Units are whatever the file uses (no rescaling on read).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")


@dataclass
class Skeleton:
    """A joint hierarchy.

    names:     joint names, unique, in depth-first file order.
    parents:   (J,) int array, parent index or -1 for a root; ``parents[j] < j``.
    offsets:   (J, 3) float64 OFFSET of each joint from its parent (for a root: from the
               origin).
    channels:  per joint, the channel names in file order, e.g.
               ``("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")``;
               0, 3 or 6 entries.
    end_sites: joint index → (3,) End Site offset, for joints that have one.
    """

    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        self.channels = [tuple(c) for c in self.channels]
        self.end_sites = {int(k): np.asarray(v, dtype=np.float64) for k, v in self.end_sites.items()}
        n = len(self.names)
        if not (len(self.parents) == len(self.offsets) == len(self.channels) == n):
            raise ValueError("names, parents, offsets and channels must have one entry per joint")
        if len(set(self.names)) != n:
            raise ValueError("joint names must be unique")
        if np.any(self.parents >= np.arange(n)):
            raise ValueError("joints must be in depth-first order (parents[j] < j)")
        self._index = {name: i for i, name in enumerate(self.names)}

    # -- access -----------------------------------------------------------------------
    @property
    def num_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (KeyError naming it if absent)."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no joint named {name!r}") from None

    def __contains__(self, name: str) -> bool:
        return name in self._index

    @property
    def roots(self) -> list[int]:
        return [int(j) for j in np.flatnonzero(self.parents < 0)]

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def subtree(self, j: int) -> list[int]:
        """Joint ``j`` and every joint below it (depth first, ``j`` first)."""
        out, stack = [], [j]
        while stack:
            k = stack.pop()
            out.append(k)
            stack.extend(self.children(k))
        return out

    def rotation_order(self, j: int) -> str | None:
        """The joint's rotation channel order as scipy intrinsic axes, e.g. ``"ZXY"``, or None."""
        axes = "".join(c[0] for c in self.channels[j] if c in ROTATION_CHANNELS)
        return axes or None

    def has_position(self, j: int) -> bool:
        return any(c in POSITION_CHANNELS for c in self.channels[j])

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)


@dataclass
class Motion:
    """Per-frame local transforms of a :class:`Skeleton`.

    frame_time:   seconds per frame.
    rotations:    (F, J, 4) float64 local joint rotations, quaternions (x, y, z, w);
                  identity for joints without rotation channels.
    translations: (F, J, 3) float64 local translations: the joint's position-channel
                  values where it has them, else its OFFSET (broadcast).
    source_euler: optional :class:`EulerCache` of the Euler angles a reader found in the
                  file. The writer reuses them, joint by joint, only where they still
                  reproduce ``rotations`` exactly, so a read→write round trip keeps every
                  channel as it was (angles beyond ±180° included); editing ``rotations``
                  simply makes the writer derive fresh angles. Not part of equality.
    """

    skeleton: Skeleton
    frame_time: float
    rotations: np.ndarray
    translations: np.ndarray
    source_euler: EulerCache | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.rotations = np.asarray(self.rotations, dtype=np.float64)
        self.translations = np.asarray(self.translations, dtype=np.float64)
        self.frame_time = float(self.frame_time)
        if not (np.isfinite(self.frame_time) and self.frame_time > 0):
            raise ValueError(f"frame_time must be a positive number of seconds, got {self.frame_time}")
        J = self.skeleton.num_joints
        if self.rotations.ndim != 3 or self.rotations.shape[1:] != (J, 4):
            raise ValueError(f"rotations must be (F, {J}, 4), got {self.rotations.shape}")
        if self.translations.shape != self.rotations.shape[:2] + (3,):
            raise ValueError(f"translations must be (F, {J}, 3), got {self.translations.shape}")

    @property
    def num_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return max(self.num_frames - 1, 0) * self.frame_time

    @property
    def root_translation(self) -> np.ndarray:
        """(F, 3) local translation of the first root."""
        return self.translations[:, self.skeleton.roots[0]]

    def rotations_of(self, name: str) -> np.ndarray:
        """(F, 4) local rotations (x, y, z, w) of the joint called ``name``."""
        return self.rotations[:, self.skeleton.index(name)]

    def translations_of(self, name: str) -> np.ndarray:
        """(F, 3) local translations of the joint called ``name``."""
        return self.translations[:, self.skeleton.index(name)]


class EulerCache:
    """Euler angles as read from a file, for an exact re-write.

    orders: per joint, the rotation order (scipy intrinsic axes, e.g. ``"ZXY"``) the angles
            are in, or None for a joint without rotation channels.
    angles: (F, J, 3) float64 degrees, in that order; unused trailing entries are zero.
            A reader may instead give the parsed (C, F) channel columns and, per joint, the
            columns of its rotation channels (``columns`` / ``rot_cols``, -1 where absent):
            the (F, J, 3) array is then only assembled if a writer asks for it.
    """

    def __init__(self, orders, angles=None, *, columns=None, rot_cols=None):
        self.orders = tuple(orders)
        if angles is None and columns is None:
            raise ValueError("EulerCache needs angles or columns")
        self._angles = None if angles is None else np.asarray(angles, dtype=np.float64)
        self._columns = columns
        self._rot_cols = None if rot_cols is None else np.asarray(rot_cols, dtype=np.int64)

    @property
    def num_frames(self) -> int:
        return self._angles.shape[0] if self._angles is not None else self._columns.shape[1]

    @property
    def angles(self) -> np.ndarray:
        if self._angles is None:
            J = len(self.orders)
            a = np.zeros((J, 3, self.num_frames))
            for j in range(J):
                for r in range(3):
                    c = self._rot_cols[j, r]
                    if c >= 0:
                        a[j, r] = self._columns[c]
            self._angles = a.transpose(2, 0, 1)
            self._columns = self._rot_cols = None
        return self._angles
