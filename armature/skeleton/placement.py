"""Joint placement: the 17 canonical joints and their End Sites from the recognized body.

The curve skeleton says *which* surface belongs to which limb (every mesh vertex is mapped
to a node, every node to a body part); the joints are then read off that surface in the
body frame (``up``, ``forward``, ``left``):

- ankles: where the foot begins — the top of the part of the leg whose section is
  elongated front-to-back like a foot (1.35× the shin's) — on the shin's centre; a raised
  leg (its sole off the floor) is read in its own frame, along the leg;
- hips (thigh joints): on the thigh's centre just below the crotch (the first surface met
  by rays cast up between the legs, anywhere between the ankles and the shoulders), at
  the height of the pelvis' deepest front-to-back section above it (the buttocks are
  fullest level with the femoral heads), else 4 % of the height above the crotch;
- knees and elbows: the centre of the limb's surface where it crosses the plane halfway
  between its end joints (thigh ≈ shin, upper arm ≈ forearm); a clearly bent limb
  (> 25°) moves it towards the centre-line point farthest from the chord (the bend);
- wrists: where the arm's section widens into the palm (by a lasting 20 % or more), else
  71 % of the way from the shoulder to the fingertip (a blend between the two);
- shoulders: where the arm's centre line leaves the torso's outline (the torso's half
  width at that height), moved onto the upper arm's own axis (ring centres);
- Hips (root): between the thigh joints, 1.5 % of the height above them, centred in the
  torso's section; Chest 3 % of the height below the shoulders and level with them
  front-to-back; Spine 30 % of the way from Hips to Chest;
- Neck and Head: 2.5 % of the height below and above the neck's narrowest horizontal
  section, on the neck's axis;
- End Sites: the head top, the fingertip and the toe tip (surface points).

Everything is in the input mesh's coordinates and units; the only constants are ratios
(of the character's height along up, or of a limb's own length or radius), so the result is
the same at any scale and in any orientation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csgraph

from armature.skeleton.graph import Tree
from armature.skeleton.recognize import Body

# the torso's half-width is read as this quantile of the lateral offsets of its surface
# (a high one, but not the maximum: shoulder pads, collars and straps stick out)
_HALF_W_Q = 0.9
JOINTS = ["Hips", "Spine", "Chest", "Neck", "Head",
          "LeftShoulder", "LeftElbow", "LeftWrist",
          "RightShoulder", "RightElbow", "RightWrist",
          "LeftHip", "LeftKnee", "LeftAnkle",
          "RightHip", "RightKnee", "RightAnkle"]
PARENTS = {"Hips": None, "Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
           "LeftShoulder": "Chest", "LeftElbow": "LeftShoulder", "LeftWrist": "LeftElbow",
           "RightShoulder": "Chest", "RightElbow": "RightShoulder", "RightWrist": "RightElbow",
           "LeftHip": "Hips", "LeftKnee": "LeftHip", "LeftAnkle": "LeftKnee",
           "RightHip": "Hips", "RightKnee": "RightHip", "RightAnkle": "RightKnee"}
END_SITES = {"Head": "HeadTop", "LeftWrist": "LeftHandTip", "RightWrist": "RightHandTip",
             "LeftAnkle": "LeftToeTip", "RightAnkle": "RightToeTip"}


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


class Polyline:
    """A centre line (K, 3) with arc-length parametrisation."""

    def __init__(self, pts: np.ndarray):
        pts = np.asarray(pts, dtype=np.float64)
        keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 0]
        self.pts = pts[keep] if keep.sum() >= 2 else pts[:2]
        seg = np.linalg.norm(np.diff(self.pts, axis=0), axis=1)
        self.s = np.r_[0.0, np.cumsum(seg)]
        self.length = float(self.s[-1])

    def at(self, s: float) -> np.ndarray:
        s = float(np.clip(s, 0.0, self.length))
        return np.array([np.interp(s, self.s, self.pts[:, k]) for k in range(3)])

    def project(self, p: np.ndarray) -> np.ndarray:
        """Arc length of the closest point of the polyline for each point (P, 3) → (P,)."""
        a, b = self.pts[:-1], self.pts[1:]
        ab = b - a
        L2 = np.maximum((ab ** 2).sum(1), 1e-300)
        t = np.clip(np.einsum("pkd,kd->pk", p[:, None, :] - a[None], ab) / L2, 0, 1)
        q = a[None] + t[..., None] * ab[None]
        d = np.linalg.norm(p[:, None, :] - q, axis=2)
        k = np.argmin(d, axis=1)
        return self.s[k] + t[np.arange(len(p)), k] * np.sqrt(L2[k])


def _smooth(pts: np.ndarray, passes: int = 2) -> np.ndarray:
    """Light Laplacian smoothing of a polyline, ends fixed (removes node zig-zag)."""
    p = pts.copy()
    for _ in range(passes):
        if len(p) < 3:
            break
        p[1:-1] = 0.25 * p[:-2] + 0.5 * p[1:-1] + 0.25 * p[2:]
    return p


def _segment_vertices(tree: Tree, body: Body, vertex_node: np.ndarray) -> np.ndarray:
    """Body-part label per vertex: 0 torso, 1 head, 2 left arm, 3 right arm, 4 left leg,
    5 right leg. Nodes off the kept paths (a dropped extra branch) go to the nearest path
    node along the tree."""
    n = len(tree.nodes)
    label = np.full(n, -1)
    order = [("torso", 0), ("head", 1), ("LeftArm", 2), ("RightArm", 3),
             ("LeftLeg", 4), ("RightLeg", 5)]
    for name, lab in order:
        path = body.paths[name]
        inner = path[1:] if name != "torso" else path
        label[inner] = lab
    label[body.pelvis] = 0
    label[body.neck] = 0
    on = np.flatnonzero(label >= 0)
    missing = np.flatnonzero((label < 0) & tree.alive)
    if len(missing):
        _, _, src = csgraph.dijkstra(tree.adj, directed=False, indices=on, min_only=True,
                                     return_predecessors=True)
        ok = src[missing] >= 0
        label[missing[ok]] = label[src[missing[ok]]]
    label[label < 0] = 0
    return label[tree.owner[vertex_node]]


@dataclass
class _Surface:
    """The dense surface in the body frame, shared by the joint-group readers.

    P (N, 3) points with their body-part label ``part`` (see :func:`_segment_vertices`),
    ``y`` their height along up; ``floor`` / ``H`` the lowest height and the height;
    ``verts`` / ``faces`` / ``vpart`` the mesh and its vertices' labels; ``nodes`` the
    curve-skeleton nodes.
    """

    P: np.ndarray
    part: np.ndarray
    y: np.ndarray
    floor: float
    H: float
    up: np.ndarray
    fw: np.ndarray
    lf: np.ndarray
    verts: np.ndarray
    faces: np.ndarray
    vpart: np.ndarray
    nodes: np.ndarray

    def frame(self, p):  # (lat, fwd, up) coordinates
        return np.stack([p @ self.lf, p @ self.fw, p @ self.up], axis=-1)

    def from_frame(self, c):
        return c[0] * self.lf + c[1] * self.fw + c[2] * self.up


# Ratios of the character's height (H) unless said otherwise. Their values were set on the
# characters of ../shared/data/cases (issue 5) and checked on the development set (issue
# 12); anatomical ones say so.
#: a leg whose lowest point is within this of the floor stands (else it is raised)
STANDING_SOLE = 0.1
#: foot profile: slices from 0.5 % to 14 % above the sole, 1.6 % thick
FOOT_PROFILE = (0.005, 0.14, 28)
FOOT_SLICE = 0.008
#: the shin's front-to-back extent is the median of the profile above 9 %
SHIN_FROM = 0.09
#: a section longer than this times the shin's is foot (a foot is 3-4x as long as the
#: shin is deep; the heel and ankle bones widen it less)
FOOT_WIDEN = 1.35
#: the ankle: the top of the foot-like sections, kept 1.5-8 % above the sole (rigs: 1-10 %),
#: else 4.5 % (the anatomical ankle height, Drillis & Contini 0.039 + the sole)
ANKLE_RANGE = (0.015, 0.08)
ANKLE_DEFAULT = 0.045
#: the shin's centre just above the ankle, 1.5-6 % above it
SHIN_ABOVE_ANKLE = (0.015, 0.06)
#: the foot slab whose forward-most point is the toe tip
TOE_SLAB = 0.05
#: a crotch under 38 % of the height is suspect (touching thighs stop the rays): the
#: curve skeleton's leg junction, 3 % lower, wins if it is higher
LOW_CROTCH, PELVIS_BELOW_JUNCTION = 0.38, 0.03
#: the thigh section just below the crotch that places the hip joints laterally
THIGH_BAND = (0.03, 0.09)
THIGH_FALLBACK = 0.05  # the ten leg points nearest this far below the crotch, if none
#: with a raised leg, the hip's depth from a pelvis slice 4 % above the crotch
PELVIS_SLICE_ABOVE, PELVIS_SLICE_HALF = 0.04, 0.02
#: the Hips root sits this far above the thigh joints
HIPS_ABOVE_THIGHS = 0.015
#: the torso's half-width is measured in a band this half-thick around the height where
#: the arm starts; the shoulder is kept 5-35 % along the arm's centre line (default 20 %)
ARM_START_BAND = 0.04
SHOULDER_ALONG = (0.05, 0.35)
SHOULDER_DEFAULT = 0.2
#: a hanging arm's centre line arches over the shoulder: an apex within the first 40 % of
#: the line, more than 4 % above the outline crossing, is the joint
APEX_WITHIN, APEX_RISE = 0.4, 0.04
#: the wrist without a palm jump: 71 % of shoulder → fingertip (anatomical: hand 0.108
#: of 0.44 of the height shoulder to fingertip, 75 %; rigs 55-77 %)
WRIST_PRIOR = 0.71
#: the arm's section profile for the palm jump: 50-92 % of shoulder → tip; a lasting
#: widening by 20 % beyond 60 % is the palm; the wrist is kept at 62-80 %; full trust in
#: the jump at 25 % more widening
WRIST_PROFILE = (0.5, 0.92, 43)
PALM_WIDEN, PALM_FROM, WRIST_ALONG, PALM_TRUST = 1.2, 0.6, (0.62, 0.8), 0.25
#: a shoulder's depth is kept in the middle half of the surface's depth within 2 % of
#: the height around it
INSIDE_DEPTH, SECTION_NEAR = 0.5, 0.02
#: the upper arm's share of shoulder → elbow → wrist: 0.39-0.61 on the development rigs
UPPER_ARM_SHARE = (0.38, 0.62)
#: the upper arm's axis from ring centres at 25-50 % of shoulder → wrist
UPPER_ARM_RINGS = (0.25, 0.5, 6)
#: an arm more than 30° below level hangs; its joint is raised (by at most 5 %) to one
#: upper-arm radius below the top of the shoulder's surface (a column 1.5 % wide, 5 %
#: deep, up to 15 % above it), found in the first 30 % of the upper arm
HANGING_SIN, SHOULDER_CAP, SHOULDER_LIFT_MAX, PROXIMAL = 0.5, (0.015, 0.05, 0.15), 0.05, 0.3
#: the neck: the narrowest section in a column 12 % wide around the head's top, from 4 %
#: below the shoulders to 8 % below the head top (slices 1.4 % thick); without one, 6 %
#: above the shoulders; Neck and Head joints 2.5 % below and above it
NECK_COLUMN, NECK_SEARCH, NECK_SLICE, NECK_DEFAULT = 0.12, (0.04, 0.08, 44), 0.007, 0.06
NECK_HEAD_OFFSET = 0.025
#: the head is the surface 8 % of the height above the shoulders (over a T-posed arm's
#: top) within 30 % of the height of the midline (heads up to half the height wide)
HEAD_ABOVE, HEAD_HALF_WIDTH = 0.08, 0.3
#: a narrowest section is no neck when it fills 90 % of the column (a head sitting on a
#: body as wide as the column) or nothing above it is 5 % wider (the gap between ears or
#: horns): the neck is then NECK_DEFAULT above the shoulders
NECK_FILL, NECK_NARROWER = 0.9, 0.95
#: the neck's section at the Neck joint (2 % thick) and the piece of it around the neck
#: junction (gaps over 2.5 %)
NECK_SECTION, NECK_PIECE_GAP = 0.01, 0.025
#: Chest 3 % below the shoulders (at least 2 % below the neck); Spine 30 % of Hips →
#: Chest, its depth 30 % of the way from the Hips' to the shoulders'
CHEST_BELOW_SHOULDERS, CHEST_BELOW_NECK, SPINE_ALONG, SPINE_DEPTH = 0.03, 0.02, 0.3, 0.3


def place_joints(tree: Tree, body: Body, points: np.ndarray, faces: np.ndarray,
                 vertex_node: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Joint positions (name → (3,)) and End Site positions (joint name → (3,)).

    points (V, 3) / faces (F, 3): the input mesh; vertex_node (V,): each vertex's
    curve-skeleton node. One reader per joint group, in this order (each uses what the
    earlier ones placed): ankles, crotch and hip height, hips and knees, arms, neck and
    head, spine — the rules are in the module docstring and in each reader's.
    """
    verts = np.asarray(points, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    vpart = _segment_vertices(tree, body, vertex_node)
    # Slices, rings and centroids are taken over the vertices plus an area-uniform sample
    # of the surface (labelled like their nearest vertex): a low-poly or unevenly
    # decimated mesh has too few, too unevenly spread vertices for them on its own.
    P, part = _dense_surface(verts, faces, vpart)
    y = P @ body.up
    floor, top = float(y.min()), float(y.max())
    s = _Surface(P=P, part=part, y=y, floor=floor, H=top - floor, up=body.up, fw=body.forward,
                 lf=body.left, verts=verts, faces=faces, vpart=vpart, nodes=tree.nodes)
    joints: dict[str, np.ndarray] = {}
    ends: dict[str, np.ndarray] = {}
    legs = {}
    for side, lab in (("Left", 4), ("Right", 5)):
        legs[side] = _ankle(s, body, side, lab)
        joints[f"{side}Ankle"] = legs[side]["ankle"]
        ends[f"{side}Ankle"] = legs[side]["toe"]
    mid_lat, crotch, hip_h = _crotch_and_hip_height(s, body, legs)
    for side in ("Left", "Right"):
        joints[f"{side}Hip"], joints[f"{side}Knee"] = _hip_and_knee(
            s, body, side, legs[side], mid_lat, crotch, hip_h)
    shoulder_h = []
    for side, lab in (("Left", 2), ("Right", 3)):
        shoulder, elbow, wrist, tip = _arm(s, body, side, lab)
        shoulder = _inside_depth(s, shoulder)
        joints[f"{side}Shoulder"], joints[f"{side}Elbow"] = shoulder, elbow
        joints[f"{side}Wrist"], ends[f"{side}Wrist"] = wrist, tip
        shoulder_h.append(float(shoulder @ s.up))
    sh_h = float(np.mean(shoulder_h))
    joints["Neck"], joints["Head"], ends["Head"], neck_h = _neck_and_head(s, body, sh_h, mid_lat)
    _spine(s, joints, mid_lat, sh_h, neck_h)
    return joints, ends


def _inside_depth(s: _Surface, p: np.ndarray) -> np.ndarray:
    """``p`` with its depth kept in the middle INSIDE_DEPTH of the surface's depth around
    it (the points within SECTION_NEAR of it across and up): a joint lies inside the
    body, not on its back or front (an upper-arm axis extrapolated to the shoulder can
    reach the back's surface)."""
    f = s.frame(p)
    P = s.P
    near = (np.abs(P @ s.lf - f[0]) < SECTION_NEAR * s.H) & \
        (np.abs(s.y - f[2]) < SECTION_NEAR * s.H)
    if near.sum() < 10:
        return p
    z0, z1 = np.percentile(P[near] @ s.fw, [3, 97])
    q = 0.5 * (1 - INSIDE_DEPTH) * (z1 - z0)
    f[1] = float(np.clip(f[1], z0 + q, z1 - q))
    return s.from_frame(f)


def _ankle(s: _Surface, body: Body, side: str, lab: int) -> dict:
    """Ankle and toe tip of one leg: where the foot begins — the top of the part whose
    section is elongated front-to-back like a foot (FOOT_WIDEN× the shin's) — on the
    shin's centre. A raised leg (its sole off the floor) is read in its own frame, along
    the leg. Returns the leg's surface, heights, sole, ankle, toe and whether it stands."""
    up, fw, H, nodes = s.up, s.fw, s.H, s.nodes
    V = s.P[s.part == lab]
    if len(V) < 10:  # the leg owns almost no surface: fall back to its nodes
        V = nodes[body.paths[f"{side}Leg"]]
    foot_leaf = nodes[body.paths[f"{side}Leg"][-1]]
    standing = float((V @ up).min()) - s.floor < STANDING_SOLE * H
    dn = -up if standing else _unit(foot_leaf - nodes[body.pelvis])
    ax_up = -dn
    ax_fw = _unit(fw - (fw @ ax_up) * ax_up)
    ax_lf = np.cross(ax_up, ax_fw)
    vy = V @ ax_up
    sole = float(vy.min())
    ext = []
    heights = sole + H * np.linspace(*FOOT_PROFILE)
    for h0 in heights:
        sl = V[np.abs(vy - h0) < FOOT_SLICE * H]
        ext.append(np.ptp(sl @ ax_fw) if len(sl) >= 3 else np.nan)
    ext = np.array(ext)
    upper = ext[heights > sole + SHIN_FROM * H]
    shin = np.nanmedian(upper) if np.isfinite(upper).any() else np.nan
    ankle_h = sole + ANKLE_DEFAULT * H
    if np.isfinite(shin):
        foot_like = np.flatnonzero(ext > FOOT_WIDEN * shin)
        if len(foot_like):
            ankle_h = float(np.clip(heights[foot_like.max()], sole + ANKLE_RANGE[0] * H,
                                    sole + ANKLE_RANGE[1] * H))
    shin_sl = V[(vy > ankle_h + SHIN_ABOVE_ANKLE[0] * H) & (vy < ankle_h + SHIN_ABOVE_ANKLE[1] * H)]
    if len(shin_sl) < 3:
        shin_sl = V[np.argsort(np.abs(vy - ankle_h))[:10]]
    c = shin_sl.mean(0)
    ankle = (c @ ax_lf) * ax_lf + (c @ ax_fw) * ax_fw + ankle_h * ax_up
    foot = V[vy < sole + TOE_SLAB * H]
    toe = foot[np.argmax(foot @ ax_fw)] if len(foot) else foot_leaf
    return dict(V=V, vy=V @ up, sole=sole, ankle=ankle, toe=toe, standing=standing)


def _crotch_and_hip_height(s: _Surface, body: Body, legs: dict) -> tuple[float, float, float]:
    """(lateral mid plane, crotch height, hip-joint height) along up: the crotch is the
    first surface met by rays cast up between the legs from above the lower ankle,
    anywhere below the shoulders (a stocky or chibi body's crotch is well under 20 % of
    its height); the hips at the pelvis' deepest section above it (:func:`_hip_rise`)."""
    up, H, nodes = s.up, s.H, s.nodes
    lat_l = float(np.median(legs["Left"]["V"] @ s.lf))
    lat_r = float(np.median(legs["Right"]["V"] @ s.lf))
    mid_lat = 0.5 * (lat_l + lat_r)
    # rays start above the lower ankle: with a raised leg the other one still stands
    ankle_low = min(float(legs["Left"]["ankle"] @ up), float(legs["Right"]["ankle"] @ up))
    shoulder_low = min(float(nodes[sh] @ up) for sh in body.shoulders)
    crotch = _crotch_height(s.verts, s.faces, s.vpart, up, s.fw, s.lf, mid_lat, ankle_low,
                            s.floor, H, ceiling=shoulder_low,
                            fallback=float(nodes[body.pelvis] @ up))
    # thighs that touch (a heavy body, a low-poly one) stop the rays at the contact, low
    # down: then the curve skeleton's leg junction, if higher, is the better guess
    if crotch < s.floor + LOW_CROTCH * H:
        crotch = max(crotch, float(nodes[body.pelvis] @ up) - PELVIS_BELOW_JUNCTION * H)
    hip_h = crotch + _hip_rise(s.P[np.isin(s.part, (0, 4, 5))], up, s.fw, crotch,
                               shoulder_low, s.floor, H)
    return mid_lat, crotch, hip_h


def _hip_and_knee(s: _Surface, body: Body, side: str, info: dict, mid_lat: float,
                  crotch: float, hip_h: float) -> tuple[np.ndarray, np.ndarray]:
    """A thigh joint on the thigh's centre just below the crotch (body surface, not arms,
    on this side of the mid plane: independent of where the curve skeleton splits the
    legs) at ``hip_h``; the knee at the bend of the leg's centre line, else halfway
    (:func:`_limb_middle`)."""
    P, y, H = s.P, s.y, s.H
    V, vy = info["V"], info["vy"]
    sign = 1.0 if side == "Left" else -1.0
    side_mask = np.isin(s.part, (0, 4, 5)) & (sign * (P @ s.lf - mid_lat) > 0)
    thigh = P[side_mask & (y < crotch - THIGH_BAND[0] * H) & (y > crotch - THIGH_BAND[1] * H)]
    if len(thigh) < 3:
        thigh = V[np.argsort(np.abs(vy - (crotch - THIGH_FALLBACK * H)))[:10]]
    # lateral from the thigh; front-to-back from the thigh too when the leg stands, from
    # the pelvis when it is raised (the raised thigh would pull the joint forward)
    c = s.frame(thigh.mean(0))
    if not info["standing"]:
        pelvis_sl = P[np.isin(s.part, (0, 4, 5)) &
                      (np.abs(y - (crotch + PELVIS_SLICE_ABOVE * H)) < PELVIS_SLICE_HALF * H)]
        if len(pelvis_sl) >= 5:
            c[1] = float(np.median(pelvis_sl @ s.fw))
    hip = s.from_frame(np.array([c[0], c[1], hip_h]))
    line = _between(hip, info["ankle"], _smooth(s.nodes[body.paths[f"{side}Leg"]]))
    knee = _limb_middle(line, 0.0, line.length, hip, info["ankle"], P[side_mask])
    return hip, knee


def _arm(s: _Surface, body: Body, side: str, lab: int):
    """(shoulder, elbow, wrist, hand tip) of one arm. The shoulder where the arm's centre
    line leaves the torso's outline (its half-width at that height; the top of the arch
    for an arm hanging down), moved onto the upper arm's own axis and, for a hanging arm,
    up to one upper-arm radius below the top of the shoulder; the wrist where the
    section widens into the palm, else WRIST_PRIOR of shoulder → fingertip (a blend);
    the elbow at the bend, else halfway."""
    up, lf, H, P, y, nodes = s.up, s.lf, s.H, s.P, s.y, s.nodes
    T = P[s.part == 0]
    ty = T @ up
    V = P[s.part == lab]
    path = body.paths[f"{side}Arm"]
    cl = _smooth(nodes[path], passes=4)
    if len(V) < 10:
        V = nodes[path]
    end_dir = _unit(cl[-1] - cl[max(0, int(0.8 * len(cl)) - 1)])
    tip = V[np.argmax((V - cl[-1]) @ end_dir)]
    line = Polyline(np.vstack([cl, tip]))
    s_all = line.project(V)
    sign = 1.0 if side == "Left" else -1.0
    grid = np.linspace(0, line.length, 200)
    start_h = float(line.at(0.15 * line.length) @ up)
    band = T[np.abs(ty - start_h) < ARM_START_BAND * H]
    centre_lat = float(np.median(band @ lf)) if len(band) >= 5 else float(cl[0] @ lf)
    half_w = (float(np.quantile(sign * (band @ lf - centre_lat), _HALF_W_Q))
              if len(band) >= 5 else 0.08 * H)
    lat_along = np.array([sign * (line.at(x) @ lf - centre_lat) for x in grid])
    k = np.flatnonzero(lat_along >= half_w)
    s_sh = float(grid[k[0]]) if len(k) else SHOULDER_DEFAULT * line.length
    s_sh = float(np.clip(s_sh, SHOULDER_ALONG[0] * line.length, SHOULDER_ALONG[1] * line.length))
    # arms hanging down: the centre line rises from the chest to the top of the
    # shoulder and then falls along the arm, and the torso outline is only met on the
    # way down; the joint is at the top of that arch, not on the upper arm
    heights = np.array([line.at(x) @ up for x in grid])
    apex = int(np.argmax(np.where(grid <= APEX_WITHIN * line.length, heights, -np.inf)))
    if heights[apex] - line.at(s_sh) @ up > APEX_RISE * H and grid[apex] < s_sh:
        s_sh = float(grid[apex])
    shoulder = line.at(s_sh)
    # wrist: where the hand begins — the narrowest cross-section of the distal arm just
    # before the cross-section widens (the palm); without such a jump, the usual hand
    # length
    s_tip = line.length
    s_prior = s_sh + WRIST_PRIOR * (s_tip - s_sh)
    prof_s = s_sh + (s_tip - s_sh) * np.linspace(*WRIST_PROFILE)
    width = np.array([_ring_extent(line, V, s_all, x) for x in prof_s])
    s_w = s_prior
    finite = np.isfinite(width)
    if finite.sum() >= 8:
        ps, wd = prof_s[finite], width[finite]
        run_min = np.minimum.accumulate(wd)
        # a widening that lasts (three samples in a row), not one noisy ring; it is
        # trusted more the larger it is (continuous, so that a small change of the
        # input does not flip the wrist between the two estimates)
        wide = np.array([wd[i:i + 3].min() for i in range(len(wd))])
        ratio = np.where(ps > s_sh + PALM_FROM * (s_tip - s_sh), wide / run_min, 0.0)
        jump = np.flatnonzero(ratio > PALM_WIDEN)
        if len(jump):
            j = int(jump[0])
            s_j = float(ps[int(np.argmin(wd[: j + 1]))])
            s_j = float(np.clip(s_j, s_sh + WRIST_ALONG[0] * (s_tip - s_sh),
                                s_sh + WRIST_ALONG[1] * (s_tip - s_sh)))
            w = float(np.clip((ratio.max() - PALM_WIDEN) / PALM_TRUST, 0.0, 1.0))
            s_w = w * s_j + (1 - w) * s_prior
    wrist = line.at(s_w)
    # the shoulder joint lies on the upper arm's own axis (ring centres of the arm
    # surface between shoulder and elbow); a curve skeleton dips towards its chest
    # junction there, so pull the estimate onto that axis
    rings = [_ring_centre(line, V, s_all, s_sh + f * (s_w - s_sh))
             for f in np.linspace(*UPPER_ARM_RINGS)]
    rings = np.array([r for r in rings if r is not None])
    if len(rings) >= 3:
        c0 = rings.mean(0)
        axis = np.linalg.svd(rings - c0)[2][0]
        shoulder = c0 + axis * float((shoulder - c0) @ axis)
    # ... and, for an arm hanging more than 30° below level, about one upper-arm radius
    # below the top of the shoulder's surface: a curve skeleton whose arm leaves the
    # chest low would put it on the upper arm otherwise, so raise it (never lower it)
    # to that level (a level arm's centre line already runs through the joint)
    prox = V[(s_all > s_sh) & (s_all < s_sh + PROXIMAL * (s_w - s_sh))]
    hanging = len(rings) >= 3 and abs(float(axis @ up)) > HANGING_SIN
    if len(prox) >= 6 and hanging:
        rel = prox - c0
        arm_r = float(np.median(np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)))
        sc = s.frame(shoulder)
        cap = (s.part != 1) & (np.abs(P @ lf - sc[0]) < SHOULDER_CAP[0] * H) & \
            (np.abs(P @ s.fw - sc[1]) < SHOULDER_CAP[1] * H) & (y < sc[2] + SHOULDER_CAP[2] * H)
        if cap.sum() >= 3:
            lift = float(y[cap].max()) - arm_r - sc[2]
            if lift > 0:
                shoulder = shoulder + min(lift, SHOULDER_LIFT_MAX * H) * up
    elbow = _limb_middle(line, s_sh, s_w, shoulder, wrist, V)
    upper = float(np.linalg.norm(elbow - shoulder))
    frac = upper / max(upper + float(np.linalg.norm(wrist - elbow)), 1e-12)
    if not UPPER_ARM_SHARE[0] <= frac <= UPPER_ARM_SHARE[1]:
        # a "bend" that leaves one arm bone far longer than the other is the centre
        # line's kink near the shoulder, not the elbow
        elbow = _limb_middle(line, s_sh, s_w, shoulder, wrist, V, bend=False)
    return shoulder, elbow, wrist, tip


