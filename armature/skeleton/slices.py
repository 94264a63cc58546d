"""Joints of a standing character read straight from its surface, in its frame.

The second method beside the curve skeleton (armature.skeleton.placement): it needs no
connected, clean envelope, so it holds where the curve skeleton breaks — characters made
of hundreds of rigid pieces, robes and dresses, 100-vertex low-poly bodies, chibis. It
reads the body in the frame found by armature.skeleton.frame (``h`` height above the
soles, ``x`` to the character's left of its centre line, ``z`` forward):

- the **front silhouette** (every piece projected onto the frontal plane, so pieces that
  overlap or float apart are one body): the crotch is where the gap between the legs
  closes; the armpits are where the torso's silhouette widens suddenly as the arms join;
  the neck is the narrowest row between the shoulders and the head top;
- each **arm** from the surface outside the torso: its axis (principal direction), the
  hand tip (the farthest point from the armpit), the wrist at the thinnest section of
  the outer arm and the elbow between shoulder and wrist;
- each **leg** from the surface below the crotch: the ankle at the top of the foot slab
  (where the section's depth falls halfway from the foot's to the leg's: a shoe's or a
  boot's top), the knee halfway up, the hip joint above the top of the thigh;
- every joint's depth from the middle of the surface around it.

Ratios below are anatomical proportions (Drillis & Contini segment lengths: upper arm
0.186, forearm 0.146 of the height) or ranges measured on the 30 real characters of the
development set; each constant says which.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armature.errors import NotHumanError

#: Rows of the front silhouette per character height (0.6 % of the height per pixel).
ROWS = 160
#: When no arms leave the torso at ROWS and the curve skeleton gives no reading either, the
#: silhouette is drawn again at this resolution (armature.skeleton.api): arms hanging
#: beside the torso under about two pixels apart merge into it in the closing of one-pixel
#: gaps (Sketchbook's boxman was refused at 140-150 rows). Only then: where the curve
#: skeleton reads the body, a finer silhouette of arms glued to the hips is no second
#: opinion (a mannequin's hanging arms: 2.4 -> 3.9 % blended).
FINE_ROWS = 3 * ROWS // 2
#: Spacing (pixels) of the covering of the triangles the front silhouette is drawn from
#: (every pixel a triangle covers gets a point, up to the one-pixel gaps the silhouette's
#: closing fills), and of the area-weighted covering of the surface the limbs' sections
#: are measured on (a few points per pixel of a section); :func:`_covering_points`.
COVER_PX, LATTICE_PX = 1.0, 1.5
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
    height; ``gap_between_legs``: a gap was seen, ``hem``: it was taken for a hem)."""

    joints: dict[str, np.ndarray]
    end_sites: dict[str, np.ndarray]
    features: dict[str, float]


def _silhouette(x: np.ndarray, h: np.ndarray, height: float,
                cover: np.ndarray | None = None, rows: int = ROWS):
    """Occupancy image of the front view: rows by height, columns by x, both ``px`` wide;
    gaps of a pixel closed and holes filled. Returns (image, px, x0 column origin).

    With ``cover`` (points (N, 2) in the same (x, h) coordinates at most COVER_PX apart
    on the mesh's triangles, :func:`_covering_points`) the image is the pixels the
    triangles cover: the same for any tessellation of the surface and free of sampling
    noise. Points alone (``x``, ``h``) leave pixels of a thin or sparsely sampled
    part empty at random (a 550-vertex character's hips moved by 16 % of its height
    between two sample seeds)."""
    from scipy import ndimage

    px = height / rows
    if cover is not None and len(cover):
        x, h = np.concatenate([x, cover[:, 0]]), np.concatenate([h, cover[:, 1]])
    xmin = x.min()
    cols = int(np.ceil((x.max() - xmin) / px)) + 3
    r = np.clip((h / px).astype(int), 0, rows)
    c = np.clip(((x - xmin) / px).astype(int) + 1, 0, cols - 1)
    img = np.zeros((rows + 1, cols), dtype=bool)
    img[r, c] = True
    img = ndimage.binary_closing(img, structure=np.ones((3, 3)), iterations=1) | img
    img = ndimage.binary_fill_holes(img)
    return img, px, xmin - px


