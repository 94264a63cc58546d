"""Joint pieces: on characters built of separate rigid pieces, the pivot a joint turns about.

Robots, mannequins and VRoid-style parts put a small separate piece at each pivot — a ball,
a cylinder or a box around the limb at the elbow, the knee, the wrist or the shoulder —
and the artist's joint is its centre (development set: the Godot mannequin's elbows,
wrists and knees, a Quaternius mech's elbows, VRM boxes' shoulders and elbows, VRoid
shoulder-to-wrist parts: 0.0-0.4 % of the height from the rig's joint once snapped, from
2.4-6.5 % placed from the surface). :func:`snap_to_joint_pieces` moves a placed joint to
such a piece's centre when the piece is unmistakably one:

- a separate piece (connected surface, coincident vertices merged) of at least
  :data:`MIN_VERTICES` vertices, its diameter at most :data:`MAX_SIZE` of the limb
  (shoulder-wrist or hip-ankle): a pivot, not a segment or a hand; its centre is the
  area-weighted centre of its surface (independent of orientation and tessellation);
- centred within :data:`NEAR` of the limb's length from the placed joint, and on the
  limb's axis (its centre within half its cross width of the line);
- compact along the limb (no longer along it than it is wide, up to a tessellated
  ball's poles: :data:`COMPACT`) and closed around the axis
  (its surface seen in all :data:`SECTORS` sectors around its centre): a ring, a ball, a
  sleeve — not a knee pad, a plate or a strap on one side;
- not threaded on the limb: no other piece runs through it from one end to the other
  (a bracelet, a cuff or a ring on a continuous arm; a pivot's segments end in it);
- mirrored: the same joint of the other side snaps too, to a piece of about the same size
  and vertex count (decorations are rarely symmetric, a rigid body's pivots are).

One piece serves one joint (the limb's more proximal, then the nearer); of two pivots
at a shoulder the outer one is the upper arm's (VRM figures: the inner is the clavicle's).
Hips and ankles are left alone: what wraps the
thigh's top or the ankle there is a belt, a skirt or a boot far more often than a pivot
(a quaternius adventurer's belt pouches, the mannequin's feet: 2-3 % worse snapped).
Single-piece meshes are untouched. The rule moved the development set's mean limb error
from 2.77 to 2.56 % of the height, and no character got worse; the proximal claim, the
outer shoulder pivot and the wrist after its elbow's pivot then took the VRM box figure
from 4.60 to 1.86 % (24 characters 2.55 -> 2.43 %; the mech's wrists 0.02 better, no
other character changed).
"""

from __future__ import annotations

import numpy as np

from armature.mesh.proxy import vertex_components
from armature.skeleton.placement import UPPER_ARM_SHARE, sample_surface
from armature.skeleton.slices import ELBOW_FRACTION

#: Joint groups a piece may carry, with the limb (first, last joint) that measures them.
GROUPS = {"Shoulder": ("Shoulder", "Wrist"), "Elbow": ("Shoulder", "Wrist"),
          "Wrist": ("Shoulder", "Wrist"), "Knee": ("Hip", "Ankle")}
#: Fewest vertices of a pivot piece (the development set's measured 42-182; an 8-vertex
#: cube beside a round robot's wrist is a button).
MIN_VERTICES = 16
#: Largest diameter of a joint piece (twice its farthest vertex from its centre) / the
#: limb's length: a pivot, not a hand or a segment.
MAX_SIZE = 0.25
#: Largest distance from the placed joint to the piece's centre / the limb's length (the
#: placed joints measured up to 0.23 away on the pieced characters).
NEAR = 0.25
#: Longest extent along the limb / the piece's cross width. A ball is as long as it is
#: wide, but a tessellated one is longer along its poles than across its widest ring of
#: vertices: UV spheres of 9-32 rings measure 1.001-1.015 with their poles on the limb,
#: 6 rings 1.052, an icosphere about 1.0; at exactly 1.0 every UV-sphere pivot was refused
#: (the Godot mannequin's shoulder balls, 1.034: its limb error 0.98 -> 0.76 % once they
#: snap, no other development character changed). A robot's stubby finger pieces beside
#: the wrist measure 1.08 (GDBot: wrists 5 -> 9.5 % off at 1.1).
COMPACT = 1.06
#: The piece's surface must be seen in every one of these sectors around its centre.
SECTORS = 12
#: Mirrored pieces: sizes within this fraction, vertex counts within MIRROR_VERTICES.
MIRROR_SIZE = 0.25
MIRROR_VERTICES = 0.5
#: A piece another piece enters and leaves, reaching this fraction of its half-length
#: beyond its centre on both sides, is threaded on the limb (not a pivot).
THREADED = 0.8
#: Points sampled (area-uniform, fixed seed) on a candidate piece for the sector test:
#: a low-poly box has only its 8 corners as vertices.
_SAMPLES = 300