def _neck_and_head(s: _Surface, body: Body, sh_h: float, mid_lat: float):
    """(Neck, Head, head top, neck height): the neck's narrowest horizontal section
    between the shoulders and the head top (all the surface within a column around the
    head: arms next to the neck count, so a shoulder is never mistaken for a neck); the
    Neck joint a little below it (the base of the neck), the Head joint a little above
    (the skull's base), both on the neck's axis."""
    up, lf, H, P, y, nodes = s.up, s.lf, s.H, s.P, s.y, s.nodes
    Hd = P[s.part == 1]
    hcl = _smooth(nodes[body.paths["head"]])
    head_top = (Hd[np.argmax(Hd @ up)] if len(Hd) else hcl[-1])
    top_h = float(head_top @ up)
    # the head's middle: the surface above the shoulders near the body's midline, not
    # the head branch's tip (an ear, a horn or a hat's tip may end the branch)
    above = P[(y > sh_h + HEAD_ABOVE * H) & (np.abs(P @ lf - mid_lat) < HEAD_HALF_WIDTH * H)]
    head_lat = float(np.median(above @ lf)) if len(above) >= 10 else float(head_top @ lf)
    column = np.abs(P @ lf - head_lat) < NECK_COLUMN * H
    search_top = top_h - NECK_SEARCH[1] * H
    hs = np.linspace(sh_h - NECK_SEARCH[0] * H, search_top, NECK_SEARCH[2])
    widths = []
    for h0 in hs:
        sl = P[column & (np.abs(y - h0) < NECK_SLICE * H)]
        widths.append(np.ptp(sl @ lf) if len(sl) >= 4 else np.inf)
    widths = np.array(widths)
    k = int(np.argmin(widths)) if np.isfinite(widths).any() and len(hs) else -1
    if k >= 0 and widths[k] < NECK_FILL * 2 * NECK_COLUMN * H and \
            widths[k] < NECK_NARROWER * np.max(widths[k:][np.isfinite(widths[k:])]):
        narrow = float(hs[k])
    else:
        narrow = sh_h + NECK_DEFAULT * H
    neck_h = float(np.clip(narrow - NECK_HEAD_OFFSET * H, sh_h + 0.005 * H, top_h - 0.12 * H))
    head_h = float(np.clip(narrow + NECK_HEAD_OFFSET * H, neck_h + 0.02 * H, top_h - 0.06 * H))
    # both on the neck's axis: the centroid of the neck's section at the Neck joint (a
    # slice through the head would be pulled forward by the face and jaw)
    sl = P[column & (np.abs(y - neck_h) < NECK_SECTION * H)]
    if len(sl) < 4:
        sl = P[np.argsort(np.abs(y - neck_h))[:10]]
    # only the piece of that section around the neck's junction: a trunk, a hand or a
    # ponytail hanging beside the neck is a separate piece of the slice
    sl = _blob_near(sl, nodes[body.neck], up, NECK_PIECE_GAP * H)
    c = s.frame(sl)
    # centroid and box centre disagree when a hood, collar or backpack rides on the
    # neck: take the middle
    neck_axis = 0.5 * (c.mean(0) + 0.5 * (c.min(0) + c.max(0)))
    neck = s.from_frame(np.array([neck_axis[0], neck_axis[1], neck_h]))
    head = s.from_frame(np.array([neck_axis[0], neck_axis[1], head_h]))
    return neck, head, head_top, neck_h


