"""The normalized skeleton recording every reader returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Per-joint confidence levels (Recording.confidence).
MISSING = 0  #: not tracked: position unknown (NaN)
INFERRED = 1  #: the sensor guessed the position (occluded joint, low confidence)
TRACKED = 2  #: measured


@dataclass
class Recording:
    """A skeleton recording, in Armature's axes and units, one row per (frame, body).

    positions:   (F, J, 3) float64 joint positions in **metres**, **Y up, right-handed**
                 (the sensor's world frame turned by a proper rotation only, so the
                 recorded trajectory and handedness are kept); NaN where missing.
    confidence:  (F, J) uint8, :data:`TRACKED` (2), :data:`INFERRED` (1) or
                 :data:`MISSING` (0).
    timestamps:  (F,) float64 seconds since the recording's first frame.
    joint_names: Armature names (canonical where one applies, see :mod:`.joints`).
    parents:     (J,) int64 parent index, -1 for the root.
    body_ids:    (F,) int64 id of the body the row belongs to, -1 for a frame in which
                 no body was seen (its positions are NaN).
    frame_index: (F,) int64 sensor frame of each row; rows sharing a frame are bodies
                 seen together.
    format:      the reader's name (one of :data:`armature.kinect.FORMATS`).
    nominal_fps: the sensor's frame rate when the format states it, else None.
    """

    positions: np.ndarray
    confidence: np.ndarray
    timestamps: np.ndarray
    joint_names: list[str]
    parents: np.ndarray
    body_ids: np.ndarray
    frame_index: np.ndarray
    format: str = "unknown"
    source: str = ""
    nominal_fps: float | None = None
    source_joint_names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        # copies: the consistency fixes below must not write into the caller's arrays
        self.positions = np.array(self.positions, dtype=np.float64)
        F = self.positions.shape[0]
        J = len(self.joint_names)
        if self.positions.shape != (F, J, 3):
            raise ValueError(f"positions must be (F, {J}, 3), got {self.positions.shape}")
        self.confidence = np.array(self.confidence, dtype=np.uint8).reshape(F, J)
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64).reshape(F)
        self.parents = np.asarray(self.parents, dtype=np.int64).reshape(J)
        self.body_ids = np.asarray(self.body_ids, dtype=np.int64).reshape(F)
        self.frame_index = np.asarray(self.frame_index, dtype=np.int64).reshape(F)
        if not self.source_joint_names:
            self.source_joint_names = list(self.joint_names)
        # a missing joint has no position, and a NaN position is missing
        bad = ~np.all(np.isfinite(self.positions), axis=-1)
        self.confidence[bad] = MISSING
        self.positions[self.confidence == MISSING] = np.nan

    @property
    def num_rows(self) -> int:
        return self.positions.shape[0]

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        return self.joint_names.index(name)

    def body_frame_counts(self) -> dict[int, int]:
        """Body id -> number of frames in which at least one of its joints is tracked."""
        seen = np.any(self.confidence == TRACKED, axis=1) & (self.body_ids >= 0)
        ids, counts = np.unique(self.body_ids[seen], return_counts=True)
        return {int(i): int(c) for i, c in zip(ids, counts, strict=True)}

    def select_body(self, body_id: int) -> Recording:
        """One row per sensor frame for ``body_id``: frames without it are all-MISSING."""
        frames, first = np.unique(self.frame_index, return_index=True)
        F, J = len(frames), self.num_joints
        pos = np.full((F, J, 3), np.nan)
        conf = np.zeros((F, J), dtype=np.uint8)
        rows = np.flatnonzero(self.body_ids == body_id)
        slot = np.searchsorted(frames, self.frame_index[rows])
        # a body listed twice in one frame (corrupt file): the first row wins
        slot, keep = np.unique(slot, return_index=True)
        rows = rows[keep]
        pos[slot] = self.positions[rows]
        conf[slot] = self.confidence[rows]
        return Recording(pos, conf, self.timestamps[first], list(self.joint_names),
                         self.parents.copy(), np.full(F, body_id), frames, self.format,
                         self.source, self.nominal_fps, list(self.source_joint_names))
