"""Curve skeleton: topology, accuracy on the mannequin, invariances, outputs, CLI, shared data."""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from armature.cli import main
from armature.curve_skeleton import (
    CurveSkeleton,
    compute_curve_skeleton,
    write_contracted_ply,
    write_json,
    write_obj,
)
from armature.curve_skeleton.geometry import inside, winding_number
from armature.curve_skeleton.graph import n_cycles, prune_branches
from armature.curve_skeleton.surgery import collapse_to_graph
from armature.mesh import load_mesh, mesh_from_arrays
from armature.synthetic import make_mannequin, transform


def axis_distance(points: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest bone axis (segments ends (S, 2, 3))."""
    a, b = ends[:, 0], ends[:, 1]
    ab = b - a
    p = points[:, None, :]
    t = np.clip(((p - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-neighbour distance between two point sets."""
    return 0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


def check_tree_with_five_leaves(s: CurveSkeleton, n_vertices: int):
    assert s.stats["components"] == 1
    assert s.n_cycles() == 0
    assert len(s.leaves()) == 5
    assert s.vertex_node.shape == (n_vertices,)
    assert s.vertex_node.min() >= 0 and s.vertex_node.max() < len(s.nodes)
    assert s.radius.shape == (len(s.nodes),) and (s.radius > 0).all()
    if not s.stats["enveloped"]:  # on a closed input every node owns input vertices
        assert np.unique(s.vertex_node).size == len(s.nodes)
    assert inside(s.nodes, s.proxy_vertices, s.proxy_faces).all()


@pytest.fixture(scope="module", params=["t", "a", "down"])
def posed(request):
    mq = make_mannequin(request.param)
    return mq, compute_curve_skeleton(mesh_from_arrays(mq.vertices, mq.faces))


def test_mannequin_tree_five_leaves(posed):
    mq, s = posed
    check_tree_with_five_leaves(s, len(mq.vertices))


def test_mannequin_nodes_near_true_axes(posed):
    mq, s = posed
    d = axis_distance(s.nodes, mq.segment_endpoints())
    assert d.mean() < 0.02 * mq.height
    assert np.percentile(d, 90) < 0.04 * mq.height


def test_mannequin_leaves_are_the_extremities(posed):
    mq, s = posed
    tips = np.array([mq.joints[k] for k in ("HeadTop", "LeftHandTip", "RightHandTip", "LeftToeTip", "RightToeTip")])
    leaves = s.nodes[s.leaves()]
    d = np.linalg.norm(leaves[:, None] - tips[None], axis=-1)
    # one leaf per extremity, each within 12 % of the height of its tip
    assert sorted(np.argmin(d, axis=1).tolist()) == [0, 1, 2, 3, 4]
    assert d.min(axis=1).max() < 0.12 * mq.height


@pytest.fixture(scope="module")
def reference():
    mq = make_mannequin("a", target_vertices=3000)
    return mq, compute_curve_skeleton(mesh_from_arrays(mq.vertices, mq.faces), target_vertices=3000)


@pytest.mark.parametrize(
    "how", ["scale0.01", "scale100", "rotate", "shuffle"],
)
def test_invariance(reference, how):
    mq, ref = reference
    v, f = mq.vertices, mq.faces
    back = lambda x: x  # noqa: E731
    if how.startswith("scale"):
        k = float(how[5:])
        moved = transform(mq, scale=k, translation=(3.0 * k, -1.0 * k, 2.0 * k))
        v = moved.vertices
        back = lambda x: (x - np.array([3.0, -1.0, 2.0]) * k) / k  # noqa: E731
    elif how == "rotate":
        r = Rotation.from_euler("zyx", [35, -60, 110], degrees=True)
        v = transform(mq, rotation=r).vertices
        back = lambda x: r.inv().apply(x)  # noqa: E731
    perm = np.arange(len(v))
    if how == "shuffle":
        perm = np.random.default_rng(1).permutation(len(v))
        inv = np.argsort(perm)
        v, f = v[perm], inv[f]
    s = compute_curve_skeleton(mesh_from_arrays(v, f), target_vertices=3000)
    tol = 0.01 * mq.height
    assert len(s.leaves()) == len(ref.leaves()) and s.n_cycles() == 0
    assert chamfer(back(s.nodes), ref.nodes) < tol
    assert chamfer(back(s.nodes[s.leaves()]), ref.nodes[ref.leaves()]) < 2 * tol
    # each input vertex maps to a node at the same place
    per_vertex = back(s.nodes[s.vertex_node])[np.argsort(perm)]
    assert np.median(np.linalg.norm(per_vertex - ref.nodes[ref.vertex_node], axis=1)) < tol
    assert s.radius.mean() == pytest.approx(
        ref.radius.mean() * (float(how[5:]) if how.startswith("scale") else 1.0), rel=0.05
    )


def test_outputs_round_trip(tmp_path, reference):
    _, s = reference
    write_json(s, tmp_path / "s.json")
    doc = json.loads((tmp_path / "s.json").read_text())
    assert set(doc) >= {"nodes", "edges", "radius", "vertex_node", "stats"}
    back = CurveSkeleton.from_json(doc)
    np.testing.assert_allclose(back.nodes, s.nodes, atol=1e-8)
    np.testing.assert_array_equal(back.edges, s.edges)
    np.testing.assert_array_equal(back.vertex_node, s.vertex_node)
    assert doc["stats"]["leaves"] == 5 and "seconds" in doc["stats"]
    write_obj(s, tmp_path / "s.obj")
    lines = (tmp_path / "s.obj").read_text().splitlines()
    assert sum(ln.startswith("v ") for ln in lines) == len(s.nodes)
    assert sum(ln.startswith("l ") for ln in lines) == len(s.edges)
    write_contracted_ply(s, tmp_path / "c.ply")
    c = load_mesh(tmp_path / "c.ply")
    assert c.n_vertices == len(s.contracted_vertices) and c.n_faces == len(s.proxy_faces)


def test_cli(tmp_path, reference, capsys):
    mq, _ = reference
    src = tmp_path / "m.ply"
    mq.to_trimesh().export(src)
    out = tmp_path / "out" / "s.json"
    rc = main(["curve-skeleton", str(src), "-o", str(out), "--obj", str(tmp_path / "s.obj"),
               "--contracted", str(tmp_path / "c.ply"), "--target-vertices", "2000"])  # fmt: skip
    assert rc == 0
    doc = json.loads(out.read_text())
    assert len(doc["vertex_node"]) == len(mq.vertices) and doc["stats"]["leaves"] == 5
    assert (tmp_path / "s.obj").exists() and (tmp_path / "c.ply").exists()
    assert capsys.readouterr().err == ""  # quiet when stderr is not a TTY
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    rc = main(["curve-skeleton", str(bad), "-o", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "line 4" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.json").exists()


def test_surgery_keeps_handles():
    """A torus contracts to a loop: one cycle survives the edge collapse."""
    import trimesh

    t = trimesh.creation.torus(major_radius=1.0, minor_radius=0.25, major_sections=48, minor_sections=16)
    v, f = np.asarray(t.vertices), np.asarray(t.faces)
    # fake a contraction: pull every vertex 97 % of the way onto the core circle
    core = v.copy()
    core[:, 2] = 0
    core /= np.linalg.norm(core, axis=1, keepdims=True)
    nodes, edges, vn = collapse_to_graph(v + 0.97 * (core - v), f)
    assert n_cycles(len(nodes), edges) == 1
    assert vn.shape == (len(v),) and vn.max() < len(nodes)


def test_prune_removes_short_spurs_only():
    # a T: long horizontal bar, a long stem, and one short spur
    nodes = np.array([[-5, 0, 0], [0, 0, 0], [5, 0, 0], [0, -5, 0], [0, 0.5, 0]], float)
    edges = np.array([[0, 1], [1, 2], [1, 3], [1, 4]])
    vn = np.arange(5)
    w = np.ones(5)
    radius = np.ones(5)
    n2, e2, vn2, _ = prune_branches(nodes, edges, vn, w, radius, 2.0)
    assert len(n2) == 4 and len(e2) == 3
    assert vn2[4] == vn2[1]  # the spur's vertices go to its junction


def test_winding_number():
    import trimesh

    s = trimesh.creation.icosphere(2)
    w = winding_number(np.array([[0, 0, 0], [0.5, 0.2, 0], [2, 0, 0]]), s.vertices, s.faces)
    np.testing.assert_allclose(w, [1, 1, 0], atol=1e-9)


def test_compiled_winding_number_agrees_with_numpy(monkeypatch):
    """The compiled kernel (many point-triangle pairs) is numpy's formula: the same sums to
    rounding, and the same inside() answers, on points all over and near a mannequin."""
    from armature.curve_skeleton import geometry as G
    from armature.synthetic.mannequin import make_mannequin

    m = make_mannequin("a", target_vertices=1500)
    rng = np.random.default_rng(3)
    lo, hi = m.vertices.min(0), m.vertices.max(0)
    near = m.vertices[rng.integers(0, len(m.vertices), 300)] + rng.normal(0, 0.004, (300, 3))
    pts = np.vstack([lo + rng.random((300, 3)) * (hi - lo), near])
    monkeypatch.setattr(G, "COMPILED_PAIRS", 10**12)
    slow = G.winding_number(pts, m.vertices, m.faces)
    slow_in = G.inside(pts, m.vertices, m.faces)
    monkeypatch.setattr(G, "COMPILED_PAIRS", 1)
    if not G._compiled():
        pytest.skip("numba is not installed")
    fast = G.winding_number(pts, m.vertices, m.faces)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
    assert np.array_equal(G.inside(pts, m.vertices, m.faces), slow_in)
    assert 0.2 < slow_in.mean() < 0.8  # both answers are exercised
    # the kernel's Python source is the formula too (what numba compiles)
    from armature.mesh import winding

    np.testing.assert_allclose(winding._exact_py(pts[:5], m.vertices[m.faces]), slow[:5], atol=1e-12)


HUMANS = ["makehuman", "cesiumman", "quaternius_adventurer"]


@pytest.fixture(scope="module")
def shared_skeletons(shared_data):
    return {
        name: (m := load_mesh(shared_data / "cases" / name / "mesh.ply"), compute_curve_skeleton(m))
        for name in HUMANS
    }


@pytest.mark.shared
@pytest.mark.parametrize("name", HUMANS)
def test_shared_humans(shared_skeletons, name):
    mesh, s = shared_skeletons[name]
    check_tree_with_five_leaves(s, mesh.n_vertices)


@pytest.mark.shared
def test_fertility_keeps_four_loops(shared_data):
    m = load_mesh(shared_data / "meshes" / "libigl_fertility.off")
    s = compute_curve_skeleton(m)
    assert s.n_cycles() == 4 and s.stats["components"] == 1


@pytest.mark.parametrize("seed, pose", [(3, "a"), (7, "down")])
def test_jittered_mannequins(seed, pose):
    """Other proportions and arm angles: still one tree, five leaves, on the axes."""
    mq = make_mannequin(pose, seed=seed, target_vertices=3000)
    s = compute_curve_skeleton(mesh_from_arrays(mq.vertices, mq.faces), target_vertices=3000)
    check_tree_with_five_leaves(s, len(mq.vertices))
    assert axis_distance(s.nodes, mq.segment_endpoints()).mean() < 0.02 * mq.height


def test_open_multi_piece_input_gives_one_tree():
    """The mannequin as an open soup of three pieces with holes: one tree, five leaves."""
    mq = make_mannequin("a", target_vertices=3000)
    v, f = mq.vertices, mq.faces
    keep = f[np.random.default_rng(0).random(len(f)) > 0.05]
    piece = np.argmax(np.abs(v[keep].mean(axis=1)), axis=1)
    vs, fs, off = [], [], 0
    for k in range(3):
        used, inv = np.unique(keep[piece == k], return_inverse=True)
        vs.append(v[used])
        fs.append(inv.reshape(-1, 3) + off)
        off += len(used)
    soup = mesh_from_arrays(np.concatenate(vs), np.concatenate(fs))
    s = compute_curve_skeleton(soup, target_vertices=3000)
    assert s.stats["enveloped"]
    check_tree_with_five_leaves(s, soup.n_vertices)
    assert axis_distance(s.nodes, mq.segment_endpoints()).mean() < 0.02 * mq.height