def _spine(s: _Surface, joints: dict, mid_lat: float, sh_h: float, neck_h: float) -> None:
    """Hips, Spine and Chest (into ``joints``), and the spine chain's plane: the trunk's
    centre (slices of torso and leg surface, never of the arms) at HIPS_ABOVE_THIGHS above
    the thigh joints, CHEST_BELOW_SHOULDERS below the shoulders and SPINE_ALONG between;
    all on the mid-sagittal plane between the thigh joints, the chest level with the
    shoulder joints front-to-back (slices there also cut backpacks, breasts and collars),
    the spine's depth between the hips' and the shoulders'."""
    H = s.H
    trunk = s.P[np.isin(s.part, (0, 4, 5))]
    trunk_y = trunk @ s.up

    def torso_centre(h0: float) -> np.ndarray:
        sl = trunk[np.abs(trunk_y - h0) < 0.02 * H]
        if len(sl) < 5:
            sl = trunk[np.argsort(np.abs(trunk_y - h0))[:20]]
        c = s.frame(sl.mean(0))
        return s.from_frame(np.array([c[0], c[1], h0]))

    hip_mid = 0.5 * (joints["LeftHip"] + joints["RightHip"])
    hips_h = float(hip_mid @ s.up) + HIPS_ABOVE_THIGHS * H
    chest_h = sh_h - CHEST_BELOW_SHOULDERS * H
    joints["Hips"] = torso_centre(hips_h)
    chest_h = min(chest_h, neck_h - CHEST_BELOW_NECK * H)
    joints["Chest"] = torso_centre(chest_h)
    joints["Spine"] = torso_centre(hips_h + SPINE_ALONG * (chest_h - hips_h))
    sh_mid = s.frame(0.5 * (joints["LeftShoulder"] + joints["RightShoulder"]))
    hips_f = s.frame(joints["Hips"])
    for name in ("Hips", "Spine", "Chest", "Neck", "Head"):
        c = s.frame(joints[name])
        if name in ("Hips", "Spine"):
            c[0] = mid_lat
        if name == "Chest":
            c[1] = sh_mid[1]
        if name == "Spine":
            c[1] = (1 - SPINE_DEPTH) * hips_f[1] + SPINE_DEPTH * sh_mid[1]
        joints[name] = s.from_frame(c)


