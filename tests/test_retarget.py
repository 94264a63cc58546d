"""Retargeting on generated skeletons and motions (and the shared BVH files when present)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armature.bvh import (
    Motion,
    forward_kinematics,
    read_bvh,
    rename_joints,
    skeleton_from_positions,
    write_bvh,
)
from armature.errors import InputFormatError, NotHumanError
from armature.retarget import retarget

CANON = ["Hips", "Spine", "Chest", "Neck", "Head", "LeftShoulder", "LeftElbow", "LeftWrist",
         "RightShoulder", "RightElbow", "RightWrist", "LeftHip", "LeftKnee", "LeftAnkle",
         "RightHip", "RightKnee", "RightAnkle"]
PARENT = {"Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
          "LeftShoulder": "Chest", "LeftElbow": "LeftShoulder", "LeftWrist": "LeftElbow",
          "RightShoulder": "Chest", "RightElbow": "RightShoulder", "RightWrist": "RightElbow",
          "LeftHip": "Hips", "LeftKnee": "LeftHip", "LeftAnkle": "LeftKnee",
          "RightHip": "Hips", "RightKnee": "RightHip", "RightAnkle": "RightKnee"}
SEGMENTS = [("LeftShoulder", "LeftElbow"), ("LeftElbow", "LeftWrist"),
            ("RightShoulder", "RightElbow"), ("RightElbow", "RightWrist"),
            ("LeftHip", "LeftKnee"), ("LeftKnee", "LeftAnkle"),
            ("RightHip", "RightKnee"), ("RightKnee", "RightAnkle"),
            ("Hips", "Neck"), ("Neck", "Head"), ("LeftShoulder", "RightShoulder"),
            ("LeftHip", "RightHip")]


def body(pose="T", scale=1.0, up="y", arm_drop=45.0):
    """A canonical 17-joint skeleton (cm, facing +Z, left at +X), T- or A-pose."""
    p = {"Hips": (0, 95, 0), "Spine": (0, 107, -1), "Chest": (0, 127, -2), "Neck": (0, 146, 0),
         "Head": (0, 157, 1), "LeftHip": (9, 90, 0), "LeftKnee": (10, 50, 2),
         "LeftAnkle": (10, 9, -2)}
    drop = np.radians(arm_drop if pose == "A" else 0.0)
    arm = np.array([np.cos(drop), -np.sin(drop), 0.0])
    p["LeftShoulder"] = (17, 142, -2)
    p["LeftElbow"] = tuple(np.array(p["LeftShoulder"]) + 28 * arm)
    p["LeftWrist"] = tuple(np.array(p["LeftElbow"]) + 25 * arm)
    for n in list(p):
        if n.startswith("Left"):
            x, y, z = p[n]
            p["Right" + n[4:]] = (-x, y, z)
    pos = np.array([p[n] for n in CANON], float) * scale
    ends = {"Head": pos[4] + np.array([0, 18, 0]) * scale}
    for s, sign in (("Left", 1), ("Right", -1)):
        w = pos[CANON.index(s + "Wrist")]
        ends[s + "Wrist"] = w + 8 * scale * arm * np.array([sign, 1, 1])
        ends[s + "Ankle"] = pos[CANON.index(s + "Ankle")] + np.array([0, -8, 14]) * scale
    if up == "z":  # Y-up → Z-up: (x, y, z) → (x, -z, y)
        rot = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float)
        pos = pos @ rot.T
        ends = {k: rot @ v for k, v in ends.items()}
    parents = [-1 if n == "Hips" else CANON.index(PARENT[n]) for n in CANON]
    return skeleton_from_positions(CANON, parents, pos, end_sites=ends)


def wiggle(skel, frames=120, fps=30.0, amplitude=35.0, seed=0, walk=True):
    """A smooth synthetic motion on ``skel``: every joint turns on sinusoids, the root walks."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    J = skel.num_joints
    freq = rng.uniform(0.3, 1.2, (J, 3))
    phase = rng.uniform(0, 2 * np.pi, (J, 3))
    rv = np.radians(amplitude) * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])
    rv[:, 0] *= 0.4
    rot = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat().reshape(frames, J, 4)
    tr = np.broadcast_to(skel.offsets, (frames, J, 3)).copy()
    if walk:
        tr[:, 0, 2] += 120.0 * t
        tr[:, 0, 1] += 3.0 * np.sin(2 * np.pi * 2 * t)
    return Motion(skel, 1.0 / fps, rot, tr)


