"""Mesh (+ curve skeleton) → 17-joint BVH rest skeleton, with a report.

``build_skeleton(path, …)`` is the public entry point (CLI and HTTP service);
``skeleton_from_curve(mesh, curve, …)`` does the same from objects already in memory.
Here: the sequence of stages (:mod:`armature.skeleton.stages`), the report's assembly and
the second try on a coarser proxy; the plausibility checks are
:mod:`armature.skeleton.plausibility`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from armature.errors import ArmatureError, NotHumanError, UnusableSkeletonError
from armature.skeleton.naming import joint_name
from armature.skeleton.placement import END_SITES, JOINTS, PARENTS
from armature.skeleton.plausibility import LIMB_JOINTS
from armature.skeleton.recognize import axis_name, parse_axis
from armature.skeleton.stages import (
    BLEND,
    BLEND_MAX,
    BLENDED,
    DISAGREE,
    Choice,
    CurveReading,
    FrameReading,
    Orientation,
    assess,
    cross_check,
    orient,
    place,
    place_curve_joints,
    read_curve_skeleton,
    read_frame,
    read_surface,
)
from armature.skeleton.verdict import (
    CHECK_APART,
)

Progress = Callable[[str, float], Any]

#: The curve skeleton's own clean-up prunes leaf branches shorter than 2 junction radii;
#: for a skeleton that is too eager (an elephant's stocky leg is 1.9 radii long), so the
#: builder asks it to prune lazily (only stubs under 1 radius, and branches carrying
#: under 2 % of the surface) and leaves the choice of the five extremities among the
#: survivors to the tree pruning (protrusion beyond the junction) and to the body
#: recognizer, which tries every choice of five and leaves out ears, horns or a weapon.
PRUNE_FACTOR = 1.0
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
                        _curve_unstable: bool = False,
                        _frames: dict | None = None) -> SkeletonResult:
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
    resolution, so the surface reading is used whenever there is one. ``_frames`` (for
    :func:`build_skeleton`'s retry): a dict shared by the calls on one ``mesh``, which
    keeps stage 1's reading (the surface samples and cues: the mesh's alone) for the next.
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
    fr = _kept_frame(_frames, up) or _keep_frame(_frames, up, read_frame(V, F, up_v))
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


def _kept_frame(cache: dict | None, up) -> FrameReading | None:
    """A copy of the stage 1 reading ``cache`` keeps for this ``up`` (the later stages
    reassign its attributes and extend its warnings: each call gets its own), or None."""
    kept = None if cache is None else cache.get(str(up))
    return None if kept is None else replace(kept, warnings=list(kept.warnings))


def _keep_frame(cache: dict | None, up, fr: FrameReading) -> FrameReading:
    """``fr``, a copy of it kept in ``cache`` for the next reading of the same mesh."""
    if cache is not None:
        cache[str(up)] = replace(fr, warnings=list(fr.warnings))
    return fr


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
        curve2 = compute_curve_skeleton(mesh, target_vertices=coarse, prune_factor=PRUNE_FACTOR,
                                        proxy_base=getattr(res.curve, "proxy_base", None))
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
    frames: dict = {}  # stage 1's reading, the same for the retry's readings
    try:
        res = skeleton_from_curve(mesh, curve, up=up, forward=forward, naming=naming,
                                  markers=markers, progress=progress, _timings=timings,
                                  _frames=frames)
    except NotHumanError as e:
        raise NotHumanError(f"{path}: {e}") from None
    first = _disagreement(res)
    if first is not None and (first > RETRY_FAR or _refereed(res)) and \
            _coarser_differs(res, target_vertices):
        res = _retry_coarser(mesh, res, first, target_vertices, up=up, forward=forward,
                             naming=naming, markers=markers, _frames=frames)
    res.curve.proxy_base = None  # the envelope's grid: not kept beyond the job
    res.report["timings"]["total_s"] = round(time.perf_counter() - t0, 4)
    res.report["input"] = str(path)
    return res
