"""The BVH skeleton built from a recording: fixed bone lengths and a T-pose rest.

Rest pose (all rotations zero): Y up, the character faces +Z, its left is +X; the
spine goes up +Y, arms along ±X (palms down), legs straight down, feet forward.
Children of a branching joint (hips, chest) keep the body's own average layout around
that joint (e.g. hips a little below the pelvis centre), turned so the spine child is
exactly +Y and the left/right pair as close to ±X as it can be; the rotation fit at
such a joint then has small residuals.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .rotations import apply_t, dot, fit_branch, kabsch, normalize

_X, _Y, _Z = np.eye(3)
# Residual of the branch fit (degrees, 95th percentile) above which a child gets its own
# zero-length joint (see insert_branch_joints).
BRANCH_RESIDUAL_DEG = 0.5
# Tilt of a left/right line (degrees, 95th percentile) that fixed lengths would cause,
# above which the pair hangs from a girdle joint at its midpoint.
GIRDLE_LINE_DEG = 1.0
# The rest layout and the joint-insertion tests are statistics over the take; this many
# evenly spaced frames estimate them as well as all of a long take, at a fixed cost.
MAX_FIT_FRAMES = 3000
_CHAIN = {"Spine", "Chest", "Neck", "Head"}
_ARM = ("Collar", "Shoulder", "Elbow", "Wrist", "Hand", "HandTip")
# Direction a hinge's far bone takes when the hinge bends, in the T-pose, by the name of
# the hinge joint: elbows bend forward (+Z, palms down), wrists palm-down (-Y),
# knees backward (-Z).
_FLEX = {"Elbow": _Z, "Wrist": -_Y, "Knee": -_Z, "Neck": _Z, "Head": _Z, "Chest": _Z,
         "Spine": _Z}


def side_of(name: str) -> tuple[float, str]:
    """(+1, rest) for a Left joint, (-1, rest) for Right, (0, name) otherwise."""
    for prefix, s in (("Left", 1.0), ("Right", -1.0)):
        if name.startswith(prefix) and len(name) > len(prefix):
            return s, name[len(prefix):]
    return 0.0, name


def rule_direction(name: str) -> np.ndarray | None:
    """T-pose direction of the bone ending at joint ``name`` (from its parent), if known."""
    s, base = side_of(name)
    if s == 0:
        if base in _CHAIN:
            return _Y.copy()
        if base == "Nose":
            return _Z.copy()
        return None
    if base in _ARM:
        return s * _X
    if base == "Thumb":
        return normalize(np.array([s, 0.0, 1.0]))
    if base == "Hip":
        return s * _X
    if base in ("Knee", "Ankle"):
        return -_Y
    if base in ("Foot", "Toe"):
        return _Z.copy()
    if base == "Eye":
        return normalize(np.array([s * 0.5, 0.5, 0.5]))
    if base == "Ear":
        return normalize(np.array([s, 0.0, -0.5]))
    return None


def flex_direction(name: str, bone: np.ndarray) -> np.ndarray:
    """Unit direction ⊥ ``bone`` that the next bone takes when hinge ``name`` bends."""
    base = side_of(name)[1]
    d = _FLEX.get(base, _Z)
    p = d - (d @ bone) * bone
    if np.linalg.norm(p) < 1e-6:
        p = _Y - (_Y @ bone) * bone
    return normalize(p)


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """Weighted median of 1-D ``values`` (positive total weight required)."""
    order = np.argsort(values)
    v, w = values[order], weights[order]
    c = np.cumsum(w)
    return float(v[np.searchsorted(c, 0.5 * c[-1])])


@dataclass
class Rig:
    """BVH skeleton of a recording, joints in depth-first order.

    source:    (J,) index of each rig joint in the recording's joints.
    parents:   (J,) parent index in rig order, -1 for the root.
    offsets:   (J, 3) rest offsets in metres (root: zero).
    lengths:   (J,) bone length to the parent, metres (root: 0).
    end_sites: leaf index -> (3,) End Site offset, metres.
    """

    names: list[str]
    source: np.ndarray
    parents: np.ndarray
    offsets: np.ndarray
    lengths: np.ndarray
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    dropped: list[str] = field(default_factory=list)
    branch_joints: set[int] = field(default_factory=set)
    girdles: set[int] = field(default_factory=set)
    #: per rig joint, the recording joints whose mean is its position: one, or the
    #: left/right pair of a girdle (:func:`rig_track`)
    columns: list[tuple[int, ...]] = field(default_factory=list)

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def ends(self, k: int) -> list[tuple[int, np.ndarray]]:
        """Joints that show where child ``k`` of a branching joint points, each with its
        rest vector from that branching joint: ``k`` itself, the only child of a
        zero-length joint, or both sides of a girdle."""
        if k in self.girdles:
            return [(c, self.offsets[k] + self.offsets[c]) for c in self.children(k)]
        if k in self.branch_joints:
            c = self.children(k)[0]
            return [(c, self.offsets[c])]
        return [(k, self.offsets[k])]


def primary_child(names: list[str], kids: list[int]) -> int | None:
    """Position in ``kids`` of the spine/neck continuation (or the hand), if any."""
    return next((i for i, c in enumerate(kids) if side_of(names[c])[1] in _CHAIN | {"Hand"}),
                None)


def depth_first(parents: np.ndarray, keep: np.ndarray, root_hint: int) -> tuple[list[int], np.ndarray]:
    """Depth-first order of the kept joints and their parents in that order.

    A joint that is not kept is bypassed (its children hang from its nearest kept
    ancestor); extra roots hang from the main root.
    """
    J = len(parents)

    def kept_parent(j: int) -> int:
        p = int(parents[j])
        while p >= 0 and not keep[p]:
            p = int(parents[p])
        return p

    par = np.array([kept_parent(j) if keep[j] else -2 for j in range(J)])
    roots = [j for j in range(J) if keep[j] and par[j] == -1]
    root = root_hint if root_hint in roots else roots[0]
    for r in roots:
        if r != root:
            par[r] = root
    order: list[int] = []
    stack = [root]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed([c for c in range(J) if par[c] == j]))
    pos = {j: i for i, j in enumerate(order)}
    new_par = np.array([-1 if par[j] < 0 else pos[par[j]] for j in order], dtype=np.int64)
    return order, new_par


def bone_lengths(samples: np.ndarray, conf: np.ndarray, order: list[int], parents: np.ndarray,
                 fallback: np.ndarray) -> np.ndarray:
    """Robust length of every rig bone: weighted median over the recording's samples.

    samples: (S, Jsrc, 3) raw positions, conf (S, Jsrc) levels (0/1/2). Samples where both
    ends are tracked weigh 1, those with an inferred end 0.2; bones never seen with both
    ends present fall back to the median over the filled track ``fallback`` (F, J, 3).
    """
    L = np.zeros(len(order))
    for j in range(1, len(order)):
        a, b = order[j], order[parents[j]]
        ok = (conf[:, a] > 0) & (conf[:, b] > 0)
        if ok.any():
            d = np.linalg.norm(samples[ok, a] - samples[ok, b], axis=-1)
            w = np.where((conf[ok, a] == 2) & (conf[ok, b] == 2), 1.0, 0.2)
            L[j] = weighted_median(d, w)
        else:
            L[j] = float(np.median(np.linalg.norm(fallback[:, j] - fallback[:, parents[j]],
                                                  axis=-1)))
    return L


def symmetrize(names: list[str], lengths: np.ndarray) -> np.ndarray:
    """Average the lengths of Left/Right bone pairs."""
    out = lengths.copy()
    idx = {n: i for i, n in enumerate(names)}
    for n, i in idx.items():
        if n.startswith("Left") and "Right" + n[4:] in idx:
            k = idx["Right" + n[4:]]
            out[i] = out[k] = 0.5 * (lengths[i] + lengths[k])
    return out


def _align_to_rules(m: np.ndarray, rules: np.ndarray, primary: int | None) -> np.ndarray:
    """Turn the layout ``m`` (n, 3) as close as possible to ``rules``, primary exactly."""
    from scipy.spatial.transform import Rotation

    w = np.ones(len(m))
    if primary is not None:
        w[primary] = np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        R, _ = Rotation.align_vectors(rules, m, weights=w)
    return R.apply(m)


def rest_directions(names: list[str], parents: np.ndarray, track: np.ndarray,
                    weight: np.ndarray) -> np.ndarray:
    """(J, 3) unit rest direction of each bone (parent -> joint); row 0 (root) is zero.

    Known joints follow :func:`rule_direction`; children of a branching joint get the
    body's average layout (a weighted Procrustes mean over frames) aligned to the rules;
    joints with no rule get their average direction in the root's frame.
    """
    J = len(names)
    dirs = np.zeros((J, 3))
    rules = [rule_direction(n) for n in names]
    children = [list(np.flatnonzero(parents == j)) for j in range(J)]
    obs = normalize(track - track[:, np.maximum(parents, 0)])  # (F, J, 3), root row junk

    # the root's frame, for joints without a rule
    rc = [c for c in children[0] if rules[c] is not None]
    if len(rc) >= 2:
        B = kabsch(np.array([rules[c] for c in rc]), obs[:, rc], weight[:, rc])
    else:
        B = np.broadcast_to(np.eye(3), (len(track), 3, 3))
    for j in range(1, J):
        if rules[j] is None:
            local = apply_t(B, obs[:, j])  # Bᵀ d
            m = normalize(np.nansum(local * weight[:, j, None], axis=0))
            rules[j] = m if np.linalg.norm(m) > 0 else _Y.copy()
        dirs[j] = rules[j]

    for p in range(J):
        kids = children[p]
        if len(kids) < 2:
            continue
        r = np.array([dirs[c] for c in kids])
        target = r.copy()
        primary = primary_child(names, kids)
        d, w = obs[:, kids], weight[:, kids]
        for _ in range(3):
            R = fit_branch(r, d, w, primary)
            local = apply_t(R, d)  # Rᵀ d per child
            m = normalize(np.sum(local * w[..., None], axis=0))
            r = _align_to_rules(m, target, primary)
        dirs[kids] = r
    return dirs


def build_rig(names_src: list[str], parents_src: np.ndarray, samples: np.ndarray,
              conf: np.ndarray, track: np.ndarray, weight: np.ndarray,
              symmetric: bool = False) -> tuple[Rig, np.ndarray, np.ndarray]:
    """Rig of the recording; returns (rig, track in rig order, weights in rig order).

    samples/conf: the raw samples (for bone lengths); track/weight: the filled,
    gridded positions (F, Jsrc, 3) and their weights.
    """
    keep = np.all(np.isfinite(track), axis=(0, 2))
    root_hint = names_src.index("Hips") if "Hips" in names_src else 0
    if not keep[root_hint]:
        keep[root_hint] = False
    order, parents = depth_first(parents_src, keep, root_hint)
    names = [names_src[j] for j in order]
    tr = track[:, order]
    wt = weight[:, order]
    rows = sample_rows(len(tr))
    # a statistic over the take: evenly spaced frames estimate it as well as all of a
    # long take (the median of 3,000 samples), at a fixed cost
    keep_s = sample_rows(len(samples))
    L = bone_lengths(samples[keep_s], conf[keep_s], order, parents, tr[rows])
    if symmetric:
        L = symmetrize(names, L)
    dirs = rest_directions(names, parents, tr[rows], wt[rows])
    offsets = dirs * L[:, None]
    J = len(names)
    end_sites = {}
    for j in range(J):
        if not np.any(parents == j) and j > 0:
            end_sites[j] = dirs[j] * max(0.5 * L[j], 0.03)
    rig = Rig(names, np.array(order), parents, offsets, L, end_sites,
              [names_src[j] for j in range(len(names_src)) if not keep[j]],
              columns=[(j,) for j in order])
    return insert_branch_joints(rig, tr, wt)


def rig_track(rig: Rig, track: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(positions (F, J, 3), weights (F, J)) in rig order from the recording's track and
    weights (F, Jsrc, ·): the values :func:`build_rig` returns, for any block of frames."""
    if all(len(c) == 1 for c in rig.columns):
        idx = [c[0] for c in rig.columns]
        return track[:, idx], weight[:, idx]
    tr = np.empty((len(track), len(rig.columns), 3))
    wt = np.empty((len(track), len(rig.columns)))
    for j, c in enumerate(rig.columns):
        if len(c) == 1:
            tr[:, j], wt[:, j] = track[:, c[0]], weight[:, c[0]]
        else:  # as insert_branch_joints computes a girdle's
            tr[:, j] = 0.5 * (track[:, c[0]] + track[:, c[1]])
            wt[:, j] = np.minimum(weight[:, c[0]], weight[:, c[1]])
    return tr, wt


