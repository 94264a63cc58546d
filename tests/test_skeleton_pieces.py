"""Joint pieces (armature.skeleton.pieces): on a body of rigid pieces the placed elbows,
wrists, knees and shoulders move to the centres of their pivot pieces, and nothing else
does (generated bodies: capsule segments with a ball at each pivot)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from armature.skeleton.pieces import mesh_pieces, snap_to_joint_pieces
from armature.synthetic.mannequin import SEGMENTS, make_mannequin

PIVOTS = ["LeftShoulder", "LeftElbow", "LeftWrist", "RightShoulder", "RightElbow",
          "RightWrist", "LeftKnee", "RightKnee"]


@pytest.fixture(scope="module")
def truth():
    return {k: np.asarray(v, float) for k, v in make_mannequin().joints.items()}


def _segment(a, b, radius, gap):
    d = b - a
    L = float(np.linalg.norm(d))
    u = d / L
    seg = np.array([a + gap * u, b - gap * u])
    return trimesh.creation.cylinder(radius=radius, segment=seg, sections=16)


def _limb_axis(joints, name):
    side = "Left" if name.startswith("Left") else "Right"
    a, b = ("Shoulder", "Wrist") if "Knee" not in name else ("Hip", "Ankle")
    u = joints[side + b] - joints[side + a]
    return u / np.linalg.norm(u)


def robot(joints, *, balls=PIVOTS, ball=None, pad=None, uv_rings=None):
    """Capsule-free robot: a cylinder per bone, separated from its neighbours by a gap, and
    a ball (an icosphere; with ``uv_rings`` a UV sphere of that many rings, poles on the
    limb) at each joint of ``balls``; ``pad``: a half shell in front of the left knee
    instead of a ball."""
    parts = []
    for a, b in SEGMENTS:
        if a in joints and b in joints:
            parts.append(_segment(joints[a], joints[b], 0.03, 0.045))
    for name in balls:
        if uv_rings is None:
            s = trimesh.creation.icosphere(subdivisions=2, radius=ball or 0.04)
        else:
            s = trimesh.creation.uv_sphere(radius=ball or 0.04, count=[uv_rings, 16])
            s.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], _limb_axis(joints, name)))
        s.apply_translation(joints[name])
        parts.append(s)
    if pad is not None:
        s = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
        keep = s.vertices[s.faces].mean(axis=1)[:, 2] > 0.01  # the front half only
        s.update_faces(keep)
        s.remove_unreferenced_vertices()
        s.apply_translation(joints[pad] + [0.0, 0.0, 0.04])
        parts.append(s)
    m = trimesh.util.concatenate(parts)
    return np.asarray(m.vertices), np.asarray(m.faces)


def _misplaced(truth, shift=0.05):
    """The placed joints: each pivot moved along its limb (as a surface reading errs)."""
    j = {k: v.copy() for k, v in truth.items()}
    for name in PIVOTS:
        side = name[:4] if name.startswith("Left") else name[:5]
        a, b = (("Shoulder", "Wrist") if "Knee" not in name else ("Hip", "Ankle"))
        u = truth[side + b] - truth[side + a]
        j[name] = j[name] + shift * u
    return j


def test_pieces_are_counted_with_seam_vertices_merged():
    box = trimesh.creation.box()
    V, F = np.asarray(box.vertices), np.asarray(box.faces)
    # split every face's corners into their own vertices, as a glTF UV seam does
    V2, F2 = V[F].reshape(-1, 3), np.arange(3 * len(F)).reshape(-1, 3)
    assert mesh_pieces(V2, F2)[0] == 1
    two = trimesh.util.concatenate([box, box.copy().apply_translation([3.0, 0, 0])])
    assert mesh_pieces(np.asarray(two.vertices), np.asarray(two.faces))[0] == 2


def test_pivots_snap_to_their_balls(truth):
    V, F = robot(truth)
    joints = _misplaced(truth)
    moved = snap_to_joint_pieces(joints, V, F)
    assert sorted(m["joint"] for m in moved) == sorted(PIVOTS)
    for name in PIVOTS:
        assert np.linalg.norm(joints[name] - truth[name]) < 2e-3, name
    for name in ("Hips", "LeftHip", "LeftAnkle", "Neck"):  # never moved
        assert np.array_equal(joints[name], truth[name])


@pytest.mark.parametrize("rings", [6, 9, 12, 32])
def test_uv_sphere_pivots_snap_too(truth, rings):
    """UV spheres (a modelling tool's default ball) with their poles on the limb are a
    little longer along it than across their widest ring of vertices (1.001-1.052): they
    are balls all the same (before, the compactness test at exactly 1.0 refused every one
    of them, as it did the Godot mannequin's shoulder balls)."""
    V, F = robot(truth, uv_rings=rings)
    joints = _misplaced(truth)
    moved = snap_to_joint_pieces(joints, V, F)
    assert sorted(m["joint"] for m in moved) == sorted(PIVOTS)
    for name in PIVOTS:
        assert np.linalg.norm(joints[name] - truth[name]) < 2e-3, name


def test_a_ball_on_one_side_only_is_a_decoration(truth):
    V, F = robot(truth, balls=[p for p in PIVOTS if p != "RightElbow"])
    joints = _misplaced(truth)
    moved = {m["joint"] for m in snap_to_joint_pieces(joints, V, F)}
    assert "LeftElbow" not in moved and "RightElbow" not in moved
    assert {"LeftWrist", "RightWrist"} <= moved


def test_a_knee_pad_is_not_a_pivot(truth):
    balls = [p for p in PIVOTS if "Knee" not in p]
    V, F = robot(truth, balls=balls, pad="LeftKnee")
    V2, F2 = robot(truth, balls=balls, pad="RightKnee")
    V = np.vstack([V, V2])
    F = np.vstack([F, F2 + len(V2)])
    joints = _misplaced(truth)
    moved = {m["joint"] for m in snap_to_joint_pieces(joints, V, F)}
    assert not moved & {"LeftKnee", "RightKnee"}


def test_a_piece_as_long_as_a_forearm_is_a_segment_not_a_pivot(truth):
    V, F = robot(truth, ball=0.2)  # balls of a fifth of the height: larger than a pivot
    joints = _misplaced(truth)
    assert snap_to_joint_pieces(joints, V, F) == []


def test_one_piece_meshes_are_left_alone(truth):
    m = make_mannequin()
    joints = _misplaced(truth)
    before = {k: v.copy() for k, v in joints.items()}
    assert snap_to_joint_pieces(joints, m.vertices, m.faces) == []
    assert all(np.array_equal(joints[k], before[k]) for k in joints)


def test_rotated_scaled_and_mirrored_robots_snap_alike(truth):
    from scipy.spatial.transform import Rotation

    V, F = robot(truth)
    R = Rotation.from_euler("xyz", [31, -47, 112], degrees=True).as_matrix() * 3.7
    R[:, 0] *= -1  # and mirrored (faces reversed so the surface stays outward)
    joints = {k: v @ R.T for k, v in _misplaced(truth).items()}
    moved = snap_to_joint_pieces(joints, V @ R.T, F[:, ::-1])
    assert sorted(m["joint"] for m in moved) == sorted(PIVOTS)
    for name in PIVOTS:
        assert np.linalg.norm(joints[name] - truth[name] @ R.T) < 3.7 * 2e-3, name


@pytest.mark.parametrize("how", ["as is", "rotated"])
def test_a_real_mannequin_of_pieces(shared_data, tmp_path, how):
    """The Godot mannequin (60 pieces, a ball at each elbow, wrist and knee): the pivots
    snap, and the elbows and wrists land within 0.5 % of the height of the artist's
    joints (2.5-4.4 % placed from the surface), also turned Z-up."""
    import json

    from armature.skeleton import build_skeleton

    case = shared_data / "dev" / "cases" / "godot_mannequiny"
    if not case.exists():
        pytest.skip("development case absent")
    gt = json.loads((case / "gt.json").read_text())
    T = np.eye(3) if how == "as is" else np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    m = trimesh.load(case / "mesh.ply", process=False)
    m.vertices = m.vertices @ T.T
    path = tmp_path / "m.ply"
    m.export(path)
    res = build_skeleton(path)
    snapped = {p["joint"] for p in res.report["joint_pieces"]}
    assert {"LeftElbow", "RightElbow", "LeftWrist", "RightWrist"} <= snapped
    for ours, theirs in [("LeftElbow", "LElbow"), ("RightElbow", "RElbow"),
                         ("LeftWrist", "LWrist"), ("RightWrist", "RWrist")]:
        err = np.linalg.norm(res.joints[ours] - T @ np.array(gt["joints"][theirs]))
        assert err / gt["height"] < 0.005, (ours, err / gt["height"])


def test_bracelets_threaded_on_the_forearm_are_no_wrists(truth):
    """A ring round each forearm near the wrist (the forearm runs through it) is jewellery
    or a cuff, not a pivot: the wrists stay where they were placed."""
    V, F = robot(truth, balls=[p for p in PIVOTS if "Wrist" not in p])
    parts = [(V, F)]
    for side in ("Left", "Right"):
        e, w = truth[side + "Elbow"], truth[side + "Wrist"]
        ring = trimesh.creation.torus(major_radius=0.034, minor_radius=0.008)
        # the torus axis is +Z: turn it onto the forearm, then put it 60 % of the way down
        ring.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], w - e))
        ring.apply_translation(e + 0.6 * (w - e))
        parts.append((np.asarray(ring.vertices), np.asarray(ring.faces)))
    Vs, Fs, n = [], [], 0
    for v, f in parts:
        Vs.append(v)
        Fs.append(f + n)
        n += len(v)
    joints = _misplaced(truth, shift=-0.03)
    placed = {k: v.copy() for k, v in joints.items()}
    moved = {m["joint"] for m in snap_to_joint_pieces(joints, np.vstack(Vs), np.vstack(Fs))}
    assert not moved & {"LeftWrist", "RightWrist"}
    assert np.array_equal(joints["LeftWrist"], placed["LeftWrist"])
    assert {"LeftElbow", "RightElbow"} <= moved


