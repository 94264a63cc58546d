"""armature.live on generated data: the causal filter is the offline one, the running bone
lengths are the offline estimate, the per-frame solvers (numpy and compiled) agree with the
offline retarget functions, stream layouts read the formats as the file readers do, and a
take's saved motion is what the offline converter makes of the same frames."""

from __future__ import annotations

import numpy as np
import pytest

from armature.bvh import parse_bvh
from armature.kinect import read_recording
from armature.kinect.writers import write_recording
from armature.live import LiveInputError, LiveTake, compiled, layout_for
from armature.live.filter import OnlineOneEuro
from armature.live.lengths import RunningBoneLengths
from armature.live.replay import replay_messages
from armature.motion import convert_recording
from armature.motion.filters import OneEuroParams, one_euro
from armature.motion.rig import bone_lengths
from armature.retarget import align
from armature.retarget.rotations import matrix_to_quat
from tests.live_support import generated_take, generated_target_bvh


@pytest.fixture(scope="module")
def target():
    return parse_bvh(generated_target_bvh()).skeleton


def _feed(take, frames):
    return [take.push(f["t"], f["positions"], f.get("confidence")) for f in frames]


def test_online_one_euro_is_the_offline_filter():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.normal(0, 0.01, (120, 5, 3)), axis=0)
    p = OneEuroParams()
    f = OnlineOneEuro(30.0, p)
    online = np.array([f(x[i]) for i in range(len(x))])
    assert np.allclose(online, one_euro(x, 30.0, p), atol=1e-12)
    # a dropped sensor frame: bridged as the offline grid does (interpolated, then filtered)
    g = OnlineOneEuro(30.0, p)
    kept = [i for i in range(len(x)) if i != 40]
    out = {i: g(x[i], 2 if i == 41 else 1) for i in kept}
    grid = x.copy()
    grid[40] = 0.5 * (x[39] + x[41])
    ref = one_euro(grid, 30.0, p)
    assert np.allclose(np.array([out[i] for i in kept]), ref[kept], atol=1e-12)


def test_running_bone_lengths_converge_to_the_offline_weighted_median():
    rng = np.random.default_rng(2)
    lay = layout_for("kinect-v2-csv")
    _, frames = generated_take(frames=200, seed=5)
    take = LiveTake(parse_bvh(generated_target_bvh()).skeleton, lay)
    _feed(take, frames)
    rec = take.recording()
    conf = rec.confidence.copy()
    conf[rng.random(conf.shape) < 0.2] = 1  # some inferred samples weigh less
    est = RunningBoneLengths(lay.parents)
    for f in range(rec.num_rows):
        est.add(rec.positions[f], conf[f])
    order = list(range(lay.num_joints))
    exact = bone_lengths(rec.positions, conf, order, lay.parents, rec.positions)
    got = est.lengths()
    assert np.allclose(got[1:], exact[1:], atol=0.0006)  # half a 1 mm bin
    legs = [lay.names.index("LeftKnee"), lay.names.index("LeftAnkle")]
    part = est.lengths(legs)
    assert np.allclose(part[legs], got[legs]) and np.count_nonzero(part) == 2


def test_solvers_agree_with_the_offline_retarget_and_each_other(target):
    start, frames = generated_take(frames=45, seed=7)
    take = LiveTake(target, layout_for("kinect-v2-csv"), filter="none")
    _feed(take, frames[:1])
    take.pose()
    poser = take.poser
    rig = poser.rig
    for f in frames[1:]:
        take.push(f["t"], f["positions"], f["confidence"])
        tr = take.filtered[rig.source]
        w = np.ones(len(rig.names))
        Gs = poser.source_solver.solve(tr, w)
        # every bone below a single-child joint points exactly where the track's does
        for j, p in enumerate(rig.parents.tolist()):
            if p < 0 or rig.lengths[j] <= 0 or len(rig.children(p)) != 1:
                continue
            d = Gs[p] @ rig.offsets[j]
            want = tr[j] - tr[p]
            cos = d @ want / np.linalg.norm(d) / np.linalg.norm(want)
            assert cos > 1 - 1e-9, rig.names[j]
        G_np = poser.target_solver.solve(tr, Gs)
        G_off = align.solve_global_rotations(poser.plans, target, tr[None], Gs[None], poser.A)[0]
        assert np.allclose(G_np, G_off, atol=1e-9)
        Gs_c, G_c = poser.solver.solve(tr, w)
        assert np.allclose(Gs_c, Gs, atol=1e-9) and np.allclose(G_c, G_np, atol=1e-9)
        # the torso straightening, forward kinematics and local quaternions, compiled
        path, turn, neck_s = poser.torso
        G_ref = G_off[None].copy()
        align.straighten_torso(G_ref, target, poser.hips_t, poser.neck_t, tr[None],
                               poser.hips_s, neck_s, poser.A)
        u = poser.A @ (tr[neck_s] - tr[poser.hips_s])
        compiled.straighten(G_c, poser.offsets_t, path, turn, u / np.linalg.norm(u))
        assert np.allclose(G_c, G_ref[0], atol=1e-9)
        P, q = compiled.fk_and_locals(G_c, poser.parents_arr, poser.offsets_t, poser.root)
        par = target.parents
        local = np.where((par < 0)[:, None, None], G_c,
                         np.einsum("nki,nkj->nij", G_c[np.maximum(par, 0)], G_c))
        assert np.allclose(q, matrix_to_quat(local), atol=1e-9)
        assert np.allclose(P, poser._fk(G_c), atol=1e-9)


