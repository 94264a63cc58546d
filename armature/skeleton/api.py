"""Mesh (+ curve skeleton) → 17-joint BVH rest skeleton, with a report.

``build_skeleton(path, …)`` is the public entry point (CLI and HTTP service);
``skeleton_from_curve(mesh, curve, …)`` does the same from objects already in memory.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armature.errors import ArmatureError, NotHumanError, UnusableSkeletonError
from armature.skeleton.frame import ALIGNED_ASYMMETRY, decide_facing, surface_frame
from armature.skeleton.graph import build_tree, graft_missing_head, surface_radius
from armature.skeleton.markers import apply_markers, sides_flipped
from armature.skeleton.naming import joint_name
from armature.skeleton.pieces import snap_to_joint_pieces
from armature.skeleton.placement import END_SITES, JOINTS, PARENTS, place_joints, sample_surface
from armature.skeleton.recognize import axis_name, parse_axis, recognize
from armature.skeleton.referee import LIMBS, limb_gaps, referee_limbs
from armature.skeleton.slices import FINE_ROWS, ArmsNotFound, read_joints
from armature.skeleton.verdict import (
    CHECK_APART,
    Quality,
    facing_body_support,
    joint_asymmetry,
)
from armature.skeleton.verdict import assess as assess_signals

Progress = Callable[[str, float], Any]

#: The curve skeleton's own clean-up prunes leaf branches shorter than 2 junction radii;
#: for a skeleton that is too eager (an elephant's stocky leg is 1.9 radii long), so the
#: builder asks it to prune lazily (only stubs under 1 radius, and branches carrying
#: under 2 % of the surface) and leaves the choice of the five extremities among the
#: survivors to the tree pruning (protrusion beyond the junction) and to the body
#: recognizer, which tries every choice of five and leaves out ears, horns or a weapon.
PRUNE_FACTOR = 1.0
#: Below this cue agreement (armature.skeleton.frame) a direction is reported as uncertain
#: in the report's ``warnings``.
LOW_CONFIDENCE = 0.5
#: When the curve skeleton's limb joints are on average this far (fraction of the height)
#: from the surface reading's, the curve skeleton was misread (hair buns or boots taken
#: for limbs): the surface reading is used. Measured on the development set: 1.6-7.4 %
#: on the characters the curve skeleton reads right, 43 % on one it misreads; the
#: elephant (trunk and ears, not a human body plan for the surface reading) 20 %.
DISAGREE = 0.25
LEGS_MISMATCH = 0.25  # a stride in a relaxed stance stays well under this
#: A curve skeleton's reading further than BLEND_MAX from the surface's, whose limb joints
#: are on average further than this (fraction of the height) from the mirror images of
#: the other side's while the surface reading's are within half as far, misread a side:
#: the surface reading is used. Development characters' curve readings: 0.2-1.4 % (4.4 %
#: turned 10 degrees about up, the surface's as much); a chibi turned 10 degrees 19.6 %
#: (its surface reading 1.2 %), limb error 13.6 -> 3.0 %.
MIRROR_MISREAD = 0.1
#: Two readings that agree (limb joints within BLEND_MAX of the height on average) are
#: averaged, joint group by joint group, with these weights of the surface reading: their
#: errors are largely independent (development set, the 13 characters the curve skeleton
#: reads, mean error curve / surface / a quarter of the surface's: elbows 2.84 / 2.91 /
#: 2.73, wrists 2.52 / 2.91 / 2.39, thigh joints 3.05 / 4.58 / 2.89, knees 2.49 / 3.19 /
#: 2.27, ankles 2.43 / 3.10 / 2.37; shoulders 3.18 / 3.12, half and half 2.63). One weight
#: for every group: half for the shoulders was no better on the characters' mean (2.75
#: vs 2.77 %) and moved the shoulder line off both readings (the live poses' chest then
#: lagged the offline retarget's by up to 1.03 deg on a real take, 0.86 at a quarter).
#: The characters' limb means: 2.87 -> 2.77 %, the worst 6.22 -> 4.94 %; the best get
#: worse by up to 0.3 % (quaternius_adventurer 1.61 -> 1.92).
BLEND_MAX = 0.1
BLENDED = "curve skeleton and surface slices"
BLEND = {"Shoulder": 0.25, "Elbow": 0.25, "Wrist": 0.25, "Hip": 0.25, "Knee": 0.25,
         "Ankle": 0.25}
#: Limits of :func:`standing_human_problem` (fractions of the height; the measured
#: ranges are in its docstring).
FEET_OFF_FLOOR = 0.2
LEG_MIN = 0.09
#: A head branch whose tip is above this fraction of the height is no snout or trunk.
SNOUT_BELOW = 0.9
#: Surface samples for the frame cues and the surface reading (area-uniform, the mesh's
#: vertices left out so that any tessellation of a surface reads alike). Development set:
#: with the vertices plus 30,000 samples, the characters' limb error moved by 0.67 % of
#: the height on average between three sample seeds (7.9 % on a 550-vertex character, a
#: 16 % hip move), and midpoint-subdivided copies of the meshes (same surfaces, 20-70k
#: vertices) read 4.18 % on average against 2.48 %, one mirrored. With area samples
#: only, and the surface reading on the triangles themselves (armature.skeleton.slices):
#: 2.42-2.46 % over three seeds (case spread 0.11 %, the rest in the curve skeleton's
#: placement), subdivided copies 2.54 %, none mirrored.
SURFACE_SAMPLES = 40000
LIMB_JOINTS = [j for j in JOINTS if j.startswith(("Left", "Right"))]
#: A curve skeleton read as a human whose limb joints are on average further than this
#: (fraction of the height) from the surface reading's is computed again on a proxy of
#: RETRY_PROXY of the vertices, and that reading is kept if it agrees within this: the
#: contraction of one proxy tessellation can merge an arm into the head (midpoint-
#: subdivided copies of CesiumMan and the Quaternius cleric, decimated to a 5,000-vertex
#: proxy: wrists 33-35 % off, disagreement 7.7 and 9.2 %; on a 2,500-vertex proxy 1.2 and
#: 1.7 %, limb error 1.7-1.8 %). The development characters read well at 1.3-5.8 %, so
#: none is retried; a coarser proxy is no better in general (24 characters: 2.55 ->
#: 2.64 %), only as a second opinion.
RETRY_DISAGREE = 0.06
#: Readings further apart than this (the verdict's CHECK_APART), or with a limb the mirror
#: referee had to decide, are tried again on the coarser proxy: the third opinion
#: (_retry_coarser). Development set: quaternius_mech_mike (4.90 % apart) reads 4.45 %
#: apart there, limb error 3.46 -> 3.14 %; quaternius_bunny (4.66 %) is no human there,
#: and its surface reading alone is better than the blend, 4.42 -> 3.47 %; the other 22
#: are not retried (the elephant, 19 %, keeps its first reading). Dev mean 2.33 -> 2.28 %.
RETRY_FAR = CHECK_APART
RETRY_PROXY = 0.5


@dataclass
class SkeletonResult:
    """What :func:`build_skeleton` returns.

    skeleton: the :class:`armature.bvh.Skeleton` (17 joints, depth-first, root ``Hips``
    with position channels, every joint ZXY rotations, End Sites at head top, hand tips
    and toe tips); its rest pose puts every joint where it sits inside the mesh.
    motion: a one-frame rest :class:`armature.bvh.Motion` (zero rotations, root at the
    Hips position), ready for :func:`armature.bvh.write_bvh`.
    joints: canonical joint name → (3,) position in mesh coordinates and units (also the
    End Site points under ``HeadTop``, ``LeftHandTip``, …, in ``end_sites``).
    curve: the curve skeleton it was built from. report: a JSON-ready dict (joint
    positions, bone lengths, up/forward, curve-skeleton statistics, timings per stage,
    ``quality``). quality: the :class:`armature.skeleton.verdict.Quality` (``verdict``
    good / check / unusable, ``reason``, ``markers`` that would settle a doubt).
    """

    skeleton: Any
    motion: Any
    joints: dict[str, np.ndarray]
    curve: Any
    report: dict
    end_sites: dict[str, np.ndarray] = field(default_factory=dict)
    quality: Any = None


def _axis_arg(spec, what: str) -> np.ndarray | None:
    try:
        return parse_axis(spec)
    except ValueError as e:
        raise ArmatureError(f"--{what}: {e}") from None


def skeleton_from_curve(mesh, curve, *, up="auto", forward="auto", naming="biovision",
                        markers: dict | None = None, progress: Progress | None = None,
                        _timings: dict | None = None,
                        _curve_unstable: bool = False) -> SkeletonResult:
    """The 17-joint skeleton of ``mesh`` (``.vertices`` (V, 3), ``.faces`` (F, 3)) from its
    curve skeleton ``curve`` (``.nodes`` (N, 3), ``.edges`` (E, 2), ``.vertex_node`` (V,)
    per mesh vertex, optional ``.stats``), both in the mesh's coordinates. A ``.radius``
    is not needed: each node's radius is measured here as its distance to the surface.

    The stages, in order (each function's docstring states its rule):
    :func:`read_frame` (up from the surface cues), :func:`read_curve_skeleton` (the body
    recognized on the curve skeleton's tree), :func:`orient` (the facing: cues, curve
    skeleton, markers), :func:`place_curve_joints` (the curve skeleton's joints, refused
    when they are no standing human), :func:`read_surface` (the second reading, from the
    surface's slices), :func:`cross_check` (which reading, or their blend),
    :func:`place` (joint pieces, markers), :func:`assess` (the verdict), then the BVH and
    the report are assembled.

    up / forward: ``"auto"`` or an axis ``"+x" … "-z"`` to force it. naming:
    ``"biovision"`` or ``"mixamo"``. markers: parsed user markers
    (:func:`armature.skeleton.markers.parse_markers`): the marked joints snap to them and
    left/right markers settle the facing. Raises NotHumanError when neither reading is a
    recognizable human (the message says what was found). ``_curve_unstable`` (for
    :func:`build_skeleton`'s retry): the curve skeleton was no human at another
    resolution, so the surface reading is used whenever there is one.
    """
    timings = dict(_timings or {})
    up_v, fw_v = _axis_arg(up, "up"), _axis_arg(forward, "forward")
    if up_v is not None and fw_v is not None and abs(float(up_v @ fw_v)) > 0.99:
        raise ArmatureError(f"--forward {forward} cannot be parallel to --up {up}")
    joint_name("Hips", naming)  # validates the scheme before any work
    V, F, nodes, edges, vnode = _inputs(mesh, curve)

    t0 = time.perf_counter()
    if progress:
        progress("recognizing the body", 0.85)
    fr = read_frame(V, F, up_v)
    cur = read_curve_skeleton(fr, nodes, edges, V, F, vnode, fw_v)
    ori = orient(fr, cur, V, vnode, fw_v, markers)
    t1 = time.perf_counter()
    timings["recognize_s"] = round(t1 - t0, 4)
    if progress:
        progress("placing joints", 0.9)
    place_curve_joints(fr, cur, ori, V, F, vnode)
    reading, slice_error = read_surface(fr, ori, V, F, curve_read=cur.body is not None)
    choice = cross_check(fr, cur, ori, reading, slice_error, unstable=_curve_unstable)
    pieces, marked = place(choice, V, F, ori.up, markers)
    quality = assess(fr, ori, choice, marked)
    t2 = time.perf_counter()
    timings["place_joints_s"] = round(t2 - t1, 4)
    res = _assemble(fr, cur, ori, choice, pieces, marked, V, F, nodes, edges, curve,
                    naming, timings, t2)
    res.quality = quality
    res.report["quality"] = quality.as_dict()
    return res


def _inputs(mesh, curve):
    """The mesh's and curve skeleton's arrays ``V, F, nodes, edges, vertex_node``.

    Rule: a curve skeleton of under 5 nodes or 4 edges is no human (NotHumanError); one
    that maps another number of vertices than the mesh has is refused (ArmatureError);
    vertices it left out (index -1 or past its nodes) go to their nearest node."""
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    nodes = np.asarray(curve.nodes, dtype=np.float64).reshape(-1, 3)
    edges = np.asarray(curve.edges, dtype=np.int64).reshape(-1, 2)
    vnode = np.asarray(curve.vertex_node, dtype=np.int64).reshape(-1)
    if len(nodes) < 5 or len(edges) < 4:
        raise NotHumanError(f"not a recognizable human: the curve skeleton has only "
                            f"{len(nodes)} nodes")
    if len(vnode) != len(V):
        raise ArmatureError(f"curve skeleton maps {len(vnode)} vertices but the mesh has "
                            f"{len(V)}")
    unmapped = (vnode < 0) | (vnode >= len(nodes))
    if unmapped.any():  # vertices the curve skeleton left out: nearest node
        from scipy.spatial import cKDTree

        vnode = vnode.copy()
        vnode[unmapped] = cKDTree(nodes).query(V[unmapped])[1]
    return V, F, nodes, edges, vnode


@dataclass
class FrameReading:
    """Stage 1 (:func:`read_frame`): the surface samples and their frame.

    surface: (SURFACE_SAMPLES, 3) area-uniform samples; frame: the surface cues'
    :class:`~armature.skeleton.frame.SurfaceFrame`; aligned: the body is mirror-symmetric
    about an axis plane; up / up_source: the up the pipeline reads the surface in (None:
    to be read from the curve skeleton); warnings: the report's, gathered by every stage.
    """

    surface: np.ndarray
    frame: Any
    aligned: bool
    up: np.ndarray | None
    up_source: str
    warnings: list[str] = field(default_factory=list)


@dataclass
class CurveReading:
    """Stages 2 and 4 (:func:`read_curve_skeleton`, :func:`place_curve_joints`): the
    curve skeleton's tree, its recognized body (None: not read as a human, ``error``
    says why), the extremities found before a head graft, and the placed joints and end
    sites (canonical name → (3,))."""

    tree: Any
    body: Any
    found: int
    error: Exception | None
    joints: dict | None = None
    ends: dict | None = None


@dataclass
class Orientation:
    """Stage 3 (:func:`orient`): unit ``up`` and ``forward`` in mesh coordinates, what
    decided the facing (``source``), its cue agreement (``confidence``, [0, 1]) and the
    cues with their votes."""

    up: np.ndarray
    forward: np.ndarray
    source: str
    confidence: float
    cues: list[dict]


@dataclass
class Choice:
    """Stage 6 (:func:`cross_check`): the joints and end sites used, which reading gave
    them (``method``), the curve skeleton's limb joints' mean distance from the surface
    reading's (fraction of the height, None without both) and the surface reading (or
    why there is none)."""

    method: str
    joints: dict
    ends: dict
    disagreement: float | None
    reading: Any
    slice_error: Exception | None
    limbs: dict = field(default_factory=dict)
    gaps: dict = field(default_factory=dict)


def read_frame(V, F, up_v) -> FrameReading:
    """Stage 1, read the frame. Rule: a forced ``up_v`` is used; otherwise the surface
    cues' up when the body is mirror-symmetric about an axis plane (lateral asymmetry at
    most ALIGNED_ASYMMETRY) and the cues do not read the file upside down; otherwise up is
    left to the curve skeleton (feet to head), and the cues are read again in its frame."""
    # the surface cues and the surface reading need an even, dense sampling whatever the
    # vertex count: area-uniform samples only (a 500-vertex low-poly body has few
    # vertices but a whole surface; a dense mesh's vertices crowd where it is detailed)
    surface = sample_surface(V, F, SURFACE_SAMPLES, seed=1)
    frame = surface_frame(surface, up=up_v, vertices=V, faces=F)
    aligned = frame.lateral_asymmetry <= ALIGNED_ASYMMETRY
    if up_v is not None:
        return FrameReading(surface, frame, aligned, up_v, "forced")
    if aligned and not frame.up_contested:
        return FrameReading(surface, frame, aligned, frame.up, "surface cues")
    # rotated off the axes, or the cues read the file upside down: up from the curve
    # skeleton (feet to head), the surface cues read again in its frame
    return FrameReading(surface, frame, aligned, None, "")


def read_curve_skeleton(fr: FrameReading, nodes, edges, V, F, vnode, fw_v) -> CurveReading:
    """Stage 2, read the curve skeleton: its tree and the body recognized on it
    (:func:`_recognize_tree`), each node's radius measured as its distance to the surface.

    Rules when it is no human: with up left to it (stage 1) and the body aligned but the
    cues contested, the file's convention (the cues' up turned over) stands with a
    warning; with up left to it otherwise, its NotHumanError is raised (no frame to read
    the surface in either); else the error is kept and the surface reading decides.
    When it read up itself, the surface frame is read again with its up and shoulder line
    (a warning when the body is aligned: the cues and the convention disagreed)."""
    samples = sample_surface(V, F, min(20000, 4 * len(V)), seed=0)
    radius = surface_radius(nodes, np.vstack([V, samples]))
    try:
        tree, body, found = _recognize_tree(nodes, edges, radius, V, vnode, fr.up, fw_v,
                                            fr.up_source)
    except NotHumanError as e:
        if fr.up is None and fr.aligned and fr.frame.up_contested:
            # the cues read the file upside down and the curve skeleton cannot say:
            # the file's convention (+Y/+Z up) stands, with a warning
            fr.up, fr.up_source = -fr.frame.up, "convention"
            fr.frame = surface_frame(fr.surface, up=fr.up, vertices=V, faces=F)
            fr.warnings.append(f"up {axis_name(fr.up)} is the file's convention: the "
                               "surface cues read the body upside down; pass --up to force "
                               "it")
        elif fr.up is None:  # no frame to read the surface in either
            raise
        return CurveReading(None, None, 0, e)
    if fr.up is None:
        fr.frame = surface_frame(fr.surface, up=body.up, lateral=body.left, vertices=V,
                                 faces=F)
        if fr.aligned:
            fr.warnings.append("the surface cues and the file's convention disagree on up; "
                               f"the curve skeleton's {body.up_axis or 'reading'} was used: "
                               "pass --up to force it")
    return CurveReading(tree, body, found, None)


def orient(fr: FrameReading, cur: CurveReading, V, vnode, fw_v, markers) -> Orientation:
    """Stage 3, the facing. Rules: a forced ``fw_v`` is used (made perpendicular to up);
    else the surface cues and the curve skeleton's own facing vote
    (:func:`~armature.skeleton.frame.decide_facing`; a head branch ending at the top of
    the head — ears, hair, a hat — has no vote) and, when the vote turns the curve
    skeleton's facing (or it came from the convention or the knees), the body is
    recognized again for the voted facing; a cue agreement under LOW_CONFIDENCE is
    warned about. Left/right markers then overrule every cue (:func:`_markers_facing`)."""
    body = cur.body
    if fw_v is not None:
        up_vec = body.up if body is not None else fr.up
        fw_vec = body.forward if body is not None else fw_v - np.dot(fw_v, up_vec) * up_vec
        return Orientation(up_vec, fw_vec, "forced", 1.0,
                           [{"cue": "forced", "vote": 1.0, "weight": 1.0, "value": 0.0}])
    curve_src = body.forward_source if body else ""
    if curve_src == "head branch":
        # a snout or trunk reaches out below the top of the head; a branch ending at
        # the top (ears, hair buns, a hat) that leans forward says nothing
        tip = float(cur.tree.nodes[body.head] @ body.up)
        hh = fr.surface @ body.up
        if tip > hh.min() + SNOUT_BELOW * float(np.ptp(hh)):
            curve_src = "head branch at the top"
    facing = decide_facing(fr.frame, body.forward if body else None, curve_src)
    if body is not None and (float(np.dot(facing.forward, body.forward)) < 0.99 or
                             body.forward_source in ("convention", "knees")):
        # the surface cues outvote the curve skeleton's facing (a fused or lost leg
        # turns its feet cue backwards): read left and right again for that facing
        cur.body = body = recognize(cur.tree, V, vnode, up=body.up, forward=facing.forward,
                                    up_source=body.up_source,
                                    forward_source=f"cues ({facing.source})")
    if facing.confidence < LOW_CONFIDENCE:
        fr.warnings.append(f"facing {facing.axis} is uncertain (cue agreement "
                           f"{facing.confidence:.2f}): left and right may be swapped; "
                           "pass --forward to force it")
    up_vec = body.up if body is not None else fr.up
    ori = Orientation(up_vec, body.forward if body is not None else facing.forward,
                      "", facing.confidence, [c.as_dict() for c in facing.cues])
    if markers:
        _markers_facing(fr, cur, ori, V, vnode, markers)
    ori.source = cur.body.forward_source if cur.body is not None else \
        f"cues ({facing.source})"
    return ori


def _markers_facing(fr: FrameReading, cur: CurveReading, ori: Orientation, V, vnode,
                    markers) -> None:
    """Left/right markers overrule every cue: a ``markers`` cue (weight None, "overrules")
    joins ``ori.cues``, and when the markers sit on the other side than the facing's left, the
    facing is turned round (the body recognized again for it, the facing warning
    dropped)."""
    flipped = sides_flipped(markers, V.mean(0), np.cross(ori.up, ori.forward))
    if flipped is None:
        return
    # weight None: the markers overrule the cues (no finite weight says so, and Infinity
    # is not JSON: report.json would not parse in a browser)
    ori.cues.append({"cue": "markers", "vote": -1.0 if flipped else 1.0,
                     "weight": None, "value": 0.0, "overrules": True})
    if flipped:  # the user's left/right markers overrule every cue
        ori.forward = -ori.forward
        if cur.body is not None:
            cur.body = recognize(cur.tree, V, vnode, up=cur.body.up, forward=ori.forward,
                                 up_source=cur.body.up_source, forward_source="markers")
        fr.warnings[:] = [w for w in fr.warnings if not w.startswith("facing")]


def place_curve_joints(fr: FrameReading, cur: CurveReading, ori: Orientation, V, F,
                       vnode) -> None:
    """Stage 4, the curve skeleton's joints (armature.skeleton.placement) on its body.
    Rule: a placement that is no standing human (:func:`standing_human_problem`; the
    mirror test only in a frame read from an aligned surface) refuses the curve
    skeleton's reading (``cur.body`` None, ``cur.error`` says why)."""
    if cur.body is None:
        return
    cur.joints, cur.ends = place_joints(cur.tree, cur.body, V, F, vnode)
    why = standing_human_problem(cur.joints, fr.surface, ori.up, ori.forward,
                                 mirrored=fr.aligned and fr.up is not None)
    if why is not None:
        cur.body, cur.error = None, NotHumanError(f"not a recognizable human: {why}")