def segment_error(src: Motion, out: Motion, src_names=None) -> float:
    """Mean angle (deg) between the 12 body segments of two motions after one best global
    rotation (the target may use other axes), like ../shared/tools/score_retarget.py."""
    ps, _ = forward_kinematics(src)
    po, _ = forward_kinematics(out)
    sn = src_names or {n: n for n in CANON}
    si = {c: src.skeleton.index(n) for c, n in sn.items()}
    oi = {n: out.skeleton.index(n) for n in CANON}
    a = np.stack([ps[:, si[q]] - ps[:, si[p]] for p, q in SEGMENTS], 1)
    b = np.stack([po[:, oi[q]] - po[:, oi[p]] for p, q in SEGMENTS], 1)
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    u, _, vt = np.linalg.svd(a.reshape(-1, 3).T @ b.reshape(-1, 3))
    r = u @ np.diag([1, 1, np.sign(np.linalg.det(u @ vt))]) @ vt
    cos = np.clip(np.einsum("ij,fsj,fsi->fs", r, b, a), -1, 1)
    return float(np.degrees(np.arccos(cos)).mean())


def test_identity_retarget_is_exact():
    skel = body("T")
    src = wiggle(skel)
    out, report = retarget(skel, src)
    assert out.skeleton.names == skel.names
    np.testing.assert_allclose(out.skeleton.offsets, skel.offsets)
    dots = np.abs(np.einsum("fjc,fjc->fj", out.rotations, src.rotations))
    assert dots.min() > 1 - 1e-12
    np.testing.assert_allclose(out.translations, src.translations, atol=1e-9)
    assert report["mean_bone_error_deg"] < 1e-6
    assert report["mapping"] == {n: n for n in CANON}


@pytest.mark.parametrize("up", ["y", "z"])
def test_scaled_a_pose_target_receives_t_pose_motion(up):
    src = wiggle(body("T"), seed=3)
    target = body("A", scale=2.0, up=up)
    out, report = retarget(target, src)
    assert segment_error(src, out) < 0.5
    assert report["scale"] == pytest.approx(2.0)
    assert report["target_up"] == f"+{up}" and report["source_up"] == "+y"
    # the root travels the source's path, doubled, along the target's own axes
    hips = forward_kinematics(out)[0][:, 0]
    travel = hips[-1] - hips[0]
    fwd = np.array([0, 0, 1.0]) if up == "y" else np.array([0, -1.0, 0])
    src_travel = src.translations[-1, 0] - src.translations[0, 0]
    assert travel @ fwd == pytest.approx(2 * src_travel[2], rel=1e-6)


