"""Body recognition and joint placement (issue 5) on generated curve skeletons.

The mannequin (armature.synthetic) gives a surface with known joints; its curve skeleton
here is generated along the true bone axes (tests/test_skeleton_synth.py) with node noise and
finger/toe spurs, so these tests exercise recognition and placement independently of the
contraction pipeline (tests/test_skeleton_cli.py runs the whole command).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armature.bvh import format_bvh, parse_bvh, rest_positions
from armature.errors import ArmatureError, NotHumanError
from armature.skeleton import JOINTS, skeleton_from_curve
from armature.skeleton.graph import build_tree
from armature.skeleton.recognize import snap_axis
from armature.synthetic.mannequin import make_mannequin, transform
from tests.test_skeleton_synth import bone_curve

LIMBS = [j for j in JOINTS if j.startswith(("Left", "Right"))]


@pytest.fixture(scope="module")
def mannequins():
    cache = {}

    def get(pose="t", seed=None, **kw):
        key = (pose, seed, tuple(sorted(kw.get("proportions", {}).items())))
        if key not in cache:
            cache[key] = make_mannequin(pose, seed=seed, **kw)
        return cache[key]

    return get


def errors(result, joints, height):
    return {j: 100 * float(np.linalg.norm(result.joints[j] - joints[j])) / height
            for j in JOINTS}


def run(m, rng_seed=0, **kw):
    curve = bone_curve(m.joints, m.vertices, m.height, rng=np.random.default_rng(rng_seed))
    return skeleton_from_curve(m, curve, **kw)


POSES = [("t", None), ("a", None), ("down", None), ("t", 3), ("a", 1), ("down", 3)]


@pytest.mark.parametrize("pose,seed", POSES)
def test_mannequin_poses_joint_error(mannequins, pose, seed):
    m = mannequins(pose, seed)
    res = run(m)
    e = errors(res, m.joints, m.height)
    limb = np.mean([e[j] for j in LIMBS])
    assert limb <= 2.25, f"mean limb error {limb:.2f}% of height: {e}"
    assert max(e[j] for j in LIMBS) <= 5.0, e
    assert np.mean(list(e.values())) <= 2.5, e
    rep = res.report
    assert rep["up"]["axis"] == "+y" and rep["forward"]["axis"] == "+z"
    assert rep["forward"]["source"] == "feet"
    # the character's left is +X on the mannequin
    assert res.joints["LeftShoulder"][0] > 0 > res.joints["RightShoulder"][0]
    assert res.joints["LeftAnkle"][0] > 0 > res.joints["RightAnkle"][0]


def test_mannequin_mean_error_within_two_percent(mannequins):
    """Over the poses and body variants, joints are within 2 % of the height on average."""
    limbs, alls = [], []
    for pose, seed in POSES:
        m = mannequins(pose, seed)
        e = errors(run(m), m.joints, m.height)
        limbs.append(np.mean([e[j] for j in LIMBS]))
        alls.append(np.mean(list(e.values())))
    assert np.mean(limbs) <= 2.0, limbs
    assert np.mean(alls) <= 2.25, alls


def test_proportions_change_the_joints(mannequins):
    """Long legs and short arms move the joints with the surface (not fixed ratios)."""
    m = mannequins("a", proportions={"leg_length": 1.15, "arm_length": 0.88})
    res = run(m)
    e = errors(res, m.joints, m.height)
    assert np.mean([e[j] for j in LIMBS]) <= 2.0, e
    base = run(mannequins("a"))
    knee_drop = base.joints["LeftKnee"][1] / 1.75 - res.joints["LeftKnee"][1] / m.height
    true_drop = (mannequins("a").joints["LeftKnee"][1] / 1.75
                 - m.joints["LeftKnee"][1] / m.height)
    assert abs(knee_drop - true_drop) < 0.02


@pytest.mark.parametrize("angles,scale", [((90, 0, 0), 1.0), ((0, 0, -90), 100.0),
                                          ((31, -47, 112), 0.01), ((180, 0, 0), 3.0)])
def test_any_orientation_and_scale(mannequins, angles, scale):
    m0 = mannequins("a")
    R = Rotation.from_euler("xyz", angles, degrees=True)
    m = transform(m0, rotation=R, scale=scale, translation=(5.0 * scale, -2.0 * scale, 1.0))
    res = run(m)
    e = errors(res, m.joints, m.height)
    assert np.mean([e[j] for j in LIMBS]) <= 2.0, e
    up_true = R.apply([0.0, 1.0, 0.0])
    fw_true = R.apply([0.0, 0.0, 1.0])
    assert np.dot(res.report["up"]["vector"], up_true) > np.cos(np.radians(10))
    assert np.dot(res.report["forward"]["vector"], fw_true) > np.cos(np.radians(20))
    if np.allclose(np.abs(up_true), np.round(np.abs(up_true)), atol=1e-9):
        name = snap_axis(up_true)[1]
        assert res.report["up"]["axis"] == name


def test_same_joints_rotated(mannequins):
    """Rotating the input rotates the joints (up to the tolerance of the method)."""
    m0 = mannequins("t", 3)
    R = Rotation.from_euler("zyx", [120, 35, -30], degrees=True)  # far from every axis
    m1 = transform(m0, rotation=R)
    c0 = bone_curve(m0.joints, m0.vertices, m0.height, rng=np.random.default_rng(0))
    c1 = SimpleNamespace(**{**vars(c0), "nodes": R.apply(c0.nodes)})
    a = skeleton_from_curve(m0, c0)
    b = skeleton_from_curve(m1, c1)
    for j in JOINTS:
        d = np.linalg.norm(R.apply(a.joints[j]) - b.joints[j]) / m0.height
        assert d < 0.015, (j, d)


def test_forced_up_and_forward(mannequins):
    m = mannequins("a")
    res = run(m, up="+y", forward="+z")
    assert res.report["up"]["source"] == "forced"
    assert res.report["forward"]["source"] == "forced"
    # forcing the opposite facing makes the character's left the other side
    back = run(m, forward="-z")
    assert back.report["forward"]["axis"] == "-z"
    assert back.joints["LeftShoulder"][0] < 0 < back.joints["RightShoulder"][0]
    # forcing up on a lying mannequin
    lying = transform(m, rotation=Rotation.from_euler("x", 90, degrees=True))
    res = run(lying, up="+z")
    assert res.report["up"]["axis"] == "+z"
    with pytest.raises(ArmatureError, match="parallel"):
        run(m, up="+y", forward="-y")
    with pytest.raises(ArmatureError, match="axis"):
        run(m, up="sideways")


def test_bvh_rest_pose_is_the_joints(mannequins):
    m = mannequins("t")
    res = run(m)
    motion = parse_bvh(format_bvh(res.motion), "rest.bvh")
    assert motion.num_frames == 1
    sk = motion.skeleton
    assert sk.names[0] == "Hips" and sk.parents[0] == -1
    pos = rest_positions(sk)
    for j in JOINTS:
        np.testing.assert_allclose(pos[sk.index(j)], res.joints[j], atol=1e-5)
    np.testing.assert_allclose(motion.translations[0, 0], res.joints["Hips"], atol=1e-5)
    np.testing.assert_allclose(motion.rotations[..., 3], 1.0)
    assert len(sk.end_sites) == 5
    head = sk.index("Head")
    np.testing.assert_allclose(pos[head] + sk.end_sites[head], res.end_sites["HeadTop"],
                               atol=1e-5)
    rep = res.report
    assert set(rep["joints"]) == set(JOINTS)
    assert rep["bone_lengths"]["LeftKnee"] == pytest.approx(
        np.linalg.norm(res.joints["LeftKnee"] - res.joints["LeftHip"]))
    assert {"recognize_s", "place_joints_s", "assemble_s"} <= set(rep["timings"])


def test_mixamo_naming(mannequins):
    res = run(mannequins("t"), naming="mixamo")
    names = res.skeleton.names
    assert "mixamorig:LeftArm" in names and "mixamorig:RightUpLeg" in names
    assert all(n.startswith("mixamorig:") for n in names)
    # canonical names stay the keys of .joints
    assert set(res.joints) == set(JOINTS)
    with pytest.raises(ArmatureError, match="naming"):
        run(mannequins("t"), naming="maya")


def test_extra_branch_is_tolerated(mannequins):
    """A sword hanging from the hip (a sixth, minor extremity) is left out."""
    m = mannequins("a")
    curve = bone_curve(m.joints, m.vertices, m.height, rng=np.random.default_rng(1))
    hips = int(np.argmin(np.linalg.norm(curve.nodes - m.joints["Hips"], axis=1)))
    start = curve.nodes[hips]
    extra = [start + m.height * np.array([0.13, -0.03 - 0.04 * k, 0.05]) for k in range(5)]
    nodes = np.vstack([curve.nodes, extra])
    n0 = len(curve.nodes)
    edges = np.vstack([curve.edges, [[hips, n0]], [[n0 + k, n0 + k + 1] for k in range(4)]])
    sword = SimpleNamespace(nodes=nodes, edges=edges, radius=np.full(len(nodes), 0.03),
                            vertex_node=curve.vertex_node, stats={})
    res = skeleton_from_curve(m, sword)
    e = errors(res, m.joints, m.height)
    assert np.mean([e[j] for j in LIMBS]) <= 2.5, e
    assert res.report["recognition"]["extremities_found"] == 6


def quadruped(height=1.0):
    """A horse-like tree: body along X, four legs down, neck+head forward, a tail."""
    def line(a, b, k=8):
        return [np.asarray(a) + t * (np.asarray(b) - np.asarray(a)) for t in np.linspace(0, 1, k)]

    parts = {
        "spine": line([0, 1.0, 0], [1.4, 1.0, 0], 15),
        "neck": line([1.4, 1.0, 0], [2.2, 1.7, 0], 9)[1:],
        "tail": line([0, 1.0, 0], [-0.6, 0.6, 0], 6)[1:],
        "fl": line([1.4, 1.0, 0], [1.4, 0.0, 0.2])[1:],
        "fr": line([1.4, 1.0, 0], [1.4, 0.0, -0.2])[1:],
        "bl": line([0, 1.0, 0], [0, 0.0, 0.2])[1:],
        "br": line([0, 1.0, 0], [0, 0.0, -0.2])[1:],
    }
    nodes, edges = [], []
    for name, pts in parts.items():
        start = {"spine": None, "neck": 14, "tail": 0, "fl": 14, "fr": 14, "bl": 0,
                 "br": 0}[name]
        prev = start
        for p in pts:
            nodes.append(p)
            cur = len(nodes) - 1
            if prev is not None:
                edges.append((prev, cur))
            prev = cur
    return np.array(nodes) * height, np.array(edges)


def tube_surface(nodes, edges, r):
    """Surface points around every edge (a stand-in mesh for the refusal tests)."""
    pts, vnode = [], []
    for a, b in edges:
        for t in (0.25, 0.75):
            c = nodes[a] + t * (nodes[b] - nodes[a])
            for ang in np.linspace(0, 2 * np.pi, 6, endpoint=False):
                pts.append(c + r * np.array([np.cos(ang), 0.3, np.sin(ang)]))
                vnode.append(a if t < 0.5 else b)
    pts = np.array(pts)
    faces = np.array([[i, i + 1, i + 2] for i in range(0, len(pts) - 2, 3)])
    return SimpleNamespace(vertices=pts, faces=faces), np.array(vnode)


def test_quadruped_is_refused():
    nodes, edges = quadruped()
    mesh, vnode = tube_surface(nodes, edges, 0.08)
    curve = SimpleNamespace(nodes=nodes, edges=edges, vertex_node=vnode, stats={})
    with pytest.raises(NotHumanError, match=r"found 6 extremities") as exc:
        skeleton_from_curve(mesh, curve)
    assert "\n" not in str(exc.value)
    # without its tail it has five extremities but still not a human's layout
    keep = np.ones(len(nodes), bool)
    keep[23:28] = False  # the tail nodes
    idx = -np.ones(len(nodes), int)
    idx[keep] = np.arange(keep.sum())
    e2 = idx[edges]
    e2 = e2[(e2 >= 0).all(1)]
    mesh2, vnode2 = tube_surface(nodes[keep], e2, 0.08)
    curve2 = SimpleNamespace(nodes=nodes[keep], edges=e2, vertex_node=vnode2, stats={})
    with pytest.raises(NotHumanError, match="found 5 extremities but"):
        skeleton_from_curve(mesh2, curve2)


def test_too_few_extremities_refused():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0], [1, 2, 0], [3, 0, 0]], float)
    edges = np.array([[0, 1], [1, 2], [1, 3], [3, 4], [2, 5]])
    mesh, vnode = tube_surface(nodes, edges, 0.1)
    curve = SimpleNamespace(nodes=nodes, edges=edges, vertex_node=vnode, stats={})
    with pytest.raises(NotHumanError, match="found 3 extremities, expected 5"):
        skeleton_from_curve(mesh, curve)


def test_tree_joins_pieces_breaks_loops_prunes_spurs():
    # a plus sign whose right arm is a separate piece, with a loop and a tiny spur
    nodes = [[x, 0, 0] for x in np.linspace(-1, 0, 6)] + \
            [[0, y, 0] for y in np.linspace(0.2, 1, 5)] + \
            [[0, -y, 0] for y in np.linspace(0.2, 1, 5)] + \
            [[x, 0, 0] for x in np.linspace(0.1, 1, 5)] + [[-0.5, 0.03, 0]]
    nodes = np.array(nodes, float)
    edges = [(i, i + 1) for i in range(5)] + [(5, 6)] + [(i, i + 1) for i in range(6, 10)] + \
            [(5, 11)] + [(i, i + 1) for i in range(11, 15)] + \
            [(i, i + 1) for i in range(16, 20)] + [(2, 21), (6, 4)]
    tree = build_tree(nodes, np.array(edges), np.full(len(nodes), 0.05))
    assert tree.components == 2
    assert tree.loops == 1
    assert tree.pruned == 1 and not tree.alive[21] and tree.owner[21] == 2
    assert len(tree.leaves) == 4
    assert csgraph_connected(tree)


def csgraph_connected(tree):
    from scipy.sparse import csgraph

    sub = tree.adj[tree.alive][:, tree.alive]
    return csgraph.connected_components(sub, directed=False)[0] == 1


def test_snap_axis():
    v, name = snap_axis(np.array([0.05, 0.99, 0.0]) / np.linalg.norm([0.05, 0.99, 0]))
    assert name == "+y" and np.allclose(v, [0, 1, 0])
    v, name = snap_axis(np.array([0.0, 0.7071, -0.7071]))
    assert name is None


@pytest.mark.parametrize("angle", [45, 70])
def test_dancer_with_a_raised_leg(mannequins, angle):
    """A leg swung forward (an arabesque-like pose): up comes from the standing leg and
    the raised leg's joints from its own frame."""
    from armature.synthetic.mannequin import SEGMENTS

    m = mannequins("a")
    V = m.vertices.copy()
    J = {k: v.copy() for k, v in m.joints.items()}
    segs = [i for i, (a, _) in enumerate(SEGMENTS) if a in ("LeftHip", "LeftKnee", "LeftAnkle")]
    moved = np.isin(m.vertex_bone, segs)
    R = Rotation.from_euler("x", -angle, degrees=True)  # the left leg swings forward (+Z)
    c = J["LeftHip"]
    V[moved] = R.apply(V[moved] - c) + c
    for k in ("LeftKnee", "LeftAnkle", "LeftToeTip"):
        J[k] = R.apply(J[k] - c) + c
    dancer = SimpleNamespace(vertices=V, faces=m.faces)
    res = skeleton_from_curve(dancer, bone_curve(J, V, m.height))
    assert res.report["up"]["axis"] == "+y"
    e = errors(res, J, m.height)
    assert np.mean([e[j] for j in LIMBS]) <= 2.5, e
    assert max(e[j] for j in ("LeftKnee", "LeftAnkle")) <= 5.0, e