def _clavicle_ball(truth, side):
    """A point a third of the way from the chest's centre line to the shoulder."""
    s = truth[side + "Shoulder"]
    return s + (np.array([0.0, s[1], s[2]]) - s) * 0.35


def test_the_outer_of_two_shoulder_pivots_is_the_upper_arms(truth):
    """A VRM figure's clavicle cube and its upper arm's cube: the shoulder joint is the
    outer one, even when the placed shoulder is nearer the inner one."""
    V, F = robot(truth)
    extra = []
    for side in ("Left", "Right"):
        b = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
        b.apply_translation(_clavicle_ball(truth, side))
        extra.append(b)
    m = trimesh.util.concatenate([trimesh.Trimesh(V, F, process=False), *extra])
    joints = {k: v.copy() for k, v in truth.items()}
    for side in ("Left", "Right"):  # placed between the two, nearer the inner ball
        joints[side + "Shoulder"] = 0.4 * truth[side + "Shoulder"] + 0.6 * _clavicle_ball(truth, side)
    snap_to_joint_pieces(joints, np.asarray(m.vertices), np.asarray(m.faces))
    for side in ("Left", "Right"):
        assert np.linalg.norm(joints[side + "Shoulder"] - truth[side + "Shoulder"]) < 2e-3, side


def test_a_piece_claimed_by_two_joints_goes_to_the_same_joint_on_both_sides(truth):
    """Elbow balls only, the placed elbows and wrists about equally far from them — the
    left a little nearer its elbow, the right a little nearer its wrist: the limb's more
    proximal joint keeps a piece both claim, so both balls go to the elbows and both snap
    (nearest per side gave one to each joint, and a joint snaps only with its mirror
    image; on a decimated VRM figure both cubes went to the wrists, 15 % off)."""
    V, F = robot(truth, balls=["LeftElbow", "RightElbow"])
    joints = {k: v.copy() for k, v in truth.items()}
    for side, (de, dw) in (("Left", (0.050, 0.055)), ("Right", (0.052, 0.051))):
        e, w = truth[side + "Elbow"], truth[side + "Wrist"]
        u = (w - e) / np.linalg.norm(w - e)
        joints[side + "Elbow"] = e - de * u
        joints[side + "Wrist"] = e + dw * u
    moved = {m["joint"] for m in snap_to_joint_pieces(joints, V, F)}
    assert {"LeftElbow", "RightElbow"} <= moved
    for side in ("Left", "Right"):
        assert np.linalg.norm(joints[side + "Elbow"] - truth[side + "Elbow"]) < 2e-3