def read_surface(fr: FrameReading, ori: Orientation, V, F, *, curve_read: bool):
    """Stage 5, the second reading, straight from the surface's front silhouette and
    slices (armature.skeleton.slices): the fallback when the curve skeleton is not read
    as a human, and a cross-check of it. Returns ``(reading, error)``.

    Rules: only in a frame not read from the curve skeleton alone (stage 1 or its
    convention fallback); when the curve skeleton was not read and the arms were not
    found, the silhouette is read again at FINE_ROWS (arms hanging close beside the
    torso)."""
    reading, error = None, None
    if fr.up is not None:
        try:
            reading = read_joints(fr.surface, ori.up, ori.forward, (V, F))
        except NotHumanError as e:
            error = e
    if not curve_read and isinstance(error, ArmsNotFound):
        # no reading yet: the arms may hang too close beside the torso for the silhouette
        try:
            reading = read_joints(fr.surface, ori.up, ori.forward, (V, F), rows=FINE_ROWS)
        except NotHumanError:
            pass
    return reading, error


def cross_check(fr: FrameReading, cur: CurveReading, ori: Orientation, reading,
                slice_error, *, unstable: bool = False) -> Choice:
    """Stage 6, cross-check and choose. First, in a frame read from the surface, a limb
    the two readings put further than LIMB_DISPUTED apart is refereed by the mirror image
    of the opposite limb (armature.skeleton.referee): the reading it sides with gives
    that limb (not blended), and the limb is left out of ``d``; limbs nobody decides stay
    ``"disputed"`` for the verdict. Then, with the curve skeleton's other limb joints on
    average ``d`` (fraction of the height) from the surface reading's:

    - d > DISAGREE, or every limb joint's mean distance over BLEND_MAX while the curve
      reading's sides are no mirror images and the surface's are
      (:func:`_misread_sides`, aligned frames only), or ``unstable``
      (the caller found the curve skeleton no human at another resolution): the surface
      reading, with a warning;
    - d <= BLEND_MAX: the two blended joint group by joint group (BLEND);
    - otherwise the curve skeleton's; without a surface reading, the curve skeleton's;
    - the curve skeleton not read: the surface reading with a warning; neither: the
      curve skeleton's NotHumanError (naming what the surface reading found).
    """
    method, disagreement, limbs, gaps = "curve skeleton", None, {}, {}
    if cur.body is not None:
        joints, ends = cur.joints, cur.ends
        if reading is not None:
            surface, up_vec, fw_vec = fr.surface, ori.up, ori.forward
            h = float(np.ptp(surface @ up_vec))
            # a limb the readings disagree about: the mirror image of the other side decides
            gaps = limb_gaps(joints, reading.joints, h)
            limbs = (referee_limbs(joints, reading.joints, surface, up_vec, fw_vec)
                     if fr.up is not None else {})
            decided = {j for limb, who in limbs.items() if who != "disputed"
                       for j in LIMBS[limb]}
            disagreement = float(np.mean([np.linalg.norm(joints[j] - reading.joints[j])
                                          for j in LIMB_JOINTS if j not in decided]) / h)
            # a side misread that far is the surface's whole (every limb joint counted:
            # the turned dev chibi, 14 % apart, reads 3.0 % so and 4.6 % refereed)
            raw = float(np.mean([np.linalg.norm(joints[j] - reading.joints[j])
                                 for j in LIMB_JOINTS]) / h)
            lopsided = (raw > BLEND_MAX and fr.aligned and fr.up is not None and
                        _misread_sides(joints, reading.joints, surface, up_vec, fw_vec))
            if disagreement > DISAGREE or lopsided or unstable:
                method = "surface slices"
                why = (" and its sides are no mirror images" if lopsided else
                       " and at another resolution it is no human" if unstable else "")
                far = raw if lopsided else disagreement
                fr.warnings.append(f"the curve skeleton's reading is {100 * far:.0f}"
                                   f" % of the height away from the surface's{why}"
                                   ": the surface's was used; check the joints or pass "
                                   "--markers")
            else:
                _take_refereed_limbs(fr, joints, ends, reading, limbs)
                if disagreement <= BLEND_MAX:
                    method = BLENDED
                    for j in LIMB_JOINTS:
                        if j in decided:
                            continue
                        w = BLEND[j.removeprefix("Left").removeprefix("Right")]
                        joints[j] = (1 - w) * joints[j] + w * np.asarray(reading.joints[j],
                                                                         float)
    elif reading is not None:
        method = "surface slices"
        fr.warnings.append(f"the curve skeleton was not read as a human ({cur.error}); the "
                           "joints were read from the surface alone (less precise): check "
                           "them or pass --markers")
    else:
        raise cur.error if slice_error is None else NotHumanError(
            f"{cur.error}; the surface reading found {str(slice_error).split(': ', 1)[-1]}")
    if method == "surface slices":
        joints = {j: np.asarray(reading.joints[j], float) for j in JOINTS}
        ends = {j: np.asarray(reading.end_sites[site], float)
                for j, site in END_SITES.items()}
    return Choice(method, joints, ends, disagreement, reading, slice_error, limbs, gaps)