def _covering_points(V: np.ndarray, F: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, d) on the triangles ``F`` of vertices ``V`` (n, d), d = 2 or 3, no
    farther than ``step`` apart along any edge, and each point's share of the surface's
    area (N,) — a deterministic, area-weighted covering: a triangle longer than ``step``
    gets its barycentric lattice of ceil(longest edge / step) divisions, so that every
    pixel of side 2 x ``step`` it covers holds a point; the smaller ones (all of a dense
    mesh's) are covered by their corners, each vertex once with a third of its triangles'
    area. Hand-written: trimesh and scipy rasterise no triangles into an image, and
    scikit-image's polygon fill would add a dependency for this one loop."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    tri = V[F]
    e = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(1)
    k = np.maximum(1, np.ceil(e / step)).astype(np.int64)
    d1, d2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    if V.shape[1] == 2:
        area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    else:
        area = 0.5 * np.linalg.norm(np.cross(d1, d2), axis=1)
    small = k == 1
    vw = np.bincount(F[small].ravel(), weights=np.repeat(area[small] / 3, 3), minlength=len(V))
    used = np.bincount(F[small].ravel(), minlength=len(V)) > 0
    pts, wts = [V[used]], [vw[used]]
    for kk in np.unique(k[~small]):
        sel = k == kk
        i, j = np.triu_indices(int(kk) + 1)
        a, b = i / kk, (j - i) / kk  # every (a, b) with a + b <= 1 on the lattice
        w = np.stack([1 - a - b, a, b], axis=1)  # (m, 3) barycentric weights
        pts.append(np.matmul(w, tri[sel]).reshape(-1, V.shape[1]))  # (f, m, d)
        wts.append(np.repeat(area[sel] / len(w), len(w)))
    return np.concatenate(pts), np.concatenate(wts)


def _quantile(x: np.ndarray, q, w: np.ndarray | None = None):
    """The ``q``-quantile(s) (0-1, a number or a sequence) of ``x``, weighted by ``w`` when
    given (the first value whose cumulative weight reaches q of the total)."""
    if w is None:
        r = np.quantile(x, q)
    else:
        o = np.argsort(x, kind="stable")
        c = np.cumsum(w[o])
        k = np.minimum(np.searchsorted(c, np.asarray(q) * c[-1]), len(x) - 1)
        r = x[o][k]
    return float(r) if np.ndim(r) == 0 else np.asarray(r, float)


def _run_at(row: np.ndarray, col: int) -> tuple[int, int] | None:
    """(first, last) column of the occupied run of ``row`` containing ``col``."""
    if not row[col]:
        return None
    lo = col
    while lo > 0 and row[lo - 1]:
        lo -= 1
    hi = col
    while hi < len(row) - 1 and row[hi + 1]:
        hi += 1
    return lo, hi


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


def _depth_mid(xs, hs, zs, at_x, at_h, radius):
    """Middle of the surface's depth around front-view point (at_x, at_h)."""
    sel = (np.abs(xs - at_x) < radius) & (np.abs(hs - at_h) < radius)
    if sel.sum() < 3:
        return float(np.median(zs))
    z = zs[sel]
    return 0.5 * float(np.percentile(z, 3) + np.percentile(z, 97))


class ArmsNotFound(NotHumanError):
    """No arm leaves the torso in the front silhouette at its resolution (arms hanging
    beside it under two pixels apart merge into it): worth reading at FINE_ROWS."""


def read_joints(points: np.ndarray, up: np.ndarray, forward: np.ndarray,
                mesh: tuple[np.ndarray, np.ndarray] | None = None,
                rows: int = ROWS) -> SliceReading:
    """The 17 joints of the standing character sampled by ``points`` (N, 3), mesh units,
    whose up and forward are the unit vectors ``up`` / ``forward``; ``mesh`` (vertices
    (V, 3), faces (F, 3)), when known, makes the front silhouette exact
    (:func:`_silhouette`) and the limbs' sections free of sampling noise; ``rows``: the
    silhouette's rows per height. NotHumanError when the silhouette has no torso with
    two arms (:class:`ArmsNotFound` when no arm was found beside the torso)."""
    up = np.asarray(up, float)
    fw = np.asarray(forward, float)
    left = np.cross(up, fw)
    P = np.asarray(points, float)
    if mesh is not None and len(mesh[1]):
        MV, MF = np.asarray(mesh[0], float), np.asarray(mesh[1], np.int64)
    else:
        MV = MF = None
    hs = P @ up
    # floor and height from the mesh itself when it is known (samples fall short of a
    # rounded head's top by chance)
    used = None if MV is None else MV[np.unique(MF)]
    base = float(hs.min() if used is None else min(hs.min(), (used @ up).min()))
    hs = hs - base
    height = float(hs.max() if used is None else max(hs.max(), (used @ up).max() - base))
    xs_raw = P @ left
    cover = None
    if MV is not None:
        # the mesh's triangles in the front view, covered at COVER_PX (the silhouette)
        Vf = np.stack([MV @ left, MV @ up - base, MV @ fw], axis=1)  # (x, h, z)
        cover, cw = _covering_points(Vf[:, :2], MF, COVER_PX * height / rows)
        # the body's centre line: the median of its area from side to side (arms, hands
        # and props move it little; the midpoint of the extremes' percentiles moved two
        # pixels with the sample seed on a T-posed character) — from the triangles, so
        # the same for any sampling
        x_c = _quantile(cover[:, 0], 0.5, cw)
        cover[:, 0] -= x_c
        # and a coarser covering of the surface itself, area-weighted, for the sections
        lattice, lw_all = _covering_points(Vf, MF, LATTICE_PX * height / rows)
        lattice[:, 0] -= x_c
    else:
        x_c = float(np.median(xs_raw))
    xs = xs_raw - x_c
    zs = P @ fw
    depth = float(np.ptp(np.percentile(zs, [1, 99])))
    if depth > MAX_DEPTH * height:
        raise NotHumanError(f"not a recognizable human: it is {depth / height:.2f} of its "
                            "height deep, more than a standing body (an animal on all "
                            "fours, an object)")
    img, px, x0 = _silhouette(xs, hs, height, cover, rows)
    col_c = int(round((0.0 - x0) / px))
    col_c = int(np.clip(col_c, 0, img.shape[1] - 1))

    # --- central run width per row, the crotch -----------------------------------------
    half = np.zeros(rows + 1)
    for r in range(rows + 1):
        run = _run_at(img[r], col_c)
        half[r] = 0.0 if run is None else 0.5 * (run[1] - run[0] + 1) * px
    occupied_c = half > 0
    # crotch: the first row from the bottom whose centre is occupied, after the legs
    bottom = int(np.argmax(img.any(1)))
    crotch_r = None
    def n_px(k: int) -> int:  # k pixels of the ROWS-row silhouette, at this resolution
        return max(1, int(round(k * rows / ROWS)))

    if not occupied_c[bottom: bottom + n_px(3)].any():
        crotch_r = bottom + int(np.argmax(occupied_c[bottom:]))
    # --- armpits: the torso's silhouette widens suddenly as T-posed arms join it, or
    # arms hanging apart from it (A-pose) merge into it ----------------------------------
    start = crotch_r if crotch_r is not None else int(0.3 * rows)
    top_r = int(np.nonzero(img.any(1))[0].max())
    torso_w = np.median(half[start: start + max(3, int(0.08 * rows))])
    armpit_r = None
    apart = 0
    for r in range(start + 1, top_r):
        run = _run_at(img[r], col_c)
        if run is None:
            continue
        sides = img[r, :run[0]].any() and img[r, run[1] + 1:].any()
        if half[r] > 2.2 * max(torso_w, px) or (apart >= n_px(3) and not sides):
            armpit_r = r
            break
        apart = apart + 1 if sides else 0
    if armpit_r is None:
        raise ArmsNotFound("not a recognizable human: no arms leave its torso in the "
                            "front view")
    below = half[max(start, armpit_r - int(0.1 * rows)): armpit_r - 1]
    torso_hw = float(np.median(below)) if len(below) else float(torso_w)
    gap_seen, hem, legs_top = crotch_r is not None, False, None
    if crotch_r is not None:
        # a hem, not a crotch: the body above the gap is far wider than the two legs
        # below it (a robe or dress flaring over legs that show under it)
        legs = img[max(bottom, crotch_r - n_px(5)): crotch_r - n_px(1)]
        cols = np.nonzero(legs.any(0))[0]
        legs_hw = 0.5 * (cols.max() - cols.min() + 1) * px if len(cols) else 0.0
        above = np.median(half[crotch_r + n_px(2): crotch_r + n_px(7)])
        if above > ROBE_FLARE * legs_hw:
            crotch_r, hem = None, True
        else:
            legs_top = _legs_top(xs, hs, _inner_half_width(legs, col_c, px),
                                 crotch_r * px, height)
    if crotch_r is None:
        crotch_r = int(ROBE_CROTCH * armpit_r)
    crotch_h = crotch_r * px
    armpit_h = armpit_r * px

    J: dict[str, np.ndarray] = {}
    ends: dict[str, np.ndarray] = {}

    def point(x, h, z):  # frame coordinates -> mesh coordinates
        return (x_c + x) * left + (h + base) * up + z * fw

    rad = 0.04 * height

    # the arms' and legs' sections on the triangles' weighted covering when the mesh is
    # known (the same for any sampling: a 550-vertex character's ankle moved 9.8 % of its
    # height between two sample seeds, its wrist 6.7 %), else on the points
    if cover is not None:
        gx, gh, gz, gw = lattice[:, 0], lattice[:, 1], lattice[:, 2], lw_all
    else:
        gx, gh, gz, gw = xs, hs, zs, None

    # --- arms ---------------------------------------------------------------------------
    feats = {"crotch": crotch_h / height, "armpit": armpit_h / height,
             "torso_halfwidth": torso_hw / height, "gap_between_legs": float(gap_seen),
             "hem": float(hem), "legs_apart": float(legs_top is not None)}
    shoulder_h, hand_tip_h = [], []
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        region = _arm_region(img, px, x0, sgn, torso_hw, crotch_r, armpit_r)
        if region is None:
            raise ArmsNotFound(f"not a recognizable human: no {side.lower()} arm found")
        rr, cc, tip_rc = region
        pc = np.clip(((gx - x0) / px).astype(int), 0, img.shape[1] - 1)
        pr = np.clip((gh / px).astype(int), 0, rows)
        mask = np.zeros(img.shape, dtype=bool)
        mask[rr, cc] = True
        sel = mask[pr, pc] & (sgn * gx > 1.05 * torso_hw)
        if sel.sum() < 20:
            raise ArmsNotFound(f"not a recognizable human: no {side.lower()} arm found")
        A = np.c_[gx[sel], gh[sel], gz[sel]]
        Aw = None if gw is None else gw[sel]
        pit = np.array([sgn * torso_hw, armpit_h, np.median(zs)])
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
            run = _run_at(img[r], col_c)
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
        sh[2] = _depth_mid(xs, hs, zs, sh[0], sh[1], rad)
        axis = tip - sh
        L = float(np.linalg.norm(axis[:2]))
        u2 = axis[:2] / max(L, 1e-12)
        # the arm's sections are measured on its pixels in the front view (their
        # centres), not on the surface samples: the same for any sampling or tessellation
        Q = np.c_[x0 + (cc + 0.5) * px, (rr + 0.5) * px]
        Q = Q[sgn * Q[:, 0] > 1.05 * torso_hw]
        t = (Q - sh[:2]) @ u2 / max(L, 1e-12)
        perp = np.abs((Q - sh[:2]) @ np.array([-u2[1], u2[0]]))
        # the wrist: thinnest section of the outer arm (the forearm narrows to the
        # wrist, a hand or fist is wider)
        bins = np.linspace(*WRIST_SEARCH, 12)
        thick = np.nan_to_num(_band_widths(t, perp, bins[:-1], bins[1:]), nan=np.inf)
        k = int(np.argmin(thick)) if np.isfinite(np.min(thick)) else 7
        tw = 0.5 * (bins[k] + bins[k + 1])
        if abs(u2[1]) < np.sin(np.radians(BIG_HAND_LEVEL_DEG)):
            tw = _big_hand_wrist(t, perp, tw)
        wr2 = sh[:2] + tw * L * u2
        el2 = sh[:2] + ELBOW_FRACTION * tw * L * u2
        for name, q in (("Shoulder", sh[:2]), ("Elbow", el2), ("Wrist", wr2)):
            z = _depth_mid(xs, hs, zs, q[0], q[1], rad)
            J[side + name] = point(q[0], q[1], z)
        ends[side + "HandTip"] = point(tip[0], tip[1], tip[2])
        shoulder_h.append(sh[1])
        hand_tip_h.append(tip[1])
        feats[f"{side.lower()}_arm"] = L / height

    # --- neck and head: the narrowest row between the shoulders and the head top -------
    sh_h = float(np.mean(shoulder_h))
    lo_r = int(sh_h / px) + 1
    hi_r = lo_r + max(2, int(0.6 * (top_r - lo_r)))
    narrow_r = lo_r + int(np.argmin(np.where(half[lo_r:hi_r] > 0, half[lo_r:hi_r], np.inf)))
    narrow_h = narrow_r * px
    neck_h = 0.5 * (sh_h + narrow_h)
    head_h = narrow_h + 0.25 * (narrow_h - sh_h)
    for name, hh in (("Neck", neck_h), ("Head", head_h)):
        J[name] = point(0.0, hh, _depth_mid(xs, hs, zs, 0.0, hh, rad))

    # --- legs ---------------------------------------------------------------------------
    hip_h = crotch_h * (1 + HIP_ABOVE_CROTCH)
    # a gap that closes low (thighs that touch, a hem or a robe's slit) puts the crotch
    # below the pelvis: an adult-proportioned body (head under HIP_CLAMP_HEAD of the
    # height) has its hips at HIP_OF_SHOULDER of the shoulder height; a chibi's short
    # legs are read as they are
    head_frac = 1.0 - neck_h / height
    lo, hi = HIP_OF_SHOULDER
    if legs_top is not None:
        # separate legs turn about their tops
        hip_h = legs_top
    elif head_frac < HIP_CLAMP_HEAD:
        if hip_h < (lo + HIP_RAMP) * sh_h:
            # below the range the reading is no reading (the gap closed low): the median;
            # a gap that closed that low (feet apart under legs that touch, a robe's
            # slit) is no crotch either: the legs are read up to a robe's crotch. Near the
            # range's bottom the two are blended (HIP_RAMP), so that the joints do not
            # jump as the reading crosses it
            w = float(np.clip((hip_h / sh_h - lo) / HIP_RAMP, 0.0, 1.0))
            hip_h = w * hip_h + (1 - w) * HIP_MEDIAN * sh_h
            crotch_h = w * crotch_h + (1 - w) * max(crotch_h, ROBE_CROTCH * armpit_h)
            feats["crotch"] = crotch_h / height
        else:
            hip_h = min(hip_h, hi * sh_h)
    feats["head"] = head_frac
    # the legs: each side below the crotch, within 1.2 torso half-widths of the centre line
    # where a hanging hand could be beside the thigh, the whole side below the hands (a
    # spread stance's feet)
    free_h = min(hand_tip_h) - BELOW_HANDS * height
    for side, sgn in (("Left", 1.0), ("Right", -1.0)):
        leg = (sgn * gx > 0) & (gh < crotch_h) & ((sgn * gx < 1.2 * torso_hw) | (gh < free_h))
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
        J[side + "Ankle"] = point(ax, ankle_h, az)
        J[side + "Knee"] = point(kx, knee_h, kz)
        J[side + "Hip"] = point(tx, hip_h, tz)
        foot = (lh < foot_top) & np.isfinite(lz)
        toe = np.argmax(lz[foot]) if foot.any() else 0
        ends[side + "ToeTip"] = point(lx[foot][toe], lh[foot][toe], lz[foot][toe]) \
            if foot.any() else point(ax, 0.0, az)

    # --- spine ---------------------------------------------------------------------------
    hip_mid = 0.5 * (J["LeftHip"] + J["RightHip"])
    J["Hips"] = hip_mid
    for name, f in (("Spine", SPINE_FRACTION), ("Chest", CHEST_FRACTION)):
        q = hip_mid + f * (J["Neck"] - hip_mid)
        hh = float((q @ up) - base)
        J[name] = point(0.0, hh, _depth_mid(xs, hs, zs, 0.0, hh, rad))
    ends["HeadTop"] = point(0.0, height, _depth_mid(xs, hs, zs, 0.0, height, rad))
    feats.update({"neck": neck_h / height, "shoulder": sh_h / height})
    for name, (lo, hi) in PLAUSIBLE.items():
        v = feats["left_arm"] if name == "arm" else feats[name]
        if not lo <= v <= hi:
            raise NotHumanError(f"not a recognizable human: its {name} reads at {v:.2f} of "
                                f"its height (humans: {lo}-{hi})")
    return SliceReading(joints=J, end_sites=ends, features=feats)
