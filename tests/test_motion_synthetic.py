"""Synthetic takes: known skeleton + known rotations -> FK positions -> every format ->
read back -> converted -> the same rotations and positions."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armature.bvh import forward_kinematics, read_bvh
from armature.errors import ArmatureError
from armature.kinect import FORMATS, INFERRED, MISSING, TRACKED, Recording, read_recording
from armature.kinect.joints import (
    AZURE_BONES,
    AZURE_KINECT,
    KINECT_V1,
    KINECT_V1_PARENT,
    KINECT_V2,
    KINECT_V2_PARENT,
    armature_name,
    parents_from_edges,
    parents_from_map,
)
from armature.kinect.writers import write_recording
from armature.motion import convert_file, convert_recording

# True rest offsets (metres) by (parent, joint), left side; consistent with the T-pose
# Armature builds (spine +Y, arms +X, legs -Y, feet +Z), so rotations compare 1:1.
_OFF = {
    ("Hips", "Spine"): (0, .22, 0), ("Spine", "Chest"): (0, .24, 0), ("Chest", "Neck"): (0, .10, 0),
    ("Spine", "Neck"): (0, .34, 0), ("Neck", "Head"): (0, .16, 0), ("Head", "Nose"): (0, 0, .10),
    ("Chest", "LeftShoulder"): (.17, -.05, 0), ("Neck", "LeftShoulder"): (.17, -.08, 0),
    ("Chest", "LeftCollar"): (.04, -.02, 0), ("LeftCollar", "LeftShoulder"): (.13, 0, 0),
    ("LeftShoulder", "LeftElbow"): (.28, 0, 0), ("LeftElbow", "LeftWrist"): (.25, 0, 0),
    ("LeftWrist", "LeftHand"): (.08, 0, 0), ("LeftHand", "LeftHandTip"): (.07, 0, 0),
    ("LeftWrist", "LeftThumb"): (.03, 0, .03), ("Hips", "LeftHip"): (.09, -.06, 0),
    ("LeftHip", "LeftKnee"): (0, -.42, 0), ("LeftKnee", "LeftAnkle"): (0, -.40, 0),
    ("LeftAnkle", "LeftFoot"): (0, 0, .13), ("Nose", "LeftEye"): tuple(np.ones(3) / np.sqrt(3) * .04),
    ("LeftEye", "LeftEar"): tuple(np.array([1, 0, -.5]) / np.sqrt(1.25) * .06),
}
for (a, b), v in list(_OFF.items()):
    if "Left" in a + b:
        _OFF[(a.replace("Left", "Right"), b.replace("Left", "Right"))] = (-v[0], v[1], v[2])


def layout(kind: str) -> tuple[list[str], np.ndarray]:
    if kind == "v2":
        return [armature_name(n) for n in KINECT_V2], parents_from_map(KINECT_V2, KINECT_V2_PARENT)
    if kind == "v1":
        return [armature_name(n) for n in KINECT_V1], parents_from_map(KINECT_V1, KINECT_V1_PARENT)
    return ([armature_name(n) for n in AZURE_KINECT],
            parents_from_edges(AZURE_KINECT, AZURE_BONES, "PELVIS"))


def _smooth(rng, F, speed, amp, n=3):
    t = np.arange(F)[:, None] / 30.0
    w = rng.uniform(0.5, 2.0, n) * speed
    return amp * np.sin(2 * np.pi * w * t + rng.uniform(0, 2 * np.pi, n))


def _unit(v):
    return np.asarray(v, float) / np.linalg.norm(v)


# Hinges bend toward these directions in the T-pose (the convention Armature documents:
# elbows forward, wrists palm-down, knees backward).
_FLEX = {"Elbow": (0, 0, 1), "Wrist": (0, -1, 0), "Knee": (0, 0, -1)}


def synthetic_take(kind: str, F: int = 90, seed: int = 0, speed: float = 1.0):
    """(names, parents, positions (F, J, 3), local rotations {name: Rotation}).

    Rotations are random and smooth, but only where the positions determine them: the
    twist of a single-child joint is read from the next bone's plane, so the joint below
    bends only in that plane (about ``n``), and a joint whose child is a leaf only swings.
    """
    rng = np.random.default_rng(seed)
    names, parents = layout(kind)
    J = len(names)
    kids = [list(np.flatnonzero(parents == j)) for j in range(J)]
    off = np.array([_OFF[(names[parents[j]], names[j])] if parents[j] >= 0 else (0, 0, 0)
                    for j in range(J)], dtype=float)
    local = {}

    def swing_only(q):
        u = _unit(np.cross(q, [0.3, 0.5, 0.8]))
        v = np.cross(q, u)
        phi = _smooth(rng, F, speed, 1.5, 1)[:, 0]
        axis = np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v
        return Rotation.from_rotvec(axis * _smooth(rng, F, speed, 0.5, 1))

    for c in range(J):
        if not kids[c]:
            local[c] = Rotation.identity(F)
            continue
        p = parents[c]
        one = len(kids[c]) == 1
        q = _unit(off[kids[c][0]]) if one else None
        leaf_below = one and not kids[kids[c][0]]
        if p < 0 or len(kids[p]) > 1:  # free, unless only a leaf follows
            local[c] = swing_only(q) if leaf_below else Rotation.from_rotvec(_smooth(rng, F, speed, 0.5))
            continue
        rp = _unit(off[c])
        alpha = _smooth(rng, F, speed, 0.5, 1)[:, 0]
        pairs = [(a, b) for a in kids[c] for b in kids[c]
                 if names[a].startswith("Left") and names[b] == "Right" + names[a][4:]]
        if not one and not pairs:  # e.g. a wrist: its hand is the next bone
            q = _unit(off[next(k for k in kids[c] if names[k].endswith("Hand"))])
        if pairs:  # c branches: keep its left/right line in the plane (rp, line)
            line = off[pairs[0][0]] - off[pairs[0][1]]
            n = _unit(np.cross(rp, line))
            alpha = alpha * min(1.0, (np.arccos(abs(_unit(line) @ rp)) - 0.35) / 0.5)
        elif abs(q @ rp) < 0.95:
            n = _unit(np.cross(rp, q))
            alpha = alpha * min(1.0, (np.arccos(abs(q @ rp)) - 0.35) / 0.5)
        else:  # straight chain: a clear bend toward the hinge's flex direction
            base = names[c].replace("Left", "").replace("Right", "")
            n = _unit(np.cross(rp, _FLEX.get(base, (0, 0, 1))))
            alpha = 0.8 + 0.3 * np.sin(alpha)
        R = Rotation.from_rotvec(n[None] * alpha[:, None])
        if not pairs and not leaf_below:  # the twist about the next bone is c's own
            R = R * Rotation.from_rotvec(q[None] * _smooth(rng, F, speed, 0.5, 1))
        local[c] = R
    yaw = Rotation.from_euler("y", np.pi + _smooth(rng, F, speed, 0.6)[:, :1])
    local[0] = yaw * local[0]
    glob, pos = {}, np.zeros((F, J, 3))
    root = np.stack([0.3 * np.sin(np.arange(F) / 20), 0.1 + 0.02 * np.cos(np.arange(F) / 7),
                     2.5 + 0.2 * np.cos(np.arange(F) / 25)], axis=1)
    topo = [int(np.flatnonzero(parents < 0)[0])]
    for j in topo:
        topo += kids[j]
    for j in topo:
        if parents[j] < 0:
            glob[j], pos[:, j] = local[j], root
        else:
            p = parents[j]
            glob[j] = glob[p] * local[j]
            pos[:, j] = pos[:, p] + glob[p].apply(off[j])
    return names, parents, pos, {names[j]: local[j] for j in range(J)}


def truth_recording(kind: str, F: int = 90, seed: int = 0, fps: float = 30.0,
                    speed: float = 1.0) -> tuple:
    """A synthetic take as a Recording (every joint tracked) and its true local rotations;
    ``speed`` scales the motion's frequencies (1: a fast, demanding take)."""
    names, parents, pos, rots = synthetic_take(kind, F, seed, speed)
    rec = Recording(pos, np.full(pos.shape[:2], TRACKED), np.arange(F) / fps, names, parents,
                    np.zeros(F), np.arange(F), nominal_fps=fps)
    return rec, rots