def _take_refereed_limbs(fr: FrameReading, joints: dict, ends: dict, reading,
                        limbs: dict) -> None:
    """The limbs the mirror referee gave to the surface reading take its joints and end
    site (the curve skeleton misread them; for an arm, the neck and head as well), with a
    warning; those it gave to the curve skeleton keep theirs unblended (the caller leaves
    them out of the blend)."""
    for limb, who in limbs.items():
        if who == "surface":
            for j in LIMBS[limb]:
                joints[j] = np.asarray(reading.joints[j], float).copy()
            tip = LIMBS[limb][-1]
            ends[tip] = np.asarray(reading.end_sites[END_SITES[tip]], float).copy()
            if limb.endswith("Arm"):
                # an arm misread by the curve skeleton was merged into its head branch: the
                # neck and head are the surface's too (generated chibis whose right arm
                # was: neck 9.2 / 11.5 % of the height off, the surface's 2.2 %; head
                # 16.9 / 18.9 %, the surface's 7.3 / 6.7 %)
                for j in ("Neck", "Head"):
                    joints[j] = np.asarray(reading.joints[j], float).copy()
                ends["Head"] = np.asarray(reading.end_sites[END_SITES["Head"]], float).copy()
        if who != "disputed":
            fr.warnings.append(f"the two readings of the {_limb_words(limb)} disagree; the "
                               f"{'surface' if who == 'surface' else 'curve skeleton'}'s, "
                               "which mirrors the other side, was used")


