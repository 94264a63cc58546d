"""Per-format stream layouts: which joints a live frame lists, in what order, units and axes.

A format name (the ``armature motion --format`` names) fixes the joint set and order and
the sensor's axes, exactly as the file reader of that format reads them (Kinect v1/v2 and
NTU camera space is already Y up, metres; Azure Kinect is millimetres with +Y down, turned
half a turn about X; MSR Action3D decides its left/right pairs and up from the body, here
from the first frame that shows it). The generic formats take their joints (and parents,
``up``, ``handedness``) from the start message.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from armature.errors import ArmatureError
from armature.kinect import FORMATS
from armature.kinect import joints as kj
from armature.limits import MAX_RECORDING_JOINTS

UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}


class LiveInputError(ArmatureError):
    """A start or frame message that cannot be used (one line, names the field)."""


def _up_rotation(up: str) -> np.ndarray:
    """Proper rotation taking the axis ``up`` to +Y (the readers' quarter/half turns)."""
    from armature.kinect.readers import _up_rotation as reader_up

    try:
        return reader_up(up)
    except ArmatureError as e:
        raise LiveInputError(str(e)) from None


@dataclass
class StreamLayout:
    """Joints of one live stream.

    sensor_names: the names a client may use (the format's own), in the default order.
    names:        Armature names (canonical where one applies), same order.
    parents:      (J,) parent indices, -1 for the root.
    rotation:     (3, 3) proper rotation from the sensor's axes to Armature's (Y up).
    units:        the format's own length unit (``m`` or ``mm``), the default of ``units``.
    confidence:   how the ``confidence`` numbers read: ``kinect`` (2 tracked, 1 inferred,
                  0 not tracked), ``azure`` (SDK levels 0 none, 1 low, ≥ 2 medium/high),
                  ``msr`` (> 0 tracked, else inferred), ``generic`` (≥ 0.5 tracked,
                  (0, 0.5) inferred, 0 missing).
    nominal_fps:  the sensor's rate (the output grid of the saved BVH).
    order:        (n,) index into ``names`` of each position the client sends.
    """

    format: str
    sensor_names: list[str]
    names: list[str]
    parents: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    units: str = "m"
    confidence: str = "kinect"
    nominal_fps: float = 30.0
    order: np.ndarray | None = None
    settle_sides: bool = False  # MSR Action3D: left/right and up from the first body

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_sent(self) -> int:
        return len(self.order) if self.order is not None else self.num_joints

    def levels(self, conf: np.ndarray) -> np.ndarray:
        """Client confidence numbers (n,) -> TRACKED/INFERRED/MISSING levels (n,)."""
        c = np.asarray(conf, dtype=float)
        if self.confidence == "azure":
            return np.where(c >= 2, 2, np.where(c >= 1, 1, 0)).astype(np.uint8)
        if self.confidence == "msr":
            return np.where(c > 0, 2, 1).astype(np.uint8)
        if self.confidence == "generic":
            return np.where(c >= 0.5, 2, np.where(c > 0, 1, 0)).astype(np.uint8)
        s = np.rint(c)
        return np.where(s >= 2, 2, np.where(s == 1, 1, 0)).astype(np.uint8)

    def settle(self, pos: np.ndarray) -> StreamLayout:
        """The layout fixed from the first body seen (MSR Action3D's sides and up); ``pos``
        is (J, 3) in layout order after :attr:`rotation`. Other formats: unchanged."""
        if not self.settle_sides:
            return self
        from armature.kinect.readers import _resolve_sides

        names = _resolve_sides(kj.MSR_ACTION3D, pos[None])
        rot = self.rotation
        head, hip = pos[names.index("Head"), 1], pos[names.index("HipCenter"), 1]
        if np.isfinite(head - hip) and head < hip:
            rot = _up_rotation("-y") @ rot
        return replace(self, names=_unique([kj.armature_name(n) for n in names]),
                       parents=kj.parents_from_map(names, kj.KINECT_V1_PARENT), rotation=rot,
                       settle_sides=False)


def _unique(names: list[str]) -> list[str]:
    out, seen = [], {}
    for n in names:
        if n in seen:
            seen[n] += 1
            n = f"{n}_{seen[n]}"
        else:
            seen[n] = 0
        out.append(n)
    return out


def _kinect(fmt: str, sensor: list[str], parent_map: dict, **kw) -> StreamLayout:
    return StreamLayout(fmt, list(sensor), _unique([kj.armature_name(n) for n in sensor]),
                        kj.parents_from_map(sensor, parent_map), **kw)


def _generic(fmt: str, joints, up: str, handedness: str) -> StreamLayout:
    if not joints or not isinstance(joints, list):
        raise LiveInputError(f"start: joints: {fmt} needs the joint list "
                             "([{\"name\": …, \"parent\": …}, …] or names)")
    if len(joints) > MAX_RECORDING_JOINTS:  # before any work per joint
        raise LiveInputError(f"start: joints: {len(joints):,} joints, more than the limit of "
                             f"{MAX_RECORDING_JOINTS}")
    names, given = [], {}
    for i, j in enumerate(joints):
        if isinstance(j, str):
            name, parent = j, None
        elif isinstance(j, dict) and isinstance(j.get("name"), str):
            name, parent = j["name"], j.get("parent")
        else:
            raise LiveInputError(f"start: joints[{i}]: a name or {{\"name\", \"parent\"}}")
        if parent is not None and not isinstance(parent, str):
            raise LiveInputError(f"start: joints[{i}]: parent must be a joint name or null")
        names.append(name)
        given[name] = parent
    if len(set(names)) != len(names):
        raise LiveInputError("start: joints: names must be unique")
    arm = _unique([kj.armature_name(n) for n in names])
    if any(given.values()):
        for child, par in given.items():
            if par and par not in given:
                raise LiveInputError(f"start: joint {child!r}: parent {par!r} is not a joint")
        parents = kj.parents_from_map(names, {k: v for k, v in given.items() if v})
        bad = kj.tree_error(names, parents)
        if bad:
            raise LiveInputError(f"start: joints: {bad}")
    else:
        parents = None
        for layout, pmap in ((kj.KINECT_V2, kj.KINECT_V2_PARENT),
                             (kj.KINECT_V1, kj.KINECT_V1_PARENT)):
            ren = {kj.armature_name(k): kj.armature_name(v) for k, v in pmap.items()}
            if set(names) <= set(layout):
                parents = kj.parents_from_map(names, pmap)
            elif set(arm) <= {kj.armature_name(n) for n in layout}:
                parents = kj.parents_from_map(arm, ren)
            if parents is not None:
                break
        if parents is None:
            raise LiveInputError("start: joints: hierarchy unknown; give each joint's parent")
    rot = _up_rotation(str(up))
    if str(handedness).lower().startswith("l"):
        rot = rot @ np.diag([1.0, 1.0, -1.0])  # left-handed tracker: Z flipped first
    return StreamLayout(fmt, names, arm, parents, rot, "m", "generic", 30.0)


def layout_for(fmt: str, joints: list | None = None, *, up: str = "+y",
               handedness: str = "right") -> StreamLayout:
    """The layout of format ``fmt``; ``joints`` (names, sensor or Armature ones, a subset
    in any order) says which positions a frame lists, by default all in the format's order.
    Raises LiveInputError naming what is wrong."""
    if fmt not in FORMATS:
        raise LiveInputError(f"format: unknown {fmt!r}; one of {', '.join(FORMATS)}")
    if fmt in ("generic-json", "generic-csv"):
        return _generic(fmt, joints, up, handedness)
    if fmt in ("kinect-v2-csv", "ntu-skeleton"):
        lay = _kinect(fmt, kj.KINECT_V2, kj.KINECT_V2_PARENT)
    elif fmt == "kinect-v1-text":
        lay = _kinect(fmt, kj.KINECT_V1, kj.KINECT_V1_PARENT)
    elif fmt == "azure-json":
        names = list(kj.AZURE_KINECT)
        lay = StreamLayout(fmt, names, _unique([kj.armature_name(n) for n in names]),
                           kj.parents_from_edges(names, kj.AZURE_BONES, "PELVIS"),
                           _up_rotation("-y"), "mm", "azure", 30.0)
    else:  # msr-action3d
        names = list(kj.MSR_ACTION3D)
        lay = StreamLayout(fmt, names, names, kj.parents_from_map(
            [n.replace("A", "Left").replace("B", "Right") if n[-1] in "AB" else n
             for n in names], kj.KINECT_V1_PARENT), np.eye(3), "m", "msr", 15.0,
            settle_sides=True)
    if joints is None:
        return lay
    if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
        raise LiveInputError("start: joints must be a list of joint names")
    if len(joints) > len(lay.names):
        raise LiveInputError(f"start: joints: {len(joints):,} names for the {len(lay.names)} "
                             f"joints of {fmt}")
    index = {n: i for i, n in enumerate(lay.sensor_names)}
    index.update({n: i for i, n in enumerate(lay.names)})
    bad = [j for j in joints if j not in index]
    if bad:
        raise LiveInputError(f"start: joints: {bad[0]!r} is not a {fmt} joint "
                             f"(joints: {', '.join(lay.sensor_names)})")
    order = np.array([index[j] for j in joints], dtype=np.int64)
    if len(set(order.tolist())) != len(order):
        raise LiveInputError("start: joints: a joint is listed twice")
    return replace(lay, order=order)
