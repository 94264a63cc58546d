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


def place_joints(tree: Tree, body: Body, points: np.ndarray, faces: np.ndarray,
                 vertex_node: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Joint positions (name → (3,)) and End Site positions (joint name → (3,)).

    points (V, 3) / faces (F, 3): the input mesh; vertex_node (V,): each vertex's
    curve-skeleton node.
    """
    up, fw, lf = body.up, body.forward, body.left
    verts = np.asarray(points, dtype=np.float64)
    vpart = _segment_vertices(tree, body, vertex_node)
    # Slices, rings and centroids are taken over the vertices plus an area-uniform sample
    # of the surface (labelled like their nearest vertex): a low-poly or unevenly
    # decimated mesh has too few, too unevenly spread vertices for them on its own.
    P, part = _dense_surface(verts, np.asarray(faces, dtype=np.int64), vpart)
    y = P @ up
    floor, top = float(y.min()), float(y.max())
    H = top - floor
    nodes = tree.nodes
    joints: dict[str, np.ndarray] = {}
    ends: dict[str, np.ndarray] = {}

    def frame(p):  # (lat, fwd, up) coordinates
        return np.stack([p @ lf, p @ fw, p @ up], axis=-1)

    def from_frame(c):
        return c[0] * lf + c[1] * fw + c[2] * up

    # ---- legs ---------------------------------------------------------------------------
    # Each leg is read in its own frame: "down" is -up for a standing leg (its sole on the
    # floor), else the direction from the pelvis junction to the foot's tip (a raised leg);
    # the foot's length is measured along the facing direction made perpendicular to it.
    leg_info = {}
    for side, lab in (("Left", 4), ("Right", 5)):
        V = P[part == lab]
        if len(V) < 10:  # the leg owns almost no surface: fall back to its nodes
            V = nodes[body.paths[f"{side}Leg"]]
        foot_leaf = nodes[body.paths[f"{side}Leg"][-1]]
        standing = float((V @ up).min()) - floor < 0.1 * H
        if standing:
            dn = -up
        else:
            dn = _unit(foot_leaf - nodes[body.pelvis])
        ax_up = -dn
        ax_fw = _unit(fw - (fw @ ax_up) * ax_up)
        ax_lf = np.cross(ax_up, ax_fw)
        vy = V @ ax_up
        sole = float(vy.min())
        ext = []
        heights = sole + H * np.linspace(0.005, 0.14, 28)
        for h0 in heights:
            sl = V[np.abs(vy - h0) < 0.008 * H]
            ext.append(np.ptp(sl @ ax_fw) if len(sl) >= 3 else np.nan)
        ext = np.array(ext)
        upper = ext[heights > sole + 0.09 * H]
        shin = np.nanmedian(upper) if np.isfinite(upper).any() else np.nan
        ankle_h = sole + 0.045 * H
        if np.isfinite(shin):
            foot_like = np.flatnonzero(ext > 1.35 * shin)
            if len(foot_like):
                ankle_h = float(np.clip(heights[foot_like.max()], sole + 0.015 * H,
                                        sole + 0.08 * H))
        shin_sl = V[(vy > ankle_h + 0.015 * H) & (vy < ankle_h + 0.06 * H)]
        if len(shin_sl) < 3:
            shin_sl = V[np.argsort(np.abs(vy - ankle_h))[:10]]
        c = shin_sl.mean(0)
        ankle = (c @ ax_lf) * ax_lf + (c @ ax_fw) * ax_fw + ankle_h * ax_up
        foot = V[vy < sole + 0.05 * H]
        toe = foot[np.argmax(foot @ ax_fw)] if len(foot) else foot_leaf
        leg_info[side] = dict(V=V, vy=V @ up, sole=sole, ankle=ankle, toe=toe,
                              standing=standing)
        joints[f"{side}Ankle"] = ankle
        ends[f"{side}Ankle"] = toe

    # crotch: the first surface met going up between the legs (rays cast along up from
    # between the ankles, across the body's depth)
    lat_l = float(np.median(leg_info["Left"]["V"] @ lf))
    lat_r = float(np.median(leg_info["Right"]["V"] @ lf))
    mid_lat = 0.5 * (lat_l + lat_r)
    # rays start above the lower ankle: with a raised leg the other one still stands
    ankle_low = min(float(joints["LeftAnkle"] @ up), float(joints["RightAnkle"] @ up))
    # the crotch lies between the ankles and the shoulders, wherever the proportions put it
    # (a stocky or chibi body's crotch is well under 20 % of its height)
    shoulder_low = min(float(nodes[s] @ up) for s in body.shoulders)
    crotch = _crotch_height(verts, faces, vpart, up, fw, lf, mid_lat, ankle_low, floor, H,
                            ceiling=shoulder_low, fallback=float(nodes[body.pelvis] @ up))
    # thighs that touch (a heavy body, a low-poly one) stop the rays at the contact, low
    # down: then the curve skeleton's leg junction, if higher, is the better guess
    if crotch < floor + 0.38 * H:
        crotch = max(crotch, float(nodes[body.pelvis] @ up) - 0.03 * H)
    hip_h = crotch + _hip_rise(P[np.isin(part, (0, 4, 5))], up, fw, crotch, shoulder_low,
                               floor, H)
    for side in ("Left", "Right"):
        info = leg_info[side]
        V, vy = info["V"], info["vy"]
        # the thigh: body surface (not arms) on this side of the mid plane just below the
        # crotch — independent of where the curve skeleton splits the legs
        sign = 1.0 if side == "Left" else -1.0
        side_mask = np.isin(part, (0, 4, 5)) & (sign * (P @ lf - mid_lat) > 0)
        thigh = P[side_mask & (y < crotch - 0.03 * H) & (y > crotch - 0.09 * H)]
        if len(thigh) < 3:
            thigh = V[np.argsort(np.abs(vy - (crotch - 0.05 * H)))[:10]]
        # lateral from the thigh; front-to-back from the thigh too when the leg stands, from
        # the pelvis when it is raised (the raised thigh would pull the joint forward)
        c = frame(thigh.mean(0))
        if not info["standing"]:
            pelvis_sl = P[np.isin(part, (0, 4, 5)) & (np.abs(y - (crotch + 0.04 * H)) < 0.02 * H)]
            if len(pelvis_sl) >= 5:
                c[1] = float(np.median(pelvis_sl @ fw))
        hip = from_frame(np.array([c[0], c[1], hip_h]))
        joints[f"{side}Hip"] = hip
        # knee: bend of the leg centre line between hip and ankle, else halfway
        line = _between(hip, info["ankle"], _smooth(nodes[body.paths[f"{side}Leg"]]))
        knee = _limb_middle(line, 0.0, line.length, hip, info["ankle"], P[side_mask])
        joints[f"{side}Knee"] = knee

    # ---- torso --------------------------------------------------------------------------
    T = P[part == 0]
    ty = T @ up

    # the trunk's centre line: slices of torso and leg surface (the pelvis belongs to
    # whichever the curve skeleton gave it), never of the arms
    trunk = P[np.isin(part, (0, 4, 5))]
    trunk_y = trunk @ up

    def torso_centre(h0: float) -> np.ndarray:
        sl = trunk[np.abs(trunk_y - h0) < 0.02 * H]
        if len(sl) < 5:
            sl = trunk[np.argsort(np.abs(trunk_y - h0))[:20]]
        c = frame(sl.mean(0))
        return from_frame(np.array([c[0], c[1], h0]))

    hip_mid = 0.5 * (joints["LeftHip"] + joints["RightHip"])
    hips_h = float(hip_mid @ up) + 0.015 * H

    # ---- arms ---------------------------------------------------------------------------
    shoulder_h = []
    for side, lab in (("Left", 2), ("Right", 3)):
        V = P[part == lab]
        path = body.paths[f"{side}Arm"]
        cl = _smooth(nodes[path], passes=4)
        if len(V) < 10:
            V = nodes[path]
        end_dir = _unit(cl[-1] - cl[max(0, int(0.8 * len(cl)) - 1)])
        tip = V[np.argmax((V - cl[-1]) @ end_dir)]
        line = Polyline(np.vstack([cl, tip]))
        s_all = line.project(V)
        # shoulder: where the arm line leaves the torso's outline (the torso's half-width
        # around the height where the arm starts)
        sign = 1.0 if side == "Left" else -1.0
        grid = np.linspace(0, line.length, 200)
        start_h = float(line.at(0.15 * line.length) @ up)
        band = T[np.abs(ty - start_h) < 0.04 * H]
        centre_lat = float(np.median(band @ lf)) if len(band) >= 5 else float(cl[0] @ lf)
        half_w = (float(np.quantile(sign * (band @ lf - centre_lat), _HALF_W_Q))
                  if len(band) >= 5 else 0.08 * H)
        lat_along = np.array([sign * (line.at(s) @ lf - centre_lat) for s in grid])
        k = np.flatnonzero(lat_along >= half_w)
        s_sh = float(grid[k[0]]) if len(k) else 0.2 * line.length
        s_sh = float(np.clip(s_sh, 0.05 * line.length, 0.35 * line.length))
        # arms hanging down: the centre line rises from the chest to the top of the
        # shoulder and then falls along the arm, and the torso outline is only met on the
        # way down; the joint is at the top of that arch, not on the upper arm
        heights = np.array([line.at(x) @ up for x in grid])
        apex = int(np.argmax(np.where(grid <= 0.4 * line.length, heights, -np.inf)))
        if heights[apex] - line.at(s_sh) @ up > 0.04 * H and grid[apex] < s_sh:
            s_sh = float(grid[apex])
        shoulder = line.at(s_sh)
        # wrist: where the hand begins — the narrowest cross-section of the distal arm just
        # before the cross-section widens by a third (the palm); without such a jump, the
        # usual hand length (29 % of shoulder → fingertip)
        s_tip = line.length
        s_prior = s_sh + 0.71 * (s_tip - s_sh)
        prof_s = s_sh + (s_tip - s_sh) * np.linspace(0.5, 0.92, 43)
        width = np.array([_ring_extent(line, V, s_all, s) for s in prof_s])
        s_w = s_prior
        finite = np.isfinite(width)
        if finite.sum() >= 8:
            ps, wd = prof_s[finite], width[finite]
            run_min = np.minimum.accumulate(wd)
            # a widening that lasts (three samples in a row), not one noisy ring; it is
            # trusted more the larger it is (continuous, so that a small change of the
            # input does not flip the wrist between the two estimates)
            wide = np.array([wd[i:i + 3].min() for i in range(len(wd))])
            ratio = np.where(ps > s_sh + 0.6 * (s_tip - s_sh), wide / run_min, 0.0)
            jump = np.flatnonzero(ratio > 1.2)
            if len(jump):
                j = int(jump[0])
                s_j = float(ps[int(np.argmin(wd[: j + 1]))])
                s_j = float(np.clip(s_j, s_sh + 0.62 * (s_tip - s_sh),
                                    s_sh + 0.8 * (s_tip - s_sh)))
                w = float(np.clip((ratio.max() - 1.2) / 0.25, 0.0, 1.0))
                s_w = w * s_j + (1 - w) * s_prior
        wrist = line.at(s_w)
        # the shoulder joint lies on the upper arm's own axis (ring centres of the arm
        # surface between shoulder and elbow); a curve skeleton dips towards its chest
        # junction there, so pull the estimate onto that axis
        rings = [_ring_centre(line, V, s_all, s_sh + f * (s_w - s_sh))
                 for f in np.linspace(0.25, 0.5, 6)]
        rings = np.array([r for r in rings if r is not None])
        if len(rings) >= 3:
            c0 = rings.mean(0)
            axis = np.linalg.svd(rings - c0)[2][0]
            shoulder = c0 + axis * float((shoulder - c0) @ axis)
        # ... and, for an arm hanging more than 30° below level, about one upper-arm radius
        # below the top of the shoulder's surface: a curve skeleton whose arm leaves the
        # chest low would put it on the upper arm otherwise, so raise it (never lower it)
        # to that level (a level arm's centre line already runs through the joint)
        prox = V[(s_all > s_sh) & (s_all < s_sh + 0.3 * (s_w - s_sh))]
        hanging = len(rings) >= 3 and abs(float(axis @ up)) > 0.5  # > 30° below level
        if len(prox) >= 6 and hanging:
            rel = prox - c0
            arm_r = float(np.median(np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)))
            sc = frame(shoulder)
            cap = (part != 1) & (np.abs(P @ lf - sc[0]) < 0.015 * H) & \
                (np.abs(P @ fw - sc[1]) < 0.05 * H) & (y < sc[2] + 0.15 * H)
            if cap.sum() >= 3:
                lift = float(y[cap].max()) - arm_r - sc[2]
                if lift > 0:
                    shoulder = shoulder + min(lift, 0.05 * H) * up
        elbow = _limb_middle(line, s_sh, s_w, shoulder, wrist, V)
        joints[f"{side}Shoulder"] = shoulder
        joints[f"{side}Elbow"] = elbow
        joints[f"{side}Wrist"] = wrist
        ends[f"{side}Wrist"] = tip
        shoulder_h.append(float(shoulder @ up))

    # ---- neck and head --------------------------------------------------------------------
    Hd = P[part == 1]
    head_path = body.paths["head"]
    hcl = _smooth(nodes[head_path])
    head_top = (Hd[np.argmax(Hd @ up)] if len(Hd) else hcl[-1])
    sh_h = float(np.mean(shoulder_h))
    top_h = float(head_top @ up)
    # the neck's narrowest horizontal section between the shoulders and the head top (all
    # the surface within a column around the head: arms next to the neck count, so a
    # shoulder is never mistaken for a neck); the Neck joint sits a little below it (the
    # base of the neck), the Head joint a little above (the skull's base)
    HT = P
    hty = y
    head_lat = float(np.median(Hd[Hd @ up > top_h - 0.05 * H] @ lf)) if len(Hd) else \
        float(head_top @ lf)
    column = np.abs(HT @ lf - head_lat) < 0.12 * H
    hs = np.linspace(sh_h - 0.04 * H, top_h - 0.08 * H, 44)
    widths = []
    for h0 in hs:
        sl = HT[column & (np.abs(hty - h0) < 0.007 * H)]
        widths.append(np.ptp(sl @ lf) if len(sl) >= 4 else np.inf)
    widths = np.array(widths)
    if np.isfinite(widths).any() and len(hs):
        narrow = float(hs[int(np.argmin(widths))])
    else:
        narrow = sh_h + 0.06 * H
    neck_h = float(np.clip(narrow - 0.025 * H, sh_h + 0.005 * H, top_h - 0.12 * H))
    head_h = float(np.clip(narrow + 0.025 * H, neck_h + 0.02 * H, top_h - 0.06 * H))

    # both on the neck's axis: the centroid of the neck's section at the Neck joint (a
    # slice through the head would be pulled forward by the face and jaw)
    sl = HT[column & (np.abs(hty - neck_h) < 0.01 * H)]
    if len(sl) < 4:
        sl = HT[np.argsort(np.abs(hty - neck_h))[:10]]
    # only the piece of that section around the neck's junction: a trunk, a hand or a
    # ponytail hanging beside the neck is a separate piece of the slice
    sl = _blob_near(sl, nodes[body.neck], up, 0.025 * H)
    c = frame(sl)
    # centroid and box centre disagree when a hood, collar or backpack rides on the
    # neck: take the middle
    neck_axis = 0.5 * (c.mean(0) + 0.5 * (c.min(0) + c.max(0)))
    joints["Neck"] = from_frame(np.array([neck_axis[0], neck_axis[1], neck_h]))
    joints["Head"] = from_frame(np.array([neck_axis[0], neck_axis[1], head_h]))
    ends["Head"] = head_top

    chest_h = sh_h - 0.03 * H
    joints["Hips"] = torso_centre(hips_h)
    chest_h = min(chest_h, neck_h - 0.02 * H)
    joints["Chest"] = torso_centre(chest_h)
    joints["Spine"] = torso_centre(hips_h + 0.3 * (chest_h - hips_h))
    # the spine chain sits on the mid-sagittal plane between the thigh joints; the chest
    # level with the shoulder joints front-to-back (slices there also cut backpacks,
    # breasts and collars), the spine between hips and chest
    sh_mid = frame(0.5 * (joints["LeftShoulder"] + joints["RightShoulder"]))
    hips_f = frame(joints["Hips"])
    for name in ("Hips", "Spine", "Chest", "Neck", "Head"):
        c = frame(joints[name])
        if name in ("Hips", "Spine"):
            c[0] = mid_lat
        if name == "Chest":
            c[1] = sh_mid[1]
        if name == "Spine":
            c[1] = 0.7 * hips_f[1] + 0.3 * sh_mid[1]
        joints[name] = from_frame(c)
    return joints, ends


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
                 V: np.ndarray) -> np.ndarray:
    """The knee/elbow between joints p0 and p1 (at arc lengths s0, s1 of the limb's centre
    line ``line``). A straight limb: the centre of the limb's surface where it crosses the
    plane halfway between p0 and p1 (thigh ≈ shin, upper arm ≈ forearm). A clearly bent
    one: the centre-line point farthest from the p0–p1 chord, blended in as the bend angle
    p0 → point → p1 grows from 25° to 45°."""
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
    if chord <= 0:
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
