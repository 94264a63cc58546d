"""Separate pieces of a character bound the way an artist binds them: a piece that one bone
runs through, or that no bone runs through (an eye, a button, a plate of armour, a crown),
follows one joint rigidly; a piece that bends at a joint (a sleeve over the elbow, a leg
in one piece, a body) keeps the smooth weights.

Counted on the 22 development characters' own rigs: of 299 pieces no bone runs through,
296 are bound rigidly to one joint by their artist; of the 122 pieces that one joint's
bones run through with every other joint's below 5 % of it, 102 are rigid.

A piece is the set of vertices joined by faces (after welding coincident vertices). What
runs through it is read from its generalized winding number at samples along every bone
(|w| > 0.5: inside; robust to the piece being open), giving for each piece and joint the
length of the joint's bones inside the piece (``inside``, input units). For the piece's
main joint ``m`` (the most length inside):

- nothing inside: rigid to the joint its *host* is bound to — the joint of the nearest
  vertex of a piece something runs through (an eye takes the head it sits in; an ear
  plate the head it is fixed on, not the arm it hangs above); when the votes split between
  two branches (a collar on both shoulders), their common ancestor (:func:`host_joint`);
- rigid to ``m`` when no other joint has more than RIGID_RATIO of m's length inside, no
  child of ``m`` has more than CHILD_SHARE of its own bones inside (that piece would hold
  a joint of m's: a hand at the end of a forearm piece), and the piece does not reach far
  beyond the bone: its points' 95th-percentile distance from m's bones is at most REACH
  times their median (long hair around the head bone that hangs down the back and over the
  shoulders lies on the body it should follow; a helmet or a bracer wraps its bone);
- otherwise smooth.

Development set (score_skin.py, mean / p95 % of height) for the thresholds: RIGID_RATIO
0.3 / 0.35 / 0.4 / 0.6 / 0.8 → 0.43/2.24, 0.42/2.23, 0.44/2.34, 0.44/2.33, 1.30/6.04 (0.8
binds whole bodies to one joint); CHILD_SHARE 0 (off) / 0.2 / 0.5 at RIGID_RATIO 0.4:
0.45/2.36, 0.44/2.34, 0.45/2.36; REACH off / 2 / 3 / 4: 0.42/2.22, 0.39/2.04, 0.39/2.04,
0.42/2.22 (long hair rigid on the head: raylib_girl 1.28 % against 0.63); a split host
vote to the common ancestor (SPLIT_VOTE 0.4 / 0.6 / 0.8 alike) against the first joint of
the tie: 0.38/1.95 against 0.39/2.04 (the adventurer's collar and belt: 0.50 → 0.30). Copying the host's weights vertex by vertex onto a piece
nothing runs through (instead of binding it rigidly) cost 0.02-0.04 %; a rule that
makes a piece smooth as soon as it holds a joint with bone on both sides put a bunny's
head (whose neck is inside it) on its shoulders (0.56 → 2.46 %).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

RIGID_RATIO = 0.35
#: A hosted piece whose second most voted joint has more than this share of the first's
#: votes, on another branch of the skeleton, follows their common ancestor.
SPLIT_VOTE = 0.6
#: Pieces of more triangles than this are tested with the fast winding numbers.
FAST_FACES = 2000
CHILD_SHARE = 0.2
REACH = 3.0

_kernels: dict = {}


def _jit():
    if not _kernels:
        import numba

        _kernels["gwn"] = numba.njit(cache=True, nogil=True)(_piece_winding_py)
    return _kernels["gwn"]


def _piece_winding_py(P, tri, tlab, npieces, lo, hi):
    """(N, pieces) winding number of each piece at each point, exact (van Oosterom–
    Strackee); 0 where the point lies outside the piece's bounding box (an inside test
    only needs the box)."""
    n = P.shape[0]
    out = np.zeros((n, npieces))
    inbox = np.zeros((n, npieces), dtype=np.bool_)
    for i in range(n):
        for p in range(npieces):
            inbox[i, p] = (lo[p, 0] <= P[i, 0] and P[i, 0] <= hi[p, 0]
                           and lo[p, 1] <= P[i, 1] and P[i, 1] <= hi[p, 1]
                           and lo[p, 2] <= P[i, 2] and P[i, 2] <= hi[p, 2])
    for t in range(tri.shape[0]):
        p = tlab[t]
        for i in range(n):
            if not inbox[i, p]:
                continue
            ax = tri[t, 0, 0] - P[i, 0]
            ay = tri[t, 0, 1] - P[i, 1]
            az = tri[t, 0, 2] - P[i, 2]
            bx = tri[t, 1, 0] - P[i, 0]
            by = tri[t, 1, 1] - P[i, 1]
            bz = tri[t, 1, 2] - P[i, 2]
            cx = tri[t, 2, 0] - P[i, 0]
            cy = tri[t, 2, 1] - P[i, 1]
            cz = tri[t, 2, 2] - P[i, 2]
            la = np.sqrt(ax * ax + ay * ay + az * az)
            lb = np.sqrt(bx * bx + by * by + bz * bz)
            lc = np.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
            den = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
                   + (bx * cx + by * cy + bz * cz) * la + (cx * ax + cy * ay + cz * az) * lb)
            out[i, p] += np.arctan2(det, den) / (2.0 * np.pi)
    return out


@dataclass
class PieceBinding:
    """What :func:`bind_pieces` decided: ``rigid`` {piece: joint} (with ``hosted`` the
    pieces nothing runs through), ``smooth`` the pieces that keep smooth weights, and the
    piece of every vertex (``labels``)."""

    labels: np.ndarray
    count: int
    rigid: dict = field(default_factory=dict)
    hosted: set = field(default_factory=set)
    smooth: list = field(default_factory=list)


def inside_lengths(vertices, faces, labels, count, a, b, owner, num_joints, samples=16):
    """(pieces, J): the length of each joint's bones inside each piece (input units).

    Each piece's winding number is evaluated only at the bone samples inside its bounding
    box: exactly (:func:`_piece_winding_py`) for small pieces, through the fast winding
    field (:class:`armature.mesh.winding.WindingField`) for pieces of more than
    FAST_FACES triangles (a body of 60k triangles at ~300 samples: 1.6 s exact, ~20 ms)."""
    from armature.mesh.winding import WindingField

    t = (np.arange(samples) + 0.5) / samples
    P = np.ascontiguousarray((a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(-1, 3))
    share = np.repeat(np.linalg.norm(b - a, axis=1) / samples, samples)
    joint = np.repeat(owner, samples)
    lo = np.full((count, 3), np.inf)
    hi = np.full((count, 3), -np.inf)
    for k in range(3):
        np.minimum.at(lo[:, k], labels, vertices[:, k])
        np.maximum.at(hi[:, k], labels, vertices[:, k])
    flab = labels[faces[:, 0]]
    nfaces = np.bincount(flab, minlength=count)
    big = nfaces > FAST_FACES
    w = np.zeros((len(P), count))
    small = ~big[flab]
    if small.any():
        # the small pieces: one exact pass (pieces renumbered so the kernel's arrays stay
        # as small as they are few)
        ids = np.flatnonzero(~big)
        renum = np.full(count, -1, dtype=np.int64)
        renum[ids] = np.arange(len(ids))
        ws = _jit()(P, np.ascontiguousarray(vertices[faces[small]]), renum[flab[small]],
                    len(ids), lo[ids], hi[ids])
        w[:, ids] = ws
    for p in np.flatnonzero(big):
        inbox = np.all((P >= lo[p]) & (P <= hi[p]), axis=1)
        if inbox.any():
            w[inbox, p] = WindingField(vertices, faces[flab == p])(P[inbox])
    inside = np.abs(w) > 0.5
    L = np.zeros((count, num_joints))
    for p in range(count):
        L[p] = np.bincount(joint[inside[:, p]], weights=share[inside[:, p]], minlength=num_joints)
    return L


def reach(points, a, b, bones) -> float:
    """How far a piece reaches beyond its bone: the 95th percentile of its points'
    distances from the ``bones`` (mask of segments) over their median."""
    ab = b[bones] - a[bones]
    den = np.maximum(np.einsum("sk,sk->s", ab, ab), 1e-300)
    t = np.clip(np.einsum("nsk,sk->ns", points[:, None] - a[bones][None], ab) / den, 0.0, 1.0)
    d = np.linalg.norm(points[:, None] - (a[bones][None] + t[..., None] * ab[None]), axis=2)
    d = d.min(axis=1)
    return float(np.percentile(d, 95) / max(float(np.median(d)), 1e-300))


def host_joint(votes: np.ndarray, parents: np.ndarray) -> int:
    """The joint a hosted piece follows from its vertices' votes (J,): the most voted,
    unless the runner-up has more than SPLIT_VOTE of the winner's votes on another
    branch — then their nearest common ancestor (a collar lying on both shoulders follows
    the chest, not whichever side happens to be counted first)."""
    order = np.argsort(-votes, kind="stable")
    top = int(order[0])
    if len(votes) < 2 or votes[order[1]] <= SPLIT_VOTE * votes[top]:
        return top
    other = int(order[1])
    line = [top]
    while parents[line[-1]] >= 0:
        line.append(int(parents[line[-1]]))
    j = other
    while j >= 0 and j not in line:
        j = int(parents[j])
    return top if j < 0 or j == other else j


def bind_pieces(W, vertices, faces, a, b, owner, parents, pieces=None) -> PieceBinding:
    """Bind the pieces of (vertices, faces) in place in the dense (V, J) weights ``W`` (see
    the module docstring). vertices are welded (pieces meet only through shared ones);
    pieces: (count, label of each vertex) when known
    (:func:`armature.mesh.proxy.vertex_components`)."""
    from armature.mesh.proxy import vertex_components

    J = len(parents)
    count, labels = pieces if pieces is not None else vertex_components(len(vertices), faces)
    out = PieceBinding(labels=labels, count=count)
    if count <= 1:
        out.smooth = [0]
        return out
    L = inside_lengths(vertices, faces, labels, count, a, b, owner, J)
    bone_length = np.bincount(owner, weights=np.linalg.norm(b - a, axis=1), minlength=J)
    parents = np.asarray(parents)
    carried = np.zeros(count, dtype=bool)
    for p in range(count):
        if L[p].max() <= 0:
            continue
        carried[p] = True
        order = np.argsort(-L[p], kind="stable")
        main = int(order[0])
        second = L[p, order[1]] if J > 1 else 0.0
        kids = np.flatnonzero(parents == main)
        holds_joint = bool(np.any(L[p, kids] > CHILD_SHARE * bone_length[kids]))
        if (second <= RIGID_RATIO * L[p, main] and not holds_joint
                and reach(vertices[labels == p], a, b, owner == main) <= REACH):
            out.rigid[p] = main
        else:
            out.smooth.append(p)
    for p, j in out.rigid.items():
        m = labels == p
        W[m] = 0.0
        W[m, j] = 1.0
    guests = np.flatnonzero(~carried[labels])
    if len(guests):
        hosts = np.flatnonzero(carried[labels])
        if len(hosts):
            from scipy.spatial import cKDTree

            _, i = cKDTree(vertices[hosts]).query(vertices[guests])
            vote = W[hosts[i]].argmax(axis=1)
        else:  # nothing runs through any piece: each follows its own majority
            vote = W[guests].argmax(axis=1)
        for p in np.unique(labels[guests]):
            sel = labels[guests] == p
            j = host_joint(np.bincount(vote[sel], minlength=J), parents)
            W[labels == p] = 0.0
            W[labels == p, j] = 1.0
            out.rigid[int(p)] = j
            out.hosted.add(int(p))
    return out
