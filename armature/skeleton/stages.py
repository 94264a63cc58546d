"""The skeleton pipeline's stages, in the order
:func:`armature.skeleton.api.skeleton_from_curve` runs them: read the frame (up, the surface samples), read the curve skeleton (its tree
recognised as a body), orient (facing, sides), place the curve reading's joints, read the
surface (slices), cross-check and choose between the two readings (the mirror referee for a
limb they disagree on), place, and assess (the verdict). Each stage's rule is in its
docstring; the thresholds, with what they were measured on, beside them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armature.errors import NotHumanError
from armature.skeleton.frame import ALIGNED_ASYMMETRY, decide_facing, surface_frame
from armature.skeleton.graph import build_tree, graft_missing_head, surface_radius
from armature.skeleton.markers import apply_markers, sides_flipped
from armature.skeleton.pieces import snap_to_joint_pieces
from armature.skeleton.placement import END_SITES, JOINTS, place_joints, sample_surface
from armature.skeleton.plausibility import LIMB_JOINTS, misread_sides, standing_human_problem
from armature.skeleton.recognize import axis_name, recognize
from armature.skeleton.referee import LIMBS, limb_gaps, referee_limbs
from armature.skeleton.slices import FINE_ROWS, ArmsNotFound, read_joints
from armature.skeleton.verdict import (
    Quality,
    facing_body_support,
    joint_asymmetry,
)
from armature.skeleton.verdict import assess as assess_signals

#: Below this cue agreement (armature.skeleton.frame) a direction is reported as uncertain
#: in the report's ``warnings``.
LOW_CONFIDENCE = 0.5
#: When the curve skeleton's limb joints are on average this far (fraction of the height)
#: from the surface reading's, the curve skeleton was misread (hair buns or boots taken
#: for limbs): the surface reading is used. Measured on the development set: 1.6-7.4 %
#: on the characters the curve skeleton reads right, 43 % on one it misreads; the
#: elephant (trunk and ears, not a human body plan for the surface reading) 20 %.
DISAGREE = 0.25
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
                        misread_sides(joints, reading.joints, surface, up_vec, fw_vec))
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