def test_facing_fallback_without_feet(mannequins):
    """Feet that stick out little (toes cut back to the ankle): the facing still comes out
    right from the combined cues (surface and curve skeleton), each listed in the report."""
    m = mannequins("a")
    V = m.vertices.copy()
    for side in ("Left", "Right"):
        ankle = m.joints[f"{side}Ankle"]
        low = V[:, 1] < ankle[1] + 0.02 * m.height
        near = low & (np.abs(V[:, 0] - ankle[0]) < 0.08 * m.height)
        V[near, 2] = ankle[2] + np.clip(V[near, 2] - ankle[2], -0.015, 0.015) * m.height / 1.75
    flat = SimpleNamespace(vertices=V, faces=m.faces)
    res = skeleton_from_curve(flat, bone_curve(m.joints, V, m.height))
    assert res.report["forward"]["axis"] == "+z"
    names = {c["cue"] for c in res.report["forward"]["cues"]}
    assert {"toes", "heels", "face", "convention"} <= names


@pytest.mark.parametrize("props", [
    {"head_size": 2.0, "leg_length": 0.6, "arm_length": 0.7, "girth": 1.3},  # chibi
    {"girth": 1.6},  # heavy: the thighs touch down to the knees
    {"shoulder_width": 1.3, "girth": 1.2, "arm_length": 1.1},
])
def test_unusual_proportions(mannequins, props):
    m = mannequins("a", proportions=props)
    res = run(m)
    e = errors(res, m.joints, m.height)
    assert np.mean([e[j] for j in LIMBS]) <= 2.5, e
    # the mannequin puts its Chest mid-sternum, ~9 % of the height under the shoulders
    # (artist rigs: 0-6 %), so the chest is left out of the worst-joint bound
    assert max(v for j, v in e.items() if j != "Chest") <= 6.0, e
    assert np.mean(list(e.values())) <= 3.0, e