def test_zero_length_source_bones_and_extra_joints_are_folded():
    """A CMU-like source: LHipJoint, LowerBack, Spine1, zero-length Neck and collars."""
    names = ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "RHipJoint", "RightUpLeg",
             "RightLeg", "RightFoot", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
             "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightShoulder", "RightArm",
             "RightForeArm", "RightHand"]
    b = {n: np.array(v, float) for n, v in zip(CANON, body("T").offsets, strict=True)}
    pos = {}
    pos["Hips"] = b["Hips"]
    pos["LHipJoint"] = pos["Hips"]
    pos["LeftUpLeg"] = pos["Hips"] + b["LeftHip"]
    pos["LeftLeg"] = pos["LeftUpLeg"] + b["LeftKnee"]
    pos["LeftFoot"] = pos["LeftLeg"] + b["LeftAnkle"]
    for s, o in (("Right", "R"),):
        pos[o + "HipJoint"] = pos["Hips"]
        pos[s + "UpLeg"] = pos["Hips"] + b[s + "Hip"]
        pos[s + "Leg"] = pos[s + "UpLeg"] + b[s + "Knee"]
        pos[s + "Foot"] = pos[s + "Leg"] + b[s + "Ankle"]
    pos["LowerBack"] = pos["Hips"]
    pos["Spine"] = pos["Hips"] + b["Spine"]
    pos["Spine1"] = pos["Spine"] + b["Chest"]
    pos["Neck"] = pos["Spine1"]
    pos["Neck1"] = pos["Neck"] + 0.5 * b["Neck"]
    pos["Head"] = pos["Spine1"] + b["Neck"] + b["Head"]
    for s in ("Left", "Right"):
        pos[s + "Shoulder"] = pos["Spine1"]
        pos[s + "Arm"] = pos["Spine1"] + b[s + "Shoulder"]
        pos[s + "ForeArm"] = pos[s + "Arm"] + b[s + "Elbow"]
        pos[s + "Hand"] = pos[s + "ForeArm"] + b[s + "Wrist"]
    par = {"LHipJoint": "Hips", "LeftUpLeg": "LHipJoint", "LeftLeg": "LeftUpLeg",
           "LeftFoot": "LeftLeg", "RHipJoint": "Hips", "RightUpLeg": "RHipJoint",
           "RightLeg": "RightUpLeg", "RightFoot": "RightLeg", "LowerBack": "Hips",
           "Spine": "LowerBack", "Spine1": "Spine", "Neck": "Spine1", "Neck1": "Neck",
           "Head": "Neck1", "LeftShoulder": "Spine1", "LeftArm": "LeftShoulder",
           "LeftForeArm": "LeftArm", "LeftHand": "LeftForeArm", "RightShoulder": "Spine1",
           "RightArm": "RightShoulder", "RightForeArm": "RightArm", "RightHand": "RightForeArm"}
    parents = [-1 if n == "Hips" else names.index(par[n]) for n in names]
    cmu = skeleton_from_positions(names, parents, np.array([pos[n] for n in names]))
    src = wiggle(cmu, seed=5, amplitude=20.0)
    out, report = retarget(body("A", scale=1.3), src)
    assert report["mapping"]["LeftShoulder"] == "LeftArm"  # the LeftShoulder trap
    assert report["mapping"]["Chest"] == "Spine1"
    assert "LHipJoint" in report["unmapped_source"]
    mb = {c: c for c in ("Hips", "Neck", "Head")}
    for s in ("Left", "Right"):
        mb.update({s + "Shoulder": s + "Arm", s + "Elbow": s + "ForeArm", s + "Wrist": s + "Hand",
                   s + "Hip": s + "UpLeg", s + "Knee": s + "Leg", s + "Ankle": s + "Foot"})
    assert segment_error(src, out, mb) < 0.5


def test_user_map_overrides_and_renamed_target():
    skel = body("T")
    src = wiggle(skel, seed=1)
    target = rename_joints(body("A", 1.5), {"LeftElbow": "Ellbogen_links"})
    _, report = retarget(target, src)
    assert "Ellbogen_links" in report["unmapped_target"]
    out, report = retarget(target, src, mapping={"Ellbogen_links": "LeftElbow"})
    assert report["mapping"]["Ellbogen_links"] == "LeftElbow"
    assert report["how"]["Ellbogen_links"] == "user"
    out = rename_joints(out, {"Ellbogen_links": "LeftElbow"})
    assert segment_error(src, out) < 0.5
    with pytest.raises(InputFormatError, match="no joint named"):
        retarget(target, src, mapping={"Nope": "LeftElbow"})


@pytest.mark.parametrize("feet", [None, "lock"])
def test_in_place_and_fps(feet):
    src = wiggle(body("T"), frames=61)
    out, _ = retarget(body("A", 2.0), src, in_place=True, fps=60, feet=feet)
    assert out.num_frames == 121 and out.frame_time == pytest.approx(1 / 60)
    hips = forward_kinematics(out)[0][:, 0]
    assert np.ptp(hips[:, [0, 2]], axis=0).max() < 1e-9
    assert np.ptp(hips[:, 1]) > 1.0  # the bob is kept
    same, _ = retarget(src.skeleton, src, in_place=True)
    assert np.ptp(forward_kinematics(same)[0][:, 0, [0, 2]], axis=0).max() < 1e-9


