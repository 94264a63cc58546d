"""Bone-heat skin weights (armature.rig.weights) on generated meshes: capsule chains and the
synthetic mannequin. Helpers here (skeleton_of_mannequin, tube, fk) are reused by the glTF
tests."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armature.bvh.model import Motion, Skeleton
from armature.errors import ArmatureError
from armature.rig.skinning import pose_vertices
from armature.rig.weights import (
    bone_segments,
    closest_points_on_segments,
    limit_influences,
    rank_bones,
    rest_joint_positions,
    skin_weights,
)

CH6 = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
CH3 = CH6[3:]

PARENT = {
    "Hips": None, "Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
    "LeftShoulder": "Chest", "LeftElbow": "LeftShoulder", "LeftWrist": "LeftElbow",
    "RightShoulder": "Chest", "RightElbow": "RightShoulder", "RightWrist": "RightElbow",
    "LeftHip": "Hips", "LeftKnee": "LeftHip", "LeftAnkle": "LeftKnee",
    "RightHip": "Hips", "RightKnee": "RightHip", "RightAnkle": "RightKnee",
}  # fmt: skip
END = {"Head": "HeadTop", "LeftWrist": "LeftHandTip", "RightWrist": "RightHandTip",
       "LeftAnkle": "LeftToeTip", "RightAnkle": "RightToeTip"}
LIMB_SEGMENTS = {(p + a, p + b) for p in ("Left", "Right") for a, b in
                 (("Shoulder", "Elbow"), ("Elbow", "Wrist"), ("Hip", "Knee"), ("Knee", "Ankle"))}


def skeleton_of_mannequin(m) -> Skeleton:
    """The canonical 17-joint skeleton whose rest pose puts each joint where the mannequin's
    true joint is (root with 6 channels, others ZXY), End Sites at the extremities."""
    names = list(PARENT)
    parents = [names.index(PARENT[n]) if PARENT[n] else -1 for n in names]
    pos = np.array([m.joints[n] for n in names])
    offsets = np.array([pos[j] - (pos[p] if p >= 0 else 0.0) for j, p in enumerate(parents)])
    ends = {names.index(k): m.joints[v] - m.joints[k] for k, v in END.items()}
    return Skeleton(names, parents, offsets, [CH6 if p < 0 else CH3 for p in parents], ends)


def tube(length=3.0, radius=0.3, edge=0.06):
    """A closed capsule along +Z from z=0 to z=length (hemispherical caps outside)."""
    import trimesh

    m = trimesh.creation.capsule(height=length, radius=radius, count=[24, 24])
    m = m.subdivide_to_size(edge)
    v = np.array(m.vertices)
    v[:, 2] += length / 2
    return v, np.array(m.faces)


def chain_skeleton(n=3, step=1.0) -> Skeleton:
    names = [f"J{i}" for i in range(n)]
    offsets = [[0.0, 0.0, 0.0]] + [[0.0, 0.0, step]] * (n - 1)
    return Skeleton(names, [-1] + list(range(n - 1)), offsets, [CH6] + [CH3] * (n - 1),
                    {n - 1: [0.0, 0.0, step]})


def fk(skeleton: Skeleton, rotations, translations):
    """Global positions (F, J, 3) and rotations (F, J, 4) (BVH: local = T(t)·R)."""
    F, J = rotations.shape[:2]
    gr = [None] * J
    gp = np.zeros((F, J, 3))
    for j, p in enumerate(skeleton.parents):
        r = Rotation.from_quat(rotations[:, j])
        if p < 0:
            gr[j], gp[:, j] = r, translations[:, j]
        else:
            gr[j] = gr[p] * r
            gp[:, j] = gp[:, p] + gr[p].apply(translations[:, j])
    return gp, np.stack([g.as_quat() for g in gr], axis=1)


def check_rows(idx, w, num_joints):
    assert idx.shape == w.shape and idx.shape[1] == 4
    assert idx.dtype.kind == "i" and idx.min() >= 0 and idx.max() < num_joints
    assert np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-9)
    assert np.all(np.diff(w, axis=1) <= 1e-12), "rows sorted by decreasing weight"
    assert np.all(idx[w == 0] == 0), "empty slots carry joint index 0"


# -- capsule chains -------------------------------------------------------------------


def test_tube_chain_weights_follow_the_bones():
    v, f = tube()
    sk = chain_skeleton()
    idx, w = skin_weights(v, f, sk)
    check_rows(idx, w, 3)
    truth = np.clip(np.floor(v[:, 2]), 0, 2).astype(int)
    interior = np.abs(v[:, 2] - np.round(v[:, 2])) > 0.15  # away from the joint planes
    assert (idx[interior, 0] == truth[interior]).mean() > 0.99
    # Smooth across a joint: at the joint plane both bones share the vertex.
    at_joint = np.abs(v[:, 2] - 1.0) < 0.03
    shared = np.isin(idx[at_joint, :2], [0, 1]).all(axis=1) & (w[at_joint, 1] > 0.3)
    assert shared.mean() > 0.9
    # Far from the joints one bone dominates fully.
    mid = np.abs(v[:, 2] - 1.5) < 0.03
    assert np.all(w[mid, 0] > 0.75)


def test_split_vertices_are_welded_so_seams_do_not_crack():
    """A triangle soup (every face with its own three vertices, like STL): coincident
    vertices get identical weights, equal to those of the welded mesh."""
    v, f = tube(edge=0.12)
    sk = chain_skeleton()
    soup_v = v[f.reshape(-1)]
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    idx_s, w_s = skin_weights(soup_v, soup_f, sk)
    idx, w = skin_weights(v, f, sk)
    np.testing.assert_array_equal(idx_s, idx[f.reshape(-1)])
    np.testing.assert_allclose(w_s, w[f.reshape(-1)], atol=1e-9)


def test_joint_positions_form_equals_skeleton_form():
    v, f = tube()
    sk = chain_skeleton()
    pos = rest_joint_positions(sk)
    a = skin_weights(v, f, sk)
    b = skin_weights(v, f, pos, parents=sk.parents, end_sites={2: pos[2] + [0, 0, 1.0]})
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_allclose(a[1], b[1])


def test_a_bone_does_not_reach_through_empty_space():
    """Two parallel closed tubes a little apart: no vertex is dominated by the other tube's
    bones, not even on the sides that face each other (distances run through the solid)."""
    va, fa = tube(length=2.0, radius=0.25)
    vb = va + [0.56, 0.0, 0.0]  # 6 cm of air between them: two voxel cells
    v = np.vstack([va, vb])
    f = np.vstack([fa, fa + len(va)])
    pos = np.array([[0, 0, 0], [0, 0, 1.0], [0.56, 0, 0], [0.56, 0, 1.0]])
    parents = np.array([-1, 0, -1, 2])
    ends = {1: [0, 0, 2.0], 3: [0.56, 0, 2.0]}
    idx, w = skin_weights(v, f, pos, parents=parents, end_sites=ends)
    check_rows(idx, w, 4)
    dense = np.zeros((len(v), 4))
    np.add.at(dense, (np.repeat(np.arange(len(v)), 4), idx.ravel()), w.ravel())
    assert np.all(dense[: len(va), 2:] == 0) and np.all(dense[len(va):, :2] == 0)


def test_open_mesh_weights_follow_the_bones():
    """An open tube (lower cap removed): the winding number fills its inside."""
    v, f = tube()
    keep = ~(v[f][:, :, 2] < 0.0).any(axis=1)  # drop the lower cap: open
    f = f[keep]
    sk = chain_skeleton()
    idx, w = skin_weights(v, f, sk)
    check_rows(idx, w, 3)
    used = np.unique(f)
    truth = np.clip(np.floor(v[used, 2]), 0, 2).astype(int)
    interior = np.abs(v[used, 2] - np.round(v[used, 2])) > 0.2
    assert (idx[used][interior, 0] == truth[interior]).mean() > 0.99


def test_ties_at_a_shared_joint_go_to_the_bone_the_point_faces():
    """Two bones meeting at a right angle at (1, 0, 0): points past the end of the first
    and before the start of the second are equally near both; the angle bisector decides
    (the heel behind an ankle belongs to the foot), whatever the order of the segments."""
    a = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    b = np.array([[1.0, 0, 0], [1.0, 1, 0]])
    pts = np.array([[1.3, -0.1, 0], [1.1, -0.3, 0], [0.5, 0.2, 0], [1.2, 0.5, 0]])
    for perm in ([0, 1], [1, 0]):
        order, _, d = rank_bones(pts, a[perm], b[perm])
        first = np.array(perm)[order[:, 0]]
        assert list(first) == [1, 0, 0, 1]
        assert np.isclose(d[0, 0], d[0, 1]) and np.isclose(d[1, 0], d[1, 1])


def test_limit_influences_truncates_and_renormalizes():
    W = np.array([[0.5, 0.2, 0.1, 0.1, 0.1], [0, 0, 0, 0, 0], [0.0, 3.0, 0.0, 0.0, 1.0]])
    idx, w = limit_influences(W, 4, fallback=np.array([0, 4, 0]))
    check_rows(idx, w, 5)
    assert list(idx[0]) [:1] == [0] and np.isclose(w[0, 0], 0.5 / 0.9)
    assert idx[1, 0] == 4 and w[1, 0] == 1.0
    assert list(idx[2, :2]) == [1, 4] and np.allclose(w[2, :2], [0.75, 0.25])


@pytest.mark.parametrize("bad", ["index", "nan", "shape"])
def test_bad_input_raises_one_line_error(bad):
    v, f = tube(edge=0.3)
    sk = chain_skeleton()
    if bad == "index":
        f = f.copy()
        f[0, 0] = len(v) + 5
    elif bad == "nan":
        v = v.copy()
        v[3, 1] = np.nan
    else:
        v = v[:, :2]
    with pytest.raises(ArmatureError) as e:
        skin_weights(v, f, sk)
    assert "\n" not in str(e.value)


# -- the mannequin --------------------------------------------------------------------


@pytest.fixture(scope="module", params=["t", "a", "down"])
def rigged_mannequin(request):
    from armature.synthetic.mannequin import make_mannequin

    m = make_mannequin(request.param)
    sk = skeleton_of_mannequin(m)
    idx, w = skin_weights(m.vertices, m.faces, sk)
    return m, sk, idx, w


def test_mannequin_weights_are_valid_and_dominated_by_the_true_bone(rigged_mannequin):
    m, sk, idx, w = rigged_mannequin
    check_rows(idx, w, sk.num_joints)
    # The joint a vertex belongs to in skin terms: the owner (parent joint) of its bone.
    owner = np.array([sk.index(m.segments[b][0]) for b in m.vertex_bone])
    dominated = idx[:, 0] == owner
    # The mannequin's labels follow the straight-line nearest bone (angle bisector at a
    # joint); the weights follow distances through the solid, which the artists' own
    # weights prefer (score_skin.py, development set: hip regions 0.52 / 0.57 % against the
    # straight-line rigid baseline's 0.76 / 0.89). They differ where the bisector is
    # shallow: the top of the thigh above the hip joint (Hips), the armpit, the neck.
    # Measured (4k vertices, t / a / down; the mannequin as decimated since the proxy's
    # pymeshlab fallback, 6578cd2): all 0.912 / 0.917 / 0.893, within the bone's span
    # 0.969 / 0.973 / 0.956, limbs 0.885 / 0.882 / 0.855, mid-bone 0.998 / 1.0 / 0.991,
    # mid-limb 1.0 (the earlier decimation: 0.934 / 0.937 / 0.919 overall). (Issue 8's bone
    # heat: 0.964-0.970 overall, limbs 0.994-0.998.)
    assert dominated.mean() >= 0.88
    ends = m.segment_endpoints()[m.vertex_bone]
    ab = ends[:, 1] - ends[:, 0]
    t = np.einsum("vk,vk->v", m.vertices - ends[:, 0], ab) / np.einsum("vk,vk->v", ab, ab)
    within = (t >= 0) & (t <= 1)
    assert dominated[within].mean() >= 0.95
    limb = np.array([tuple(m.segments[b]) in LIMB_SEGMENTS for b in m.vertex_bone])
    assert dominated[limb].mean() >= 0.84
    mid = (t > 0.2) & (t < 0.8)
    assert dominated[mid].mean() >= 0.98
    assert dominated[mid & limb].mean() >= 0.99


def test_posed_limb_vertices_stay_within_a_bone_length_of_their_bone(rigged_mannequin):
    m, sk, idx, w = rigged_mannequin
    rng = np.random.default_rng(7)
    F = 12
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (F, sk.num_joints, 1))
    # Large but plausible joint angles on every joint (up to 80° per axis).
    eul = rng.uniform(-80, 80, size=(F, sk.num_joints, 3))
    eul[:, 0] = rng.uniform(-30, 30, size=(F, 3))
    rot[:] = Rotation.from_euler("ZXY", eul.reshape(-1, 3), degrees=True).as_quat().reshape(F, -1, 4)
    tr = np.tile(sk.offsets, (F, 1, 1))
    tr[:, 0] += rng.normal(0, 0.3, size=(F, 3))
    gp, gq = fk(sk, rot, tr)
    posed = pose_vertices(m.vertices, idx, w, rest_joint_positions(sk), gq, gp)
    assert posed.shape == (F, len(m.vertices), 3)
    for seg_i, (a, b) in enumerate(m.segments):
        if (a, b) not in LIMB_SEGMENTS:
            continue
        sel = m.vertex_bone == seg_i
        ja, jb = sk.index(a), sk.index(b)
        length = np.linalg.norm(sk.offsets[jb])
        for fr in range(F):
            _, d = closest_points_on_segments(posed[fr, sel], gp[fr, ja][None], gp[fr, jb][None])
            assert d.max() <= length, f"{a}->{b} frame {fr}: {d.max():.3f} > {length:.3f}"


def test_rest_pose_skinning_is_the_identity(rigged_mannequin):
    m, sk, idx, w = rigged_mannequin
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (1, sk.num_joints, 1))
    gp, gq = fk(sk, rot, sk.offsets[None])
    posed = pose_vertices(m.vertices, idx, w, rest_joint_positions(sk), gq, gp)
    np.testing.assert_allclose(posed[0], m.vertices, atol=1e-12)


def test_segments_of_a_skeleton_belong_to_the_parent_joint():
    from armature.synthetic.mannequin import make_mannequin

    m = make_mannequin("t", target_vertices=1500, resolution=60)
    sk = skeleton_of_mannequin(m)
    a, b, owner = bone_segments(sk)
    assert len(a) == 16 + 5  # one per child link plus one per End Site
    for s in range(len(a)):
        np.testing.assert_allclose(a[s], rest_joint_positions(sk)[owner[s]])


def test_motion_model_round_trip_for_fk_helper():
    sk = chain_skeleton()
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (2, 3, 1))
    rot[1, 1] = Rotation.from_euler("x", 90, degrees=True).as_quat()
    Motion(sk, 1 / 30, rot, np.tile(sk.offsets, (2, 1, 1)))
    gp, _ = fk(sk, rot, np.tile(sk.offsets, (2, 1, 1)))
    np.testing.assert_allclose(gp[1, 2], [0, -1, 1], atol=1e-12)