def mesh_pieces(V: np.ndarray, F: np.ndarray) -> tuple[int, np.ndarray]:
    """(number of pieces, piece label per vertex): connected surfaces, vertices at the same
    place (within 1e-5 of the mesh's size) merged first (glTF splits vertices at UV seams)."""
    if len(F) == 0:
        return 1, np.zeros(len(V), dtype=np.int64)
    size = float(np.ptp(V, axis=0).max()) or 1.0
    _, inv = np.unique(np.round(V / (size * 1e-5)).astype(np.int64), axis=0,
                       return_inverse=True)
    inv = inv.reshape(-1)
    count, lab = vertex_components(int(inv.max()) + 1, inv[F])
    return count, lab[inv]


def _closed_around(V, F, faces_of_piece, centre, axis) -> bool:
    """Whether the piece's surface is seen in all SECTORS sectors around ``centre`` about
    ``axis`` (area-uniform samples of its faces)."""
    pts = sample_surface(V, F[faces_of_piece], _SAMPLES, seed=0)
    e1 = np.cross(axis, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    d = pts - centre
    ang = np.arctan2(d @ e2, d @ e1)
    sector = np.floor((ang + np.pi) / (2 * np.pi / SECTORS)).astype(np.int64) % SECTORS
    return len(np.unique(sector)) == SECTORS


def _threaded(V, lab, piece, centre, axis, half_length, radius, span) -> bool:
    """Whether another piece runs right through ``piece`` along the limb (vertices inside
    its radius on both sides, within ``span`` of its centre): a bracelet, a cuff or a
    ring on a continuous arm. A pivot's neighbours end inside it or short of it. Vertices
    only: a low-poly segment has them at its ends alone."""
    d = V - centre
    along = d @ axis
    across = np.linalg.norm(d - np.outer(along, axis), axis=1)
    near = (lab != piece) & (across < radius) & (np.abs(along) < span)
    if not near.any():
        return False
    others, at = lab[near], along[near]
    lo = np.full(int(lab.max()) + 1, np.inf)
    hi = np.full(int(lab.max()) + 1, -np.inf)
    np.minimum.at(lo, others, at)
    np.maximum.at(hi, others, at)
    reach = THREADED * half_length
    return bool(np.any((lo <= -reach) & (hi >= reach)))


def snap_to_joint_pieces(joints: dict, V: np.ndarray, F: np.ndarray) -> list[dict]:
    """Move the joints of :data:`GROUPS` in ``joints`` (canonical name → (3,) position,
    changed in place) to the centre of their joint piece (module docstring), then a wrist
    whose forearm the elbow's move made implausible (:func:`_wrists_after_elbows`);
    returns one entry per moved joint for the report: ``joint``, ``piece_vertices`` (0 for
    such a wrist), ``moved`` (the distance, mesh units), ``rule`` ("pivot piece" or
    "forearm after the elbow's pivot")."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    count, lab = mesh_pieces(V, F)
    if count < 2:
        return []
    # per piece: the area-weighted centre of its surface and its radius about it (both
    # independent of the mesh's orientation and of how densely it is tessellated)
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face_lab = lab[F[:, 0]]
    weight = np.bincount(face_lab, weights=area, minlength=count)
    centre = np.stack([np.bincount(face_lab, weights=area * tri[:, :, k].mean(axis=1),
                                   minlength=count) for k in range(3)], axis=1)
    has = weight > 0
    centre[has] /= weight[has, None]
    radius = np.zeros(count)
    np.maximum.at(radius, lab, np.linalg.norm(V - centre[lab], axis=1))
    nv = np.bincount(lab, minlength=count)

    found: dict[str, tuple[float, int, float]] = {}  # joint -> (distance, piece, size)
    for side in ("Left", "Right"):
        for group, (first, last) in GROUPS.items():
            name = side + group
            a, b = np.asarray(joints[side + first], float), np.asarray(joints[side + last], float)
            L = float(np.linalg.norm(b - a))
            if L <= 0:
                continue
            u = (b - a) / L
            j = np.asarray(joints[name], float)
            dist = np.linalg.norm(centre - j, axis=1)
            ok = has & (nv >= MIN_VERTICES) & (2 * radius <= MAX_SIZE * L) & (dist <= NEAR * L)
            best = None
            for i in np.flatnonzero(ok)[np.argsort(dist[ok])]:
                Q = V[lab == i] - centre[i]
                along = Q @ u
                across = np.linalg.norm(Q - np.outer(along, u), axis=1).max()
                rel = centre[i] - a
                if np.linalg.norm(rel - (rel @ u) * u) > across:  # off the limb axis
                    continue
                if np.ptp(along) > COMPACT * 2 * across:
                    continue
                if not _closed_around(V, F, np.flatnonzero(face_lab == i), centre[i], u):
                    continue
                if _threaded(V, lab, i, centre[i], u, 0.5 * np.ptp(along), across, 0.5 * L):
                    continue
                cand = (float(dist[i]), int(i), float(2 * radius[i] / L))
                if group != "Shoulder":
                    best = cand
                    break
                # two pivots at the shoulder (a VRM figure's clavicle cube, then its upper
                # arm's): the upper arm turns about the outer one
                if best is None or (centre[i] - centre[best[1]]) @ u > 0:
                    best = cand
            if best is not None:
                found[name] = best
    # one piece, one joint: the more proximal joint of the limb keeps it (shoulder, elbow,
    # wrist; the same on both sides, as a joint snaps only with its mirror image), then
    # the nearer. VRM boxes' elbow cube is about as near the placed wrist as the placed
    # elbow: by distance alone it went to the elbow on one side and to the wrist on the
    # other (neither snapped), or to both wrists of a decimated copy (15 % off); a wrist
    # left without its pivot is then placed from its elbow's (_wrists_after_elbows)
    order = {g: k for k, g in enumerate(GROUPS)}
    by_piece: dict[int, str] = {}
    for name, (_, i, _) in sorted(found.items(), key=lambda kv: (
            order[kv[0].removeprefix("Left").removeprefix("Right")], kv[1][0])):
        if i in by_piece:
            continue
        by_piece[i] = name
    found = {n: found[n] for n in by_piece.values()}
    moved = []
    for group in GROUPS:
        left, right = found.get("Left" + group), found.get("Right" + group)
        if left is None or right is None:
            continue
        if abs(left[2] - right[2]) > MIRROR_SIZE * max(left[2], right[2]):
            continue
        if abs(int(nv[left[1]]) - int(nv[right[1]])) > MIRROR_VERTICES * max(nv[left[1]], nv[right[1]]):
            continue
        for name, (_, i, _) in (("Left" + group, left), ("Right" + group, right)):
            new = centre[i].copy()
            moved.append({"joint": name, "piece_vertices": int(nv[i]),
                          "moved": float(np.linalg.norm(new - np.asarray(joints[name], float))),
                          "rule": "pivot piece"})
            joints[name] = new
    moved += _wrists_after_elbows(joints, {m["joint"] for m in moved})
    return moved


def _wrists_after_elbows(joints: dict, snapped: set[str]) -> list[dict]:
    """A wrist left where it was placed when its elbow moved to a pivot piece, now making
    the upper arm's share of shoulder → elbow → wrist implausible (outside
    placement.UPPER_ARM_SHARE, the development rigs' 0.39-0.61), moves along its forearm
    to the share of slices.ELBOW_FRACTION (an anthropometric 0.54): the elbow's pivot is
    the surer of the two (VRM boxes of uniform width leave the wrist's section nowhere
    in particular: 8.2 % of the height off, the forearm a third of the upper arm)."""
    out = []
    for side in ("Left", "Right"):
        el, wr = side + "Elbow", side + "Wrist"
        if el not in snapped or wr in snapped:
            continue
        s, e, w = (np.asarray(joints[side + k], float) for k in ("Shoulder", "Elbow", "Wrist"))
        upper, fore = float(np.linalg.norm(e - s)), float(np.linalg.norm(w - e))
        if fore <= 0 or UPPER_ARM_SHARE[0] <= upper / (upper + fore) <= UPPER_ARM_SHARE[1]:
            continue
        new = e + (w - e) / fore * upper * (1 - ELBOW_FRACTION) / ELBOW_FRACTION
        out.append({"joint": wr, "piece_vertices": 0, "moved": float(np.linalg.norm(new - w)),
                    "rule": "forearm after the elbow's pivot"})
        joints[wr] = new
    return out
