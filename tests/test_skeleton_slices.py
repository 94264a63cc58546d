"""The surface reading (armature.skeleton.slices) on generated bodies and leg profiles."""

from __future__ import annotations

import numpy as np
import pytest

from armature.skeleton import JOINTS
from armature.skeleton.placement import sample_surface
from armature.skeleton.slices import FOOT_BIN, _foot_top, read_joints
from armature.synthetic.mannequin import make_mannequin

LIMBS = [j for j in JOINTS if j.startswith(("Left", "Right"))]
UP, FW = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("pose", ["a", "t"])
def test_reading_of_a_mannequin(pose):
    """The mannequin's joints from its surface alone, in its known frame (measured: limb
    error 1.9 % of the height in A-pose, 2.3 % in T-pose; 2.4 and 2.5 % before the
    shoulder was put on the arm's axis)."""
    m = make_mannequin(pose)
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces)
    r = read_joints(np.vstack([V, sample_surface(V, F, 30000, seed=1)]), UP, FW)
    err = {j: np.linalg.norm(r.joints[j] - m.joints[j]) / m.height for j in LIMBS}
    assert np.mean(list(err.values())) < 0.03, err
    assert r.joints["LeftWrist"][0] > 0 > r.joints["RightWrist"][0]  # +x is its left


