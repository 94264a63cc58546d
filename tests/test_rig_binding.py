"""Geodesic voxel binding (armature.rig.weights.bind_skin) on generated characters: what an
artist's weights respect — mirror symmetry, no weight across touching legs, separate rigid
pieces on one bone, every vertex weighted — and the report."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from armature.rig.weights import bind_skin, rest_joint_positions, skin_weights
from armature.synthetic.mannequin import make_mannequin
from tests.test_rig_weights import check_rows, skeleton_of_mannequin

LEG = ("Hip", "Knee", "Ankle")


def dense(idx, w, J):
    D = np.zeros((len(idx), J))
    np.add.at(D, (np.repeat(np.arange(len(idx)), idx.shape[1]), idx.ravel()), w.ravel())
    return D


def swap_side(name: str) -> str:
    if name.startswith("Left"):
        return "Right" + name[4:]
    if name.startswith("Right"):
        return "Left" + name[5:]
    return name


@pytest.fixture(scope="module")
def mannequin():
    m = make_mannequin("a")
    return m, skeleton_of_mannequin(m)


def test_a_mirrored_character_gets_mirrored_weights(mannequin):
    m, sk = mannequin
    centre = (m.vertices.max(axis=0) + m.vertices.min(axis=0)) / 2
    flip = np.array([-1.0, 1.0, 1.0])

    def mirror(p):
        return (np.asarray(p) - centre) * flip + centre

    class Mirrored:
        joints = {k: mirror(m.joints[swap_side(k)]) for k in m.joints}

    sk_m = skeleton_of_mannequin(Mirrored)
    v_m = mirror(m.vertices)
    f_m = m.faces[:, ::-1]  # keep the triangles facing out
    W = dense(*skin_weights(m.vertices, m.faces, sk), sk.num_joints)
    W_m = dense(*skin_weights(v_m, f_m, sk_m), sk.num_joints)
    perm = [sk.index(swap_side(n)) for n in sk.names]
    diff = np.abs(W_m[:, perm] - W).max(axis=1)
    # The voxel grid is centred on the box, so its cells map onto each other: the only
    # differences left are rounding ties of a surface sample on a cell face.
    assert np.percentile(diff, 99) < 1e-6
    assert diff.max() < 0.05


def test_touching_legs_get_no_weight_from_the_other_leg():
    """Thighs and knees pressed together (fused where they touch): no vertex of one leg
    carries weight of the other leg's joints (bone heat gave knees ~10 % of the other
    knee's weight through the contact)."""
    m = make_mannequin("a", proportions={"hip_width": 0.5, "girth": 1.2})
    sk = skeleton_of_mannequin(m)
    assert np.abs(m.vertices[:, 0][m.vertices[:, 1] < m.joints["LeftHip"][1]]).min() < 0.01
    W = dense(*skin_weights(m.vertices, m.faces, sk), sk.num_joints)
    left = [sk.index("Left" + j) for j in LEG]
    right = [sk.index("Right" + j) for j in LEG]
    # the legs below the groin (at the hip joints' height the pelvis blends with both)
    below = m.vertices[:, 1] < m.joints["LeftHip"][1] - 0.03 * m.height
    x = m.vertices[:, 0]
    assert W[below & (x > 0.005)][:, right].max() == 0.0
    assert W[below & (x < -0.005)][:, left].max() == 0.0
    # and the legs still bend smoothly at the knee
    knee = np.abs(m.vertices[:, 1] - m.joints["LeftKnee"][1]) < 0.01
    both = W[knee & (x > 0)][:, [sk.index("LeftHip"), sk.index("LeftKnee")]]
    assert (both.min(axis=1) > 0.2).mean() > 0.5


def _with_pieces(m, pieces):
    v, f = m.vertices, m.faces
    for pv, pf in pieces:
        f = np.vstack([f, np.asarray(pf) + len(v)])
        v = np.vstack([v, pv])
    return v, f