CASES = [("kinect-v2-csv", "v2", {}), ("ntu-skeleton", "v2", {}), ("kinect-v1-text", "v1", {}),
         ("msr-action3d", "v1", {}), ("msrc-12", "v1", {}), ("keraal", "v2", {}),
         ("azure-json", "azure", {}),
         ("generic-csv", "v2", {"units": "mm", "up": "+z"}),
         ("generic-json", "azure", {"units": "cm", "up": "-y"})]


def test_every_format_is_covered():
    assert {c[0] for c in CASES} == set(FORMATS)


def _angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    return (Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude()


@pytest.mark.parametrize("fmt,kind,kw", CASES, ids=[c[0] for c in CASES])
def test_round_trip_recovers_rotations_and_positions(tmp_path, fmt, kind, kw):
    fps = 15.0 if fmt == "msr-action3d" else 30.0
    truth, rots = truth_recording(kind, fps=fps, seed=len(fmt))
    path = tmp_path / "take.dat"  # no telling extension: detection reads the content
    write_recording(truth, path, fmt, **kw)
    rec = read_recording(path)
    assert rec.format == fmt
    motion, report = convert_recording(rec, filter="none", units="m", origin="keep")
    names = motion.skeleton.names
    assert sorted(names) == sorted(truth.joint_names)  # no helper joints on rigid data
    assert motion.num_frames == truth.num_rows and motion.fps == pytest.approx(fps)
    pos, _ = forward_kinematics(motion)
    for j, n in enumerate(names):
        err = np.linalg.norm(pos[:, j] - truth.positions[:, truth.joint_names.index(n)], axis=1)
        assert err.max() < 3e-4, (n, err.max())
        ang = _angle(motion.rotations[:, j], rots[n].as_quat())
        assert ang.max() < 0.01, (n, np.degrees(ang.max()))
    assert report["frames_in"] == report["frames_out"] == truth.num_rows
    assert report["gaps_filled"] == {} and report["joints_added"] == []


def test_bvh_file_round_trip_and_units(tmp_path):
    truth, _ = truth_recording("v2")
    src = tmp_path / "take.csv"
    write_recording(truth, src, "kinect-v2-csv")
    from armature.cli import main

    out, rep = tmp_path / "take.bvh", tmp_path / "r.json"
    assert main(["motion", str(src), "-o", str(out), "--filter", "none", "--origin", "keep", "--report", str(rep)]) == 0
    m = read_bvh(out)
    pos, _ = forward_kinematics(m)
    hips = truth.joint_names.index("LeftWrist")
    j = m.skeleton.index("LeftWrist")
    assert np.abs(pos[:, j] / 100.0 - truth.positions[:, hips]).max() < 1e-3  # cm by default
    report = json.loads(rep.read_text())
    assert report["units"] == "cm" and report["body"] == 0 and report["filter"]["name"] == "none"
    assert report["bone_lengths_m"]["LeftElbow"] == pytest.approx(0.28, abs=1e-4)
    # Euler channels continuous: no jump above 90° between frames
    from armature.bvh import channel_values

    assert np.abs(np.diff(channel_values(m)[:, 3:], axis=0)).max() < 90


def test_gaps_are_interpolated_and_reported():
    truth, _ = truth_recording("v2", F=60)
    conf = truth.confidence.copy()
    w = truth.joint_names.index("LeftWrist")
    conf[20:26, w] = MISSING
    conf[40:45, truth.joint_names.index("LeftKnee")] = INFERRED
    pos = truth.positions.copy()
    pos[20:26, w] = 0.0
    rec = Recording(pos, conf, truth.timestamps, truth.joint_names, truth.parents,
                    truth.body_ids, truth.frame_index, nominal_fps=30.0)
    motion, report = convert_recording(rec, filter="none", units="m", origin="keep")
    assert report["gaps_filled"] == {"LeftWrist": 6}
    fk, _ = forward_kinematics(motion)
    j = motion.skeleton.index("LeftWrist")
    # the filled wrist points from the (tracked) elbow to the linear interpolation of the
    # wrist across the gap
    t = np.arange(20, 26)
    lin = truth.positions[19, w] + (t - 19)[:, None] / 7.0 * (truth.positions[26, w]
                                                              - truth.positions[19, w])
    e = truth.joint_names.index("LeftElbow")
    want = lin - truth.positions[20:26, e]
    got = fk[20:26, j] - fk[20:26, motion.skeleton.index("LeftElbow")]
    cos = np.sum(want * got, axis=1) / np.linalg.norm(want, axis=1) / np.linalg.norm(got, axis=1)
    assert cos.min() > np.cos(np.radians(0.1))
    ok = np.r_[0:20, 26:60]
    assert np.linalg.norm(fk[ok, j] - truth.positions[ok, w], axis=1).max() < 1e-6


def test_irregular_timestamps_resampled_and_dropped_frames_filled(tmp_path):
    truth, _ = truth_recording("v2", F=90)
    keep = np.setdiff1d(np.arange(90), [10, 11, 50])
    t = truth.timestamps[keep] + np.random.default_rng(1).uniform(-1e-3, 1e-3, len(keep))
    rec = Recording(truth.positions[keep], truth.confidence[keep], t - t[0], truth.joint_names,
                    truth.parents, np.zeros(len(keep)), keep, nominal_fps=30.0)
    motion, report = convert_recording(rec, filter="none", units="m", origin="keep")
    assert motion.num_frames == 90 and report["resampled"]
    fk, _ = forward_kinematics(motion)
    h = truth.joint_names.index("Head")
    j = motion.skeleton.index("Head")
    assert np.abs(fk[keep, j] - truth.positions[keep, h]).max() < 1e-6  # kept frames exact
    # a different output rate interpolates
    m2, r2 = convert_recording(rec, filter="none", fps=60, origin="keep")
    assert m2.frame_time == pytest.approx(1 / 60) and abs(m2.num_frames - 179) <= 1


def test_body_selection_and_trimming():
    a, _ = truth_recording("v2", F=40, seed=1)
    b, _ = truth_recording("v2", F=40, seed=2)
    # body 7 seen in frames 0..39, body 3 only in frames 10..19; frames 40..44 have no body
    rows = [(f, 7, a.positions[f]) for f in range(40)] + \
        [(f, 3, b.positions[f]) for f in range(10, 20)] + \
        [(f, -1, np.full((25, 3), np.nan)) for f in range(40, 45)]
    rows.sort(key=lambda r: r[0])
    fidx = np.array([r[0] for r in rows])
    rec = Recording(np.stack([r[2] for r in rows]),
                    np.where(np.array([r[1] for r in rows])[:, None] >= 0, TRACKED, MISSING)
                    * np.ones((1, 25), dtype=np.uint8),
                    fidx / 30.0, a.joint_names, a.parents, [r[1] for r in rows], fidx,
                    nominal_fps=30.0)
    m, rep = convert_recording(rec, filter="none")
    assert rep["body"] == 7 and m.num_frames == 40
    assert rep["frames_trimmed"] == {"start": 0, "end": 5}
    m3, rep3 = convert_recording(rec, filter="none", body=3)
    assert rep3["body"] == 3 and m3.num_frames == 10
    assert rep3["frames_trimmed"] == {"start": 10, "end": 25}
    with pytest.raises(ArmatureError, match="no tracked body with id 5"):
        convert_recording(rec, body=5)


def test_all_zero_recording_fails_and_writes_nothing(tmp_path):
    src = tmp_path / "a00_skeleton3D.txt"
    src.write_text("0.000000 0.000000 0.000000 0.000000\n" * 20 * 5)
    with pytest.raises(ArmatureError) as e:
        convert_file(src)
    assert str(e.value) == f"no tracked body in {src}"
    from armature.cli import main

    out = tmp_path / "out.bvh"
    assert main(["motion", str(src), "-o", str(out)]) == 2
    assert not out.exists() and list(tmp_path.iterdir()) == [src]


def test_filter_smooths_jitter_but_follows_motion():
    truth, _ = truth_recording("v2", F=150, speed=0.2)  # about 1 m/s at the hands
    rng = np.random.default_rng(3)
    noisy = truth.positions + rng.normal(0, 0.01, truth.positions.shape)
    rec = Recording(noisy, truth.confidence, truth.timestamps, truth.joint_names, truth.parents,
                    truth.body_ids, truth.frame_index, nominal_fps=30.0)
    raw, _ = convert_recording(rec, filter="none", units="m", origin="keep")
    smooth, rep = convert_recording(rec, units="m", origin="keep")
    assert rep["filter"]["name"] == "one-euro" and rep["filter"]["time_constant"] > 0

    def jitter(m):
        fk, _ = forward_kinematics(m)
        return np.abs(np.diff(fk, 2, axis=0)).mean()

    assert jitter(smooth) < 0.7 * jitter(raw)

    def error(m):  # distance to the noise-free take, over the joints it shares
        fk, _ = forward_kinematics(m)
        idx = [m.skeleton.index(n) for n in truth.joint_names]
        return np.linalg.norm(fk[:, idx] - truth.positions, axis=-1).mean()

    assert error(smooth) < 0.04  # the lag of a ~1 m/s take stays a few cm


def test_symmetric_bone_lengths():
    truth, _ = truth_recording("v2", F=30)
    pos = truth.positions.copy()
    # stretch the left forearm by 2 cm
    e, w = truth.joint_names.index("LeftElbow"), truth.joint_names.index("LeftWrist")
    d = pos[:, w] - pos[:, e]
    shift = d / np.linalg.norm(d, axis=1, keepdims=True) * 0.02
    for j in (w, truth.joint_names.index("LeftHand"), truth.joint_names.index("LeftHandTip"),
              truth.joint_names.index("LeftThumb")):
        pos[:, j] += shift
    rec = Recording(pos, truth.confidence, truth.timestamps, truth.joint_names, truth.parents,
                    truth.body_ids, truth.frame_index, nominal_fps=30.0)
    _, rep = convert_recording(rec, filter="none")
    assert rep["bone_lengths_m"]["LeftWrist"] == pytest.approx(0.27, abs=1e-4)
    _, rep = convert_recording(rec, filter="none", symmetric=True)
    assert rep["bone_lengths_m"]["LeftWrist"] == pytest.approx(0.26, abs=1e-4)
    assert rep["bone_lengths_m"]["RightWrist"] == pytest.approx(0.26, abs=1e-4)


def test_degenerate_inputs_give_a_motion_or_a_clear_error(tmp_path):
    truth, _ = truth_recording("v2", F=1)
    m, rep = convert_recording(truth)  # a single frame
    assert m.num_frames == 1 and rep["frames_out"] == 1
    # a generic skeleton of unknown names, one bone of zero length, one joint never seen
    doc = {"fps": 30, "joints": [{"name": "root"}, {"name": "a", "parent": "root"},
                                 {"name": "b", "parent": "a"}, {"name": "c", "parent": "b"},
                                 {"name": "ghost", "parent": "c"}],
           "frames": [{"time": k / 30, "positions": [[0, 1, 0], [0, 1, 0], [0.1 * k, 1.5, 0],
                                                     [0.2, 1.8, 0.01 * k], None]}
                      for k in range(10)]}
    p = tmp_path / "odd.json"
    p.write_text(json.dumps(doc))
    m, rep = convert_file(p, filter="none")
    assert rep["joints_dropped"] == ["ghost"] and "ghost" not in m.skeleton.names
    assert np.all(np.isfinite(m.rotations)) and np.all(np.isfinite(m.translations))
    doc["frames"][3]["time"] = 0.0
    p.write_text(json.dumps(doc))
    with pytest.raises(ArmatureError, match="timestamps do not increase"):
        convert_file(p)


@pytest.mark.parametrize("frames", [1, 2, 5, 12, 40])
def test_twist_outlier_residual_on_takes_shorter_than_its_window(frames):
    """The twist outlier test's neighbour mean on any take length (a take shorter than the
    window once came back with the window's length and broke the broadcast)."""
    from armature.motion.rotations import TWIST_OUTLIER_WINDOW, _residual_to_neighbours

    rng = np.random.default_rng(frames)
    raw = rng.uniform(-np.pi, np.pi, frames)
    trust = rng.uniform(0, 1, frames)
    fps = 30.0
    got = _residual_to_neighbours(raw, trust, fps)
    assert got.shape == (frames,)
    half = max(1, int(round(0.5 * TWIST_OUTLIER_WINDOW * fps)))
    for i in range(frames):  # brute force: the trusted neighbours' mean phasor
        nb = [j for j in range(max(0, i - half), min(frames, i + half + 1))
              if j != i and trust[j] >= 0.5]
        ref = sum(np.exp(1j * raw[j]) for j in nb)
        want = abs(np.angle(np.exp(1j * raw[i]) * np.conj(ref))) if abs(ref) > 1e-9 else 0.0
        assert got[i] == pytest.approx(want, abs=1e-9)