def _leg(profile, height=1.0, n=4000, seed=0):
    """Points of one leg whose depth at height h is profile(h) (fractions of height)."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(0, 0.45, n) * height
    d = np.array([profile(v / height) for v in h]) * height
    z = (rng.uniform(-0.5, 0.5, n)) * d
    return h, z


@pytest.mark.parametrize("name,profile,top", [
    # a shoe: a 15 %-long foot up to 4 % of the height, a 5 % shin above it
    ("shoe", lambda h: 0.15 if h < 0.04 else 0.05, 0.04),
    # a boot that stays deep up the calf (rigify_sophia, gdquest_gobot): its top at 10 %
    ("boot", lambda h: 0.22 if h < 0.10 else 0.12, 0.10),
    # a boot tapering from 23 % to 12 % between 6 % and 13 % of the height
    ("tapering boot", lambda h: 0.23 if h < 0.06 else max(0.12, 0.23 - 1.57 * (h - 0.06)),
     0.095),
])
def test_foot_top_of_shoes_and_boots(name, profile, top):
    h, z = _leg(profile)
    assert _foot_top(h, z, 0.45, 1.0) == pytest.approx(top, abs=0.012), name


def test_foot_top_without_a_foot_or_a_sole():
    """A straight stump has no foot slab, and a leg with no surface near the sole (a
    side whose foot was cut off by the leg mask) gives the lowest row, not an error (it
    raised "All-NaN slice encountered" on makehuman)."""
    h, z = _leg(lambda h: 0.06)
    assert _foot_top(h, z, 0.45, 1.0) == FOOT_BIN
    keep = h > 0.05
    assert _foot_top(h[keep], z[keep], 0.45, 1.0) == FOOT_BIN


def test_arms_hidden_by_a_dress_hang_from_the_shoulders():
    """Arms hanging inside a straight dress show only their forearms and hands (like
    raylib_girl's): the visible arm is too short for an arm, so the shoulder is put on
    its axis at the shortest arm length measured (this was refused before: "its arm
    reads at 0.13 of its height"; measured now: limb error 6.1 %, shoulders 12.8 % —
    the mannequin's arm is 0.34 of its height, the rule assumes 0.29)."""
    import trimesh

    m = make_mannequin("down")
    h, J = m.height, m.joints
    top, bot = J["LeftShoulder"][1] - 0.02 * h, J["LeftKnee"][1] + 0.05 * h
    dress = trimesh.creation.cylinder(radius=1.0, height=top - bot, sections=48)
    V = dress.vertices
    r = abs(J["LeftElbow"][0]) + 0.02 * h  # the dress reaches out to the elbows
    dress.vertices = np.c_[V[:, 0] * r, V[:, 2] + 0.5 * (top + bot),
                           V[:, 1] * 0.6 * r + J["Hips"][2]]
    both = trimesh.util.concatenate([m.to_trimesh(), dress])
    V, F = np.asarray(both.vertices, float), np.asarray(both.faces)
    r = read_joints(np.vstack([V, sample_surface(V, F, 30000, seed=1)]), UP, FW)
    err = {j: np.linalg.norm(r.joints[j] - J[j]) / h for j in LIMBS}
    assert np.mean(list(err.values())) < 0.075, err
    assert max(err["LeftShoulder"], err["RightShoulder"]) < 0.15, err
    assert r.joints["LeftShoulder"][1] > J["LeftElbow"][1]


def _box_character(knee_gap: bool = False, arm_gap: float = 0.03):
    """A character of separate boxes, like Sketchbook's boxman (height 1.0, +y up, facing
    +z): torso, head, arms hanging apart beside the torso (``arm_gap`` from it) and legs
    under it, each a piece of its own (gaps of 2-3 %). ``knee_gap``: the legs joined to
    the torso instead, each broken at the knee. Returns (mesh, the joints its rig would
    have)."""
    import trimesh

    def box(lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        b = trimesh.creation.box(extents=hi - lo)
        b.apply_translation(0.5 * (lo + hi))
        return b

    parts = [box([-0.12, 0.36, -0.07], [0.12, 0.72, 0.07]),
             box([-0.13, 0.74, -0.13], [0.13, 1.0, 0.13])]
    for s in (1, -1):
        a0, a1 = 0.12 + arm_gap, 0.21 + arm_gap
        parts.append(box([a0 if s > 0 else -a1, 0.35, -0.045],
                         [a1 if s > 0 else -a0, 0.68, 0.045]))
        if knee_gap:
            parts += [box([s * 0.02 if s > 0 else -0.11, 0.19, -0.045],
                          [0.11 if s > 0 else -0.02, 0.37, 0.045]),
                      box([s * 0.02 if s > 0 else -0.11, 0.0, -0.045],
                          [0.11 if s > 0 else -0.02, 0.17, 0.045])]
        else:
            parts.append(box([s * 0.02 if s > 0 else -0.11, 0.0, -0.045],
                             [0.11 if s > 0 else -0.02, 0.34, 0.045]))
    J = {}
    for side, s in (("Left", 1), ("Right", -1)):
        J[side + "Shoulder"] = np.array([s * (0.165 + arm_gap), 0.68, 0.0])
        J[side + "Elbow"] = np.array([s * (0.165 + arm_gap), 0.515, 0.0])
        J[side + "Hip"] = np.array([s * 0.065, 0.34, 0.0])
        J[side + "Knee"] = np.array([s * 0.065, 0.17, 0.0])
    return trimesh.util.concatenate(parts), J


def test_a_character_of_separate_boxes_turns_about_the_pieces_tops():
    """Arms hanging apart beside the torso and legs under it, each a separate piece: the
    shoulders at the arms' tops on their axes, the hips at the legs' tops (boxman read
    8.1 % before: shoulders at the torso's edge, hips 11 % high by the proportion clamp;
    1.6 % now)."""
    mesh, J = _box_character()
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    r = read_joints(np.vstack([V, sample_surface(V, F, 30000, seed=1)]), UP, FW)
    assert r.features["legs_apart"] == 1.0
    for name, want in J.items():
        # the elbow by the arm's anatomical proportions (0.42 of shoulder to finger tip),
        # the box rig's at half the box
        tol = 0.065 if "Elbow" in name else 0.02
        assert np.linalg.norm(r.joints[name] - want) < tol, (name, r.joints[name], want)


def test_arms_hanging_a_pixel_beside_the_torso_are_read_at_a_finer_resolution(tmp_path):
    """Arms hanging 1.7 % of the height beside the torso merge into it in the 160-row
    silhouette's closing of one-pixel gaps ("no arms leave its torso": Sketchbook's boxman
    was refused at 140-150 rows); with no curve-skeleton reading either, the silhouette is
    drawn again at FINE_ROWS. The legs' width is the median of the rows below the torso
    (an arm hanging lower than the torso's bottom had passed for a leg at 240 rows and
    lost the legs' tops: hips 9 % high)."""
    from armature.skeleton import build_skeleton
    from armature.skeleton.slices import FINE_ROWS, ArmsNotFound

    mesh, J = _box_character(arm_gap=0.017)
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    S = sample_surface(V, F, 40000, seed=1)
    with pytest.raises(ArmsNotFound, match="no arms leave its torso"):
        read_joints(S, UP, FW, (V, F))
    r = read_joints(S, UP, FW, (V, F), rows=FINE_ROWS)
    assert r.features["legs_apart"] == 1.0 and r.features["silhouette_rows"] == FINE_ROWS
    for name, want in J.items():
        tol = 0.065 if "Elbow" in name else 0.02
        assert np.linalg.norm(r.joints[name] - want) < tol, (name, r.joints[name], want)
    # the command: the curve skeleton of the boxes is no human, the finer silhouette is
    path = tmp_path / "boxes.ply"
    mesh.export(path)
    res = build_skeleton(path, forward="+z")
    assert res.report["method"] == "surface slices"
    assert res.report["surface_reading"]["silhouette_rows"] == FINE_ROWS
    for name, want in J.items():
        tol = 0.065 if "Elbow" in name else 0.03
        assert np.linalg.norm(res.joints[name] - want) < tol, (name, res.joints[name], want)


def test_legs_broken_at_the_knee_keep_their_hips():
    """A gap in the legs far below the torso (VRM constraint boxes' knees) is no hip."""
    mesh, J = _box_character(knee_gap=True)
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    r = read_joints(np.vstack([V, sample_surface(V, F, 30000, seed=1)]), UP, FW)
    assert r.features["legs_apart"] == 0.0
    assert r.joints["LeftHip"][1] > 0.3


def _arm_profile(widths):
    """Points of a front-view arm: per 0.01 of shoulder → hand tip, 10 points spread up
    to ``widths(t)`` from the axis."""
    t = np.repeat(np.arange(0.0, 1.0, 0.01), 10)
    perp = np.tile(np.linspace(0.0, 1.0, 10), 100) * np.array([widths(x) for x in t])
    return t, perp


def test_a_big_fist_moves_the_wrist_before_it():
    from armature.skeleton.slices import _big_hand_wrist

    def fist(x):  # forearm narrowing to 0.45, a fist twice as wide, then fingers
        if x < 0.45:
            return 0.06 - 0.03 * x
        return 0.095 if x < 0.7 else 0.04
    t, perp = _arm_profile(fist)
    assert abs(_big_hand_wrist(t, perp, 0.7) - 0.45) <= 0.06  # bins of 4 % of the arm
    # a hand only a third wider (a palm seen edge-on, a cuff, a sleeve): the usual wrist
    t, perp = _arm_profile(lambda x: 0.045 if x < 0.5 else 0.06)
    assert _big_hand_wrist(t, perp, 0.7) == 0.7


def test_a_chibi_with_hands_longer_than_her_arms(shared_data):
    """Rigify Sophia: her fists are 1.9-2.4x her forearms and as long as her arms; the
    wrists were read 8 % of her height out in the hands, now 3.1 % (sections measured on
    the front view's pixels)."""
    import json

    from armature.skeleton import build_skeleton

    case = shared_data / "dev" / "cases" / "rigify_sophia"
    if not case.exists():
        pytest.skip("development case absent")
    gt = json.loads((case / "gt.json").read_text())
    res = build_skeleton(case / "mesh.ply")
    for ours, theirs in (("LeftWrist", "LWrist"), ("RightWrist", "RWrist")):
        err = np.linalg.norm(res.joints[ours] - np.array(gt["joints"][theirs])) / gt["height"]
        assert err < 0.035, (ours, err)


def test_covering_points_leave_no_pixel_of_a_triangle_empty():
    """The lattice behind the exact silhouette: every half-pixel cell a big triangle
    covers holds a point, a tiny one keeps its corners, and the weights sum to the area."""
    from armature.skeleton.silhouette import covering_points as _covering_points

    V = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 6.0], [3.0, 3.0], [3.1, 3.0], [3.0, 3.1],
                  [3.0, 3.2]])
    F = np.array([[0, 1, 2], [3, 4, 5], [4, 5, 6]])  # a big one, two tiny ones sharing an edge
    pts, w = _covering_points(V, F, 0.5)
    assert np.isclose(w.sum(), 30.0 + 0.005 + 0.005)
    assert np.isclose(pts[:4], V[3:]).all()  # the tiny ones' corners, each vertex once
    cells = {(int(x), int(y)) for x, y in pts}
    inside = {(i, j) for i in range(10) for j in range(6)
              if (i + 0.5) / 10 + (j + 0.5) / 6 <= 1.0}  # cell centres inside the big one
    assert inside <= cells
    assert np.isclose(pts, [3.1, 3.0]).all(1).any()