def _limb_words(limb: str) -> str:
    """``"LeftArm"`` → ``"left arm"``."""
    side = "left" if limb.startswith("Left") else "right"
    return f"{side} {limb.removeprefix('Left').removeprefix('Right').lower()}"


def place(choice: Choice, V, F, up, markers) -> tuple[list[dict], list[str]]:
    """Stage 7, place: on a character of rigid pieces the pivots move to their own
    pieces (armature.skeleton.pieces), then the marked joints snap to the user's markers
    (armature.skeleton.markers; ``up`` for the height-only ones). Changes
    ``choice.joints`` in place; returns (the joint pieces, the marked joints)."""
    pieces = snap_to_joint_pieces(choice.joints, V, F)
    marked = apply_markers(choice.joints, markers, up) if markers else []
    return pieces, marked


def assess(fr: FrameReading, ori: Orientation, choice: Choice, marked: list[str]) -> Quality:
    """Stage 8, the verdict (armature.skeleton.verdict.assess): from how far the two
    readings are apart (on average and limb by limb, after the mirror referee), whether
    the joints of a mirror-symmetric body (aligned frame read from the surface) are mirror
    images, and whether the body itself favours the facing (not judged when forced or set
    by markers); the user's markers settle the doubts about the joints they pin."""
    by_markers = any(c.get("cue") == "markers" for c in ori.cues)
    judged = ori.source != "forced" and not by_markers
    symmetric = fr.aligned and fr.up is not None
    q = assess_signals(
        method=choice.method, apart=choice.disagreement, limbs=choice.limbs,
        limb_gaps=choice.gaps,
        asymmetry=joint_asymmetry(choice.joints, fr.surface, ori.up, ori.forward)
        if symmetric else None,
        facing_confidence=ori.confidence if judged else None,
        facing_body_support=facing_body_support(ori.cues) if judged else None,
        marked=marked)
    if q.verdict == "good":
        q.reason = (f"the curve skeleton's and the surface's readings agree within "
                    f"{100 * choice.disagreement:.1f} % of the height"
                    if choice.disagreement is not None else
                    f"one reading ({choice.method}), with plausible proportions and "
                    "mirror-image sides" if symmetric else
                    f"one reading ({choice.method}), with plausible proportions")
    return q