def test_too_many_extremities_refused():
    """A star of eight long arms is no human, whatever five of them are picked."""
    nodes = [np.zeros(3)]
    edges = []
    for k in range(8):
        d = np.array([np.cos(k * np.pi / 4), np.sin(k * np.pi / 4), 0.1 * (k % 2)])
        prev = 0
        for t in np.linspace(0.1, 1.0, 8):
            nodes.append(t * d)
            edges.append((prev, len(nodes) - 1))
            prev = len(nodes) - 1
    nodes = np.array(nodes)
    mesh, vnode = tube_surface(nodes, np.array(edges), 0.05)
    curve = SimpleNamespace(nodes=nodes, edges=np.array(edges), vertex_node=vnode, stats={})
    with pytest.raises(NotHumanError, match="found 8 extremities, expected 5"):
        skeleton_from_curve(mesh, curve)


@pytest.mark.parametrize("pose", ["a", "down"])
def test_lost_head_branch_is_grafted(mannequins, pose):
    """A curve skeleton with four extremities, the head merged into the shoulders (its
    surface mapped to the chest node): the head is found on the surface above the arms."""
    from armature.synthetic.mannequin import SEGMENTS

    m = mannequins(pose)
    curve = bone_curve(m.joints, m.vertices, m.height, headless=True)
    head = [i for i, (_, b) in enumerate(SEGMENTS) if b in ("Neck", "Head", "HeadTop")]
    chest = int(np.argmin(np.linalg.norm(curve.nodes - m.joints["Chest"], axis=1)))
    curve.vertex_node[np.isin(m.vertex_bone, head)] = chest
    res = skeleton_from_curve(m, curve)
    rec = res.report["recognition"]
    assert rec["extremities_found"] == 4 and rec["head_grafted"]
    assert res.report["up"]["axis"] == "+y"
    e = errors(res, m.joints, m.height)
    assert np.mean([e[j] for j in LIMBS]) <= 2.5, e
    assert e["Neck"] <= 3.0 and e["Head"] <= 3.0, e
    assert np.linalg.norm(res.end_sites["HeadTop"] - m.joints["HeadTop"]) < 0.02 * m.height


