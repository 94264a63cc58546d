"""Curve skeleton of the synthetic mannequin: topology, accuracy, invariances, outputs."""

import numpy as np
import pytest

from armature.curve_skeleton import compute_curve_skeleton
from armature.mesh import mesh_from_arrays
from armature.synthetic import make_mannequin


def axis_distance(points: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest bone axis (segments ends (S, 2, 3))."""
    a, b = ends[:, 0], ends[:, 1]
    ab = b - a
    p = points[:, None, :]
    t = np.clip(((p - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)


@pytest.fixture(scope="module", params=["t", "a", "down"])
def posed(request):
    mq = make_mannequin(request.param)
    skel = compute_curve_skeleton(mesh_from_arrays(mq.vertices, mq.faces))
    return mq, skel


def test_one_tree_five_leaves(posed):
    mq, s = posed
    assert s.stats["components"] == 1
    assert s.n_cycles() == 0
    assert len(s.leaves()) == 5
    assert s.vertex_node.shape == (len(mq.vertices),)
    assert s.vertex_node.min() >= 0 and s.vertex_node.max() < len(s.nodes)
    assert s.radius.shape == (len(s.nodes),) and (s.radius > 0).all()


def test_nodes_near_true_axes(posed):
    mq, s = posed
    d = axis_distance(s.nodes, mq.segment_endpoints())
    assert d.mean() < 0.02 * mq.height
