"""Body recognition on the pruned curve-skeleton tree: head, hands, feet, up and facing.

Which extremity is which comes from the tree's *shape*, not from the coordinate axes, so it
works in any orientation and at any scale. For every way of naming five extremities
(head ``h``, hands ``a, b``, feet ``c, d``) the tree distances between the tips give, via
Gromov products ``g(x; y, z) = (d(x,y) + d(x,z) - d(y,z)) / 2`` (the distance from ``x`` to
the point where the paths to ``y`` and ``z`` part):

- the head-to-pelvis distance ``g(h; c, d)`` and the head-to-shoulder distances
  ``g(h; a, c)``, ``g(h; b, c)`` (an arm must leave the torso above the pelvis);
- the branch lengths of the head, both arms and both legs, and the torso length.

A human naming has symmetric arms and legs, a head branch usually shorter than the legs
(a longer one — a cartoon head, an elephant's trunk — costs little more: a limb misread as
the head breaks the pairs' symmetry anyway), a torso shorter than about 1.5 legs, and
legs that continue the torso (they leave the pelvis away from the head, not sideways as
a quadruped's do). With six or seven extremities (a weapon, a tail, a ponytail, ears)
every choice of five is tried, and the ones left out must be minor next to the legs, or,
when they leave the head branch beyond the neck (ears, horns, a hat), next to the head
branch. The naming with the least cost wins; if even that one breaks a hard limit the
input is refused with :class:`~armature.errors.NotHumanError`.

Up axis: from the ankles (80 % of the way down the legs' paths) to the head tip (to the
neck when the head tip is more than 20° off that line: a trunk, a bent head), snapped
to ±X/±Y/±Z within 15°.
Facing: a head branch whose tip reaches more than 15 % of the height out in front of the
neck (a trunk, a snout) points forward; else the feet — the surface below the ankles sticks out forward of the shins (toes are
longer than heels). Fallback when the feet give no clear direction (both under 1 % of the
height, or pointing opposite ways): the knees (they bend forward); if neither, the usual
modelling convention (+Z for a Y-up character, -Y for a Z-up one, else the axis most
perpendicular to up and to the shoulder line). Left = up × forward (right-handed axes),
the character's own left.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from armature.errors import NotHumanError
from armature.skeleton.frame import FOOT_MIN_LENGTH
from armature.skeleton.graph import Tree

AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
        "+z": (0, 0, 1), "-z": (0, 0, -1)}
SNAP_DEGREES = 15.0
MAX_COST = 12.0  # above this the best naming is too far from human proportions
#: With a known up, the pelvis→neck line of a standing body is within 60° of it (real
#: characters: under 15°; relaxed stances lean a little more).
UPRIGHT_COS = float(np.cos(np.radians(60.0)))


@dataclass
class Body:
    """A recognized body on the tree (node indices into ``tree.nodes``).

    head, hands (left, right), feet (left, right): extremity (leaf) nodes.
    pelvis: where the leg paths meet the head path; shoulders (left, right): where each
    arm's path leaves the head-to-pelvis path; neck: the shoulder junction nearer the head.
    paths: node index arrays — "torso" pelvis→neck, "head" neck→head tip, "LeftArm" /
    "RightArm" shoulder junction→hand tip, "LeftLeg" / "RightLeg" pelvis→foot tip.
    up, forward, left: unit (3,) vectors in mesh coordinates; up_axis / forward_axis the
    snapped axis name ("+y", …) or None; forward_source how facing was decided.
    cost: the naming's cost (0 = textbook proportions); features: the measured ratios.
    """

    head: int
    hands: tuple[int, int]
    feet: tuple[int, int]
    pelvis: int
    neck: int
    shoulders: tuple[int, int]
    paths: dict[str, np.ndarray]
    up: np.ndarray
    forward: np.ndarray
    left: np.ndarray
    up_axis: str | None
    forward_axis: str | None
    up_source: str
    forward_source: str
    cost: float
    features: dict[str, float] = field(default_factory=dict)
    extremities: int = 5


def parse_axis(spec: str | None) -> np.ndarray | None:
    """``"auto"``/None → None; ``"+y"``, ``"-z"``, … → unit vector. ValueError otherwise."""
    if spec is None or str(spec).lower() == "auto":
        return None
    key = str(spec).lower().strip()
    if key in ("x", "y", "z"):
        key = "+" + key
    if key not in AXES:
        raise ValueError(f"axis must be auto or one of {', '.join(AXES)}, got {spec!r}")
    return np.array(AXES[key], dtype=np.float64)


def snap_axis(v: np.ndarray, degrees: float = SNAP_DEGREES) -> tuple[np.ndarray, str | None]:
    """Snap a unit vector to the nearest ±X/±Y/±Z if within ``degrees``; (vector, name)."""
    best = max(AXES, key=lambda k: float(np.dot(v, AXES[k])))
    if float(np.dot(v, AXES[best])) >= np.cos(np.radians(degrees)):
        return np.array(AXES[best], dtype=np.float64), best
    return v / np.linalg.norm(v), None


def axis_name(v: np.ndarray) -> str | None:
    for k, a in AXES.items():
        if np.allclose(v, a, atol=1e-9):
            return k
    return None


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


# Soft ranges of a human naming (ratios to the mean leg branch length): (low, high) inside
# which the cost is zero, and hard limits outside which the naming is not human at all.
_SOFT = {"head": (0.12, 0.75), "torso": (0.4, 1.5), "arm": (0.5, 1.4)}
_WIDTH = {"head": 0.25, "torso": 0.5, "arm": 0.25}
# (the torso's hard limit is loose: curve skeletons of characters whose thighs touch split
# the legs low, at the knees; its soft range starts at 0.4 — real rigs measure 0.46-1.1 —
# so that arms read upside down, hanging from the hips after a loop was opened at the
# shoulder, cost more than the arms hanging from the shoulders)
_HARD = {"head": (0.03, 8.0), "torso": (0.1, 4.0), "arm": (0.3, 2.5)}


# A head branch longer than the soft range is a cartoon head, a trunk, a hat or a long
# neck rather than a misnaming (a limb read as the head also breaks the pairs' symmetry),
# so its cost grows slowly above the range: an elephant's neck-to-trunk-tip branch is 5x
# its stocky legs.
_HEAD_LONG_WIDTH = 1.0


def _range_cost(x: float, lo: float, hi: float, width: float = 0.25,
                width_high: float | None = None) -> float:
    if x <= 0:
        return 1e6
    if x < lo:
        return (np.log(lo / x) / width) ** 2
    if x > hi:
        return (np.log(x / hi) / (width_high or width)) ** 2
    return 0.0


def _naming_features(M: np.ndarray, h, a, b, c, d) -> dict[str, float] | None:
    """Branch lengths of one naming from the tip distance matrix ``M``; None if impossible."""
    def g(x, y, z):
        return 0.5 * (M[x, y] + M[x, z] - M[y, z])

    hp = g(h, c, d)
    ha, hb = g(h, a, c), g(h, b, c)
    # the arms must leave the head-pelvis path strictly above the pelvis, and the legs meet
    # below both arms (the same attachment measured against the other leg)
    if not (ha < hp and hb < hp and g(h, a, d) < hp and g(h, b, d) < hp):
        return None
    la, lb = M[a, h] - ha, M[b, h] - hb
    lc, ld = M[c, h] - hp, M[d, h] - hp
    lh = min(ha, hb)
    torso = hp - lh
    leg = 0.5 * (lc + ld)
    if min(la, lb, lc, ld, lh, leg) <= 0:
        return None
    return {"head": lh / leg, "torso": torso / leg, "arm": 0.5 * (la + lb) / leg,
            "arm_asym": abs(np.log(la / lb)), "leg_asym": abs(np.log(lc / ld)),
            "shoulder_gap": abs(ha - hb) / max(torso, 1e-12), "leg_len": leg,
            "head_len": lh, "torso_len": torso, "arm_len": 0.5 * (la + lb)}


def _naming_cost(f: dict[str, float]) -> tuple[float, str | None]:
    """(cost, reason it is not human or None)."""
    cost = (f["arm_asym"] / 0.15) ** 2 + (f["leg_asym"] / 0.15) ** 2
    cost += (max(0.0, f["shoulder_gap"] - 0.3) / 0.3) ** 2
    reason = None
    for k, (lo, hi) in _SOFT.items():
        cost += _range_cost(f[k], lo, hi, _WIDTH[k],
                            _HEAD_LONG_WIDTH if k == "head" else None)
        hlo, hhi = _HARD[k]
        if not (hlo <= f[k] <= hhi) and reason is None:
            what = {"head": "head branch is", "torso": "torso is", "arm": "arms are"}[k]
            reason = f"its {what} {f[k]:.2f}× the leg length"
    if f["arm_asym"] > 0.7 or f["leg_asym"] > 0.7:
        reason = reason or "its limbs are not in symmetric pairs"
    return float(cost), reason


def naming_score(tree: Tree, M: np.ndarray, dist: np.ndarray, leaves: list[int],
                 subset: tuple[int, ...], naming: tuple[int, int, int, int, int],
                 f: dict[str, float], up: np.ndarray | None
                 ) -> tuple[float, str | None, int, int]:
    """The whole score of one naming: ``(cost, reason it is not human or None, pelvis node,
    neck node)``. 0 is a textbook human; the terms:

    - proportions and symmetry (:func:`_naming_cost`: arm and leg pairs, shoulder gap, the
      head, torso and arm ranges :data:`_SOFT` / :data:`_HARD` relative to the legs);
    - legs continue the torso: the pelvis→feet direction points away from the head
      (a quadruped's legs leave its body sideways), hard limit cos > -0.5;
    - with a known ``up`` the torso stands along it (hard limit :data:`UPRIGHT_COS`);
    - both legs leave the pelvis the same way (within 110°);
    - every extremity left out is minor next to the legs (a spur, a weapon) or belongs to
      the head (ears, horns, a hat, a trunk) and is minor next to the head branch (hard
      limit 1.5× the scale).

    ``M``: tip-to-tip tree distances; ``dist``: distances from each leaf to every node;
    ``leaves``: leaf node ids; ``subset``: the five kept extremities (indices into
    ``leaves``); ``naming``: (head, hand, hand, foot, foot) among them; ``f``:
    :func:`_naming_features`.
    """
    h, a, b, c, d = naming
    k = len(leaves)
    cost, reason = _naming_cost(f)
    # legs continue the torso: the pelvis→feet direction points away from the
    # head (a quadruped's legs leave its body sideways)
    pelvis = int(np.argmin(dist[h] + dist[c] + dist[d]))
    upper = a if M[h, a] + M[h, c] - M[a, c] <= M[h, b] + M[h, c] - M[b, c] else b
    neck = int(np.argmin(dist[h] + dist[upper] + dist[c]))
    axis = _unit(tree.nodes[neck] - tree.nodes[pelvis])
    feet = _unit(0.5 * (tree.nodes[leaves[c]] + tree.nodes[leaves[d]]) - tree.nodes[pelvis])
    along = float(np.dot(axis, feet))
    if along > -0.5:
        reason = reason or "its legs do not continue its torso"
    cost += (max(0.0, along + 0.8) / 0.3) ** 2
    # with a known up (forced, or read from the surface: armature.skeleton.frame)
    # the torso must stand: a bunny's ears read as legs put its feet above
    # its head
    if up is not None:
        rise = float(np.dot(axis, up))
        if rise < UPRIGHT_COS:
            reason = reason or "its head is not above its feet"
        cost += (max(0.0, 0.9 - rise) / 0.2) ** 2
    # both legs leave the pelvis the same way (a quadruped read with its neck
    # as a leg fails here)
    legs = [_unit(tree.nodes[leaves[x]] - tree.nodes[pelvis]) for x in (c, d)]
    if float(np.dot(*legs)) < np.cos(np.radians(110)):
        reason = reason or "its legs point apart"
    # an extremity left out must be minor next to the legs (a spur, a weapon),
    # or belong to the head (ears, horns, a hat, a trunk: it leaves the head
    # branch beyond the neck) and be minor next to the head branch
    kept = [x for x in range(k) if x in subset]
    for x in range(k):
        if x not in subset:
            reach = min(0.5 * (M[x, y] + M[x, z] - M[y, z])
                        for y, z in itertools.combinations(kept, 2))
            on_head = 0.5 * (M[h, x] + M[h, c] - M[x, c]) < f["head_len"]
            scale = max(f["leg_len"], f["head_len"]) if on_head else f["leg_len"]
            cost += 4.0 * (reach / scale) ** 2
            if reach > 1.5 * scale:
                reason = reason or "it has more than four limbs"
    return cost, reason, pelvis, neck


def recognize(tree: Tree, points: np.ndarray, vertex_node: np.ndarray, *,
              up: np.ndarray | None = None, forward: np.ndarray | None = None,
              up_source: str = "forced", forward_source: str = "forced") -> Body:
    """Name the extremities of ``tree`` and find up/forward/left.

    points (V, 3) are the input mesh vertices and vertex_node (V,) their curve-skeleton
    node (used for the facing). ``up`` / ``forward`` force those directions (unit vectors
    in mesh coordinates; ``up_source`` / ``forward_source`` say where they came from, for
    the report); a known up also rules out namings whose torso does not stand along it.
    Raises NotHumanError naming what was found.
    """
    leaves = [int(x) for x in tree.leaves]
    k = len(leaves)
    if k < 5 or k > 7:  # up to two extra branches (a weapon, a tail, a ponytail)
        raise NotHumanError(f"not a recognizable human: found {k} extremities, expected 5 "
                            "(head, two hands, two feet)")
    dist, pred = tree.distances(leaves)
    cost, h, a, b, c, d, f, pelvis = _best_naming(tree, leaves, dist, up)
    nodes = tree.nodes
    L = leaves

    def path_between(i_leaf: int, target: int) -> np.ndarray:
        return tree.path(pred[i_leaf], target)[::-1]  # target → leaf

    shoulder_a = int(np.argmin(dist[h] + dist[a] + dist[c]))
    shoulder_b = int(np.argmin(dist[h] + dist[b] + dist[c]))
    neck = shoulder_a if dist[h][shoulder_a] <= dist[h][shoulder_b] else shoulder_b
    head_tip = nodes[L[h]]
    leg_paths = {c: path_between(c, pelvis), d: path_between(d, pelvis)}
    feet_mid = _feet_mid(nodes, [leg_paths[c], leg_paths[d]], head_tip)
    if up is not None:
        up_v, up_name = _unit(np.asarray(up, float)), axis_name(up)
    else:
        up_v, up_name, up_source = _body_up(head_tip, nodes[neck], feet_mid)
    fw, fw_name, fw_source = _body_forward(
        tree, points, vertex_node, leg_paths, up_v, head_tip, nodes[neck],
        _unit(nodes[L[a]] - nodes[L[b]]), forward, forward_source)
    left_v = _unit(np.cross(up_v, fw))

    # --- left / right --------------------------------------------------------------------
    # decided near the shoulders and hips (a quarter of the way along each limb), so that
    # crossed arms or legs do not swap sides
    def side_point(x, start):
        return _along(nodes[path_between(x, start)], 0.25)

    if np.dot(side_point(a, shoulder_a) - side_point(b, shoulder_b), left_v) < 0:
        a, b = b, a
        shoulder_a, shoulder_b = shoulder_b, shoulder_a
    if np.dot(side_point(c, pelvis) - side_point(d, pelvis), left_v) < 0:
        c, d = d, c
    paths = {
        "torso": tree.path(csg_pred(tree, pelvis), neck),
        "head": path_between(h, neck),
        "LeftArm": path_between(a, shoulder_a),
        "RightArm": path_between(b, shoulder_b),
        "LeftLeg": path_between(c, pelvis),
        "RightLeg": path_between(d, pelvis),
    }
    return Body(head=L[h], hands=(L[a], L[b]), feet=(L[c], L[d]), pelvis=pelvis, neck=neck,
                shoulders=(shoulder_a, shoulder_b), paths=paths, up=up_v, forward=fw,
                left=left_v, up_axis=up_name, forward_axis=fw_name, up_source=up_source,
                forward_source=fw_source, cost=cost,
                features={k2: float(v) for k2, v in f.items()}, extremities=k)


def _best_naming(tree: Tree, leaves: list[int], dist: np.ndarray, up):
    """The cheapest naming of five of the ``leaves`` as head, two hands and two feet
    (:func:`naming_score`); returns ``(cost, h, a, b, c, d, features, pelvis)`` with
    indices into ``leaves``. Raises NotHumanError when none is a human, or the cheapest
    costs more than MAX_COST."""
    k = len(leaves)
    M = dist[:, leaves]
    best = None
    reasons = []
    for subset in itertools.combinations(range(k), 5):
        for h in subset:
            rest = [x for x in subset if x != h]
            for pair in itertools.combinations(rest, 2):
                a, b = pair
                c, d = [x for x in rest if x not in pair]
                f = _naming_features(M, h, a, b, c, d)
                if f is None:
                    continue
                cost, reason, pelvis, neck = naming_score(tree, M, dist, leaves, subset,
                                                          (h, a, b, c, d), f, up)
                cand = (cost, reason, subset, h, a, b, c, d, f, pelvis, neck)
                if reason is not None:
                    reasons.append((cost, reason))
                if best is None or (reason is None, -cost) > (best[1] is None, -best[0]):
                    best = cand
    if best is not None and best[1] is None and best[0] > MAX_COST:
        best = (best[0], f"its proportions are far from a human's (cost {best[0]:.0f})",
                *best[2:])
    if best is None or best[1] is not None:
        why = best[1] if best is not None else min(reasons)[1] if reasons else "no naming gives a head, two arms and two legs"
        if k == 5:
            raise NotHumanError(f"not a recognizable human: found 5 extremities but {why}")
        raise NotHumanError(f"not a recognizable human: found {k} extremities, expected 5 "
                            f"(no five of them read as head, hands and feet: {why})")
    cost, _, _, h, a, b, c, d, f, pelvis, _ = best
    return cost, h, a, b, c, d, f, pelvis


def _along(pts: np.ndarray, frac: float) -> np.ndarray:
    """The point ``frac`` of the way along the polyline ``pts`` (K, 3), by arc length."""
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    return np.array([np.interp(frac * s[-1], s, pts[:, i]) for i in range(3)])


def _feet_mid(nodes: np.ndarray, leg_paths: list[np.ndarray], head_tip: np.ndarray):
    """Where the body stands: a standing body's head is above its ankles, not above its
    toes, so up is measured from the legs' paths at 80 % of the way from the pelvis to the
    toe tips (their midpoint; with one leg raised — a dancer — the standing one's)."""
    lower = [_along(nodes[p], 0.8).tolist() for p in leg_paths]
    feet_mid = np.mean(lower, axis=0)
    rough = _unit(head_tip - feet_mid)
    drop = float(np.dot(np.subtract(*lower), rough))
    if abs(drop) > 0.08 * float(np.linalg.norm(head_tip - feet_mid)):
        feet_mid = np.asarray(lower[1] if drop > 0 else lower[0])
    return feet_mid


def _body_up(head_tip, neck, feet_mid):
    """Up read on the curve skeleton: feet to head tip, snapped to an axis within
    SNAP_DEGREES; a head branch ending far off the body's line (an elephant's trunk, a
    head bent forward on a long neck: over 20 degrees off feet to neck) would tilt that,
    so then up is measured to the neck. Returns ``(unit up, axis name or None, source)``."""
    raw = _unit(head_tip - feet_mid)
    up_source = "feet to head"
    to_neck = _unit(neck - feet_mid)
    if float(np.dot(raw, to_neck)) < np.cos(np.radians(20.0)):
        raw, up_source = to_neck, "feet to neck"
    up_v, up_name = snap_axis(raw)
    return up_v, up_name, up_source


def _body_forward(tree, points, vertex_node, leg_paths, up_v, head_tip, neck, hand_line,
                  forward, forward_source):
    """The facing perpendicular to ``up_v``: a forced ``forward`` (made perpendicular);
    else a head branch reaching out in front of the neck by over 15 % of the height (a
    trunk, a snout); else the feet and knees (:func:`_facing`). Snapped to an axis when
    one is near. Returns ``(unit forward, axis name or None, source)``."""
    if forward is not None:
        fw = np.asarray(forward, float) - np.dot(forward, up_v) * up_v
        if np.linalg.norm(fw) < 1e-6:
            raise NotHumanError("the forced forward axis is parallel to the up axis")
        fw, fw_source = _unit(fw), forward_source
    else:
        # a head branch reaching far out in front of the neck (a trunk, a snout) faces
        # the way the character does; a human head tip sits above its neck
        reach = head_tip - neck
        reach = reach - np.dot(reach, up_v) * up_v
        body_h = float(np.ptp(points @ up_v))
        if np.linalg.norm(reach) > 0.15 * body_h:
            fw, fw_source = _unit(reach), "head branch"
        else:
            fw, fw_source = _facing(points, tree.owner[vertex_node], leg_paths, tree.nodes,
                                    up_v, hand_line)
    fw_snapped, fw_name = snap_axis(fw) if forward is None else (fw, axis_name(fw))
    if abs(np.dot(fw_snapped, up_v)) < 1e-9:
        fw = fw_snapped
    else:
        fw_name = None
    return fw, fw_name, fw_source


def csg_pred(tree: Tree, source: int) -> np.ndarray:
    return tree.distances([source])[1][0]


def _facing(points, owner_of_vertex, leg_paths, nodes, up, hand_line):
    """Facing direction perpendicular to ``up``; (unit vector, source description)."""
    height = float(np.ptp(points @ up))
    side = hand_line - np.dot(hand_line, up) * up
    depth = np.cross(up, _unit(side))  # front-back, either way: the feet's length
    votes = []
    knee_votes = []
    for path in leg_paths.values():
        mask = np.isin(owner_of_vertex, path[len(path) // 3:])
        if mask.sum() < 8:
            continue
        p = points[mask]
        y = p @ up
        sole = y.min()
        # bands relative to the leg's own height (sole to its junction), so that short or
        # long legs are read alike: 8.5 % of it is 4 % of a textbook body's height
        leg_h = max(float(nodes[path[0]] @ up) - sole, 0.2 * height)
        foot = p[y < sole + 0.085 * leg_h]
        shin = p[(y > sole + 0.17 * leg_h) & (y < sole + 0.34 * leg_h)]
        if len(foot) < 3 or len(shin) < 3:
            continue
        if np.ptp(np.percentile(foot @ depth, [5, 95])) >= FOOT_MIN_LENGTH * height:
            # a foot (not a stilt's pointed tip): the surface below the ankle sticks out
            v = foot.mean(0) - shin.mean(0)
            votes.append(v - np.dot(v, up) * up)
        # knee: the middle of the leg sits forward of the hip–ankle line when bent
        seg = nodes[path]
        mid = seg[len(seg) // 2] - 0.5 * (seg[0] + seg[-1])
        knee_votes.append(mid - np.dot(mid, up) * up)
    if len(votes) == 2:
        v0, v1 = votes
        if np.dot(v0, v1) > 0 and np.linalg.norm(v0 + v1) > 0.02 * height:
            return _unit(v0 + v1), "feet"
    elif len(votes) == 1 and np.linalg.norm(votes[0]) > 0.01 * height:
        return _unit(votes[0]), "feet"
    if len(knee_votes) == 2 and np.dot(*knee_votes) > 0 and \
            np.linalg.norm(knee_votes[0] + knee_votes[1]) > 0.02 * height:
        return _unit(knee_votes[0] + knee_votes[1]), "knees"
    # modelling convention: Y-up faces +Z, Z-up faces -Y; otherwise the axis most
    # perpendicular to up and to the shoulder line
    name = snap_axis(up)[1]
    if name in ("+y", "-y"):
        return np.array([0.0, 0.0, 1.0]), "convention"
    if name in ("+z", "-z"):
        return np.array([0.0, -1.0, 0.0]), "convention"
    return _unit(depth), "convention"