def test_four_limbs_without_a_head_are_refused():
    """Four extremities and nothing above either pair: still not a human."""
    nodes = np.array([[0, 0, 0], [0, 1, 0], [-1, 1.5, 0], [1, 1.5, 0], [-1, -0.5, 0],
                      [1, -0.5, 0]], float)
    edges = np.array([[0, 1], [1, 2], [1, 3], [0, 4], [0, 5]])
    mesh, vnode = tube_surface(nodes, edges, 0.05)
    curve = SimpleNamespace(nodes=nodes, edges=edges, vertex_node=vnode, stats={})
    with pytest.raises(NotHumanError, match="found 4 extremities, expected 5"):
        skeleton_from_curve(mesh, curve)


def chain_tree(parts: dict, attach: dict, k: int = 8):
    """Nodes and edges of a tree made of straight chains: ``parts`` name → (start, end)
    points, ``attach`` name → (other part, node index within it) or None for the root."""
    nodes, edges, first = [], [], {}
    for name, (a, b) in parts.items():
        pts = [np.asarray(a, float) + t * (np.asarray(b, float) - np.asarray(a, float))
               for t in np.linspace(0, 1, k)]
        if attach[name] is not None:
            pts = pts[1:]
        start = len(nodes)
        first[name] = start
        nodes.extend(pts)
        edges.extend((i, i + 1) for i in range(start, len(nodes) - 1))
        if attach[name] is not None:
            other, at = attach[name]
            edges.append((first[other] + at, start))
    return np.array(nodes), np.array(edges)


