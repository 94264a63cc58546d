"""Rules of the curve-skeleton joint placement (armature.skeleton.placement) on generated
surfaces and centre lines."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from armature.skeleton.placement import (
    INSIDE_DEPTH,
    Polyline,
    _inside_depth,
    _limb_middle,
    _neck_and_head,
    _Surface,
)

UP, FW, LF = np.eye(3)[1], np.eye(3)[2], np.eye(3)[0]


def _box_surface(half=(0.2, 0.1, 0.85), n=20000, seed=0) -> _Surface:
    """Points on the faces of an upright box torso 1.7 tall (lat, fwd, up half extents)."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(-1, 1, (n, 3)) * half
    k = rng.integers(0, 3, n)
    P[np.arange(n), k] = np.sign(rng.uniform(-1, 1, n)) * np.asarray(half)[k]
    P = P[:, [0, 2, 1]] + [0, half[2], 0]  # (lat, up, fwd) = (x, y, z)
    return _surface(P, np.zeros(n, int), np.zeros((0, 3)))


def test_a_joint_on_the_back_is_moved_inside():
    """A shoulder read on the back's surface comes to the middle half of the body's depth
    there; one inside stays where it is; the other coordinates never change."""
    s = _box_surface()
    on_back = np.array([0.15, 1.5, -0.1])
    q = _inside_depth(s, on_back)
    limit = 0.1 * INSIDE_DEPTH
    assert -limit - 0.01 <= q[2] <= -limit + 0.01, q
    assert np.allclose(q[:2], on_back[:2])
    inside = np.array([0.15, 1.5, 0.02])
    assert np.allclose(_inside_depth(s, inside), inside)
    far = np.array([3.0, 1.5, -0.1])  # no surface near: unchanged
    assert np.allclose(_inside_depth(s, far), far)


def test_straight_elbow_reading_ignores_a_kink():
    """An arm centre line with a sharp kink at 35 % of its length (as near a shoulder
    whose armpit the envelope filled): the bend reading takes the kink, the straight one
    the middle of the limb's surface between the joints."""
    p0, p1 = np.array([0.0, 1.4, 0.0]), np.array([0.6, 1.4, 0.0])
    kink = np.array([0.21, 1.25, 0.0])
    line = Polyline(np.array([p0, kink, p1]))
    rng = np.random.default_rng(1)
    t = rng.uniform(0, 1, 3000)
    ang = rng.uniform(0, 2 * np.pi, 3000)
    V = np.c_[0.6 * t, 1.4 + 0.04 * np.cos(ang), 0.04 * np.sin(ang)]  # a straight tube
    bent = _limb_middle(line, 0.0, line.length, p0, p1, V)
    straight = _limb_middle(line, 0.0, line.length, p0, p1, V, bend=False)
    assert np.linalg.norm(bent - kink) < 0.02
    assert np.linalg.norm(straight - [0.3, 1.4, 0.0]) < 0.02


def _surface(P, part, nodes) -> _Surface:
    return _Surface(P=P, part=part, y=P @ UP, floor=0.0, H=float(np.ptp(P @ UP)), up=UP,
                    fw=FW, lf=LF, verts=P, faces=np.zeros((0, 3), int),
                    vpart=part, nodes=nodes)


def test_a_head_on_the_shoulders_with_ears():
    """A bunny-like body: a ball head wider than the torso sitting straight on it (no
    narrower neck), two long ears on top, and a head branch that ends in one ear (the
    curve skeleton took it for the head's tip). The neck is at the head's base on the
    midline, not in the ear (measured before: 43 % of the height too high, 20 % aside)."""
    rng = np.random.default_rng(2)

    def box(lo, hi, n):
        return rng.uniform(lo, hi, (n, 3))

    torso = box([-0.14, 0.0, -0.1], [0.14, 0.45, 0.1], 6000)
    arms = box([-0.45, 0.30, -0.06], [0.45, 0.45, 0.06], 4000)
    d = rng.normal(size=(8000, 3))
    ball = 0.19 * d / np.linalg.norm(d, axis=1)[:, None] * [2.0, 1.0, 1.0] + [0, 0.64, 0]
    ears = np.vstack([box([x - 0.04, 0.78, -0.02], [x + 0.04, 1.0, 0.02], 1500)
                      for x in (-0.2, 0.2)])
    P = np.vstack([torso, arms, ball, ears])
    part = np.r_[np.zeros(len(torso) + len(arms), int), np.ones(len(ball) + len(ears), int)]
    nodes = np.array([[0.0, 0.45, 0.0], [0.2, 1.0, 0.0]])
    body = SimpleNamespace(paths={"head": np.array([0, 1])}, neck=0)
    neck, head, _, neck_h = _neck_and_head(_surface(P, part, nodes), body, 0.39, 0.0)
    assert 0.38 < neck_h < 0.48, neck_h
    assert neck_h < head[1] < 0.55, head
    assert abs(neck[0]) < 0.03 and abs(head[0]) < 0.03, (neck, head)
