"""Property tests of the rotation solver and the One Euro filter (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from armature.motion.filters import OneEuroParams, affine_scan, one_euro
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
    """The filter one frame at a time: the paper's recurrence with each low-pass step
    exact for straight lines between samples (first-order hold) and τ from the
    time-defined parameters."""
    def coef(tau):
        h = 1.0 / (tau * fps)
        a = np.exp(-h)
        return a, 1 - (1 - a) / h, (1 - a) / h - a

    out = np.empty_like(x)
    out[0] = x[0]
    vel = np.zeros_like(x)
    vel[1:] = np.diff(x, axis=0) * fps
    vh = vel[0].copy()
    ad = np.exp(-1.0 / (p.velocity_time * fps))  # the velocity is constant between samples
    for i in range(1, len(x)):
        vh = ad * vh + (1 - ad) * vel[i]
        tau = p.time_constant / (1.0 + np.linalg.norm(vh, axis=-1) / p.speed)
        a, b0, b1 = (c[..., None] for c in coef(tau))
        out[i] = a * out[i - 1] + b0 * x[i] + b1 * x[i - 1]
    return out


@settings(max_examples=25, deadline=None)
@given(seed=seeds, tc=st.floats(0.03, 2.0), speed=st.floats(0.01, 5.0))
def test_one_euro_equals_the_reference_recurrence(seed, tc, speed):
    x = np.cumsum(np.random.default_rng(seed).normal(0, 0.01, (120, 4, 3)), axis=0)
    p = OneEuroParams(tc, speed, 0.16)
    assert np.allclose(one_euro(x, 30.0, p), _one_euro_loop(x, 30.0, p), atol=1e-12)


def test_one_euro_smooths_stillness_and_follows_motion():
    rng = np.random.default_rng(0)
    # a still joint with 3 mm of jitter (a Kinect v2's tracked torso joints; hands more)
    still = np.ones((300, 1, 3)) + rng.normal(0, 0.003, (300, 1, 3))
    f = one_euro(still, 30.0)
    assert np.abs(f[60:] - 1).std() < 0.3 * np.abs(still[60:] - 1).std()
    t = np.arange(300) / 30.0
    moving = np.stack([1.0 * t, 0 * t, 0 * t], axis=1)[:, None]  # 1 m/s, no noise
    lag = np.abs(one_euro(moving, 30.0) - moving)[60:, 0, 0].max()
    assert lag < 0.04  # a ramp lags by the smoothing time at that speed (16 ms at 1 m/s)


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


def test_one_euro_parameters_map_to_the_papers_cutoffs():
    p = OneEuroParams.from_cutoffs(0.5, 5.0, 1.0)
    assert p.time_constant == pytest.approx(1 / np.pi) and p.speed == pytest.approx(0.1)
    assert p.velocity_time == pytest.approx(1 / (2 * np.pi))
    d = p.as_dict()
    assert d["min_cutoff_hz"] == pytest.approx(0.5) and d["beta_hz_per_m_s"] == pytest.approx(5.0)


def test_one_euro_is_the_same_filter_at_15_and_30_fps():
    """A smooth signal sampled at 15 and at 30 fps comes out as the same continuous-time
    filter's response: on the shared frames the two agree several times better than with
    the paper's first-order step or the zero-order-hold step (which lag differently at
    different rates)."""
    from armature.motion import filters

    t30 = np.arange(300) / 30.0

    def sig(t):
        return np.stack([0.3 * np.sin(2 * np.pi * 0.7 * t), 0.1 * np.sin(2 * np.pi * 1.9 * t),
                         0 * t], axis=1)[:, None]

    def disagreement(p):
        f30 = one_euro(sig(t30), 30.0, p)[::2]
        f15 = one_euro(sig(t30[::2]), 15.0, p)
        return np.abs(f30 - f15)[30:].max()

    fixed = OneEuroParams(0.3, 1e9, 0.16)  # speed effectively infinite: a fixed low-pass
    ours = disagreement(fixed)
    for name, coef in (("paper", lambda h: (1 / (1 + h), h / (1 + h), 0.0 * h)),
                       ("zoh", lambda h: (np.exp(-h), 1 - np.exp(-h), 0.0 * h))):
        orig = filters._lowpass_coefficients
        filters._lowpass_coefficients = lambda tau, fps, c=coef: c(1.0 / (np.asarray(tau) * fps))
        try:
            theirs = disagreement(fixed)
        finally:
            filters._lowpass_coefficients = orig
        assert ours < 0.2 * theirs, (name, ours, theirs)
    adaptive = disagreement(OneEuroParams())  # the adaptive filter too
    orig = filters._lowpass_coefficients
    filters._lowpass_coefficients = lambda tau, fps: (lambda h: (1 / (1 + h), h / (1 + h), 0.0 * h))(
        1.0 / (np.asarray(tau) * fps))
    try:
        assert adaptive < 0.7 * disagreement(OneEuroParams())
    finally:
        filters._lowpass_coefficients = orig


def test_steady_angle_follows_trusted_frames_and_bridges_the_rest():
    t = np.arange(120) / 30.0
    true = 1.5 * np.sin(2 * np.pi * 0.5 * t) + 2.8  # crosses ±π when wrapped
    raw = np.angle(np.exp(1j * true))
    trust = np.ones(120)
    assert np.allclose(steady_angle(raw, trust, 30.0), np.unwrap(raw), atol=1e-5)
    # a straight limb for 20 frames: the reference there is noise, trust 0
    rng = np.random.default_rng(1)
    noisy = raw.copy()
    noisy[50:70] = rng.uniform(-np.pi, np.pi, 20)
    trust[50:70] = 0.0
    got = steady_angle(noisy, trust, 30.0)
    assert np.abs(np.diff(got)).max() < 0.5  # no flip (π); the bridge is a phasor chord
    assert np.allclose(got[:50], np.unwrap(raw)[:50], atol=1e-4)
    # scattered, weakly trusted, noisy frames are pulled toward their neighbours
    trust[:] = 1.0
    odd = np.arange(30, 90, 4)
    noisy = raw.copy()
    noisy[odd] += rng.choice([-1, 1], len(odd)) * rng.uniform(1.5, 3.0, len(odd))
    trust[odd] = 0.3
    got = steady_angle(noisy, trust, 30.0)
    err = np.abs(np.angle(np.exp(1j * (got - true))))[odd]
    assert err.max() < 0.25 * np.abs(np.angle(np.exp(1j * (noisy - true))))[odd].min()
    assert np.all(steady_angle(raw, np.zeros(120), 30.0) == 0)


def test_steady_angle_never_flips_on_fully_trusted_jumps_when_smoothing():
    """A reference that flips half a turn for three frames while fully trusted (a Kinect
    hand jumping): the smoothed twist stays put (outlier), and a lasting half turn is
    carried at the rate limit, not in one frame."""
    t = np.arange(120) / 30.0
    true = 0.3 * np.sin(2 * np.pi * 0.4 * t)
    noisy = true.copy()
    noisy[40:43] += np.pi
    got = steady_angle(noisy, np.ones(120), 30.0, smooth=True)
    assert np.abs(got - true).max() < np.radians(10)
    step = true.copy()
    step[60:] += np.pi * 0.9
    got = steady_angle(step, np.ones(120), 30.0, smooth=True)
    assert np.abs(np.diff(got)).max() <= np.radians(720) / 30 + 1e-9
    assert abs(got[-1] - step[-1]) < 0.05  # it does get there


def test_transported_swing_is_continuous_through_the_antipode():
    """A bone sweeping through the direction opposite its rest one: the minimal swing's
    axis turns half a turn there; the transported frame does not."""
    from armature.motion.rotations import axis_angle, quat_to_matrix, transported_swing

    r = np.array([1.0, 0.0, 0.0])
    a = np.linspace(0.2, 2 * np.pi - 0.2, 200)  # in the x-z plane, through -x at a = π
    d = np.stack([np.cos(a), 0.05 * np.ones_like(a), np.sin(a)], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    Mq, phi = transported_swing(r, d)
    M = quat_to_matrix(Mq)
    T = M @ axis_angle(r, -phi)
    assert np.allclose(M @ r, d, atol=1e-9) and np.allclose(T @ r, d, atol=1e-9)

    def steps(R):
        q = matrix_to_quat(R)
        return 2 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), 0, 1))

    assert steps(T).max() < 0.05  # ~ the direction's own step (0.031 rad)
    assert steps(M).max() > 0.8  # the minimal swing jumps there (66° in one step)
    # no twist of its own: each step of T is the minimal rotation between the directions
    inc = T[1:] @ np.swapaxes(T[:-1], 1, 2)
    ang = np.arccos(np.clip((np.trace(inc, axis1=1, axis2=2) - 1) / 2, -1, 1))
    dir_step = np.arccos(np.clip(np.sum(d[1:] * d[:-1], axis=1), -1, 1))
    assert np.allclose(ang, dir_step, atol=1e-7)


def test_rotation_rate_limit_carries_a_glitch_and_leaves_the_rest():
    from scipy.spatial.transform import Rotation

    from armature.motion.rotations import limit_rotation_rate

    t = np.arange(90) / 30.0
    rv = np.stack([0.4 * np.sin(2 * np.pi * 0.5 * t), 0 * t, 0 * t], axis=1)
    rv[45:] += [0, 2.5, 0]  # a lasting jump of ~143° at frame 45
    q = Rotation.from_rotvec(rv).as_quat()
    out, n = limit_rotation_rate(q, np.radians(45))
    step = 2 * np.arccos(np.clip(np.abs(np.sum(out[1:] * out[:-1], axis=1)), 0, 1))
    assert step.max() <= np.radians(45) + 1e-9 and 0 < n <= 6
    same = np.abs(np.sum(out * q, axis=1)) > 1 - 1e-12
    assert same[:40].all() and same[51:].all()  # only around the jump
    smooth, n0 = limit_rotation_rate(q[:45], np.radians(45))
    assert n0 == 0 and np.array_equal(smooth, q[:45])