def test_poses_before_a_body_are_the_rest_pose(target):
    lay = layout_for("kinect-v2-csv")
    take = LiveTake(target, lay)
    take.push(0.0, [None] * lay.num_joints)
    msg = take.pose_message(0)
    assert msg["tracked"] is False
    assert all(q == [0.0, 0.0, 0.0, 1.0] for q in msg["rotations"].values())
    _, frames = generated_take(frames=3)
    for f in frames:
        take.push(f["t"] + 0.1, f["positions"], f["confidence"])
    assert take.pose_message(3)["tracked"] is True


def test_a_recent_frame_is_posed_as_when_it_was_the_newest(target):
    """A server that fell behind poses the frames it missed afterwards, in order: each
    pose has the rotations it would have had at once; a frame older than the kept ones
    is refused, not posed from the wrong state."""
    from armature.live.take import RECENT_FRAMES

    lay = layout_for("kinect-v2-csv", handedness="right")
    _, frames = generated_take(frames=12, seed=5)
    at_once, later = LiveTake(target, lay, filter="one-euro"), LiveTake(target, lay,
                                                                        filter="one-euro")
    ref = []
    for f in frames:
        at_once.push(f["t"], f["positions"], f["confidence"])
        ref.append(at_once.pose())
    later.push(frames[0]["t"], frames[0]["positions"], frames[0]["confidence"])
    later.pose()  # the rig, built from frame 0 as in at_once
    for f in frames[1:]:
        later.push(f["t"], f["positions"], f["confidence"])
    for k in range(1, len(frames)):
        assert later.keeps(k)
        got = later.pose(k)
        assert np.allclose(got["rotations"], ref[k]["rotations"], atol=1e-9), k
        # the root's place scales with the running bone-length estimate of when the pose
        # is made (a later, better one): the body's shape about it is the same
        assert np.allclose(got["positions"] - got["root"], ref[k]["positions"] - ref[k]["root"],
                           atol=1e-9), k
    for f in generated_take(frames=RECENT_FRAMES + 1, seed=6)[1]:
        later.push(f["t"] + 1.0, f["positions"], f["confidence"])
    assert not later.keeps(1)
    with pytest.raises(LiveInputError, match="no longer kept"):
        later.pose(1)


def test_joint_subsets_in_any_order_units_and_errors(target):
    lay = layout_for("kinect-v2-csv")
    start, frames = generated_take(frames=10)
    order = list(reversed(lay.sensor_names))[:20]  # 20 joints, reversed, sensor names
    sub = layout_for("kinect-v2-csv", order)
    take = LiveTake(target, sub, units="cm")
    idx = [lay.sensor_names.index(n) for n in order]
    for f in frames:
        pos = [[v * 100 for v in f["positions"][i]] for i in idx]
        take.push(f["t"], pos, [2] * 20)
    full = LiveTake(target, lay)
    _feed(full, frames)
    keep = [lay.sensor_names.index(n) for n in order]
    assert np.allclose(take.raw[-1][keep], full.raw[-1][keep], atol=1e-9)
    assert np.isnan(take.raw[-1][[i for i in range(25) if i not in keep]]).all()
    assert layout_for("kinect-v2-csv", ["Hips", "SpineMid"]).order.tolist() == [0, 1]
    for bad, word in ((["Nope"], "Nope"), (["Hips", "SpineBase"], "twice")):
        with pytest.raises(LiveInputError, match=word):
            layout_for("kinect-v2-csv", bad)
    with pytest.raises(LiveInputError, match="unknown"):
        layout_for("kinect-v9")
    with pytest.raises(LiveInputError, match="joint list"):
        layout_for("generic-json")
    with pytest.raises(LiveInputError, match="units"):
        LiveTake(target, lay, units="furlong")
    t = LiveTake(target, lay)
    for args, word in (((0.0, [[0, 1, 2]] * 24), "25 joints"), ((float("nan"), frames[0]["positions"]), "finite"),
                       ((0.0, [[0, "x", 2]] + frames[0]["positions"][1:]), r"positions\[0\]"),
                       ((0.0, frames[0]["positions"], [2, 2]), "confidence")):
        with pytest.raises(LiveInputError, match=word):
            t.push(*args)
    t.push(1.0, frames[0]["positions"])
    with pytest.raises(LiveInputError, match="does not increase"):
        t.push(1.0, frames[0]["positions"])