def test_a_wrist_follows_its_elbows_pivot_when_the_forearm_became_implausible(truth):
    """The elbows snap to their balls, the wrists were placed a third of a forearm out:
    they move to the anthropometric share along their forearms; wrists that leave
    plausible forearms stay where they were placed."""
    from armature.skeleton.slices import ELBOW_FRACTION

    V, F = robot(truth, balls=["LeftElbow", "RightElbow"])

    def placed(wrist_at):
        joints = {k: v.copy() for k, v in truth.items()}
        for side in ("Left", "Right"):
            e, w = truth[side + "Elbow"], truth[side + "Wrist"]
            joints[side + "Elbow"] = e + 0.03 * (w - e) / np.linalg.norm(w - e)
            joints[side + "Wrist"] = e + wrist_at * (w - e)
        return joints

    joints = placed(0.35)
    moved = {m["joint"]: m for m in snap_to_joint_pieces(joints, V, F)}
    for side in ("Left", "Right"):
        assert moved[side + "Wrist"]["rule"] == "forearm after the elbow's pivot"
        upper = np.linalg.norm(truth[side + "Elbow"] - truth[side + "Shoulder"])
        fore = np.linalg.norm(joints[side + "Wrist"] - joints[side + "Elbow"])
        assert upper / (upper + fore) == pytest.approx(ELBOW_FRACTION, abs=0.01)
    joints = placed(0.9)
    before = {k: v.copy() for k, v in joints.items()}
    moved = {m["joint"] for m in snap_to_joint_pieces(joints, V, F)}
    assert {"LeftElbow", "RightElbow"} <= moved and not {"LeftWrist", "RightWrist"} & moved
    assert np.array_equal(joints["LeftWrist"], before["LeftWrist"])