def _assemble(fr: FrameReading, cur: CurveReading, ori: Orientation, choice: Choice,
              pieces, marked, V, F, nodes, edges, curve, naming, timings,
              t2) -> SkeletonResult:
    """The BVH rest skeleton (ZXY rotations, End Sites) of the chosen joints, its
    one-frame rest motion and the report."""
    from armature.bvh import bone_lengths, rest_motion, skeleton_from_positions

    joints, ends, body, tree = choice.joints, choice.ends, cur.body, cur.tree
    up_vec, fw_vec, frame, reading = ori.up, ori.forward, fr.frame, choice.reading
    names = [joint_name(j, naming) for j in JOINTS]
    parents = [-1 if PARENTS[j] is None else JOINTS.index(PARENTS[j]) for j in JOINTS]
    pos = np.array([joints[j] for j in JOINTS])
    end_sites = {joint_name(j, naming): ends[j] for j in END_SITES}
    skel = skeleton_from_positions(names, parents, pos, end_sites=end_sites,
                                   rotation_order="ZXY")
    motion = rest_motion(skel, frames=1, frame_time=1 / 30)
    timings["assemble_s"] = round(time.perf_counter() - t2, 4)

    lengths = bone_lengths(skel)
    height = float(np.ptp(V @ up_vec))
    end_points = {END_SITES[j]: ends[j] for j in END_SITES}
    report = {
        "units": "mesh units (the input's own)",
        "naming": naming,
        "height": height,
        "joints": {j: [float(x) for x in joints[j]] for j in JOINTS},
        "end_sites": {k: [float(x) for x in v] for k, v in end_points.items()},
        "bone_lengths": {JOINTS[i]: float(lengths[skel.index(names[i])])
                         for i in range(len(JOINTS)) if parents[i] >= 0},
        "method": choice.method,
        "up": {"vector": [float(x) for x in up_vec], "axis": axis_name(up_vec),
               "source": body.up_source if body is not None else fr.up_source,
               # not aligned with an axis: up read from the curve skeleton alone
               "confidence": (1.0 if fr.up_source == "forced" else
                              round(frame.up_confidence, 3) if fr.up is not None else None),
               "cues": [c.as_dict() for c in frame.cues["up"]]},
        "forward": {"vector": [float(x) for x in fw_vec], "axis": axis_name(fw_vec),
                    "source": ori.source, "confidence": round(ori.confidence, 3),
                    "cues": ori.cues},
        "lateral_asymmetry_pct": round(frame.lateral_asymmetry, 3),
        "warnings": fr.warnings,
        "markers": marked,
        "joint_pieces": pieces,
        "left": [float(x) for x in np.cross(up_vec, fw_vec)],
        "recognition": ({
            "extremities_found": int(cur.found),
            "head_grafted": bool(len(tree.leaves) > cur.found),
            "spurs_pruned": int(tree.pruned),
            "curve_pieces": int(tree.components),
            "loops_opened": int(tree.loops),
            "cost": float(body.cost),
            "ratios_to_leg": {k: round(float(body.features[k]), 4)
                              for k in ("head", "torso", "arm", "arm_asym", "leg_asym")},
        } if body is not None else {"refused": str(cur.error)}),
        "surface_reading": ({"disagreement_pct": None if choice.disagreement is None
                             else round(100 * choice.disagreement, 2),
                             "blend": BLEND if choice.method == BLENDED else None,
                             "limbs_refereed": choice.limbs,
                             "limb_joints": {j: [float(x) for x in reading.joints[j]]
                                             for j in LIMB_JOINTS},
                             **{k: round(float(v), 4) for k, v in reading.features.items()}}
                            if reading is not None else {"refused": str(choice.slice_error)}),
        "curve_skeleton": {"nodes": int(len(nodes)), "edges": int(len(edges)),
                           **_plain(getattr(curve, "stats", {}) or {})},
        "mesh": {"vertices": int(len(V)), "faces": int(len(F))},
        "timings": timings,
    }
    joints_out = {j: np.asarray(joints[j], dtype=np.float64) for j in JOINTS}
    return SkeletonResult(skeleton=skel, motion=motion, joints=joints_out, curve=curve,
                          report=report, end_sites=end_points)