def branch_joint_name(names: list[str], child: str) -> str:
    """Readable name of the zero-length joint inserted above ``child``."""
    side = "Left" if child.startswith("Left") else "Right" if child.startswith("Right") else ""
    base = side_of(child)[1]
    name = {"Shoulder": f"{side}Collar", "Hip": f"{side}Pelvis"}.get(base, f"{child}Root")
    while name in names:
        name += "Root"
    return name


def sample_rows(n: int, at_most: int = MAX_FIT_FRAMES) -> np.ndarray:
    """Evenly spaced frame indices (all of them for a short take)."""
    return np.arange(n) if n <= at_most else np.linspace(0, n - 1, at_most).astype(np.int64)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(dot(normalize(a), normalize(b)), -1.0, 1.0)))


def insert_branch_joints(rig: Rig, track: np.ndarray, weight: np.ndarray,
                         max_residual_deg: float = BRANCH_RESIDUAL_DEG,
                         max_line_deg: float = GIRDLE_LINE_DEG
                         ) -> tuple[Rig, np.ndarray, np.ndarray]:
    """Add joints where one rotation per BVH joint cannot follow a branching joint's
    children; returns (rig, track, weight) with the new joints' rows.

    A rotation at a branching joint moves its children rigidly, but a shrug moves a
    shoulder relative to the neck, and Kinect v1 hangs the head and both shoulders from
    one joint whose distances to them vary a lot. Two remedies, chosen from the data:

    * girdle: when the left/right pair's line (shoulder line, hip line) would tilt by more
      than ``max_line_deg`` (95th percentile) because the two bone lengths are fixed, the
      pair hangs from a joint at its midpoint (``ShoulderGirdle``, ``HipGirdle``) with the
      two bones exactly opposite, so the line's direction is reproduced whatever the
      lengths;
    * zero-length joint: when the branch fit leaves another child more than
      ``max_residual_deg`` off, a zero-length joint goes between (``LeftCollar`` above a
      shoulder, ``LeftPelvis`` above a hip, ``<child>Root`` otherwise); its small
      rotation carries exactly what the fit misses.
    """
    names = rig.names
    full_track, full_weight = track, weight
    rows = sample_rows(len(track))
    track, weight = track[rows], weight[rows]
    girdles: list[tuple[int, int, int]] = []
    collars: list[int] = []
    for p in range(len(names)):
        kids = rig.children(p)
        if len(kids) < 2:
            continue
        primary = primary_child(names, kids)
        in_pair: set[int] = set()
        for lft in kids:
            if not names[lft].startswith("Left"):
                continue
            rgt = next((k for k in kids if names[k] == "Right" + names[lft][4:]), None)
            if rgt is None:
                continue
            model = (rig.lengths[lft] * normalize(track[:, lft] - track[:, p])
                     - rig.lengths[rgt] * normalize(track[:, rgt] - track[:, p]))
            err = _angle_deg(model, track[:, lft] - track[:, rgt])
            if np.percentile(err, 95) > max_line_deg:
                girdles.append((p, lft, rgt))
                in_pair |= {lft, rgt}
        rest = normalize(rig.offsets[kids])
        obs = normalize(track[:, kids] - track[:, p, None])
        G = fit_branch(rest, obs, np.minimum(weight[:, kids], weight[:, p, None]), primary)
        got = np.matmul(rest, np.swapaxes(G, 1, 2))
        err = np.degrees(np.arccos(np.clip(dot(got, obs), -1, 1)))
        p95 = np.percentile(err, 95, axis=0)
        collars += [c for i, c in enumerate(kids) if i != primary and c not in in_pair
                    and p95[i] > max_residual_deg]
    track, weight = full_track, full_weight
    if not girdles and not collars:
        return rig, track, weight

    # new joints are appended, then everything is put back in depth-first order
    J = len(names)
    all_names = list(names)
    parent = list(rig.parents)
    offsets = list(rig.offsets)
    lengths = list(rig.lengths)
    source = list(rig.source)
    columns = list(rig.columns)
    cols = [track[:, j] for j in range(J)]
    wcols = [weight[:, j] for j in range(J)]
    kind: dict[int, str] = {}
    for c in collars:
        p = int(rig.parents[c])
        n = len(all_names)
        all_names.append(branch_joint_name(all_names, names[c]))
        parent.append(p)
        parent[c] = n
        offsets.append(np.zeros(3))
        lengths.append(0.0)
        source.append(rig.source[p])
        columns.append(rig.columns[p])
        cols.append(track[:, p])
        wcols.append(weight[:, p])
        kind[n] = "collar"
    for p, lft, rgt in girdles:
        n = len(all_names)
        base = side_of(names[lft])[1]
        gname = f"{base}Girdle"
        while gname in all_names:
            gname += "Root"
        mid = 0.5 * (track[:, lft] + track[:, rgt])
        wmid = np.minimum(weight[:, lft], weight[:, rgt])
        good = wmid >= 0.5 if np.any(wmid >= 0.5) else np.ones(len(wmid), dtype=bool)
        half = 0.5 * float(np.median(np.linalg.norm(track[good, lft] - track[good, rgt], axis=-1)))
        reach = float(np.median(np.linalg.norm(mid[good] - track[good, p], axis=-1)))
        lateral = normalize(rig.offsets[lft] - rig.offsets[rgt])
        all_names.append(gname)
        parent.append(p)
        parent[lft] = parent[rgt] = n
        offsets.append(normalize(rig.offsets[lft] + rig.offsets[rgt]) * reach)
        lengths.append(reach)
        offsets[lft], offsets[rgt] = lateral * half, -lateral * half
        lengths[lft] = lengths[rgt] = half
        source.append(rig.source[p])
        columns.append(rig.columns[lft] + rig.columns[rgt])
        cols.append(mid)
        wcols.append(wmid)
        kind[n] = "girdle"
    order, new_par = depth_first(np.array(parent), np.ones(len(all_names), dtype=bool), 0)
    pos = {j: i for i, j in enumerate(order)}
    out = Rig([all_names[j] for j in order], np.array([source[j] for j in order]), new_par,
              np.array([offsets[j] for j in order]), np.array([lengths[j] for j in order]),
              {pos[j]: v for j, v in rig.end_sites.items()}, rig.dropped,
              {pos[j] for j, k in kind.items() if k == "collar"},
              {pos[j] for j, k in kind.items() if k == "girdle"},
              [columns[j] for j in order])
    return out, np.stack([cols[j] for j in order], axis=1), np.stack([wcols[j] for j in order],
                                                                      axis=1)