@pytest.mark.parametrize("fmt", ["kinect-v2-csv", "azure-json", "ntu-skeleton",
                                 "kinect-v1-text", "generic-json", "msr-action3d"])
def test_streamed_frames_read_as_the_file_reader_reads_them(tmp_path, target, fmt):
    """A generated take written in ``fmt``, replayed as messages and streamed, is recorded
    exactly as ``read_recording`` reads the file, and saved as ``convert_recording``
    converts it."""
    src_fmt = {"generic-json": "kinect-v2-csv", "msr-action3d": "kinect-v1-text"}.get(fmt, fmt)
    _, frames = generated_take(src_fmt, frames=40, seed=11)
    seed = LiveTake(target, layout_for(src_fmt))
    _feed(seed, frames)
    path = tmp_path / f"take.{ {'azure-json': 'json', 'generic-json': 'json', 'ntu-skeleton': 'skeleton', 'kinect-v1-text': 'txt', 'msr-action3d': 'txt'}.get(fmt, 'csv') }"
    write_recording(seed.recording(), path, fmt)
    doc = replay_messages(path)
    assert doc["format"] == fmt
    lay = layout_for(fmt, doc["start"]["joints"])
    take = LiveTake(target, lay, units=doc["start"]["units"], filter="none")
    _feed(take, doc["frames"])
    rec = read_recording(path)
    got = take.recording()
    assert got.joint_names == rec.joint_names
    assert np.allclose(got.positions, rec.positions, atol=2e-5, equal_nan=True)
    motion, report, out, _ = take.finish()
    ref, _ = convert_recording(rec, filter="none", fps=report["fps"], origin="keep")
    assert motion.skeleton.names == ref.skeleton.names
    assert np.allclose(motion.skeleton.offsets, ref.skeleton.offsets, atol=1e-2)
    assert out.skeleton.names == target.names and out.num_frames == ref.num_frames


def test_feet_lock_holds_the_planted_foot(target):
    """The generated body drifts sideways while its right foot stays low and slow: with
    feet=lock the character's right ankle stays put; without, it drifts along."""
    _, frames = generated_take(frames=60, seed=4, drift=0.15, noise=0.001)
    ankle = target.names.index("RightAnkle")
    runs = {}
    for feet in ("none", "lock"):
        take = LiveTake(target, layout_for("kinect-v2-csv"), filter="none", feet=feet)
        xs = []
        for i, f in enumerate(frames):
            take.push(f["t"], f["positions"], f["confidence"])
            xs.append(take.pose_message(i)["positions"][target.names[ankle]])
        runs[feet] = np.array(xs)
    drift_free = np.ptp(runs["none"][10:, 0])
    drift_locked = np.ptp(runs["lock"][10:, 0])
    assert drift_free > 5.0  # cm: the body moves ~15 cm in 2 s
    assert drift_locked < 0.2 * drift_free


def test_rig_rebuilt_from_the_take_so_far_matches_the_offline_rig(shared_data):
    """Kinect v1 hangs head and shoulders from one joint whose distances vary: offline
    inserts girdle joints, decided over the take. Live starts from the first frame's rig
    and rebuilds it from the frames so far (REBUILD_AT); by then it is the offline one."""
    from armature.bvh import forward_kinematics
    from armature.retarget import retarget

    path = shared_data / "kinect/v1_utkinect/joints_s01_e01.txt"
    target = parse_bvh(generated_target_bvh()).skeleton
    doc = replay_messages(path)
    take = LiveTake(target, layout_for(doc["format"]), filter="none")
    poses = []
    for i, f in enumerate(doc["frames"]):
        take.push(f["t"], f["positions"], f["confidence"])
        poses.append(take.pose_message(i))
    offline, _ = convert_recording(read_recording(path), filter="none", origin="keep")
    assert take.poser.rig.names == offline.skeleton.names
    assert "ShoulderGirdle" in offline.skeleton.names
    out, _ = retarget(target, offline)
    P_off, _ = forward_kinematics(out)
    slot = np.array(take.slots)
    late = slot[300:]
    P_live = np.array([[p["positions"][n] for n in target.names] for p in poses[300:]])
    P_ref = P_off[late]
    worst = 0.0
    for j, p in enumerate(target.parents.tolist()):
        if p < 0:
            continue
        a, b = P_ref[:, j] - P_ref[:, p], P_live[:, j] - P_live[:, p]
        cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        worst = max(worst, float(np.percentile(np.degrees(np.arccos(np.clip(cos, -1, 1))), 95)))
    assert worst < 2.0, worst