#: At most this many ways of opening the loops are tried (products of per-loop choices).
MAX_LOOP_OPENINGS = 64


def _recognize_tree(nodes, edges, radius, V, vnode, up_v, fw_v, up_source="forced"):
    """Tree, recognized body and extremity count (before a head graft) of a curve
    skeleton.

    Loops (a hand resting on a hip, arms hanging against the body) are first opened at
    their thinnest-for-its-length edges (armature.skeleton.graph.build_tree). When there
    were loops, the other ways of opening them next to a junction
    (:func:`~armature.skeleton.graph.loop_cut_candidates`: the arm hanging from the
    shoulder or from the hip) are tried too, up to :data:`MAX_LOOP_OPENINGS`, and the
    recognizer's cheapest body wins. Only when the first opening gives a human: if it
    does not, its NotHumanError is raised (trying every opening of a robot made of
    touching pieces found a "human" with a hand at the shoulder).
    """
    import itertools

    from armature.skeleton.graph import loop_cut_candidates

    def attempt(drop):
        tree = build_tree(nodes, edges, radius, points=V, vertex_node=vnode, drop_edges=drop)
        found = len(tree.leaves)
        tree = graft_missing_head(tree, V, vnode)
        return tree, recognize(tree, V, vnode, up=up_v, forward=fw_v,
                               up_source=up_source), found

    # not a human with the first opening: refused (trying the others made a "human" out of
    # a robot whose limbs are several touching pieces)
    best = attempt(None)
    if best[0].loops > 0:
        cands = loop_cut_candidates(nodes, edges)
        if cands and all(cands):
            combos = itertools.islice(itertools.product(*cands), MAX_LOOP_OPENINGS)
            for drop in combos:
                try:
                    res = attempt(drop)
                except NotHumanError:
                    continue
                if res[1].cost < best[1].cost:
                    best = res
    return best