def test_a_low_poly_character_reads_alike_with_any_sample_seed(shared_data):
    """Kenney's 550-vertex mini character: the silhouette is drawn from the mesh's triangles,
    its centre line is the area's median and the arms' and legs' sections are measured on
    an area-weighted covering of the triangles, so the sample seed no longer moves joints
    (before: seed 2 put the centre column on a foot, the crotch at 5 % of the height and
    the hips 17.7 % low — limb error 3.0 -> 10.9 % —, seed 3 the right ankle 9.8 % and the
    right wrist 6.7 % away; now every joint within 0.7 %)."""
    import trimesh

    case = shared_data / "dev" / "cases" / "kenney_mini_female"
    if not case.exists():
        pytest.skip("development case absent")
    m = trimesh.load(case / "mesh.ply", process=False)
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces)
    h = float(np.ptp(V[:, 1]))
    rs = [read_joints(sample_surface(V, F, 40000, seed=s), UP, FW, (V, F)) for s in (1, 2, 3)]
    for r in rs[1:]:
        d = {j: float(np.linalg.norm(r.joints[j] - rs[0].joints[j])) / h for j in JOINTS}
        assert max(d.values()) < 0.015, d


def test_a_head_over_the_arms_roots_is_no_part_of_the_arms():
    """A chibi's big head (a separate sphere) hanging over its T-posed arms' roots in the
    front view joins the arms' regions there: the arms' axes were read through the head
    (gdquest_gobot: shoulders and elbows 5-6 % of the height high). The arm's region ends
    where the way back from its hand passes the armpit (measured here: shoulder, elbow,
    wrist 6.9 / 5.3 / 4.5 % -> 4.1 / 2.3 / 0.9 % of the mannequin's height)."""
    import trimesh

    m = make_mannequin("t")
    head = trimesh.creation.icosphere(subdivisions=3, radius=0.35 * m.height)
    head.apply_translation([0.0, m.joints["LeftShoulder"][1] + 0.3 * m.height, 0.0])
    V = np.vstack([m.vertices, head.vertices])
    F = np.vstack([m.faces, head.faces + len(m.vertices)])
    r = read_joints(sample_surface(V, F, 40000, seed=1), UP, FW, (V, F))
    for joint, tol in (("Shoulder", 0.05), ("Elbow", 0.035), ("Wrist", 0.02)):
        err = [np.linalg.norm(r.joints[s + joint] - m.joints[s + joint]) / m.height
               for s in ("Left", "Right")]
        assert np.mean(err) < tol, (joint, err)