def test_degenerate_and_non_human_motions_are_refused():
    skel = body("T")
    src = wiggle(skel)
    tr = src.translations.copy()
    tr[:, 1:] = 0.0  # every bone of zero length, like MakeHuman's tpose.bvh
    flat = Motion(skel, src.frame_time, src.rotations, tr)
    with pytest.raises(InputFormatError, match="zero length"):
        retarget(body("A"), flat)
    names = [f"joint{i}" for i in range(4)]
    blob = skeleton_from_positions(names, [-1, 0, 1, 2], np.arange(12.0).reshape(4, 3))
    with pytest.raises(NotHumanError):
        retarget(blob, src)


def _walk_with_contacts(skel, frames=180, fps=60.0):
    """Legs swing alternately while the root moves forward: the planted foot slides."""
    t = np.arange(frames) / fps
    J = skel.num_joints
    rot = np.zeros((frames, J, 4))
    rot[..., 3] = 1
    tr = np.broadcast_to(skel.offsets, (frames, J, 3)).copy()
    phase = 2 * np.pi * 1.0 * t
    for s, sign in (("Left", 1), ("Right", -1)):
        hip = skel.index(s + "Hip")
        knee = skel.index(s + "Knee")
        swing = np.radians(25) * np.sin(phase) * sign
        rot[:, hip] = Rotation.from_euler("x", -swing[:, None]).as_quat()
        bend = np.radians(30) * np.clip(np.sin(phase + (0 if sign > 0 else np.pi)), 0, None)
        rot[:, knee] = Rotation.from_euler("x", bend[:, None]).as_quat()
    tr[:, 0, 2] += 200.0 * t
    return Motion(skel, 1 / fps, rot, tr)


def test_feet_lock_removes_skating_with_small_pose_change():
    src = _walk_with_contacts(body("T"))
    target = body("A", 1.2)
    free, r0 = retarget(target, src)
    locked, r1 = retarget(target, src, feet="lock")
    assert sum(c["frames"] for c in r1["contacts"].values()) > 0
    assert r1["foot_skate"]["after"] < 0.25 * r1["foot_skate"]["before"]
    assert abs(segment_error(src, locked) - segment_error(src, free)) < 2.0