def standing_human_problem(joints, surface, up, forward, *, mirrored: bool) -> str | None:
    """Why a reading (canonical joint → (3,) in mesh coordinates) is no standing human,
    or None. ``surface``: (N, 3) samples; ``up`` / ``forward``: unit vectors; ``mirrored``:
    the character has a left/right mirror plane (armature.skeleton.frame). The tests and
    the ranges measured on the development characters' rigs:

    - legs: hip → knee → ankle, each at least LEG_MIN of the height (rigs: 0.14-0.56; ears or
      a tail read as legs are shorter);
    - what the body stands on (the lowest 3 % of the surface) lies under its ankles:
      median distance at most FEET_OFF_FLOOR (rigs: 0.02-0.11);
    - with a mirror plane, the ankles are mirror images within LEGS_MISMATCH (rigs:
      under 0.002; a quadruped's tail and hind leg are not).
    """
    h = surface @ up
    height = float(np.ptp(h))
    legs = [np.linalg.norm(joints[f"{s}Hip"] - joints[f"{s}Knee"]) +
            np.linalg.norm(joints[f"{s}Knee"] - joints[f"{s}Ankle"]) for s in ("Left", "Right")]
    leg = float(np.min(legs)) / height
    if leg < LEG_MIN:
        return f"a leg is {leg:.2f} of its height (humans: 0.14-0.56)"
    low = surface[h < h.min() + 0.03 * height]
    d = np.minimum(np.linalg.norm(low - joints["LeftAnkle"], axis=1),
                   np.linalg.norm(low - joints["RightAnkle"], axis=1))
    off = float(np.median(d) / height)
    if off > FEET_OFF_FLOOR:
        return (f"what it stands on is not under its feet ({100 * off:.0f} % of its height "
                "away: an animal on all fours, a tail or a stand?)")
    if mirrored:
        left = np.cross(up, forward)
        c = _mid_plane(surface, left)
        la, ra = joints["LeftAnkle"], joints["RightAnkle"]
        mism = float(np.linalg.norm(_reflect(la, left, c) - ra) / height)
        if mism > LEGS_MISMATCH:
            return (f"its legs are not a mirrored pair ({100 * mism:.0f} % of its height "
                    "apart from mirror images: an animal on all fours, a tail read as a leg?)")
    return None


def _mid_plane(surface, left) -> float:
    """Where the surface's left/right mid-plane crosses the unit vector ``left``."""
    return 0.5 * float(np.sum(np.percentile(surface @ left, [1, 99])))


def _reflect(p, left, c):
    """The mirror image of point ``p`` across the plane ``x @ left == c``."""
    return p - 2.0 * (float(p @ left) - c) * left


def mirror_mismatch(joints, surface, up, forward) -> float:
    """Mean distance (fraction of the height) of the left limb joints from the mirror
    images of the right ones, across the surface's mid-plane along ``up`` x ``forward``."""
    left = np.cross(up, forward)
    c = _mid_plane(surface, left)
    d = [np.linalg.norm(joints[j] - _reflect(joints["Right" + j[4:]], left, c))
         for j in LIMB_JOINTS if j.startswith("Left")]
    return float(np.mean(d)) / float(np.ptp(surface @ up))


def _misread_sides(curve_joints, surface_joints, surface, up, forward) -> bool:
    """The curve skeleton misread one side (an arm merged into the head by one
    contraction: a turned chibi's right wrist 55 % of its height off): its limb joints
    are further than MIRROR_MISREAD from mirror images while the surface reading's are
    within half as far."""
    c = mirror_mismatch(curve_joints, surface, up, forward)
    return c > MIRROR_MISREAD and mirror_mismatch(surface_joints, surface, up, forward) < 0.5 * c