def cartoon_biped_with_trunk():
    """An elephant-like biped: short stocky legs, long arms, a head whose branch runs on
    into a trunk reaching forward (+Z) and down, two ears on the head. Y up."""
    parts = {
        "torso": ((0, 0.25, 0), (0, 0.55, 0)),
        "lleg": ((0, 0.25, 0), (0.15, 0.0, 0)),
        "rleg": ((0, 0.25, 0), (-0.15, 0.0, 0)),
        "larm": ((0, 0.55, 0), (0.45, 0.53, 0.03)),
        "rarm": ((0, 0.55, 0), (-0.45, 0.53, 0.03)),
        "neck": ((0, 0.55, 0), (0, 0.9, 0)),
        "trunk": ((0, 0.9, 0), (0, 0.5, 0.45)),
        "lear": ((0, 0.9, 0), (0.3, 0.85, -0.1)),
        "rear": ((0, 0.9, 0), (-0.3, 0.85, -0.1)),
    }
    attach = {"torso": None, "lleg": ("torso", 0), "rleg": ("torso", 0),
              "larm": ("torso", 7), "rarm": ("torso", 7), "neck": ("torso", 7),
              "trunk": ("neck", 6), "lear": ("neck", 6), "rear": ("neck", 6)}
    return chain_tree(parts, attach)


