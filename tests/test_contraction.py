"""Laplacian contraction: operator, monotone contraction, stopping, scale invariance, solvers."""

import numpy as np
import pytest
import trimesh

from armature.contraction import contract, cotangent_laplacian, robust_laplacian, vertex_areas
from armature.mesh import mesh_from_arrays, prepare_proxy
from armature.synthetic import make_mannequin


@pytest.fixture(scope="module")
def proxy():
    mq = make_mannequin("t", resolution=90, target_vertices=None)
    return prepare_proxy(mesh_from_arrays(mq.vertices, mq.faces), target_vertices=1500)


def test_cotangent_laplacian_matches_robust_on_a_delaunay_mesh():
    s = trimesh.creation.icosphere(3)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    L = cotangent_laplacian(v, f)
    R = robust_laplacian(v, f)
    assert abs(L - R).max() < 1e-9
    np.testing.assert_allclose(np.asarray(L.sum(axis=1)).ravel(), 0, atol=1e-9)
    assert abs(L - L.T).max() < 1e-12
    assert vertex_areas(v, f).sum() / 3 == pytest.approx(s.area)


def test_contraction_shrinks_to_a_thin_shape(proxy):
    r = contract(proxy.vertices, proxy.faces)
    ratios = [h["area_ratio"] for h in r.history]
    assert ratios[0] < 0.5 and ratios[-1] < 0.02
    assert all(b < 1.05 * a for a, b in zip(ratios, ratios[1:], strict=False))  # ~monotone
    assert np.isfinite(r.vertices).all() and r.vertices.shape == proxy.vertices.shape
    assert r.stop_reason in ("max_iterations", "area_ratio", "stalled")
    # the contracted points stay inside the body's extent
    lo, hi = proxy.vertices.min(0), proxy.vertices.max(0)
    assert (r.vertices >= lo - 1e-9).all() and (r.vertices <= hi + 1e-9).all()


def test_stopping_rules(proxy):
    r = contract(proxy.vertices, proxy.faces, max_iterations=3)
    assert r.iterations == 3 and r.stop_reason == "max_iterations"
    r = contract(proxy.vertices, proxy.faces, area_ratio=0.5, max_iterations=20)
    assert r.stop_reason == "area_ratio" and r.iterations <= 2


def test_scale_and_translation_invariance(proxy):
    a = contract(proxy.vertices, proxy.faces, max_iterations=5)
    b = contract(proxy.vertices * 100.0 + [5.0, -3.0, 2.0], proxy.faces, max_iterations=5)
    np.testing.assert_allclose((b.vertices - [5.0, -3.0, 2.0]) / 100.0, a.vertices, atol=2e-5)


def test_solvers_agree(proxy):
    q = contract(proxy.vertices, proxy.faces, max_iterations=3, solver="qdldl")
    s = contract(proxy.vertices, proxy.faces, max_iterations=3, solver="superlu")
    np.testing.assert_allclose(q.vertices, s.vertices, atol=1e-5)  # metres
    assert q.factorizations + q.refactorizations == 3


def test_fixed_pattern_reuses_the_symbolic_factorisation(proxy):
    r = contract(proxy.vertices, proxy.faces, laplacian="cotangent", max_iterations=2)
    assert r.factorizations == 1 and r.refactorizations == 1  # two solves, one analysis


def test_divergence_keeps_the_last_good_iterate(proxy):
    # the extrinsic cotangent operator blows up after a few iterations (see iterate.py)
    r = contract(proxy.vertices, proxy.faces, laplacian="cotangent", max_iterations=10)
    assert np.isfinite(r.vertices).all()
    if r.stop_reason == "diverged":
        assert r.iterations == len(r.history)