def _plain(d: dict) -> dict:
    """JSON-friendly copy of a stats dict (numpy scalars and arrays to Python)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out[str(k)] = _plain(v)
        elif isinstance(v, np.ndarray):
            out[str(k)] = v.tolist()
        elif isinstance(v, np.generic):
            out[str(k)] = v.item()
        elif isinstance(v, (str, int, float, bool, list, tuple)) or v is None:
            out[str(k)] = v
        else:
            out[str(k)] = str(v)
    return out


def _disagreement(res: SkeletonResult) -> float | None:
    """The curve skeleton's limb joints' mean distance from the surface reading's (fraction
    of the height), None when either reading is missing."""
    d = (res.report.get("surface_reading") or {}).get("disagreement_pct")
    return None if d is None else d / 100.0


def _retry_coarser(mesh, res: SkeletonResult, first: float, target_vertices: int,
                   **kw) -> SkeletonResult:
    """The skeleton from a curve skeleton computed again on a RETRY_PROXY coarser proxy,
    when it agrees with the surface reading within RETRY_DISAGREE and better than ``res``
    (whose disagreement is ``first``); else ``res``. Either way the report's
    ``curve_skeleton.retry`` says what was tried (and ``timings.retry_s`` what it cost)."""
    from armature.curve_skeleton import compute_curve_skeleton

    t0 = time.perf_counter()
    coarse = max(500, int(RETRY_PROXY * target_vertices))
    second, res2, refused = None, None, False
    try:
        curve2 = compute_curve_skeleton(mesh, target_vertices=coarse, prune_factor=PRUNE_FACTOR)
        res2 = skeleton_from_curve(mesh, curve2, _timings=dict(res.report["timings"]), **kw)
        second = _disagreement(res2)
        refused = res2.report["method"] == "surface slices" and "refused" in \
            res2.report.get("recognition", {})
    except NotHumanError:
        refused = True
    # the second is kept only when it agrees as well as a good reading does (a body the
    # surface reading cannot fit — the elephant's trunk and ears: 19.1 and 18.4 % — keeps
    # its first reading, whose facing the second had turned round)
    # a first reading past DISAGREE (verdict unusable) also yields to a second that could
    # be blended: two of the three readings then agree
    # a first reading with a refereed limb yields to a second without one that agrees
    # within RETRY_DISAGREE: the referee repairs, a consistent reading is better still
    # (midpoint-subdivided CesiumMan: the referee's left arm left the arms 2.6 % of the
    # height from mirror images, the coarser proxy's reading 0.5 %)
    refereed = _refereed(res) and res2 is not None and not _refereed(res2)
    keep = res2 if second is not None and (second < first or refereed) and (
        second <= RETRY_DISAGREE or (first > DISAGREE and second <= BLEND_MAX)) else res
    if keep is res and refused and first <= DISAGREE and res.report["method"] != "surface slices":
        # far from the surface's and no human at another resolution: the curve skeleton's
        # reading is unstable, the surface's stands alone (quaternius_bunny 4.42 -> 3.47 %)
        keep = skeleton_from_curve(mesh, res.curve, _timings=dict(res.report["timings"]),
                                   _curve_unstable=True, **kw)
    keep.report["curve_skeleton"]["retry"] = {
        "first_proxy_vertices": res.report["curve_skeleton"].get("proxy_vertices"),
        "first_disagreement_pct": round(100 * first, 2),
        "second_proxy_vertices": res2.report["curve_skeleton"].get("proxy_vertices")
        if res2 is not None else None,
        "second_disagreement_pct": None if second is None else round(100 * second, 2),
        "second_refused": refused,
        "kept": "second" if keep is res2 else "first" if keep is res else "surface reading",
    }
    keep.report["timings"]["retry_s"] = round(time.perf_counter() - t0, 4)
    return keep


def _refereed(res: SkeletonResult) -> bool:
    """A limb of ``res`` was refereed or stays disputed (armature.skeleton.referee)."""
    return bool((res.report.get("surface_reading") or {}).get("limbs_refereed"))


def _coarser_differs(res: SkeletonResult, target_vertices: int) -> bool:
    """The RETRY_PROXY coarser proxy is another tessellation: not when the first proxy
    was the input mesh itself, a closed mesh already below the coarser budget (a
    560-vertex chibi: the same contraction twice, the same reading)."""
    stats = res.report.get("curve_skeleton", {})
    coarse = max(500, int(RETRY_PROXY * target_vertices))
    n = stats.get("proxy_vertices")
    return bool(stats.get("enveloped", True)) or n is None or n > 1.15 * coarse


def raise_if_unusable(res: SkeletonResult, source: str = "") -> None:
    """Raise UnusableSkeletonError (its message the verdict's reason, which names the
    markers that would settle it) when ``res``'s verdict is ``unusable``."""
    q = res.quality
    if q is not None and q.verdict == "unusable":
        where = f"{source}: " if source else ""
        raise UnusableSkeletonError(f"{where}skeleton unusable: {q.reason}",
                                    quality=q.as_dict(), report=res.report)


def build_skeleton(path, *, up="auto", forward="auto", part=None, target_vertices=5000,
                   naming="biovision", markers: dict | None = None,
                   progress: Progress | None = None,
                   **limits) -> SkeletonResult:
    """Load the mesh at ``path`` (optionally one ``part``), compute its curve skeleton
    (``target_vertices`` for the contraction proxy) and build the 17-joint skeleton.

    ``markers``: parsed user markers (see :func:`skeleton_from_curve`).
    ``progress(stage, fraction)`` is called as the stages advance (fraction in [0, 1]).
    ``limits``: ``max_vertices`` / ``max_faces`` / ``max_bytes`` for
    :func:`armature.mesh.load_mesh` (LimitExceededError above them, before any heavy work).
    Readings further apart than RETRY_FAR, or with a limb the mirror referee decided, are
    tried again on a coarser proxy first (:func:`_retry_coarser`); the result's
    ``quality`` is the kept reading's verdict, an ``unusable`` one included
    (:func:`raise_if_unusable` is for the shells that must fail on it).
    Raises armature.errors.* for unreadable or non-human input (one-line messages).
    """
    from armature.curve_skeleton import STAGES, compute_curve_skeleton
    from armature.mesh import load_mesh

    timings = {}
    t0 = time.perf_counter()
    if progress:
        progress("loading mesh", 0.02)
    mesh = load_mesh(path, part=part, **limits)
    t1 = time.perf_counter()
    timings["load_s"] = round(t1 - t0, 4)

    done = [0.05]

    def curve_progress(stage, fraction=0.0):
        # the curve skeleton reports a fraction within each of its STAGES: spread them
        # evenly over 5 %..80 % of the whole job, never going backwards
        k = STAGES.index(stage) if stage in STAGES else len(STAGES) - 1
        f = 0.05 + 0.75 * (k + min(max(float(fraction), 0.0), 1.0)) / len(STAGES)
        done[0] = max(done[0], f)
        progress(f"curve skeleton: {stage}", done[0])

    curve = compute_curve_skeleton(mesh, target_vertices=target_vertices,
                                   prune_factor=PRUNE_FACTOR,
                                   progress=curve_progress if progress else None)
    timings["curve_skeleton_s"] = round(time.perf_counter() - t1, 4)
    try:
        res = skeleton_from_curve(mesh, curve, up=up, forward=forward, naming=naming,
                                  markers=markers, progress=progress, _timings=timings)
    except NotHumanError as e:
        raise NotHumanError(f"{path}: {e}") from None
    first = _disagreement(res)
    if first is not None and (first > RETRY_FAR or _refereed(res)) and \
            _coarser_differs(res, target_vertices):
        res = _retry_coarser(mesh, res, first, target_vertices, up=up, forward=forward,
                             naming=naming, markers=markers)
    res.report["timings"]["total_s"] = round(time.perf_counter() - t0, 4)
    res.report["input"] = str(path)
    return res