def test_head_with_a_trunk_and_ears_is_recognized():
    """A head branch 3x the leg length (neck to trunk tip) and two ears on the head:
    the ears are left out as head features, the trunk is the head branch, up is measured
    to the neck (the trunk tip is off the body's line) and the trunk gives the facing."""
    from armature.skeleton.recognize import recognize

    nodes, edges = cartoon_biped_with_trunk()
    mesh, vnode = tube_surface(nodes, edges, 0.03)
    tree = build_tree(nodes, edges, np.full(len(nodes), 0.03), points=mesh.vertices,
                      vertex_node=vnode, min_leaves=7)
    assert len(tree.leaves) == 7
    body = recognize(tree, mesh.vertices, vnode)
    tip = {name: int(np.argmin(np.linalg.norm(nodes - np.asarray(p), axis=1)))
           for name, p in {"trunk": (0, 0.5, 0.45), "lhand": (0.45, 0.53, 0.03),
                           "rhand": (-0.45, 0.53, 0.03), "lfoot": (0.15, 0, 0),
                           "rfoot": (-0.15, 0, 0)}.items()}
    assert body.head == tip["trunk"]
    assert body.up_axis == "+y" and body.up_source == "feet to neck"
    assert body.forward_axis == "+z" and body.forward_source == "head branch"
    # facing +Z with +Y up: the character's left is +X
    assert body.hands == (tip["lhand"], tip["rhand"])
    assert body.feet == (tip["lfoot"], tip["rfoot"])
    assert body.features["head"] > 2.0  # beyond the old hard limit (1.5x the legs)


def test_quadruped_with_a_long_neck_is_still_refused():
    """Lenient long heads do not let a quadruped through: its legs leave the body
    sideways whichever branch is read as the head."""
    nodes, edges = quadruped()
    nodes = nodes.copy()
    neck = np.arange(15, 23)  # the neck+head chain, stretched to twice its length
    nodes[neck] = nodes[14] + 2.0 * (nodes[neck] - nodes[14])
    mesh, vnode = tube_surface(nodes, edges, 0.08)
    curve = SimpleNamespace(nodes=nodes, edges=edges, vertex_node=vnode, stats={})
    with pytest.raises(NotHumanError, match="not a recognizable human"):
        skeleton_from_curve(mesh, curve)


