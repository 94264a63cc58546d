"""Rules of the curve-skeleton joint placement (armature.skeleton.placement) on generated
surfaces and centre lines."""

from __future__ import annotations

import numpy as np

from armature.skeleton.placement import (
    INSIDE_DEPTH,
    Polyline,
    _inside_depth,
    _limb_middle,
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
    z = np.zeros(0)
    return _Surface(P=P, part=np.zeros(n, int), y=P @ UP, floor=0.0, H=2 * half[2],
                    up=UP, fw=FW, lf=LF, verts=P, faces=np.zeros((0, 3), int),
                    vpart=np.zeros(n, int), nodes=z.reshape(0, 3))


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