def test_separate_rigid_pieces_follow_one_bone(mannequin):
    m, sk = mannequin
    head, top = m.joints["Head"], m.joints["HeadTop"]
    eye = trimesh.creation.icosphere(2, radius=0.012)
    eye_v = eye.vertices + head + 0.45 * (top - head) + [0.03, 0.0, 0.07]
    elbow, wrist = m.joints["LeftElbow"], m.joints["LeftWrist"]
    axis = (wrist - elbow) / np.linalg.norm(wrist - elbow)
    bracer = trimesh.creation.cylinder(radius=0.05, height=0.06, sections=24)
    rot = trimesh.geometry.align_vectors([0, 0, 1], axis)
    bracer_v = trimesh.transform_points(bracer.vertices, rot) + (elbow + wrist) / 2
    shoulder = m.joints["LeftShoulder"]
    sleeve = trimesh.creation.cylinder(radius=0.065, height=0.16, sections=24)
    sleeve = sleeve.subdivide_to_size(0.01)
    up = (elbow - shoulder) / np.linalg.norm(elbow - shoulder)
    rot = trimesh.geometry.align_vectors([0, 0, 1], (up + axis) / np.linalg.norm(up + axis))
    sleeve_v = trimesh.transform_points(sleeve.vertices, rot) + elbow
    v, f = _with_pieces(m, [(eye_v, eye.faces), (bracer_v, bracer.faces),
                            (sleeve_v, sleeve.faces)])
    binding = bind_skin(v, f, sk)
    check_rows(binding.indices, binding.weights, sk.num_joints)
    W = dense(binding.indices, binding.weights, sk.num_joints)
    n0 = len(m.vertices)
    eye_w = W[n0:n0 + len(eye_v)]
    assert np.all(eye_w[:, sk.index("Head")] == 1.0)
    bracer_w = W[n0 + len(eye_v):n0 + len(eye_v) + len(bracer_v)]
    assert np.all(bracer_w[:, sk.index("LeftElbow")] == 1.0)  # the forearm's joint
    sleeve_w = W[n0 + len(eye_v) + len(bracer_v):]
    # a piece that bends at a joint is weighted like the body: both sides of the elbow
    assert sleeve_w[:, sk.index("LeftShoulder")].max() == 1.0
    assert sleeve_w[:, sk.index("LeftElbow")].max() == 1.0
    assert ((sleeve_w > 0).sum(axis=1) > 1).any()
    assert binding.report["pieces"] == 4 and binding.report["pieces_rigid"] == 2


def test_a_piece_away_from_the_body_is_bound_and_reported(mannequin):
    m, sk = mannequin
    box = trimesh.creation.box([0.1, 0.1, 0.1])
    v, f = _with_pieces(m, [(box.vertices + [1.5, 1.0, 0.0], box.faces)])
    binding = bind_skin(v, f, sk)
    check_rows(binding.indices, binding.weights, sk.num_joints)
    far = binding.indices[len(m.vertices):]
    assert np.all(binding.weights[len(m.vertices):, 0] == 1.0)
    assert len(set(far[:, 0])) == 1
    (warning,) = binding.report["warnings"]
    assert "not connected" in warning and "8 vertices" in warning


def test_the_report_says_how_the_weights_were_made(mannequin):
    m, sk = mannequin
    r = bind_skin(m.vertices, m.faces, sk).report
    assert r["method"] == "geodesic voxel binding"
    assert 0 < r["voxel_size"] < 0.05 * m.height
    assert r["pieces"] == 1 and r["pieces_rigid"] == 0 and r["warnings"] == []
    assert r["seconds"] > 0 and r["max_influences"] == 4


def test_every_vertex_is_weighted_at_most_four_times(mannequin):
    m, sk = mannequin
    idx, w = skin_weights(m.vertices, m.faces, sk)
    check_rows(idx, w, sk.num_joints)
    assert np.all(w[:, 0] > 0)
    # the rest pose deforms nothing, so the weights change nothing at rest
    assert rest_joint_positions(sk).shape == (sk.num_joints, 3)


def test_a_piece_lying_on_both_shoulders_follows_the_chest_not_one_side(mannequin):
    """A yoke across the upper back, its ends over both shoulders, no bone inside it: its
    vertices' hosts split between the left and the right shoulder, and it follows their
    common parent (the first of a tie would have bound a symmetric piece to one side)."""
    m, sk = mannequin
    ls, rs = m.joints["LeftShoulder"], m.joints["RightShoulder"]
    at = (np.abs(m.vertices[:, 1] - ls[1] - 0.03) < 0.01) & (np.abs(m.vertices[:, 0]) < 0.05)
    back = m.vertices[at][:, 2].min()
    yoke = trimesh.creation.box([1.7 * np.linalg.norm(ls - rs), 0.02, 0.01])
    yoke_v = yoke.vertices + [(ls[0] + rs[0]) / 2, ls[1] + 0.03, back - 0.006]
    v, f = _with_pieces(m, [(yoke_v, yoke.faces)])
    binding = bind_skin(v, f, sk)
    W = dense(binding.indices, binding.weights, sk.num_joints)
    assert np.all(W[len(m.vertices):, sk.index("Chest")] == 1.0)