def test_cli_writes_output_and_report(tmp_path):
    skel_path, motion_path = tmp_path / "skel.bvh", tmp_path / "m.bvh"
    write_bvh(wiggle(body("A", 2.0), frames=2), skel_path)
    write_bvh(wiggle(body("T"), frames=40), motion_path)
    out, rep = tmp_path / "out.bvh", tmp_path / "r.json"
    cmd = [sys.executable, "-c", "import sys; from armature.cli import main; sys.exit(main())",
           "retarget", "--skeleton", str(skel_path),
           "--motion", str(motion_path), "-o", str(out), "--report", str(rep), "--feet", "lock"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert read_bvh(out).num_frames == 40
    report = json.loads(rep.read_text())
    assert report["mapping"]["LeftShoulder"] == "LeftShoulder"
    assert set(report["bone_error_deg"]) >= {"LeftShoulder->LeftElbow", "LeftHip->LeftKnee"}
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT x\n{\n")
    r = subprocess.run(cmd[:7] + [str(bad)] + cmd[8:], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr


def test_shared_bvh_files(shared_data):
    """Every shared BVH but the MakeHuman pose file retargets onto an A-pose body."""
    target = body("A", 0.5, up="z")
    files = sorted((shared_data / "bvh").glob("*/*.bvh"))
    assert files
    for f in files:
        src = read_bvh(f)
        if f.name == "tpose.bvh":
            with pytest.raises(InputFormatError, match="zero length"):
                retarget(target, src)
            continue
        out, report = retarget(target, src)
        assert out.num_frames == src.num_frames
        assert report["mean_bone_error_deg"] < 2.0, (f.name, report["mean_bone_error_deg"])


def test_twist_is_carried_over():
    """A forearm spinning about its own axis spins the target's forearm by the same angle,
    although the target's arm hangs in an A-pose (the rest difference is a pure swing)."""
    skel = body("T")
    F = 30
    rot = np.zeros((F, skel.num_joints, 4))
    rot[..., 3] = 1
    elbow = skel.index("LeftElbow")
    axis = skel.offsets[skel.index("LeftWrist")] / np.linalg.norm(skel.offsets[skel.index("LeftWrist")])
    rot[:, elbow] = Rotation.from_rotvec(np.linspace(0, 2.5, F)[:, None] * axis).as_quat()
    src = Motion(skel, 1 / 30, rot, np.broadcast_to(skel.offsets, (F, skel.num_joints, 3)).copy())
    target = body("A", 1.7)
    out, _ = retarget(target, src)
    g_src = Rotation.from_quat(forward_kinematics(src)[1][:, elbow])
    g_out = Rotation.from_quat(forward_kinematics(out)[1][:, target.index("LeftElbow")])
    d_t = target.offsets[target.index("LeftWrist")]
    rest = Rotation.align_vectors([axis], [d_t / np.linalg.norm(d_t)])[0]  # minimal swing
    diff = (g_out * rest.inv()).inv() * g_src
    assert np.degrees(diff.magnitude()).max() < 1e-6


def test_bad_map_and_degenerate_target(tmp_path):
    from armature.retarget import load_map

    p = tmp_path / "map.json"
    p.write_text('{"LeftShoulder": 3}')
    with pytest.raises(InputFormatError, match="map.json"):
        load_map(p)
    p.write_text('{"LeftShoulder": "LeftArm",\n oops}')
    with pytest.raises(InputFormatError, match="line 2"):
        load_map(p)
    p.write_text('{"mapping": {"LeftShoulder": "LeftArm", "Spine": null}}')
    assert load_map(p) == {"LeftShoulder": "LeftArm", "Spine": None}
    skel = body("T")
    flat = skeleton_from_positions(skel.names, skel.parents, np.zeros((skel.num_joints, 3)))
    with pytest.raises(InputFormatError, match="target skeleton have zero length"):
        retarget(flat, wiggle(skel))


def test_rotation_order_avoids_gimbal_lock(tmp_path):
    """An elbow bending through 90° about X would flip its ZXY angles; the output switches
    that joint to an order that stays continuous and says so in the report."""
    skel = body("T")
    F = 60
    rot = np.zeros((F, skel.num_joints, 4))
    rot[..., 3] = 1
    elbow = skel.index("LeftElbow")
    rot[:, elbow] = Rotation.from_euler("ZXY", np.stack(
        [np.linspace(0, 40, F), np.linspace(0, 150, F), np.linspace(0, 30, F)], 1),
        degrees=True).as_quat()
    src = Motion(skel, 1 / 30, rot, np.broadcast_to(skel.offsets, (F, skel.num_joints, 3)).copy())
    out, report = retarget(body("T", 1.2), src)  # same rest pose: same local rotations
    assert "LeftElbow" in report["rotation_orders_changed"]
    assert "RightElbow" not in report["rotation_orders_changed"]
    path = tmp_path / "o.bvh"
    write_bvh(out, path)
    back = read_bvh(path)
    j = back.skeleton.index("LeftElbow")
    from armature.bvh import motion_euler

    angles = motion_euler(back)[:, j]
    assert np.abs(np.diff(angles, axis=0)).max() < 10.0
    assert segment_error(src, back) < 0.5


def test_a_motion_lying_on_the_floor_is_not_stood_up():
    """A body lying on its back and sliding along the floor (feet first, along +Z): its mean
    hips→neck direction is horizontal, but the world's up is still +Y."""
    skel = body("T")
    F = 40
    rot = np.zeros((F, skel.num_joints, 4))
    rot[..., 3] = 1
    rot[:, 0] = Rotation.from_euler("x", [-90], degrees=True).as_quat()  # head towards -Z
    tr = np.broadcast_to(skel.offsets, (F, skel.num_joints, 3)).copy()
    tr[:, 0] = np.stack([np.zeros(F), np.full(F, 10.0), np.linspace(0, 300, F)], 1)
    src = Motion(skel, 1 / 30, rot, tr)
    out, report = retarget(body("A", 1.5, up="z"), src)
    assert report["source_up"] == "+y" and report["target_up"] == "+z"
    hips = forward_kinematics(out)[0][:, 0]
    assert np.ptp(hips[:, 2]) < 1e-6  # slides along the floor, does not rise
    assert segment_error(src, out) < 0.5
