"""A synthetic human mannequin with known joints: one closed, manifold triangle surface.

The body is a smooth union of tapered capsules (with elliptic cross-sections for the
torso, hands and feet) around the bone axes of the canonical 17-joint skeleton of
CONVENTIONS.md. Its signed distance field is sampled on a regular grid, triangulated with
marching cubes (scikit-image, Lewiner: a closed, manifold, watertight surface) and
decimated by quadric edge collapse (topology kept) to a few thousand vertices.

Conventions: metres, +Y up, the character faces +Z, its own left is at +X, the soles
touch y = 0 and the top of the head is at y = ``height`` (before :func:`transform`).
Feet point forward (+Z), so a facing direction is detectable; the head, hands and feet
are distinct extremities.

Ground truth carried by a :class:`Mannequin`:

* ``joints`` — the 17 canonical joints plus the end points ``HeadTop``, ``LeftHandTip``,
  ``RightHandTip``, ``LeftToeTip``, ``RightToeTip`` (the extremities of the surface along
  each end bone).
* ``segments`` — the bone axes as ``(joint_a, joint_b)`` name pairs (parent first).
* ``vertex_bone`` — for each vertex, the index into ``segments`` of the bone that should
  drive it when skinning. In a skin (BVH, glTF) a joint owns the segments to its
  children, so the joint that should dominate vertex ``i`` is
  ``segments[vertex_bone[i]][0]``. That joint is the owner of the nearest bone axis
  *reachable* from the vertex (the rigging convention: Baran & Popović attach a vertex to
  its nearest visible bone), over all segments, not only the capsule that generated the
  vertex: the capsules overlap past the joints (the spine's cap above the Chest joint, the
  head sphere below the Head joint, the thigh's cap above the hip, the heel behind the
  ankle), and that flesh is moved by the joint on whose side it lies. Reachable: the
  straight line to the bone does not leave the body and enter it again (the torso's flank
  is not the arm's that hangs beside it). A vertex whose nearest point is a joint shared by
  several bones (past the end of one, before the start of the next) takes the bone whose
  direction from that joint is closest to its own (the bisector of the joint's angle: the
  heel goes to the foot, not the shin). When the generating capsule is another bone of the
  same joint (Chest→Neck vs Chest→LeftShoulder), the capsule's bone is kept, so the label
  still names the body part where the skin does not distinguish.

Everything is deterministic for a given set of arguments (``seed=None`` means the
nominal proportions; an integer seed jitters proportions and arm angle reproducibly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

CANONICAL_JOINTS: tuple[str, ...] = (
    "Hips", "Spine", "Chest", "Neck", "Head",
    "LeftShoulder", "LeftElbow", "LeftWrist",
    "RightShoulder", "RightElbow", "RightWrist",
    "LeftHip", "LeftKnee", "LeftAnkle",
    "RightHip", "RightKnee", "RightAnkle",
)  # fmt: skip
END_POINTS: tuple[str, ...] = (
    "HeadTop", "LeftHandTip", "RightHandTip", "LeftToeTip", "RightToeTip",
)  # fmt: skip

#: Bone axes (parent joint, child joint); ``vertex_bone`` indexes this list.
SEGMENTS: tuple[tuple[str, str], ...] = (
    ("Hips", "Spine"),
    ("Spine", "Chest"),
    ("Chest", "Neck"),
    ("Neck", "Head"),
    ("Head", "HeadTop"),
    ("Chest", "LeftShoulder"),
    ("LeftShoulder", "LeftElbow"),
    ("LeftElbow", "LeftWrist"),
    ("LeftWrist", "LeftHandTip"),
    ("Chest", "RightShoulder"),
    ("RightShoulder", "RightElbow"),
    ("RightElbow", "RightWrist"),
    ("RightWrist", "RightHandTip"),
    ("Hips", "LeftHip"),
    ("LeftHip", "LeftKnee"),
    ("LeftKnee", "LeftAnkle"),
    ("LeftAnkle", "LeftToeTip"),
    ("Hips", "RightHip"),
    ("RightHip", "RightKnee"),
    ("RightKnee", "RightAnkle"),
    ("RightAnkle", "RightToeTip"),
)

#: Arm angle below the horizontal, degrees, per pose.
POSE_ARM_ANGLE = {"t": 0.0, "a": 45.0, "down": 70.0}

#: Proportion multipliers (all 1.0 nominal) accepted in ``proportions``; ``arm_angle``
#: (degrees below horizontal) overrides the pose's angle.
DEFAULT_PROPORTIONS = {
    "shoulder_width": 1.0,
    "hip_width": 1.0,
    "arm_length": 1.0,
    "leg_length": 1.0,
    "torso_length": 1.0,
    "head_size": 1.0,
    "girth": 1.0,
}


@dataclass(frozen=True)
class Mannequin:
    """A generated body: triangle surface plus its true joints and bone axes.

    ``vertices`` (V, 3) float64 metres, ``faces`` (F, 3) int64 (counter-clockwise seen from
    outside: outward normals), ``joints`` name -> (3,) position, ``segments`` bone axes as
    joint-name pairs, ``vertex_bone`` (V,) int64 index into ``segments``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    joints: dict[str, np.ndarray]
    segments: list[tuple[str, str]]
    vertex_bone: np.ndarray
    pose: str = "t"
    height: float = 1.75
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    forward: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def segment_endpoints(self) -> np.ndarray:
        """(S, 2, 3) start and end point of every bone axis in ``segments``."""
        return np.array([[self.joints[a], self.joints[b]] for a, b in self.segments])

    def to_trimesh(self):
        """The surface as a ``trimesh.Trimesh`` (imports trimesh)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


@dataclass(frozen=True)
class _Primitive:
    """A tapered capsule from a to b, radii ra -> rb; optional elliptic cross-section.

    ``flat`` is a unit direction (perpendicular to the axis) along which the cross-section
    is squashed to ``flat_factor`` of the radius.
    """

    a: np.ndarray
    b: np.ndarray
    ra: float
    rb: float
    segment: int
    flat: np.ndarray | None = None
    flat_factor: float = 1.0

    def distance(self, px, py, pz) -> np.ndarray:
        """Approximate signed distance at broadcastable coordinate arrays px, py, pz."""
        ab = self.b - self.a
        l2 = float(ab @ ab)
        dx, dy, dz = px - self.a[0], py - self.a[1], pz - self.a[2]
        t = np.clip((dx * ab[0] + dy * ab[1] + dz * ab[2]) / l2, 0.0, 1.0)
        qx, qy, qz = dx - t * ab[0], dy - t * ab[1], dz - t * ab[2]
        if self.flat is not None:
            n = self.flat
            s = (qx * n[0] + qy * n[1] + qz * n[2]) * (1.0 / self.flat_factor - 1.0)
            qx, qy, qz = qx + s * n[0], qy + s * n[1], qz + s * n[2]
        return np.sqrt(qx * qx + qy * qy + qz * qz) - (self.ra + t * (self.rb - self.ra))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        r = max(self.ra, self.rb)
        return np.minimum(self.a, self.b) - r, np.maximum(self.a, self.b) + r


def _smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum (blend width k, metres): fillets where parts meet."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def _layout(pose: str, props: dict[str, float], arm_angle: float):
    """Joints and body primitives of a 1.75 m-class body before the final height scaling."""
    p = props
    g = p["girth"]
    leg = p["leg_length"]
    torso = p["torso_length"]
    # Foot: a flattened tapered capsule whose sole touches y = 0.
    foot_flat = 0.6
    r_heel, r_toe = 0.042 * g, 0.032 * g
    hip_x = 0.095 * p["hip_width"]
    knee_x, ankle_x = hip_x + 0.005, hip_x + 0.012
    ankle_y = 0.085
    hip_y = ankle_y + 0.815 * leg
    knee_y = ankle_y + 0.42 * leg
    hips_y = hip_y + 0.035
    spine_y = hips_y + 0.15 * torso
    chest_y = hips_y + 0.32 * torso
    neck_y = hips_y + 0.50 * torso
    shoulder_y = neck_y - 0.03
    hs = p["head_size"]
    head_y = neck_y + 0.11 * hs
    head_r = 0.092 * hs
    head_c0 = head_y + 0.035 * hs
    head_c1 = head_c0 + 0.07 * hs
    head_top = head_c1 + head_r
    sh_x = 0.18 * p["shoulder_width"]
    upper, fore, hand = 0.29 * p["arm_length"], 0.25 * p["arm_length"], 0.18 * p["arm_length"]
    ang = math.radians(arm_angle)

    J: dict[str, np.ndarray] = {
        "Hips": np.array([0.0, hips_y, 0.0]),
        "Spine": np.array([0.0, spine_y, -0.01]),
        "Chest": np.array([0.0, chest_y, -0.01]),
        "Neck": np.array([0.0, neck_y, -0.015]),
        "Head": np.array([0.0, head_y, 0.0]),
        "HeadTop": np.array([0.0, head_top, 0.01]),
    }
    for side, sx in (("Left", 1.0), ("Right", -1.0)):
        d = np.array([sx * math.cos(ang), -math.sin(ang), 0.0])
        sh = np.array([sx * sh_x, shoulder_y, -0.01])
        J[f"{side}Shoulder"] = sh
        J[f"{side}Elbow"] = sh + upper * d
        J[f"{side}Wrist"] = sh + (upper + fore) * d
        J[f"{side}HandTip"] = sh + (upper + fore + hand) * d
        J[f"{side}Hip"] = np.array([sx * hip_x, hip_y, 0.0])
        J[f"{side}Knee"] = np.array([sx * knee_x, knee_y, 0.01])
        J[f"{side}Ankle"] = np.array([sx * ankle_x, ankle_y, -0.01])
        J[f"{side}ToeTip"] = np.array([sx * (ankle_x + 0.01), r_toe * foot_flat, 0.165])

    seg = {s: i for i, s in enumerate(SEGMENTS)}
    z = np.array([0.0, 0.0, 1.0])
    prims = [
        # torso: elliptic (shallower front-back), tapering into the neck
        _Primitive(J["Hips"] + [0, -0.02, 0], J["Spine"], 0.125 * g, 0.12 * g,
                   seg[("Hips", "Spine")], z, 0.72),
        _Primitive(J["Spine"], J["Chest"], 0.12 * g, 0.145 * g, seg[("Spine", "Chest")], z, 0.68),
        _Primitive(J["Chest"], J["Neck"] + [0, -0.04, 0], 0.145 * g, 0.11 * g,
                   seg[("Chest", "Neck")], z, 0.62),
        _Primitive(J["Neck"] + [0, -0.04, 0], J["Head"] + [0, 0.02, 0], 0.05 * g, 0.048 * g,
                   seg[("Neck", "Head")]),
        _Primitive(np.array([0.0, head_c0, 0.01]), np.array([0.0, head_c1, 0.01]),
                   head_r, head_r, seg[("Head", "HeadTop")]),
    ]  # fmt: skip
    for side, sx in (("Left", 1.0), ("Right", -1.0)):
        d = np.array([sx * math.cos(ang), -math.sin(ang), 0.0])
        palm = np.cross(d, z)  # perpendicular to the arm in the frontal plane
        palm /= np.linalg.norm(palm)
        pelvis_end = J[f"{side}Hip"] + [0.0, 0.02, 0.0]
        prims += [
            _Primitive(J["Hips"] + [0, -0.01, 0], pelvis_end, 0.105 * g, 0.095 * g,
                       seg[("Hips", f"{side}Hip")], z, 0.85),
            _Primitive(J["Chest"] + [0, 0.12 * torso, 0], J[f"{side}Shoulder"], 0.075 * g,
                       0.058 * g, seg[("Chest", f"{side}Shoulder")], z, 0.8),
            _Primitive(J[f"{side}Shoulder"], J[f"{side}Elbow"], 0.052 * g, 0.04 * g,
                       seg[(f"{side}Shoulder", f"{side}Elbow")]),
            _Primitive(J[f"{side}Elbow"], J[f"{side}Wrist"], 0.04 * g, 0.03 * g,
                       seg[(f"{side}Elbow", f"{side}Wrist")]),
            _Primitive(J[f"{side}Wrist"] + 0.02 * d, J[f"{side}HandTip"] - 0.028 * g * d,
                       0.042 * g, 0.028 * g, seg[(f"{side}Wrist", f"{side}HandTip")], palm, 0.5),
            _Primitive(J[f"{side}Hip"], J[f"{side}Knee"], 0.082 * g, 0.052 * g,
                       seg[(f"{side}Hip", f"{side}Knee")]),
            _Primitive(J[f"{side}Knee"], J[f"{side}Ankle"], 0.052 * g, 0.036 * g,
                       seg[(f"{side}Knee", f"{side}Ankle")]),
            _Primitive(np.array([sx * ankle_x, r_heel * foot_flat, -0.035]),
                       J[f"{side}ToeTip"] - [0.0, 0.0, r_toe],
                       r_heel, r_toe, seg[(f"{side}Ankle", f"{side}ToeTip")],
                       np.array([0.0, 1.0, 0.0]), foot_flat),
        ]  # fmt: skip
    return J, prims, head_top


def make_mannequin(
    pose: str = "t",
    *,
    height: float = 1.75,
    proportions: dict[str, float] | None = None,
    resolution: int = 150,
    target_vertices: int | None = 4000,
    seed: int | None = None,
) -> Mannequin:
    """Generate a closed, manifold mannequin surface with its true joints.

    pose: ``"t"`` (arms horizontal), ``"a"`` (45° down) or ``"down"`` (70° down, hands
    clear of the hips). height: head top above the soles, metres (the whole body scales).
    proportions: multipliers overriding :data:`DEFAULT_PROPORTIONS` and/or ``arm_angle``
    in degrees below the horizontal. resolution: grid cells along the height for marching
    cubes (finer = slower; 150 resolves hands and feet well). target_vertices: decimate to
    about this many vertices (None keeps the marching-cubes mesh, ~4x more). seed: None for
    the nominal body; an int jitters proportions (±4 %) and the arm angle (±5°).
    """
    if pose not in POSE_ARM_ANGLE:
        raise ValueError(f"pose must be one of {sorted(POSE_ARM_ANGLE)}, not {pose!r}")
    if not (height > 0 and math.isfinite(height)):
        raise ValueError(f"height must be a positive number of metres, not {height!r}")
    props = dict(DEFAULT_PROPORTIONS)
    arm_angle = POSE_ARM_ANGLE[pose]
    if seed is not None:
        rng = np.random.default_rng(seed)
        for k in props:
            props[k] *= float(np.clip(rng.normal(1.0, 0.04), 0.9, 1.1))
        arm_angle += float(np.clip(rng.normal(0.0, 3.0), -5.0, 5.0))
    for k, v in (proportions or {}).items():
        if k == "arm_angle":
            arm_angle = float(v)
        elif k in props:
            props[k] = float(v)
        else:
            raise ValueError(f"unknown proportion {k!r}; known: {sorted(props)} and arm_angle")

    joints, prims, head_top = _layout(pose, props, arm_angle)
    cell, blend = head_top / resolution, 0.02
    verts, faces = _polygonize(prims, cell=cell, blend=blend)
    if target_vertices is not None and len(verts) > target_vertices * 1.2:
        verts, faces = _decimate(verts, faces, target_vertices)
    vertex_bone = _vertex_bone(verts, joints, prims, blend=blend, tol=cell)

    s = height / head_top
    return Mannequin(
        vertices=verts * s,
        faces=faces,
        joints={k: v * s for k, v in joints.items()},
        segments=list(SEGMENTS),
        vertex_bone=vertex_bone,
        pose=pose,
        height=float(height),
    )


def _polygonize(prims: list[_Primitive], cell: float, blend: float):
    """Sample the smooth union of ``prims`` on a grid of ``cell`` metres; marching cubes."""
    from skimage.measure import marching_cubes

    lo = np.min([p.bounds()[0] for p in prims], axis=0) - 3 * cell
    hi = np.max([p.bounds()[1] for p in prims], axis=0) + 3 * cell
    shape = np.ceil((hi - lo) / cell).astype(int) + 1
    axes = [lo[i] + cell * np.arange(shape[i]) for i in range(3)]
    grid = np.full(tuple(shape), 1.0, dtype=np.float64)
    for p in prims:
        # Evaluate each part only inside its own box (+ blend): ~10x faster than the full grid.
        blo, bhi = p.bounds()
        i0 = np.maximum(np.floor((blo - blend - lo) / cell).astype(int), 0)
        i1 = np.minimum(np.ceil((bhi + blend - lo) / cell).astype(int) + 1, shape)
        px = axes[0][i0[0] : i1[0], None, None]
        py = axes[1][None, i0[1] : i1[1], None]
        pz = axes[2][None, None, i0[2] : i1[2]]
        sl = tuple(slice(i0[k], i1[k]) for k in range(3))
        grid[sl] = _smooth_min(grid[sl], p.distance(px, py, pz), blend)
    verts, faces, _, _ = marching_cubes(grid, level=0.0, spacing=(cell, cell, cell))
    verts = verts.astype(np.float64) + lo
    faces = faces.astype(np.int64)
    # skimage orients triangles towards decreasing values (inside): flip for outward normals.
    if _signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _decimate(verts: np.ndarray, faces: np.ndarray, target_vertices: int):
    """Quadric decimation keeping the topology (the proxy's checked fast-simplification,
    pymeshlab's topology-preserving collapse as its fallback), to ~``target_vertices``."""
    from armature.mesh.proxy import _decimate as decimate_checked

    v, f, _ = decimate_checked(verts, faces, target_vertices)
    return v, f


def _vertex_bone(verts, joints, prims, *, blend: float, tol: float) -> np.ndarray:
    """``vertex_bone`` (see the module docstring): the nearest reachable bone decides the
    joint (:func:`_nearest_bone`); when the capsule that generated the vertex is another
    bone of that same joint (the Chest's three, the Hips' three), the capsule's bone is
    kept, so that the label still names the body part (upper torso, pelvis) where the
    skin's ownership does not call for a change."""
    bone = _nearest_bone(verts, joints, prims, blend=blend, tol=tol)
    part = _generating_part(verts, prims)
    owner = np.array([CANONICAL_JOINTS.index(a) for a, _ in SEGMENTS])  # skin owner
    return np.where(owner[part] == owner[bone], part, bone).astype(np.int64)


def _generating_part(verts: np.ndarray, prims: list[_Primitive]) -> np.ndarray:
    """Segment index of the primitive (capsule) with the smallest distance at each vertex."""
    d = np.stack([p.distance(verts[:, 0], verts[:, 1], verts[:, 2]) for p in prims], axis=1)
    seg = np.array([p.segment for p in prims], dtype=np.int64)
    return seg[np.argmin(d, axis=1)]


def _body_field(prims: list[_Primitive], pts: np.ndarray, blend: float) -> np.ndarray:
    """The body's signed distance (metres, < 0 inside) at (N, 3) points: the same smooth
    union of the primitives that :func:`_polygonize` samples."""
    f = np.full(len(pts), 1.0)
    for p in prims:
        f = _smooth_min(f, p.distance(pts[:, 0], pts[:, 1], pts[:, 2]), blend)
    return f


def _nearest_bone(
    verts: np.ndarray,
    joints: dict[str, np.ndarray],
    prims: list[_Primitive],
    *,
    blend: float,
    tol: float,
    candidates: int = 4,
    samples: int = 12,
) -> np.ndarray:
    """(V,) index into :data:`SEGMENTS` of the nearest bone axis reachable from each vertex
    through the body.

    Bones are ranked by the distance from the vertex to the axis segment; ties (the
    closest point of several bones is the joint they share) go to the bone whose direction
    from that joint makes the smallest angle with the vertex's direction from it. A bone
    is reachable unless the straight line from the vertex to its closest point leaves the
    analytic body and enters it again (sampled at ``samples`` points, inside meaning field
    ≤ ``tol``, which absorbs the surface's polygonization error): flesh on the flank of the
    torso is not the arm's that hangs a few centimetres away. The first reachable of the ``candidates`` nearest wins,
    else the nearest. Written out here rather than taken from armature.rig so that the
    ground truth does not depend on the code it checks (which works on the triangles).
    """
    a = np.array([joints[s[0]] for s in SEGMENTS])
    b = np.array([joints[s[1]] for s in SEGMENTS])
    ab = b - a
    length2 = np.einsum("sk,sk->s", ab, ab)
    rel = verts[:, None, :] - a[None]
    t = np.clip(np.einsum("vsk,sk->vs", rel, ab) / length2, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    diff = verts[:, None, :] - q
    d = np.sqrt(np.einsum("vsk,vsk->vs", diff, diff))
    # cos of the angle between (vertex - closest point) and the bone's direction from the
    # closest point onwards: 0 inside the span, < 0 past an end.
    sign = np.where(t <= 0.0, 1.0, np.where(t >= 1.0, -1.0, 0.0))
    cos = sign * np.einsum("vsk,sk->vs", diff, ab) / (np.maximum(d, 1e-300) * np.sqrt(length2))
    # Relative 1e-9: far below any real difference in distance, far above rounding.
    order = np.argsort(d * (1.0 - 1e-9 * cos), axis=1, kind="stable")
    rows = np.arange(len(verts))
    bone = order[:, 0].copy()
    todo = rows
    frac = np.linspace(0.0, 1.0, samples + 1)[1:]
    for r in range(min(candidates, len(SEGMENTS))):
        if not len(todo):
            break
        s = order[todo, r]
        v, target = verts[todo], q[todo, s]
        pts = v[:, None, :] + frac[None, :, None] * (target - v)[:, None, :]
        field = _body_field(prims, pts.reshape(-1, 3), blend).reshape(len(todo), samples)
        inside = field <= tol
        # Blocked when the line leaves the body and enters it again (another part lies
        # in between). A line that leaves and stays out is fine: some bones run a little
        # outside the flesh (the foot's axis over the instep next to the ankle).
        left = np.logical_or.accumulate(~inside, axis=1)
        ok = ~(inside[:, 1:] & left[:, :-1]).any(axis=1)
        bone[todo[ok]] = s[ok]
        todo = todo[~ok]
    return bone.astype(np.int64)


def transform(
    mannequin: Mannequin,
    *,
    rotation=None,
    scale: float = 1.0,
    translation=(0.0, 0.0, 0.0),
) -> Mannequin:
    """A copy moved by ``x' = scale * R x + translation`` (vertices, joints, up, forward).

    rotation: None, a ``scipy.spatial.transform.Rotation`` or a (3, 3) rotation matrix.
    Faces, segments and ``vertex_bone`` are unchanged; ``height`` scales with ``scale``.
    """
    if rotation is None:
        R = np.eye(3)
    elif hasattr(rotation, "as_matrix"):
        R = np.asarray(rotation.as_matrix(), dtype=np.float64)
    else:
        R = np.asarray(rotation, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError("rotation must be a scipy Rotation or a 3x3 matrix")
    t = np.asarray(translation, dtype=np.float64).reshape(3)
    s = float(scale)

    def move(x: np.ndarray) -> np.ndarray:
        return s * (np.asarray(x) @ R.T) + t

    return replace(
        mannequin,
        vertices=move(mannequin.vertices),
        joints={k: move(v) for k, v in mannequin.joints.items()},
        up=mannequin.up @ R.T,
        forward=mannequin.forward @ R.T,
        height=mannequin.height * abs(s),
    )