def test_a_spread_stance_keeps_its_feet():
    """Legs spread wide (the mannequin's legs sheared outwards below the hips, the ankles
    0.23 of the height from the centre line): the legs are read whole below the hands, not
    within a column beside the centre line that cut the feet off (ankles 15 % of the
    height off, at the sole, and knees 5.8 % before; 2.4 and 3.4 % now)."""
    m = make_mannequin("a")
    hip_h = m.joints["LeftHip"][1]

    def spread(P):
        P = np.array(P, float)
        low = P[:, 1] < hip_h
        P[low, 0] += np.sign(P[low, 0]) * 0.35 * (hip_h - P[low, 1])
        return P

    V, F = spread(m.vertices), np.asarray(m.faces)
    r = read_joints(sample_surface(V, F, 40000, seed=1), UP, FW, (V, F))
    for joint, tol in (("Ankle", 0.035), ("Knee", 0.045)):
        for side in ("Left", "Right"):
            want = spread(m.joints[side + joint][None])[0]
            assert np.linalg.norm(r.joints[side + joint] - want) / m.height < tol, (side, joint)


def test_hips_do_not_jump_with_the_silhouettes_resolution(shared_data):
    """A spacesuit's touching thighs close the gap between its legs a pixel higher or
    lower with the silhouette's resolution; its hip reading sat at the bottom of the
    proportions' range, and fell from the range's median to the reading (6 % of the
    height) between 160 and 170 rows. The two are blended near the bottom: its hips now
    move under 1 % between 150 and 180 rows."""
    case = shared_data / "dev" / "cases" / "quaternius_spacesuit_zup"
    if not case.exists():
        pytest.skip("development case absent")
    from armature.mesh.io import load_mesh

    m = load_mesh(str(case / "mesh.ply"))
    V, F = np.asarray(m.vertices, float), np.asarray(m.faces)
    up, fw = np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0])
    S = sample_surface(V, F, 40000, seed=1)
    h = float(np.ptp(V @ up))
    hips = []
    for rows in (150, 160, 170, 180):
        r = read_joints(S, up, fw, (V, F), rows=rows)
        hips.append(np.array([r.joints["LeftHip"], r.joints["RightHip"]]))
    for other in hips[1:]:
        assert np.linalg.norm(other - hips[0], axis=1).max() / h < 0.01