def test_a_reading_far_from_the_surface_is_tried_again_on_a_coarser_proxy():
    """The second opinion (api._retry_coarser): the reading that agrees better with the
    surface reading is kept, and the report says what was tried."""
    from armature.mesh import mesh_from_arrays
    from armature.skeleton.api import _disagreement, _retry_coarser

    m = make_mannequin("t")
    mesh = mesh_from_arrays(m.vertices, m.faces)
    res = run(m)
    first = _disagreement(res)
    assert first is not None and first < 0.06  # a good reading is not retried
    # as if the first reading had been far off: the coarser one is kept
    kept = _retry_coarser(mesh, res, 0.5, 3000)
    retry = kept.report["curve_skeleton"]["retry"]
    assert retry["kept"] == "second" and kept is not res
    assert retry["second_proxy_vertices"] <= 1500 and retry["second_disagreement_pct"] < 50
    assert np.mean([errors(kept, m.joints, m.height)[j] for j in LIMBS]) < 4.0
    # a first reading closer than the coarse one stays
    same = _retry_coarser(mesh, res, 0.0, 3000)
    assert same is res and same.report["curve_skeleton"]["retry"]["kept"] == "first"


def test_the_retry_reuses_the_mesh_s_envelope_and_surface_reading(shared_data, monkeypatch):
    """The coarser retry (the bunny: readings 4.66 % apart, the second one refused) cleans
    and envelopes the mesh once and reads its surface cues once for all three readings,
    and gives the skeleton the same bytes as reading everything again."""
    from armature.mesh import proxy as P
    from armature.skeleton import api

    path = shared_data / "dev" / "cases" / "quaternius_bunny_zup" / "mesh.ply"
    if not path.exists():
        pytest.skip("the development set's bunny is not here")
    calls = {"envelope_field": 0, "read_frame": 0}

    def counted(name, fn):
        def wrapper(*a, **k):
            calls[name] += 1
            return fn(*a, **k)
        return wrapper

    with monkeypatch.context() as mp:
        mp.setattr(P, "envelope_field", counted("envelope_field", P.envelope_field))
        mp.setattr(api, "read_frame", counted("read_frame", api.read_frame))
        res = api.build_skeleton(path)
    assert res.report["curve_skeleton"]["retry"]["kept"] == "surface reading"
    assert calls == {"envelope_field": 1, "read_frame": 1}
    assert res.curve.proxy_base is None  # the envelope's grid is not kept with the result
    # every reading from scratch, as before the reuse
    prepare = P.prepare_proxy
    monkeypatch.setattr(P, "prepare_proxy", lambda m, t=5000, base=None, **k: prepare(m, t, **k))
    monkeypatch.setattr(api, "_kept_frame", lambda cache, up: None)
    again = api.build_skeleton(path)
    assert format_bvh(again.motion) == format_bvh(res.motion)
    assert again.report["joints"] == res.report["joints"]


def test_a_subdivided_character_reads_like_the_original(shared_data, tmp_path):
    """CesiumMan midpoint-subdivided to 37k vertices (the same surface): its 5,000-vertex
    proxy contracted an arm into the head (left wrist 33 % of the height off, disagreement
    with the surface reading 7.7 %); the coarser second opinion reads it like the original."""
    import json

    import trimesh

    case = shared_data / "cases" / "cesiumman"
    if not case.exists():
        pytest.skip("shared case absent")
    src = trimesh.load(case / "mesh.ply", process=False)
    V, F = np.asarray(src.vertices), np.asarray(src.faces)
    while len(V) < 20000:
        V, F = trimesh.remesh.subdivide(V, F)
    trimesh.Trimesh(V, F, process=False).export(tmp_path / "sub.ply")
    gt = json.loads((case / "gt.json").read_text())
    from armature.skeleton import build_skeleton

    res = build_skeleton(tmp_path / "sub.ply")
    names = {"LShoulder": "LeftShoulder", "LElbow": "LeftElbow", "LWrist": "LeftWrist",
             "RShoulder": "RightShoulder", "RElbow": "RightElbow", "RWrist": "RightWrist"}
    err = {k: float(np.linalg.norm(res.joints[v] - np.array(gt["joints"][k]))) / gt["height"]
           for k, v in names.items()}
    assert max(err.values()) < 0.05, err
    assert res.report["curve_skeleton"]["retry"]["kept"] == "second"
