"""Property tests of the rotation solver and the One Euro filter (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from armature.motion.filters import OneEuroParams, _alpha, affine_scan, one_euro
from armature.motion.rotations import (
    fill_unreliable_angles,
    fit_branch,
    kabsch,
    make_continuous,
    matrix_to_quat,
    normalize,
    steady_angle,
    swing,
    twist_angle,
)

finite = st.floats(-1.0, 1.0, allow_nan=False, width=64)
vec3 = arrays(np.float64, 3, elements=finite).filter(lambda v: np.linalg.norm(v) > 0.1)
seeds = st.integers(0, 2**31 - 1)


def _rot(seed: int, n: int = 1) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


@settings(max_examples=60, deadline=None)
@given(seed=seeds, n=st.integers(2, 6))
def test_kabsch_recovers_a_rotation_from_exact_directions(seed, n):
    rng = np.random.default_rng(seed)
    rest = normalize(rng.normal(size=(n, 3)))
    if np.linalg.matrix_rank(rest, tol=1e-3) < 2:
        return
    R = _rot(seed, 4)
    obs = np.einsum("fij,nj->fni", R, rest)
    got = kabsch(rest, obs, rng.uniform(0.1, 1.0, n))
    assert np.allclose(got, R, atol=1e-8)
    assert np.allclose(np.linalg.det(got), 1.0)


@settings(max_examples=60, deadline=None)
@given(seed=seeds)
def test_kabsch_is_a_proper_rotation_even_for_mirrored_data(seed):
    rng = np.random.default_rng(seed)
    rest = normalize(rng.normal(size=(4, 3)))
    obs = (rest * [-1, 1, 1])[None]  # a mirror image: no rotation can match it
    R = kabsch(rest, obs)
    assert np.allclose(R[0] @ R[0].T, np.eye(3), atol=1e-10)
    assert np.linalg.det(R[0]) == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(seed=seeds)
def test_branch_fit_keeps_the_primary_child_exact(seed):
    rng = np.random.default_rng(seed)
    rest = normalize(rng.normal(size=(3, 3)))
    R = _rot(seed, 5)
    obs = normalize(np.einsum("fij,nj->fni", R, rest) + rng.normal(0, 0.05, (5, 3, 3)))
    G = fit_branch(rest, obs, None, primary=1)
    assert np.allclose(np.einsum("fij,j->fi", G, rest[1]), obs[:, 1], atol=1e-9)
    # no rotation about the primary axis does better on the others
    def cost(Gf, f):
        return np.sum((np.einsum("ij,nj->ni", Gf, rest) * obs[f]).sum(1)[[0, 2]])
    for f in range(5):
        for th in np.linspace(-np.pi, np.pi, 73):
            spin = Rotation.from_rotvec(obs[f, 1] * th).as_matrix()
            assert cost(spin @ G[f], f) <= cost(G[f], f) + 1e-9
    # exact data: the full rotation comes back
    exact = np.einsum("fij,nj->fni", R, rest)
    assert np.allclose(fit_branch(rest, exact, None, primary=0), R, atol=1e-8)


@settings(max_examples=100, deadline=None)
@given(a=vec3, b=vec3)
def test_swing_is_the_minimal_rotation(a, b):
    a, b = normalize(a), normalize(b)
    S = swing(a, b[None])[0]
    assert np.allclose(S @ a, b, atol=1e-9)
    assert np.allclose(S @ S.T, np.eye(3), atol=1e-9) and np.linalg.det(S) == pytest.approx(1)
    angle = Rotation.from_matrix(S).magnitude()
    assert angle == pytest.approx(np.arccos(np.clip(a @ b, -1, 1)), abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(axis=vec3, ref=vec3, theta=st.floats(-3.1, 3.1))
def test_twist_angle_inverts_a_rotation_about_the_axis(axis, ref, theta):
    axis = normalize(axis)
    ref = ref - (ref @ axis) * axis
    if np.linalg.norm(ref) < 0.05:
        return
    ref = normalize(ref)
    target = Rotation.from_rotvec(axis * theta).apply(ref)
    assert twist_angle(ref, target[None], axis)[0] == pytest.approx(theta, abs=1e-7)


def test_unreliable_twist_is_interpolated_without_flips():
    t = np.arange(100) / 30.0
    true = np.unwrap(np.linspace(2.5, 4.0, 100))  # crosses ±π when wrapped
    wrapped = np.angle(np.exp(1j * true))
    reliable = np.ones(100, dtype=bool)
    reliable[40:60] = False
    noisy = wrapped.copy()
    noisy[40:60] = np.random.default_rng(0).uniform(-np.pi, np.pi, 20)  # garbage when straight
    got = fill_unreliable_angles(noisy, reliable, t)
    assert np.abs(np.diff(got)).max() < 0.05
    assert np.allclose(np.angle(np.exp(1j * (got - true))), 0, atol=1e-9)
    assert np.all(fill_unreliable_angles(noisy, np.zeros(100, bool), t) == 0)


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_quaternions_made_continuous(seed):
    flip = np.random.default_rng(seed).random(50) < 0.5
    smooth = Rotation.from_rotvec(np.linspace(0, 3, 50)[:, None] * [0, 0, 1]).as_quat()
    c = make_continuous(np.where(flip[:, None], -smooth, smooth))
    assert np.all(np.einsum("fi,fi->f", c[1:], c[:-1]) > 0)
    assert np.allclose(np.abs(np.einsum("fi,fi->f", c, smooth)), 1.0)  # same rotations


@settings(max_examples=50, deadline=None)
@given(seed=seeds, n=st.integers(1, 300))
def test_affine_scan_equals_the_loop(seed, n):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(0, 1, (n, 2)), rng.normal(size=(n, 2, 3))
    got = affine_scan(a[..., None], b)
    y = b[0].copy()
    assert np.allclose(got[0], y)
    for i in range(1, n):
        y = a[i, :, None] * y + b[i]
        assert np.allclose(got[i], y, atol=1e-9)


def _one_euro_loop(x, fps, p):
    out = np.empty_like(x)
    out[0] = x[0]
    vh = np.zeros(x.shape[1:])
    ad = _alpha(p.d_cutoff, fps)
    for i in range(1, len(x)):
        vh = ad * (x[i] - x[i - 1]) * fps + (1 - ad) * vh
        a = _alpha(p.min_cutoff + p.beta * np.linalg.norm(vh, axis=-1), fps)[..., None]
        out[i] = a * x[i] + (1 - a) * out[i - 1]
    return out


@settings(max_examples=25, deadline=None)
@given(seed=seeds, mc=st.floats(0.1, 5.0), beta=st.floats(0.0, 10.0))
def test_one_euro_equals_the_reference_recurrence(seed, mc, beta):
    x = np.cumsum(np.random.default_rng(seed).normal(0, 0.01, (120, 4, 3)), axis=0)
    p = OneEuroParams(mc, beta, 1.0)
    assert np.allclose(one_euro(x, 30.0, p), _one_euro_loop(x, 30.0, p), atol=1e-12)


def test_one_euro_smooths_stillness_and_follows_motion():
    rng = np.random.default_rng(0)
    still = np.ones((300, 1, 3)) + rng.normal(0, 0.01, (300, 1, 3))
    f = one_euro(still, 30.0)
    assert np.abs(f[60:] - 1).std() < 0.35 * np.abs(still[60:] - 1).std()
    t = np.arange(300) / 30.0
    moving = np.stack([1.0 * t, 0 * t, 0 * t], axis=1)[:, None]  # 1 m/s, no noise
    lag = np.abs(one_euro(moving, 30.0) - moving)[60:, 0, 0].max()
    assert lag < 0.04  # about 30 ms behind at 1 m/s


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_matrix_to_quat_matches_scipy(seed):
    R = Rotation.random(200, random_state=seed)
    # include the awkward half turns about each axis and the identity
    extra = Rotation.concatenate([Rotation.from_rotvec(np.pi * np.eye(3)), Rotation.identity(1)])
    R = Rotation.concatenate([R, extra])
    q = matrix_to_quat(R.as_matrix())
    ref = R.as_quat()
    assert np.allclose(np.abs(np.sum(q * ref, axis=1)), 1.0, atol=1e-12)


def test_steady_angle_follows_trusted_frames_and_bridges_the_rest():
    t = np.arange(120) / 30.0
    true = 1.5 * np.sin(2 * np.pi * 0.5 * t) + 2.8  # crosses ±π when wrapped
    raw = np.angle(np.exp(1j * true))
    trust = np.ones(120)
    assert np.allclose(steady_angle(raw, trust, t), np.unwrap(raw), atol=1e-5)
    # a straight limb for 20 frames: the reference there is noise, trust 0
    rng = np.random.default_rng(1)
    noisy = raw.copy()
    noisy[50:70] = rng.uniform(-np.pi, np.pi, 20)
    trust[50:70] = 0.0
    got = steady_angle(noisy, trust, t)
    assert np.abs(np.diff(got)).max() < 0.5  # no flip (π); the bridge is a phasor chord
    assert np.allclose(got[:50], np.unwrap(raw)[:50], atol=1e-4)
    # scattered, weakly trusted, noisy frames are pulled toward their neighbours
    trust[:] = 1.0
    odd = np.arange(30, 90, 4)
    noisy = raw.copy()
    noisy[odd] += rng.choice([-1, 1], len(odd)) * rng.uniform(1.5, 3.0, len(odd))
    trust[odd] = 0.3
    got = steady_angle(noisy, trust, t)
    err = np.abs(np.angle(np.exp(1j * (got - true))))[odd]
    assert err.max() < 0.25 * np.abs(np.angle(np.exp(1j * (noisy - true))))[odd].min()
    assert np.all(steady_angle(raw, np.zeros(120), t) == 0)
