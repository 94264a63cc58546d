"""Up, facing and left of a standing character from its surface alone.

The curve skeleton's own reading of the frame (armature.skeleton.recognize) fails exactly
when the curve skeleton is broken — a fused or lost leg turns the "feet" cue backwards and
the whole skeleton comes out mirrored. The cues here use only surface samples, so they
are independent of it; the caller cross-checks the two (armature.skeleton.api).

Cues, each a :class:`Cue` with a signed vote and a weight:

- **lateral axis by mirror symmetry**: a character is far more symmetric under a
  left↔right reflection than under a front↔back or up↔down one; the axis whose reflection
  (about the middle of the body along it) maps the surface best onto itself is left/right.
- **up among the other two**: the taller of the two (a standing body is taller than it is
  deep); its sign from the **soles** (flat level faces at the bottom: soles are flat, a
  head top is rounded), the **arms** (the widest part of the body — arms, shoulders,
  sleeves — lies above the middle of its height), the **feet** (the lowest slab of a
  standing body is narrower from side to side than the top of the body's widest part)
  and the file **convention** (+Y or +Z up: glTF is Y-up, Blender exports Z-up).
- **facing**: the **toes** (the lowest ~4 % of the surface lies ahead of the shins,
  because feet stick out forward: on real characters this is right by itself nearly
  always), the **heels** (the back of the foot slab is closer to the shin line than its
  front), the **face** (the head's front carries the relief: nose, brows, visor; its
  surface lies on average ahead of the neck's) and the file **convention** (glTF
  characters face +Z, Blender's Z-up ones -Y).

Votes are combined by weight; ``confidence`` is the weighted vote over the total weight
(1 = every cue agrees at full strength; 0 = they cancel out or read nothing).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

AXIS_NAMES = ("x", "y", "z")

#: Band of height (from the sole) taken as the toes/foot slab, and the shin band above it,
#: as fractions of the height: toes of real characters reach 3-6 % of the height above the
#: floor, shins run from about 6 % to 25 %.
FOOT_BAND = 0.04
SHIN_BAND = (0.07, 0.20)
#: Top band taken as the head (fraction of the height): a realistic head is ~13 % of the
#: height, a chibi's up to half; the top 12 % is head on all of them (hats aside).
HEAD_BAND = 0.12
#: Toes and heels readings under these (fraction of the height) are no reading: feet
#: without toes (cut at the ankle, round cartoon feet, boots) measure under 0.5 % and
#: 1 %; real characters' toes 1.5-11 %, their foot-slab asymmetry 1.7-23 %.
TOES_DEAD, HEELS_DEAD = 0.0075, 0.01
#: A foot slab shorter than this front to back (fraction of the height, 5-95 % extent, mean
#: of the sides) is no foot — the pointed tip of a stilt or a mech's leg, whose slant
#: says nothing about the facing: real characters' feet measure 6.3-25 %, the tips of the
#: mech's legs 0.6 %. Toes and heels then read nothing.
FOOT_MIN_LENGTH = 0.03
#: Weights of the cues (the toes are the strongest single cue; the convention only
#: breaks ties). The face cue weighs half the convention: on the development characters
#: it read 15 facings right and 9 wrong (a cap's brim, a bunny's ears, a fringe reach
#: forward of a flat face or back of a round one), the file's convention 19 right and 3
#: wrong. At equal weights a face reading backwards outvoted a convention shrunk by a turn
#: about up (cos 10 deg = 0.98): the bunny turned 10-25 deg came out mirrored (35 % off).
#: Where up is no file axis the convention is silent and the face still breaks the tie;
#: an object's frame (no feet) still falls by it.
W_TOES, W_HEELS, W_FACE, W_CONVENTION = 3.0, 1.0, 0.25, 0.5
#: The curve skeleton's own facing (armature.skeleton.recognize), by what it read: a head
#: branch reaching far out in front of the neck (a trunk, a snout: more than 15 % of the
#: height) weighs as much as the toes (a misnamed chibi's ear or hair bun reaches out
#: too, so it is not decisive); its feet a little more than the surface's heels; its
#: knees little; its convention fallback nothing (the surface has its own).
W_CURVE = {"head branch": 3.0, "head branch at the top": 0.0, "feet": 1.5, "knees": 0.5,
           "convention": 0.0}
W_ARMS, W_FEET, W_SOLES, W_UP_CONVENTION = 1.0, 1.0, 2.5, 1.5
#: Slab (fraction of the height) at each end in which flat, level faces are measured for
#: the soles cue.
SOLE_BAND = 0.02


@dataclass
class Cue:
    """One cue's reading: ``vote`` in [-1, 1] for the candidate direction (+1: agrees),
    ``weight``, and ``value`` (the measured quantity, in % of the height where it is a
    length)."""

    name: str
    vote: float
    weight: float
    value: float

    def as_dict(self) -> dict:
        return {"cue": self.name, "vote": round(float(self.vote), 3),
                "weight": float(self.weight), "value": round(float(self.value), 4)}


@dataclass
class SurfaceFrame:
    """Unit vectors in mesh coordinates (axis-aligned: up and forward are ±X/±Y/±Z).

    up_confidence / forward_confidence: weighted agreement of the cues, in [0, 1].
    cues: every cue with its vote ("up": for the chosen up, "forward": for the chosen
    forward). lateral_asymmetry: mean mirror distance of the left/right reflection in % of
    the height (a symmetric character is under ~2 %).
    """

    up: np.ndarray
    forward: np.ndarray
    left: np.ndarray
    up_axis: str
    forward_axis: str
    up_confidence: float
    forward_confidence: float
    lateral_asymmetry: float
    cues: dict[str, list[Cue]] = field(default_factory=dict)
    #: the physical cues read the file's convention (+Y/+Z up) upside down: the caller
    #: should let another reading (the curve skeleton's) decide the sign
    up_contested: bool = False


def _name(v: np.ndarray) -> str:
    i = int(np.argmax(np.abs(v)))
    return ("+" if v[i] > 0 else "-") + AXIS_NAMES[i]


def mirror_asymmetry(points: np.ndarray, axis: np.ndarray, tree=None, n: int = 4000,
                     cap: float | None = None) -> float:
    """Mean distance from the reflection of ``points`` across the plane normal to the unit
    vector ``axis`` through the middle of their range along it, to the nearest original
    point, over a fixed subset of ``n`` points (mesh units); each distance at most ``cap``
    when given (a far reflection costs the tree search most and says no more)."""
    from scipy.spatial import cKDTree

    axis = np.asarray(axis, dtype=np.float64)
    q = points @ axis
    lo, hi = np.percentile(q, [1, 99])
    mid = 0.5 * (lo + hi)
    pick = np.linspace(0, len(points) - 1, min(n, len(points))).astype(int)
    sub = points[pick]
    refl = sub - 2.0 * (q[pick] - mid)[:, None] * axis
    tree = tree if tree is not None else cKDTree(points)
    if cap is None:
        return float(tree.query(refl)[0].mean())
    return float(np.minimum(tree.query(refl, distance_upper_bound=cap)[0], cap).mean())


def _vote(x: float, scale: float, dead: float = 0.0) -> float:
    """A signed reading ``x`` as a vote in [-1, 1]: 0 within ``dead`` of zero (too small to
    read), saturating at ``scale``."""
    if abs(x) <= dead:
        return 0.0
    return float(np.clip((x - np.sign(x) * dead) / (scale - dead), -1.0, 1.0))


def _soles(tri_c: np.ndarray, tri_n: np.ndarray, tri_a: np.ndarray, up: np.ndarray) -> float:
    """Level surface area in the lowest slab minus that in the top slab, over their sum:
    soles are flat and level, a head top (hair, a helmet) is rounded. Normals are used
    unsigned (inside-out pieces are common)."""
    u = tri_c @ up
    lo, hi = u.min(), u.max()
    band = SOLE_BAND * (hi - lo)
    level = np.abs(tri_n @ up) > 0.9
    low = tri_a[level & (u < lo + band)].sum()
    top = tri_a[level & (u > hi - band)].sum()
    return float((low - top) / (low + top)) if low + top > 0 else 0.0


def _up_cues(P: np.ndarray, up: np.ndarray, lat: np.ndarray, height: float,
             faces=None) -> list[Cue]:
    """Cues for ``up`` (a positive vote means up, negative means down); ``lat`` is the
    left/right direction."""
    u = P @ up
    x = P @ lat
    lo, hi = u.min(), u.max()
    t = (u - lo) / max(hi - lo, 1e-12)
    xc = 0.5 * sum(np.percentile(x, [1, 99]))
    cues = []
    # arms: height of the widest band (each band's 98th percentile of |x|)
    bins = np.clip((t * 20).astype(int), 0, 19)
    width = np.zeros(20)
    for b in range(20):
        sel = np.abs(x[bins == b] - xc)
        width[b] = np.percentile(sel, 98) if len(sel) > 10 else 0.0
    wide = (np.argmax(width) + 0.5) / 20.0
    cues.append(Cue("arms", _vote(wide - 0.5, 0.15), W_ARMS, 100 * (wide - 0.5)))
    # feet: the lowest 5 % is narrower side to side than the top 5 % ... of the widest half
    bot = np.abs(x[t < 0.05] - xc)
    top = np.abs(x[t > 0.95] - xc)
    if len(bot) > 10 and len(top) > 10:
        # a standing body's feet are apart but its head top is narrow: compare the spread
        # of the two end slabs against the body's widest band; the slab with the wider
        # spread is the feet (two feet at hip width vs. one head)
        spread = (np.percentile(bot, 90) - np.percentile(top, 90)) / height
        cues.append(Cue("feet", _vote(spread, 0.05), W_FEET, 100 * spread))
    if faces is not None:
        v = _soles(*faces, up)
        cues.append(Cue("soles", _vote(v, 0.5), W_SOLES, v))
    conv = float(up[1] + up[2]) if np.isclose(np.abs(up).max(), 1.0) else 0.0
    cues.append(Cue("convention", conv, W_UP_CONVENTION, 0.0))
    return cues


def _forward_cues(P: np.ndarray, up: np.ndarray, depth: np.ndarray, lat: np.ndarray,
                  height: float) -> list[Cue]:
    """Cues for ``depth`` as the facing (positive vote: it, negative: its opposite)."""
    h = P @ up
    h = h - h.min()
    z = P @ depth
    x = P @ lat
    cues = []
    foot = h < FOOT_BAND * height
    shin = (h > SHIN_BAND[0] * height) & (h < SHIN_BAND[1] * height)
    if foot.sum() > 10 and shin.sum() > 10:
        # per side of the body's centre line, so that a wide stance is read alike and a
        # raised leg (no foot on the floor on its side) is left out: toes minus shin,
        # mean of the sides
        xc = 0.5 * sum(np.percentile(x, [1, 99]))
        diffs, lengths = [], []
        for side in (x < xc, x >= xc):
            f, s = foot & side, shin & side
            if f.sum() > 5 and s.sum() > 5:
                diffs.append(np.mean(z[f]) - np.mean(z[s]))
                lengths.append(np.ptp(np.percentile(z[f], [5, 95])))
        if diffs:
            has_feet = float(np.mean(lengths)) >= FOOT_MIN_LENGTH * height
            d = float(np.mean(diffs)) / height
            vote = _vote(d, 2 * TOES_DEAD, TOES_DEAD) if has_feet else 0.0
            cues.append(Cue("toes", vote, W_TOES, 100 * d))
            # heels: the foot slab reaches further ahead of the shins than behind them
            zs = np.median(z[shin])
            ahead = np.percentile(z[foot], 95) - zs
            behind = zs - np.percentile(z[foot], 5)
            hv = (ahead - behind) / height
            vote = _vote(hv, 2 * HEELS_DEAD, HEELS_DEAD) if has_feet else 0.0
            cues.append(Cue("heels", vote, W_HEELS, 100 * hv))
    head = h > (1 - HEAD_BAND) * height
    neck_band = (h > (1 - 1.6 * HEAD_BAND) * height) & (h <= (1 - HEAD_BAND) * height)
    if head.sum() > 10 and neck_band.sum() > 10:
        # the face: the head's surface, relative to its own depth centre, bulges forward
        # (nose, brows, a visor) more than the back of the head bulges back
        zh = z[head]
        mid = 0.5 * (np.percentile(zh, 2) + np.percentile(zh, 98))
        skew = (np.mean(zh) - mid) / height
        cues.append(Cue("face", _vote(skew, 0.01), W_FACE, 100 * skew))
    conv = 0.0
    if abs(up[1]) > 0.999:
        conv = float(depth[2])  # glTF: +Z forward
    elif abs(up[2]) > 0.999:
        conv = -float(depth[1])  # Blender: -Y forward
    cues.append(Cue("convention", conv, W_CONVENTION, 0.0))
    return cues


#: The file's convention (+Y or +Z up) is overruled only when no physical cue supports it
#: (none votes above UP_SUPPORT) and together they vote against it with at least
#: UP_OVERRULE of their weight: upside-down asset files are practically unknown, while
#: each physical cue alone misreads some stylised bodies (flat-topped low-poly heads,
#: chibis whose widest part is the head, robes wider than the shoulders).
UP_OVERRULE, UP_SUPPORT = 0.5, 0.25


def _up_sign(up: np.ndarray, cues: list[Cue]) -> tuple[float, bool]:
    physical = [c for c in cues if c.name != "convention"]
    total = sum(c.weight for c in physical)
    against = (all(c.vote <= UP_SUPPORT for c in physical) and total > 0
               and sum(c.vote * c.weight for c in physical) <= -UP_OVERRULE * total)
    if abs(up[1]) > 0.999 or abs(up[2]) > 0.999:
        return (-1.0 if physical and against else 1.0), bool(physical and against)
    s = _combine(physical)[0]
    return (1.0 if s >= 0 else -1.0), False


def _combine(cues: list[Cue]) -> tuple[float, float]:
    """(signed weighted vote, confidence in [0, 1]): the weighted vote over the weight of
    every cue, so that cues which disagree or cannot read anything (a vote of 0) both
    lower it — one weak cue alone is not confidence."""
    s = sum(c.vote * c.weight for c in cues)
    tot = sum(c.weight for c in cues)
    return s, (abs(s) / tot if tot > 0 else 0.0)


def surface_frame(points: np.ndarray, *, up: np.ndarray | None = None,
                  lateral: np.ndarray | None = None,
                  vertices: np.ndarray | None = None,
                  faces: np.ndarray | None = None) -> SurfaceFrame:
    """The frame of a standing character from surface sample points (N, 3), mesh units,
    and (optional, for the soles cue) the mesh's ``vertices`` (V, 3) and ``faces`` (F, 3).

    Without ``up`` the candidates are the coordinate axes (characters are modelled
    axis-aligned); ``aligned`` is False when no axis is a mirror plane (a character
    rotated off the axes), and the caller should then read up elsewhere and call again
    with it. ``up`` (any unit vector) forces the up direction and ``lateral`` (a unit
    vector perpendicular to it, e.g. the curve skeleton's shoulder line) the left/right
    line; the facing is then read from the cues along ``up × lateral``.
    """
    from scipy.spatial import cKDTree

    P = np.asarray(points, dtype=np.float64)
    tree = cKDTree(P)
    tri = None
    if vertices is not None and faces is not None and len(faces):
        T = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
        cr = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        area = np.linalg.norm(cr, axis=1)
        ok = area > 0
        tri = (T[ok].mean(1), cr[ok] / area[ok, None], 0.5 * area[ok])
    eye = np.eye(3)
    if up is None:
        ext = np.ptp(np.percentile(P, [1, 99], axis=0), axis=0)
        asym = {i: mirror_asymmetry(P, eye[i], tree) for i in range(3)}
        lat_i = min(range(3), key=asym.get)
        up_i = max((i for i in range(3) if i != lat_i), key=lambda i: ext[i])
        up_v, lat = eye[up_i], eye[lat_i]
        lat_asym = asym[lat_i]
        height0 = float(np.ptp(P @ up_v))
        if 100 * lat_asym / height0 > ALIGNED_ASYMMETRY:
            # no axis is a mirror plane: a character turned about its up axis (a scan, a
            # posed export) still stands on one; its mirror plane is found by turning
            # about each axis in turn (:func:`_turned_mirror`)
            found = _turned_mirror(P, tree)
            if found is not None and found[2] < lat_asym:
                up_v, lat, lat_asym = found
    else:
        up_v = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
        if lateral is None:
            cands = [e - np.dot(e, up_v) * up_v for e in eye]
            cands = [c / np.linalg.norm(c) for c in cands if np.linalg.norm(c) > 0.3]
            asym = [mirror_asymmetry(P, c, tree) for c in cands]
            lat = cands[int(np.argmin(asym))]
            if 100 * min(asym) / float(np.ptp(P @ up_v)) > ALIGNED_ASYMMETRY:
                found = _turned_mirror(P, tree, about=up_v)
                if found is not None and found[2] < min(asym):
                    lat = found[1]
        else:
            lat = np.asarray(lateral, dtype=np.float64)
            lat = lat - np.dot(lat, up_v) * up_v
            lat = lat / np.linalg.norm(lat)
        lat_asym = mirror_asymmetry(P, lat, tree)
    height = float(np.ptp(P @ up_v))
    up_cues = _up_cues(P, up_v, lat, height, tri)
    if up is None:
        up_sign, contested = _up_sign(up_v, up_cues)
        up_v = up_sign * up_v
        for c in up_cues:
            c.vote *= up_sign
        up_conf = _combine(up_cues)[1]
    else:
        up_conf, contested = 1.0, False
    depth = np.cross(lat, up_v)
    fw_cues = _forward_cues(P, up_v, depth, lat, height)
    s, fw_conf = _combine(fw_cues)
    fw_sign = 1.0 if s >= 0 else -1.0
    for c in fw_cues:
        c.vote *= fw_sign
    fw_v = fw_sign * depth
    left = np.cross(up_v, fw_v)
    return SurfaceFrame(up=up_v, forward=fw_v, left=left, up_axis=_name(up_v),
                        forward_axis=_name(fw_v), up_confidence=float(up_conf),
                        forward_confidence=float(fw_conf),
                        lateral_asymmetry=float(100 * lat_asym / height),
                        cues={"up": up_cues, "forward": fw_cues}, up_contested=contested)


#: A character whose best mirror plane maps its surface within this (mean distance, % of
#: the height) is axis-aligned: real characters measure 0.1-0.7 %; one rotated off the
#: axes several %.
ALIGNED_ASYMMETRY = 1.5
#: Turns about an axis tried for the mirror plane of a character that no axis mirrors
#: (degrees: a coarse step over half a turn, then a fine one around the best), measured on
#: TURN_SUBSET points against a TURN_TREE-point subset, distances capped at TURN_CAP of the
#: character's size (:func:`mirror_asymmetry`).
TURN_COARSE_DEG, TURN_FINE_DEG = 5.0, 1.0
TURN_SUBSET, TURN_TREE, TURN_CAP = 1000, 8000, 0.05


def _turned_mirror(P: np.ndarray, tree, about: np.ndarray | None = None):
    """(up, lateral, asymmetry) of a character standing on a coordinate axis but turned
    about it: the mirror plane containing an axis that maps the surface best (its normal
    turned about each axis in TURN_COARSE_DEG steps, then in TURN_FINE_DEG ones around
    the best); up is that axis when it is the taller of the two directions in the plane
    (a standing body is taller than it is deep), else None. ``about``: turn about this
    unit vector only (a known up). The asymmetry is :func:`mirror_asymmetry`'s, on all
    the points."""
    from scipy.spatial import cKDTree

    eye = np.eye(3)
    sub = P[np.linspace(0, len(P) - 1, min(TURN_TREE, len(P))).astype(int)]
    small = cKDTree(sub)
    cap = TURN_CAP * float(np.ptp(sub, axis=0).max())

    axes = [eye[i] for i in range(3)] if about is None else [np.asarray(about, float)]

    def normal(a, deg):
        u = axes[a]
        e1 = np.cross(u, eye[int(np.argmin(np.abs(u)))])
        e1 /= np.linalg.norm(e1)
        t = np.radians(deg)
        return np.cos(t) * e1 + np.sin(t) * np.cross(u, e1)

    def asym(n):
        return mirror_asymmetry(sub, n, small, n=TURN_SUBSET, cap=cap)

    coarse = np.arange(0.0, 180.0, TURN_COARSE_DEG)
    vals = np.array([[asym(normal(a, d)) for d in coarse] for a in range(len(axes))])
    a, k = np.unravel_index(int(np.argmin(vals)), vals.shape)
    fine = coarse[k] + np.arange(-TURN_COARSE_DEG, TURN_COARSE_DEG + 1e-9, TURN_FINE_DEG)
    k = int(np.argmin([asym(normal(a, d)) for d in fine]))
    a, lat = int(a), normal(a, float(fine[k]))
    up = axes[a]
    depth = np.cross(lat, up)
    if float(np.ptp(np.percentile(P @ up, [1, 99]))) < float(np.ptp(np.percentile(P @ depth, [1, 99]))):
        return None
    return up, lat, mirror_asymmetry(P, lat, tree)


@dataclass
class Facing:
    """The facing decided from the surface cues and the curve skeleton's own reading.

    forward: unit axis vector; confidence: weighted agreement in [0, 1]; cues: every cue
    with its vote for ``forward``; source: what decided it.
    """

    forward: np.ndarray
    axis: str
    confidence: float
    cues: list[Cue]
    source: str


def decide_facing(frame: SurfaceFrame, curve_forward: np.ndarray | None,
                  curve_source: str = "curve skeleton") -> Facing:
    """Combine the surface cues of ``frame`` with the curve skeleton's facing (a unit
    vector, any direction; its component along the frame's depth axis is its vote) and
    return the facing the weighted votes agree on."""
    fw = frame.forward
    cues = [Cue(c.name, c.vote, c.weight, c.value) for c in frame.cues["forward"]]
    if curve_forward is not None:
        along = float(np.dot(np.asarray(curve_forward, float), fw))
        w = W_CURVE.get(curve_source, 0.5)
        if w > 0:
            cues.append(Cue(f"curve skeleton ({curve_source})", along, w, along))
    s, conf = _combine(cues)
    if s < 0:  # the curve skeleton outvoted the surface
        fw = -fw
        for c in cues:
            c.vote = -c.vote
    source = max(cues, key=lambda c: c.vote * c.weight).name
    return Facing(forward=fw, axis=_name(fw), confidence=float(conf), cues=cues,
                  source=source)