def sample_surface(V: np.ndarray, F: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``n`` area-uniform random points on the triangles ``F`` of vertices ``V`` (n, 3),
    in mesh units; deterministic for a given ``seed`` (``trimesh.sample.sample_surface``)."""
    import trimesh

    mesh = trimesh.Trimesh(vertices=np.asarray(V, dtype=np.float64),
                           faces=np.asarray(F, dtype=np.int64), process=False, validate=False)
    points, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points, dtype=np.float64)


def _dense_surface(V: np.ndarray, F: np.ndarray, label: np.ndarray, n: int = 30000):
    """Vertices plus ``n`` area-uniform surface samples (fixed seed), with the label of
    each sample's nearest vertex: (points (V + n, 3), labels (V + n,))."""
    from scipy.spatial import cKDTree

    if len(F) == 0:
        return V, label
    S = sample_surface(V, F, n, seed=0)
    near = cKDTree(V).query(S)[1]
    return np.vstack([V, S]), np.concatenate([label, label[near]])


def ray_hits(P: np.ndarray, faces: np.ndarray, origins: np.ndarray,
             direction: np.ndarray) -> list[np.ndarray]:
    """Every intersection of the rays ``origins + t * direction`` (t > 0) with the
    triangles: for each ray, the (k, 3) hit points (mesh units), in no order.

    trimesh's ray query with every hit (``multiple_hits=True``), through embreex when it
    is installed (a dependency), else trimesh's own triangle test; only the triangles whose
    extent across ``direction`` meets the rays' are handed to it (building embree's tree
    for a 27k-face body took 50 ms, for those few triangles under 1 ms).
    """
    import trimesh

    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    O = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    V = np.asarray(P, dtype=np.float64)
    Fi = np.asarray(faces, dtype=np.int64)
    a = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    basis = np.stack([a, np.cross(d, a)], axis=1)          # (3, 2): two axes across the rays
    t2 = V[Fi] @ basis                                      # (F, 3, 2)
    o2 = O @ basis
    pad = 1e-9 * max(float(np.ptp(t2)), 1.0) if len(Fi) else 0.0
    keep = np.all((t2.min(axis=1) <= o2.max(axis=0) + pad)
                  & (t2.max(axis=1) >= o2.min(axis=0) - pad), axis=1)
    if not keep.any():
        return [np.zeros((0, 3)) for _ in range(len(O))]
    mesh = trimesh.Trimesh(vertices=V, faces=Fi[keep], process=False, validate=False)
    loc, ray, _ = mesh.ray.intersects_location(O, np.broadcast_to(d, O.shape).copy(),
                                               multiple_hits=True)
    return [np.asarray(loc[ray == r], dtype=np.float64).reshape(-1, 3) for r in range(len(O))]


def _between(p0: np.ndarray, p1: np.ndarray, pts: np.ndarray) -> Polyline:
    """A polyline p0 → (the points of ``pts`` that project strictly between p0 and p1, in
    order, and within 15 % of |p1 - p0| of the chord) → p1: the limb centre line between
    two joints."""
    d = p1 - p0
    t = (pts - p0) @ d / max(float(d @ d), 1e-300)
    off = np.linalg.norm(pts - p0 - t[:, None] * d, axis=1)
    # nodes far from the chord belong elsewhere (a pelvis junction the legs branch from)
    inner = pts[(t > 0.02) & (t < 0.98) & (off < 0.15 * np.linalg.norm(d))]
    inner = inner[np.argsort((inner - p0) @ d)]
    return Polyline(np.vstack([p0, inner, p1]))


def _crotch_height(P, faces, part, up, fw, lf, mid_lat, ankle_top, floor, H, *,
                  ceiling: float, fallback: float) -> float:
    """Height (along up) of the crotch: median first hit of rays cast up from between the
    ankles, kept between the start of the rays (5 % of the height above the lower ankle)
    and ``ceiling`` (the lower shoulder junction); ``fallback`` (the curve skeleton's leg
    junction) when fewer than two rays give one (a robe)."""
    body = np.isin(part, (0, 4, 5))
    T = P[body]
    depth_c = float(np.median(T[np.abs(T @ up - (floor + 0.5 * H)) < 0.05 * H] @ fw)) \
        if np.any(np.abs(T @ up - (floor + 0.5 * H)) < 0.05 * H) else float(np.median(T @ fw))
    start = ankle_top + 0.05 * H
    offsets = np.linspace(-0.03, 0.03, 7) * H
    origins = np.array([mid_lat * lf + (depth_c + o) * fw + start * up for o in offsets])
    hits = []
    for loc in ray_hits(P, faces, origins, up):
        h = loc @ up
        h = h[h > start]
        if len(h):
            hits.append(h.min())
    hits = [h for h in hits if h <= ceiling]
    if len(hits) < 2:
        return fallback
    return float(np.median(hits))


def _blob_near(pts: np.ndarray, ref: np.ndarray, up: np.ndarray, gap: float) -> np.ndarray:
    """The points of a horizontal slice ``pts`` (M, 3) that form one piece (neighbours
    closer than ``gap``) with the point nearest to ``ref`` measured across ``up``; all of
    them when that piece has fewer than 4 points."""
    from scipy.sparse import coo_matrix
    from scipy.spatial import cKDTree

    if len(pts) < 4:
        return pts
    flat = pts - np.outer(pts @ up, up)
    pairs = cKDTree(flat).query_pairs(gap, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                   shape=(len(pts), len(pts)))
    _, label = csgraph.connected_components(g, directed=False)
    r = ref - (ref @ up) * up
    seed = int(np.argmin(np.linalg.norm(flat - r, axis=1)))
    keep = label == label[seed]
    return pts[keep] if keep.sum() >= 4 else pts


def _hip_rise(T: np.ndarray, up, fw, crotch: float, ceiling: float, floor: float,
              H: float) -> float:
    """How far above the crotch the hip joints sit (mesh units, along up): at the pelvis'
    deepest front-to-back section — the buttocks are fullest level with the femoral heads
    (the greater trochanters) — scanning up from the crotch.

    T: (M, 3) torso and leg surface points. The section depth (1st to 99th percentile
    along ``fw`` of a 1 %-of-height slab) is followed upwards in steps of 0.5 % of the
    height; its first local maximum that the profile then drops from by 2 % (within 20 %
    of the height, below ``ceiling``) is the hips' level, and the middle of the heights
    within 1 % of that maximum is returned, if it lies 1 % of the height to 15 % of the
    height or 60 % of the crotch's height above the floor, whichever is less, above the
    crotch. Otherwise (a belly that keeps growing, as on short legs, or a robe) 4 % of the
    height, the middle of the rigs seen (2-6 %).
    """
    ty, tf = T @ up, T @ fw
    hs = np.arange(crotch, min(crotch + 0.2 * H, ceiling), 0.005 * H)
    depth = np.full(len(hs), np.nan)
    for i, h in enumerate(hs):
        d = tf[np.abs(ty - h) < 0.005 * H]
        if len(d) >= 8:
            lo, hi = np.quantile(d, (0.01, 0.99))
            depth[i] = hi - lo
    best = -np.inf
    for i, d in enumerate(depth):
        if not np.isfinite(d):
            continue
        if d > best:
            best, at = d, i
        elif d < 0.98 * best:
            near = np.flatnonzero(depth[: i + 1] >= 0.99 * best)
            near = near[np.abs(near - at) <= np.abs(i - at)]
            rise = float(np.mean(hs[near])) - crotch
            if 0.01 * H <= rise <= min(0.15 * H, 0.6 * (crotch - floor)):
                return rise
            break
    return 0.04 * H


def _ring_extent(line: Polyline, V: np.ndarray, s_all: np.ndarray, s: float) -> float:
    """Largest distance (90th percentile) from the centre line at ``s`` of the surface
    points whose closest centre-line point is within 2 % of the line's length of ``s``,
    measured across the line: the limb's half-width there, in any direction."""
    ring = V[np.abs(s_all - s) < 0.02 * line.length]
    if len(ring) < 4:
        return np.inf
    c = line.at(s)
    d = _unit(line.at(s + 0.02 * line.length) - line.at(s - 0.02 * line.length))
    r = ring - c
    r = r - np.outer(r @ d, d)
    return float(np.quantile(np.linalg.norm(r, axis=1), 0.9))


def _ring_centre(line: Polyline, V: np.ndarray, s_all: np.ndarray, s: float):
    """Centroid of the surface ring around the centre line at ``s`` (points whose closest
    centre-line point is within 2 % of the line's length), or None if too few."""
    ring = V[np.abs(s_all - s) < 0.02 * line.length]
    return ring.mean(0) if len(ring) >= 6 else None


def _limb_middle(line: Polyline, s0: float, s1: float, p0: np.ndarray, p1: np.ndarray,
                 V: np.ndarray, bend: bool = True) -> np.ndarray:
    """The knee/elbow between joints p0 and p1 (at arc lengths s0, s1 of the limb's centre
    line ``line``). A straight limb: the centre of the limb's surface where it crosses the
    plane halfway between p0 and p1 (thigh ≈ shin, upper arm ≈ forearm). A clearly bent
    one: the centre-line point farthest from the p0–p1 chord, blended in as the bend angle
    p0 → point → p1 grows from 25° to 45° (``bend``; the straight reading without)."""
    L = max(s1 - s0, 1e-12)
    d = p1 - p0
    chord = float(np.linalg.norm(d))
    mid = 0.5 * (p0 + p1)
    straight = line.at(s0 + 0.5 * L)
    if len(V) and chord > 0:
        t = (V - p0) @ d / chord ** 2
        near = (np.abs(t - 0.5) < 0.04) & (np.linalg.norm(V - mid, axis=1) < 0.35 * chord)
        if near.sum() >= 4:
            # middle of centroid and box centre: vertex density is uneven across a limb
            Q = V[near]
            box = np.array([np.min(Q, 0), np.max(Q, 0)])
            straight = 0.5 * (Q.mean(0) + box.mean(0))
    if chord <= 0 or not bend:
        return straight
    cand = np.array([line.at(x) for x in np.linspace(s0 + 0.3 * L, s0 + 0.7 * L, 41)])
    t = (cand - p0) @ d / chord ** 2
    off = np.linalg.norm(cand - p0 - t[:, None] * d, axis=1)
    c = cand[int(np.argmax(off))]
    a, b = _unit(c - p0), _unit(p1 - c)
    ang = float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))
    if ang > 25:
        w = min(1.0, (ang - 25) / 20)
        return w * c + (1 - w) * straight
    return straight
