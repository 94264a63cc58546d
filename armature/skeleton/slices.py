"""Joints of a standing character read straight from its surface, in its frame.

The second method beside the curve skeleton (armature.skeleton.placement): it needs no
connected, clean envelope, so it holds where the curve skeleton breaks — characters made
of hundreds of rigid pieces, robes and dresses, 100-vertex low-poly bodies, chibis. It
reads the body in the frame found by armature.skeleton.frame (``h`` height above the
soles, ``x`` to the character's left of its centre line, ``z`` forward):

- the **front silhouette** (every piece projected onto the frontal plane, so pieces that
  overlap or float apart are one body; armature.skeleton.silhouette draws it from the
  triangles): the crotch is where the gap between the legs
  closes; the armpits are where the torso's silhouette widens suddenly as the arms join;
  the neck is the narrowest row between the shoulders and the head top;
- each **arm** from the surface outside the torso: its axis (principal direction), the
  hand tip (the farthest point from the armpit), the wrist at the thinnest section of
  the outer arm and the elbow between shoulder and wrist;
- each **leg** from the surface below the crotch: the ankle at the top of the foot slab
  (where the section's depth falls halfway from the foot's to the leg's: a shoe's or a
  boot's top), the knee halfway up, the hip joint above the top of the thigh;
- every joint's depth from the middle of the surface around it.

:func:`read_joints` reads them group by group (:func:`_torso`, :func:`_arm`,
:func:`_neck_and_head`, :func:`_hip_height`, :func:`_leg`, :func:`_spine`), each rule in
its function's docstring.

Ratios below are anatomical proportions (Drillis & Contini segment lengths: upper arm
0.186, forearm 0.146 of the height) or ranges measured on the 30 real characters of the
development set; each constant says which.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armature.errors import NotHumanError
from armature.skeleton.silhouette import FrontView, front_view, run_at
from armature.skeleton.silhouette import weighted_quantile as _quantile

#: Rows of the front silhouette per character height (0.6 % of the height per pixel).
ROWS = 160
#: When no arms leave the torso at ROWS and the curve skeleton gives no reading either, the
#: silhouette is drawn again at this resolution (armature.skeleton.api): arms hanging
#: beside the torso under about two pixels apart merge into it in the closing of one-pixel
#: gaps (Sketchbook's boxman was refused at 140-150 rows). Only then: where the curve
#: skeleton reads the body, a finer silhouette of arms glued to the hips is no second
#: opinion (a mannequin's hanging arms: 2.4 -> 3.9 % blended).
FINE_ROWS = 3 * ROWS // 2
#: Elbow as a fraction of the shoulder→wrist distance (upper arm 0.186 / (0.186 + 0.146)
#: of the height, Drillis & Contini).
ELBOW_FRACTION = 0.54
#: The wrist is looked for at the thinnest section between these fractions of the
#: shoulder→hand-tip distance (the hand is 0.108 of the height, 25 % of the arm; cartoon
#: fists up to 40 %).
WRIST_SEARCH = (0.62, 0.76)
#: A cartoon fist or hand: in an arm held within BIG_HAND_LEVEL_DEG of level (clear of the
#: body in the front view), the section grows to BIG_HAND times the forearm's narrowest
#: within BIG_HAND_REACH of the arm after it, before the usual wrist window. The wrist is
#: then at that narrowest section (development set: a Rigify chibi whose hand is longer
#: than her arm, wrist at 0.47 of shoulder → fingertip, fist 1.9-2.4x the forearm: 4.43 ->
#: 2.64 %; other level arms stay under 1.4x, sleeves and cuffs included; hanging arms
#: meet the torso and dress in the front view, so they are left out).
BIG_HAND = 1.8
BIG_HAND_LEVEL_DEG = 25.0
BIG_HAND_REACH = 0.2
BIG_HAND_FROM = 0.3
#: Knee as a fraction of the ankle→hip height (thigh 0.245, shank 0.246 of the height).
KNEE_FRACTION = 0.5
#: Hip joints above the crotch, as a fraction of the crotch height (development set:
#: 4-12 %; the femoral head sits above the crotch).
HIP_ABOVE_CROTCH = 0.08
#: Spine and Chest along Hips→Neck (development-set rigs: Spine 0.15-0.35, Chest 0.55-0.8).
SPINE_FRACTION, CHEST_FRACTION = 0.25, 0.68
#: Ankle height over the height of the foot slab's top (:func:`_foot_top`): measured
#: 0.8-1.9 on the development rigs (median 1.07), 0.3 on the five whose ankle joint sits
#: at the sole (Quaternius); the top of the slab, as the anatomical ankle.
ANKLE_IN_FOOT = 1.0
#: The foot's top is looked for in rows FOOT_BIN of the height high, below FOOT_SEARCH
#: of the crotch height; the foot's own depth is the deepest of the lowest FOOT_BINS rows.
FOOT_BIN, FOOT_SEARCH, FOOT_BINS = 0.01, 0.6, 3
#: An arm that is a separate piece beside the torso is put on its axis when its front
#: view is at least twice as long as it is wide.
DETACHED_ELONGATION = 0.5
#: Legs that are separate pieces: an empty band at least 1 % of the height high across
#: the legs within 6 % of the height below the torso's bottom (the box characters' gap is
#: 1.8 %).
LEGS_GAP, LEGS_GAP_SEARCH = 0.01, 0.06
#: Hip-joint height over shoulder height on the development characters: 0.38-0.72, and
#: 0.55-0.72 on all but four (three chibis, one boxman); the clamp holds for heads under
#: HIP_CLAMP_HEAD of the height (adult proportions: neck-to-top 0.18-0.38).
HIP_OF_SHOULDER = (0.55, 0.72)
HIP_MEDIAN = 0.65  # the median of the adult-proportioned ones
HIP_CLAMP_HEAD = 0.4
#: Above the range's bottom the reading's weight against the median rises from 0 to 1 over
#: this much of the shoulder height (it jumped from one to the other: touching thighs
#: close the gap between the legs a pixel higher or lower with the silhouette's
#: resolution, and a spacesuit's hips moved 6 % of the height between 160 and 170 rows).
#: Development set, surface reading alone, mean over 140-180 rows: 2.90 -> 2.83 % (every
#: resolution gains 0.02-0.15); at the 160 rows used, the whole command reads alike.
HIP_RAMP = 0.1
#: No hand hangs lower than this fraction of the height below the hand tips (the point of
#: the hand farthest out, :func:`_arm_region`; a hand is 0.108 of the height, Drillis &
#: Contini): below it a leg's points are the whole side of the body, above it only those
#: within 1.2 torso half-widths of the centre line (hanging hands beside the thighs).
#: Development set, surface reading alone: 3.02 -> 2.86 % mean limb error (a spread
#: stance's feet had been cut off by the column, its ankles put at the sole: 3.17 -> 1.79;
#: chunky T-posed legs wider than the column read whole); 0.15 reads alike.
BELOW_HANDS = 0.1
#: With no gap between the legs (a robe, a long dress), the crotch is taken at this
#: fraction of the armpit height (development set: 0.55-0.72 on characters with legs).
ROBE_CROTCH = 0.62
#: A gap between the legs is a hem when the body just above it is wider than this times
#: the legs' outer half-width just below (a pelvis is as wide as the legs under it).
ROBE_FLARE = 1.3


#: Depth (front to back, 1st-99th percentile) of a standing body over its height:
#: 0.11-0.57 on the development characters (chibis deepest); an animal on all fours is
#: longer than it is tall.
MAX_DEPTH = 0.65
#: Readings outside these ranges (fractions of the height) are no standing human.
#: Measured on the development characters: shoulders at 0.37-0.84, armpits 0.29-0.83,
#: shoulder-to-hand-tip 0.29-0.6.
PLAUSIBLE = {"shoulder": (0.3, 0.92), "armpit": (0.2, 0.9), "arm": (0.15, 0.75)}
#: The shortest shoulder-to-hand-tip length of the development characters (0.29-0.6 of
#: the height); an arm that reads shorter is partly hidden by clothes. A shoulder is at
#: least SHOULDER_MIN_X of the torso's half-width from the centre line.
ARM_MIN, SHOULDER_MIN_X = 0.29, 0.5
#: The arm's region is the pixels no farther from its tip, along the region, than the
#: armpit is plus this fraction of the height (about half an arm's thickness: the root's
#: section and the shoulder's top are kept, a head or hair touching the arm's root in the
#: front view is not). Development set, surface reading alone: 3.13 -> 3.02 % mean limb
#: error (a chibi robot whose head hangs over its T-posed arms: 3.29 -> 2.32, the arm's
#: axis had been read near-vertical through the head; 0.05-0.1 read alike, 0.035 cuts
#: into the arm's root and costs 0.35).
ARM_ROOT_MARGIN = 0.06
#: The shoulder is moved onto the arm's axis when the arm's front view is at least three
#: times as long as it is wide, by at most half an arm's width (the arm is 0.08-0.1 of
#: the height thick): measured shifts 0.001-0.04 on the development characters whose
#: axis is the arm's, 0.15-0.19 on the chibis' stubby arms.
ARM_AXIS_ELONGATION, ARM_AXIS_MAX_SHIFT = 1 / 3, 0.05


@dataclass
class SliceReading:
    """Joints (canonical name → (3,) mesh coordinates), end sites (HeadTop, LeftHandTip,
    RightHandTip, LeftToeTip, RightToeTip) and what was read (heights in fractions of the
    height; ``gap_between_legs``: a gap was seen, ``hem``: it was taken for a hem;
    ``silhouette_rows``: the silhouette's resolution, FINE_ROWS when ROWS found no arms)."""

    joints: dict[str, np.ndarray]
    end_sites: dict[str, np.ndarray]
    features: dict[str, float]


def _arm_region(img, px, x0, sgn, torso_hw, crotch_r, armpit_r):
    """Pixels (rows, cols) of one arm in the front silhouette — the region outside the
    torso's columns on that side, above the crotch, connected to the armpit — and its
    tip: the pixel farthest from the armpit along the region (geodesic, so a chibi's
    wide head beside the arm's root does not pass for the hand), cut where the way back
    from the tip passes the armpit (:data:`ARM_ROOT_MARGIN`)."""
    from scipy import ndimage
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    cols = np.arange(img.shape[1])
    xcol = x0 + (cols + 0.5) * px
    mask = img & (sgn * xcol > 1.05 * torso_hw)[None, :]
    mask[: crotch_r + 1] = False
    lab, n = ndimage.label(mask, structure=np.ones((3, 3)))
    if n == 0:
        return None
    # the component nearest the armpit, beside the torso
    seed_c = int(np.clip(round((sgn * 1.1 * torso_hw - x0) / px), 0, img.shape[1] - 1))
    rr, cc = np.nonzero(lab)
    k = int(np.argmin((rr - armpit_r) ** 2 + (cc - seed_c) ** 2))
    comp = lab == lab[rr[k], cc[k]]
    rr, cc = np.nonzero(comp)
    idx = -np.ones(img.shape, dtype=np.int64)
    idx[rr, cc] = np.arange(len(rr))
    src, dst, w = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r2, c2 = rr + dr, cc + dc
        ok = (r2 < img.shape[0]) & (c2 >= 0) & (c2 < img.shape[1])
        j = np.full(len(rr), -1)
        j[ok] = idx[r2[ok], c2[ok]]
        m = j >= 0
        src.append(np.nonzero(m)[0])
        dst.append(j[m])
        w.append(np.full(m.sum(), np.hypot(dr, dc)))
    g = coo_matrix((np.concatenate(w), (np.concatenate(src), np.concatenate(dst))),
                   shape=(len(rr), len(rr)))
    start = int(np.argmin((rr - armpit_r) ** 2 + (cc - seed_c) ** 2))
    dist = dijkstra(g, directed=False, indices=start)
    reach = np.isfinite(dist)
    # the tip: the most lateral pixel reached (a T- or A-posed hand), the farthest along
    # the region among those (a head wider than the torso rises beside the arm's root,
    # it does not reach out as far)
    lateral = np.where(reach, sgn * (cc - (0 - x0) / px), -np.inf)
    cand = np.nonzero(lateral >= lateral.max() - 1.5)[0]
    t = int(cand[np.argmax(dist[cand])])
    # the arm ends where the way back from its tip passes the armpit: a head or hair wider
    # than the torso touches the arm's root in the front view and would pass for its top
    from_tip = dijkstra(g, directed=False, indices=t)
    keep = from_tip <= from_tip[start] + ARM_ROOT_MARGIN * (img.shape[0] - 1)
    return rr[keep], cc[keep], (rr[t], cc[t])


def _foot_top(lh: np.ndarray, lz: np.ndarray, crotch_h: float, height: float,
              lw: np.ndarray | None = None) -> float:
    """Height of the top of the foot slab of one leg's points (heights ``lh``, depths
    ``lz``): where the section's depth, going up, falls halfway from the foot's (the
    deepest of the lowest FOOT_BINS rows) to the thinnest of the leg below FOOT_SEARCH
    of the crotch — a shoe's or a boot's top alike (a fixed fraction of the shin's depth
    misses boots that stay deep up the calf). ``lw``: the points' area weights, if any."""
    w = FOOT_BIN * height
    nb = max(3, int(FOOT_SEARCH * crotch_h / w))
    depth = np.full(nb, np.nan)
    for i in range(nb):
        m = (lh >= i * w) & (lh < (i + 1) * w)
        if m.sum() > 4:
            lo, hi = _quantile(lz[m], (0.03, 0.97), None if lw is None else lw[m])
            depth[i] = hi - lo
    if not np.isfinite(depth[:FOOT_BINS]).any():  # no surface at the sole on this side
        return w
    foot = np.nanmax(depth[:FOOT_BINS])
    k0 = int(np.nanargmax(depth[:FOOT_BINS]))
    thin = np.nanmin(depth[k0:])
    if foot - thin < 0.2 * foot:  # no foot sticks out of the leg (a stump, a box)
        return w
    thr = 0.5 * (foot + thin)
    for i in range(k0 + 1, nb):
        if np.isfinite(depth[i]) and depth[i] <= thr:
            j = i - 1  # the crossing between the centres of rows j and i
            while j > k0 and not np.isfinite(depth[j]):
                j -= 1
            f = (depth[j] - thr) / max(depth[j] - depth[i], 1e-12)
            return float((j + 0.5 + f * (i - j)) * w)
    return w


def _inner_half_width(rows: np.ndarray, col: int, px: float) -> float:
    """How far from column ``col`` the runs nearest to it on either side reach, over the
    image rows ``rows`` (the median of the rows: an arm hanging down to the lowest of
    them is not a leg): the legs' outer half-width, not an arm or hand hanging beside."""
    reach = []
    for row in rows:
        out = 0
        for step in (1, -1):
            c = col
            while 0 <= c < len(row) and not row[c]:
                c += step
            while 0 <= c + step < len(row) and row[c + step]:
                c += step
            if 0 <= c < len(row) and row[c]:
                out = max(out, abs(c - col))
        reach.append(out)
    return (float(np.median(reach)) + 0.5) * px if reach else 0.5 * px


def _legs_top(xs, hs, legs_hw, crotch_h, height) -> float | None:
    """The legs' top when they are pieces separate from the torso (box and toy
    characters): the lower edge of an empty band, LEGS_GAP of the height at least, across
    the legs' columns (``|xs| < legs_hw``) within LEGS_GAP_SEARCH below the crotch (the
    torso's bottom); None when the legs join the torso."""
    m = (np.abs(xs) < legs_hw) & (hs > crotch_h - LEGS_GAP_SEARCH * height) & \
        (hs < crotch_h + 0.01 * height)
    h = np.sort(hs[m])
    if len(h) < 2:
        return None
    gaps = np.diff(h)
    k = int(np.argmax(gaps))
    return float(h[k]) if gaps[k] >= LEGS_GAP * height else None


def _band_widths(t: np.ndarray, perp: np.ndarray, lo, hi) -> np.ndarray:
    """The arm's half-width in each band ``lo <= t < hi``: the 90th percentile of ``perp``
    there (NaN with 4 points or fewer)."""
    out = np.full(len(lo), np.nan)
    for i, (a, b) in enumerate(zip(lo, hi, strict=True)):
        m = (t >= a) & (t < b)
        if m.sum() > 4:
            out[i] = np.percentile(perp[m], 90)
    return out


def _big_hand_wrist(t: np.ndarray, perp: np.ndarray, tw: float, step: float = 0.04) -> float:
    """The wrist (fraction ``t`` of shoulder → hand tip) before a big hand (:data:`BIG_HAND`):
    the narrowest section between BIG_HAND_FROM and the usual window, when the section
    within BIG_HAND_REACH after it grows to BIG_HAND times it; else ``tw``. ``perp``: the
    arm points' distances from the arm's axis in the front view (90th percentile a bin)."""
    starts = np.arange(BIG_HAND_FROM, WRIST_SEARCH[0] + BIG_HAND_REACH, step)
    prof = _band_widths(t, perp, starts, starts + step)
    early = np.flatnonzero(np.isfinite(prof) & (starts + step <= WRIST_SEARCH[0]))
    if not len(early):
        return tw
    k = int(early[np.argmin(prof[early])])
    after = prof[k + 1:k + 1 + int(round(BIG_HAND_REACH / step))]
    if np.isfinite(after).any() and np.nanmax(after) >= BIG_HAND * prof[k]:
        return float(starts[k] + 0.5 * step)
    return tw


def _section_centre(lx, lh, lz, at_h, band, lw=None):
    """(median x, middle of the depth range) of a limb's points within ``band`` of the
    height ``at_h`` (three bands if that holds too few), weighted by ``lw`` if given."""
    m = np.abs(lh - at_h) < band
    if m.sum() < 3:
        m = np.abs(lh - at_h) < 3 * band
    if m.sum() < 1:
        m = np.ones(len(lh), dtype=bool)
    mw = None if lw is None else lw[m]
    lo, hi = _quantile(lz[m], (0.03, 0.97), mw)
    return _quantile(lx[m], 0.5, mw), 0.5 * float(lo + hi)


class ArmsNotFound(NotHumanError):
    """No arm leaves the torso in the front silhouette at its resolution (arms hanging
    beside it under two pixels apart merge into it): worth reading at FINE_ROWS."""


def read_joints(points: np.ndarray, up: np.ndarray, forward: np.ndarray,
                mesh: tuple[np.ndarray, np.ndarray] | None = None,
                rows: int = ROWS) -> SliceReading:
    """The 17 joints of the standing character sampled by ``points`` (N, 3), mesh units,
    whose up and forward are the unit vectors ``up`` / ``forward``; ``mesh`` (vertices
    (V, 3), faces (F, 3)), when known, makes the front silhouette exact
    (armature.skeleton.silhouette) and the limbs' sections free of sampling noise;
    ``rows``: the silhouette's rows per height. NotHumanError when the silhouette has no
    torso with two arms (:class:`ArmsNotFound` when no arm was found beside the torso)."""
    v = front_view(points, up, forward, mesh, rows)
    depth = float(np.ptp(np.percentile(v.zs, [1, 99])))
    if depth > MAX_DEPTH * v.height:
        raise NotHumanError(f"not a recognizable human: it is {depth / v.height:.2f} of its "
                            "height deep, more than a standing body (an animal on all "
                            "fours, an object)")
    t = _torso(v)
    J: dict[str, np.ndarray] = {}
    ends: dict[str, np.ndarray] = {}
    feats = {"crotch": t.crotch_h / v.height, "armpit": t.armpit_h / v.height,
             "torso_halfwidth": t.torso_hw / v.height, "gap_between_legs": float(t.gap_seen),
             "hem": float(t.hem), "legs_apart": float(t.legs_top is not None),
             "silhouette_rows": float(v.rows)}
    shoulder_h, hand_tip_h = [], []
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        arm, tip, length, arm_sh_h = _arm(v, t, side, sgn)
        J.update(arm)
        ends[side + "HandTip"] = v.point(*tip)
        shoulder_h.append(arm_sh_h)
        hand_tip_h.append(tip[1])
        feats[f"{side.lower()}_arm"] = length / v.height
    sh_h = float(np.mean(shoulder_h))
    neck_h, head_h = _neck_and_head(v, t, sh_h)
    for name, hh in (("Neck", neck_h), ("Head", head_h)):
        J[name] = v.point(0.0, hh, v.depth_mid(0.0, hh, _DEPTH_RADIUS * v.height))
    head_frac = 1.0 - neck_h / v.height
    hip_h, crotch_h = _hip_height(t, sh_h, head_frac)
    feats["crotch"] = crotch_h / v.height
    feats["head"] = head_frac
    # the legs: each side below the crotch, within 1.2 torso half-widths of the centre line
    # where a hanging hand could be beside the thigh, the whole side below the hands (a
    # spread stance's feet)
    free_h = min(hand_tip_h) - BELOW_HANDS * v.height
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        leg, toe = _leg(v, t, side, sgn, crotch_h, hip_h, free_h)
        J.update(leg)
        ends[side + "ToeTip"] = toe
    J.update(_spine(v, J))
    ends["HeadTop"] = v.point(0.0, v.height, v.depth_mid(0.0, v.height,
                                                         _DEPTH_RADIUS * v.height))
    feats.update({"neck": neck_h / v.height, "shoulder": sh_h / v.height})
    for name, (lo, hi) in PLAUSIBLE.items():
        val = feats["left_arm"] if name == "arm" else feats[name]
        if not lo <= val <= hi:
            raise NotHumanError(f"not a recognizable human: its {name} reads at {val:.2f} "
                                f"of its height (humans: {lo}-{hi})")
    return SliceReading(joints=J, end_sites=ends, features=feats)


#: A joint's depth is the middle of the surface within this fraction of the height of it
#: in the front view.
_DEPTH_RADIUS = 0.04


def _n_px(v: FrontView, k: int) -> int:
    """``k`` pixels of the ROWS-row silhouette, at ``v``'s resolution."""
    return max(1, int(round(k * v.rows / ROWS)))


@dataclass
class _Torso:
    """What the silhouette's central run says (rows of ``FrontView.img``): the crotch
    (``gap_seen``: a gap between the legs closes there; ``hem``: the gap was a robe's hem;
    ``legs_top``: the height the legs turn about when they are separate pieces), the
    armpits, the silhouette's top row and the torso's half-width below the armpits."""

    crotch_r: int
    armpit_r: int
    top_r: int
    torso_hw: float
    gap_seen: bool
    hem: bool
    legs_top: float | None
    px: float

    @property
    def crotch_h(self) -> float:
        return self.crotch_r * self.px

    @property
    def armpit_h(self) -> float:
        return self.armpit_r * self.px


def _torso(v: FrontView) -> _Torso:
    """The crotch: the first row from the bottom whose centre is occupied, after the legs
    (a hem when the body just above is ROBE_FLARE times wider than the legs below; with
    no gap, ROBE_CROTCH of the armpit height). The armpits: where the central run widens
    suddenly as T-posed arms join it, or where arms hanging apart from it (A-pose) merge
    into it. ArmsNotFound when neither happens."""
    img, px, half, col_c = v.img, v.px, v.half, v.col_c
    occupied_c = half > 0
    bottom = int(np.argmax(img.any(1)))
    crotch_r = None
    if not occupied_c[bottom: bottom + _n_px(v, 3)].any():
        crotch_r = bottom + int(np.argmax(occupied_c[bottom:]))
    start = crotch_r if crotch_r is not None else int(0.3 * v.rows)
    top_r = int(np.nonzero(img.any(1))[0].max())
    torso_w = np.median(half[start: start + max(3, int(0.08 * v.rows))])
    armpit_r = None
    apart = 0
    for r in range(start + 1, top_r):
        run = run_at(img[r], col_c)
        if run is None:
            continue
        sides = img[r, :run[0]].any() and img[r, run[1] + 1:].any()
        if half[r] > 2.2 * max(torso_w, px) or (apart >= _n_px(v, 3) and not sides):
            armpit_r = r
            break
        apart = apart + 1 if sides else 0
    if armpit_r is None:
        raise ArmsNotFound("not a recognizable human: no arms leave its torso in the "
                           "front view")
    below = half[max(start, armpit_r - int(0.1 * v.rows)): armpit_r - 1]
    torso_hw = float(np.median(below)) if len(below) else float(torso_w)
    gap_seen, hem, legs_top = crotch_r is not None, False, None
    if crotch_r is not None:
        # a hem, not a crotch: the body above the gap is far wider than the two legs
        # below it (a robe or dress flaring over legs that show under it)
        legs = img[max(bottom, crotch_r - _n_px(v, 5)): crotch_r - _n_px(v, 1)]
        cols = np.nonzero(legs.any(0))[0]
        legs_hw = 0.5 * (cols.max() - cols.min() + 1) * px if len(cols) else 0.0
        above = np.median(half[crotch_r + _n_px(v, 2): crotch_r + _n_px(v, 7)])
        if above > ROBE_FLARE * legs_hw:
            crotch_r, hem = None, True
        else:
            legs_top = _legs_top(v.xs, v.hs, _inner_half_width(legs, col_c, px),
                                 crotch_r * px, v.height)
    if crotch_r is None:
        crotch_r = int(ROBE_CROTCH * armpit_r)
    return _Torso(crotch_r=crotch_r, armpit_r=armpit_r, top_r=top_r, torso_hw=torso_hw,
                  gap_seen=gap_seen, hem=hem, legs_top=legs_top, px=px)


def _arm(v: FrontView, t: _Torso, side: str, sgn: float):
    """(Shoulder, Elbow, Wrist joints of ``side``, hand tip (x, h, z) in the frame,
    shoulder-to-tip length, shoulder height) from the surface outside the torso (:func:`_arm_region`):
    the shoulder inside the torso's edge at the arm's top-to-armpit middle, moved onto
    the arm's axis (detached arms: their own top; hidden ones: ARM_MIN from the tip); the
    wrist at the thinnest section in WRIST_SEARCH (or before a big fist); the elbow at
    ELBOW_FRACTION of shoulder to wrist."""
    img, px, x0, height = v.img, v.px, v.x0, v.height
    gx, gh, gz, gw = v.gx, v.gh, v.gz, v.gw
    torso_hw, armpit_h = t.torso_hw, t.armpit_h
    region = _arm_region(img, px, x0, sgn, torso_hw, t.crotch_r, t.armpit_r)
    if region is None:
        raise ArmsNotFound(f"not a recognizable human: no {side.lower()} arm found")
    rr, cc, tip_rc = region
    pc = np.clip(((gx - x0) / px).astype(int), 0, img.shape[1] - 1)
    pr = np.clip((gh / px).astype(int), 0, v.rows)
    mask = np.zeros(img.shape, dtype=bool)
    mask[rr, cc] = True
    sel = mask[pr, pc] & (sgn * gx > 1.05 * torso_hw)
    if sel.sum() < 20:
        raise ArmsNotFound(f"not a recognizable human: no {side.lower()} arm found")
    A = np.c_[gx[sel], gh[sel], gz[sel]]
    Aw = None if gw is None else gw[sel]
    pit = np.array([sgn * torso_hw, armpit_h, np.median(v.zs)])
    d = np.linalg.norm(A[:, :2] - pit[:2], axis=1)
    tip_xy = np.array([x0 + (tip_rc[1] + 0.5) * px, (tip_rc[0] + 0.5) * px])
    tip = A[int(np.argmin(np.linalg.norm(A[:, :2] - tip_xy, axis=1)))]
    # the arm's axis: from a shoulder inside the torso edge at the arm's top-to-armpit
    # middle, towards the hand tip
    close = d < 0.35 * d.max()
    top = (_quantile(A[close, 1], 0.95, None if Aw is None else Aw[close])
           if close.any() else armpit_h)
    sh = np.array([sgn * 0.85 * torso_hw, 0.5 * (armpit_h + max(top, armpit_h)), 0.0])
    # the arm's axis (principal direction of its front-view points, towards the tip;
    # area-weighted)
    c2 = np.average(A[:, :2], axis=0, weights=Aw)
    dev = A[:, :2] - c2 if Aw is None else (A[:, :2] - c2) * np.sqrt(Aw / Aw.mean())[:, None]
    _, sv, vt = np.linalg.svd(dev, full_matrices=False)
    u = vt[0]
    u = u if np.dot(u, tip[:2] - c2) > 0 else -u
    # an arm that never joins the torso's silhouette (a separate piece hanging beside
    # it: box and toy characters) turns about its own top, on its axis
    joined = False
    for r in np.unique(rr):
        run = run_at(img[r], v.col_c)
        if run is not None:
            edge = x0 + ((run[1] + 1) if sgn > 0 else run[0]) * px
            joined = joined or sgn * edge > 1.05 * torso_hw + px
    detached = not joined and sv[1] < DETACHED_ELONGATION * sv[0]
    if detached:
        sh[:2] = c2 + float(np.min((A[:, :2] - c2) @ u)) * u
    elif np.linalg.norm(tip[:2] - sh[:2]) < ARM_MIN * height:
        # too short for an arm: its top is hidden (a dress, a cape, wide sleeves
        # cover it down to where it leaves them) — the shoulder is on the visible
        # arm's axis, the shortest arm length measured from the hand tip
        sh[:2] = tip[:2] - ARM_MIN * height * u
        sh[0] = sgn * max(sgn * sh[0], SHOULDER_MIN_X * torso_hw)
    elif sv[1] < ARM_AXIS_ELONGATION * sv[0]:
        # the shoulder on the arm's axis (a T-pose's axis at the shoulder's height,
        # an A-pose's through it), unless that moves it further than half an arm's
        # width: the axis is then not the arm's (a stubby arm, a fist as big as it)
        on_axis = c2 + np.dot(sh[:2] - c2, u) * u
        if np.linalg.norm(on_axis - sh[:2]) < ARM_AXIS_MAX_SHIFT * height:
            sh[:2] = on_axis
    axis = tip[:2] - sh[:2]
    L = float(np.linalg.norm(axis))
    u2 = axis / max(L, 1e-12)
    # the arm's sections are measured on its pixels in the front view (their
    # centres), not on the surface samples: the same for any sampling or tessellation
    Q = np.c_[x0 + (cc + 0.5) * px, (rr + 0.5) * px]
    Q = Q[sgn * Q[:, 0] > 1.05 * torso_hw]
    tq = (Q - sh[:2]) @ u2 / max(L, 1e-12)
    perp = np.abs((Q - sh[:2]) @ np.array([-u2[1], u2[0]]))
    # the wrist: thinnest section of the outer arm (the forearm narrows to the
    # wrist, a hand or fist is wider)
    bins = np.linspace(*WRIST_SEARCH, 12)
    thick = np.nan_to_num(_band_widths(tq, perp, bins[:-1], bins[1:]), nan=np.inf)
    k = int(np.argmin(thick)) if np.isfinite(np.min(thick)) else 7
    tw = 0.5 * (bins[k] + bins[k + 1])
    if abs(u2[1]) < np.sin(np.radians(BIG_HAND_LEVEL_DEG)):
        tw = _big_hand_wrist(tq, perp, tw)
    wr2 = sh[:2] + tw * L * u2
    el2 = sh[:2] + ELBOW_FRACTION * tw * L * u2
    rad = _DEPTH_RADIUS * height
    joints = {side + name: v.point(q[0], q[1], v.depth_mid(q[0], q[1], rad))
              for name, q in (("Shoulder", sh[:2]), ("Elbow", el2), ("Wrist", wr2))}
    return joints, (tip[0], tip[1], tip[2]), L, sh[1]


def _neck_and_head(v: FrontView, t: _Torso, sh_h: float) -> tuple[float, float]:
    """(neck, head) heights: the narrowest row between the shoulders and the head top;
    the neck halfway from the shoulders to it, the head a quarter of that above it."""
    px, half = v.px, v.half
    lo_r = int(sh_h / px) + 1
    hi_r = lo_r + max(2, int(0.6 * (t.top_r - lo_r)))
    narrow_r = lo_r + int(np.argmin(np.where(half[lo_r:hi_r] > 0, half[lo_r:hi_r], np.inf)))
    narrow_h = narrow_r * px
    return 0.5 * (sh_h + narrow_h), narrow_h + 0.25 * (narrow_h - sh_h)


def _hip_height(t: _Torso, sh_h: float, head_frac: float) -> tuple[float, float]:
    """(hip-joint height, crotch height the legs are read up to): HIP_ABOVE_CROTCH above
    the crotch; separate legs turn about their tops. A gap that closes low (thighs that
    touch, a hem or a robe's slit) puts the crotch below the pelvis: an adult-proportioned
    body (head under HIP_CLAMP_HEAD of the height) has its hips at HIP_OF_SHOULDER of the
    shoulder height; a chibi's short legs are read as they are."""
    crotch_h = t.crotch_h
    hip_h = crotch_h * (1 + HIP_ABOVE_CROTCH)
    lo, hi = HIP_OF_SHOULDER
    if t.legs_top is not None:
        return t.legs_top, crotch_h
    if head_frac < HIP_CLAMP_HEAD:
        if hip_h < (lo + HIP_RAMP) * sh_h:
            # below the range the reading is no reading (the gap closed low): the median;
            # a gap that closed that low (feet apart under legs that touch, a robe's
            # slit) is no crotch either: the legs are read up to a robe's crotch. Near the
            # range's bottom the two are blended (HIP_RAMP), so that the joints do not
            # jump as the reading crosses it
            w = float(np.clip((hip_h / sh_h - lo) / HIP_RAMP, 0.0, 1.0))
            hip_h = w * hip_h + (1 - w) * HIP_MEDIAN * sh_h
            crotch_h = w * crotch_h + (1 - w) * max(crotch_h, ROBE_CROTCH * t.armpit_h)
        else:
            hip_h = min(hip_h, hi * sh_h)
    return hip_h, crotch_h


def _leg(v: FrontView, t: _Torso, side: str, sgn: float, crotch_h: float, hip_h: float,
         free_h: float):
    """(Hip, Knee, Ankle joints of ``side``, toe tip) from its side of the body below the
    crotch (within 1.2 torso half-widths of the centre line above ``free_h``): the ankle
    at the foot slab's top (:func:`_foot_top`), the knee at KNEE_FRACTION of ankle to hip,
    each on its section's centre; the hip on the thigh's, at ``hip_h``."""
    gx, gh, gz, gw, height = v.gx, v.gh, v.gz, v.gw, v.height
    leg = (sgn * gx > 0) & (gh < crotch_h) & ((sgn * gx < 1.2 * t.torso_hw) | (gh < free_h))
    if leg.sum() < 20:
        raise NotHumanError(f"not a recognizable human: no {side.lower()} leg found")
    lx, lh, lz = gx[leg], gh[leg], gz[leg]
    lw = None if gw is None else gw[leg]
    foot_top = _foot_top(lh, lz, crotch_h, height, lw)
    ankle_h = ANKLE_IN_FOOT * foot_top
    knee_h = ankle_h + KNEE_FRACTION * (hip_h - ankle_h)
    band = 0.03 * height
    ax, _ = _section_centre(lx, lh, lz, ankle_h, band, lw)
    # the ankle's depth above the heel, on the shin's line (not the foot's middle)
    _, az = _section_centre(lx, lh, lz, foot_top + band, band, lw)
    kx, kz = _section_centre(lx, lh, lz, knee_h, band, lw)
    tx, tz = _section_centre(lx, lh, lz, crotch_h - 0.04 * height, band, lw)
    joints = {side + "Ankle": v.point(ax, ankle_h, az), side + "Knee": v.point(kx, knee_h, kz),
              side + "Hip": v.point(tx, hip_h, tz)}
    foot = (lh < foot_top) & np.isfinite(lz)
    if foot.any():
        toe = int(np.argmax(lz[foot]))
        return joints, v.point(lx[foot][toe], lh[foot][toe], lz[foot][toe])
    return joints, v.point(ax, 0.0, az)


def _spine(v: FrontView, J: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Hips between the hip joints; Spine and Chest at SPINE_FRACTION / CHEST_FRACTION of
    Hips to Neck, at the body's depth middle there."""
    hip_mid = 0.5 * (J["LeftHip"] + J["RightHip"])
    out = {"Hips": hip_mid}
    for name, f in (("Spine", SPINE_FRACTION), ("Chest", CHEST_FRACTION)):
        q = hip_mid + f * (J["Neck"] - hip_mid)
        hh = float((q @ v.up) - v.base)
        out[name] = v.point(0.0, hh, v.depth_mid(0.0, hh, _DEPTH_RADIUS * v.height))
    return out
