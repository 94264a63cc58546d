"""Foot contacts, floor and foot lock of retargeting (issue 23 part 4), on generated data.

The source motions are made by forward kinematics on the generated mannequin's canonical
skeleton with *known* foot plants: the root is solved so that the planted contact point
stays exactly where it touched down (a flat foot in the walk; the toe tip, heel raised and
rolling, in the run-like motion). They are retargeted onto a mannequin of other
proportions and size, whose feet then slide unless they are locked.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial.transform import Rotation

from armature.bvh import Motion, forward_kinematics
from armature.retarget import feet as footlock
from armature.retarget import retarget
from armature.synthetic.mannequin import make_mannequin
from tests.test_rig_weights import skeleton_of_mannequin

FPS = 60.0
UP = np.array([0.0, 1.0, 0.0])


def mannequin_skeleton(pose="t", height=1.75, **proportions):
    m = make_mannequin(pose, height=height, resolution=40, target_vertices=None,
                       proportions=proportions or None)
    return skeleton_of_mannequin(m)


@pytest.fixture(scope="module")
def source_skel():
    return mannequin_skeleton("t")


@pytest.fixture(scope="module")
def target_skel():
    """Another artist's character: shorter, long-legged, wide hips, arms down, short thighs
    on long shins and big feet (so neither the root path scaled by the leg length nor the
    source's joint angles keep its feet planted)."""
    sk = mannequin_skeleton("a", height=1.3, leg_length=1.15, hip_width=1.3, torso_length=0.9)
    for s in ("Left", "Right"):
        sk.offsets[sk.index(s + "Knee")] *= 0.8
        sk.offsets[sk.index(s + "Ankle")] *= 1.25
        a = sk.index(s + "Ankle")
        sk.end_sites[a] = np.asarray(sk.end_sites[a]) * [1.0, 1.0, 1.4]
    return sk


def _rx(deg):
    return Rotation.from_rotvec(np.radians(deg)[:, None] * [1.0, 0.0, 0.0]).as_quat()


def _toe_tip(skel, pos, quat, side):
    a = skel.index(side + "Ankle")
    return pos[:, a] + Rotation.from_quat(quat[:, a]).apply(skel.end_sites[a])


def _heel(skel, pos, quat, side):
    """The rest ankle dropped onto the rest sole (the toe tip's height), carried by the ankle."""
    a = skel.index(side + "Ankle")
    rest_drop = -float(skel.end_sites[a][1])  # the toe tip sits on the sole at rest
    return pos[:, a] + Rotation.from_quat(quat[:, a]).apply([0.0, -rest_drop, 0.0])


def gait(skel, kind="walk", seconds=3.0, period=1.0):
    """(motion, stance): a gait by FK with exact plants (angles in degrees about the lateral
    axis; a foot's world pitch is + toe down).

    walk: the stance foot is flat and its knee flexes up to 15°, the thigh swinging from
    +20° to -20°; the swing foot dips its toe at toe-off (plantar flexion), so the toe tip
    goes below the floor for a while — as captured toes do.
    run: the stance foot stands on its toe tip, heel raised 30-45° and rolling, knee bent
    up to 25°; the ankle travels around the planted tip.
    Each stance and swing lasts half the period; at the hand-over both legs are straight
    and alike, so the root is continuous. The swing knee bends just enough for the swing
    foot to clear the floor by 5 % of the leg at mid-swing; the root is solved so that the
    planted point (heel for the walk, toe tip for the run) stays exactly where it touched
    down, on the floor (y = 0).
    stance: {side: (F,) bool} the frames each foot is planted."""
    F = int(seconds * FPS)
    t = np.arange(F) / FPS
    J = skel.num_joints
    rot = np.zeros((F, J, 4))
    rot[..., 3] = 1.0
    tr = np.broadcast_to(skel.offsets, (F, J, 3)).copy()
    tr[:, 0] = 0.0
    walk = kind == "walk"
    amp = 20.0 if walk else 25.0

    def stance_leg(u):
        hip = amp - 2 * amp * u
        knee = (15.0 if walk else 25.0) * np.sin(np.pi * u)
        pitch = np.zeros_like(u) if walk else 30.0 + 15.0 * np.sin(np.pi * u)
        return hip, knee, pitch

    stance = {}
    for side, shift in (("Left", 0.0), ("Right", 0.5)):
        ph = (t / period + shift) % 1.0
        st = ph < 0.5
        u = np.where(st, ph / 0.5, (ph - 0.5) / 0.5)  # progress within stance / swing
        l1 = np.linalg.norm(skel.offsets[skel.index(side + "Knee")])
        l2 = np.linalg.norm(skel.offsets[skel.index(side + "Ankle")])
        e = np.asarray(skel.end_sites[skel.index(side + "Ankle")], float)

        def tip_drop(p, e=e):  # how far the toe tip hangs below the ankle at world pitch p
            p = np.radians(p)
            return -(e[1] * np.cos(p) - e[2] * np.sin(p))

        def heel_drop(p, e=e):
            return -e[1] * np.cos(np.radians(p))

        sh, sk, sp = stance_leg(u)
        # swing: thigh forward smoothly, the foot's pitch from the stance's last to its first
        wh = -amp + 2 * amp * (1 - np.cos(np.pi * u)) / 2
        if walk:
            wp = np.where(u < 0.3, 15 * np.sin(np.pi * u / 0.3), 0.0)
        else:
            wp = 30.0 + 0 * u
        oh, ok, op = stance_leg(u)  # the other leg is in stance meanwhile
        reach = l1 * np.cos(np.radians(oh)) + l2 * np.cos(np.radians(oh - ok))
        planted_drop = reach + (heel_drop(op) if walk else tip_drop(op))
        # (the walk clears the flat foot only: its toe tip dips through the floor at toe-off)
        lowest = np.maximum(tip_drop(0 * wp if walk else wp), heel_drop(wp))
        drop = planted_drop - 0.05 * (l1 + l2) * np.sin(np.pi * u) - lowest
        c = np.clip((drop - l1 * np.cos(np.radians(wh))) / l2, -1, 1)
        fwd = np.degrees(np.arccos(c))
        shin = np.where(fwd <= wh + 1e-9, fwd, -fwd)
        hip = np.where(st, sh, wh)
        knee = np.where(st, sk, wh - shin)
        pitch = np.where(st, sp, wp)
        # world pitch of the foot = -hip + knee + ankle
        ankle = pitch + hip - knee
        rot[:, skel.index(side + "Hip")] = _rx(-hip)
        rot[:, skel.index(side + "Knee")] = _rx(knee)
        rot[:, skel.index(side + "Ankle")] = _rx(ankle)
        stance[side] = st
    m0 = Motion(skel, 1.0 / FPS, rot, tr.copy())
    pos, quat = forward_kinematics(m0)
    point = _heel if kind == "walk" else _toe_tip
    rel = {s: point(skel, pos, quat, s) for s in stance}  # root at the origin
    root = np.zeros((F, 3))
    pin = None
    side_now = None
    for f in range(F):
        s = "Left" if stance["Left"][f] else "Right"
        if s != side_now:
            # touch-down: the new foot is pinned where it is, on the floor (y = 0)
            here = (root[f - 1] if f else np.zeros(3)) + rel[s][f]
            pin = np.array([here[0], 0.0, here[2]])
            side_now = s
        root[f] = pin - rel[s][f]
    tr[:, 0] = root
    return Motion(skel, 1.0 / FPS, rot, tr), stance


def _runs(flags):
    lab, n = ndimage.label(flags)
    return [sl for (sl,) in ndimage.find_objects(lab)]


def planted_slide(skel, motion, stance, point, trim=3):
    """Largest horizontal excursion (diameter) of the planted point over each stance
    (trimmed by a few frames at both ends), per stance, in the motion's units."""
    pos, quat = forward_kinematics(motion)
    out = []
    for s, st in stance.items():
        x = point(skel, pos, quat, s)
        for sl in _runs(st):
            a, b = sl.start + trim, sl.stop - trim
            if b - a < 5:
                continue
            h = x[a:b] * [1, 0, 1]
            out.append(float(np.linalg.norm(h[:, None] - h[None], axis=-1).max()))
    return np.array(out)


def rest_height(skel):
    from armature.retarget.core import _rest_of

    rest = _rest_of(skel)
    pts = list(rest) + [rest[j] + e for j, e in skel.end_sites.items()]
    y = np.array(pts)[:, 1]
    return float(y.max() - y.min()), float(y.min())


def lowest_foot(skel, motion):
    """(F,) lowest height of ankles, toe tips and heels."""
    pos, quat = forward_kinematics(motion)
    hs = []
    for s in ("Left", "Right"):
        hs += [pos[:, skel.index(s + "Ankle"), 1], _toe_tip(skel, pos, quat, s)[:, 1],
               _heel(skel, pos, quat, s)[:, 1]]
    return np.min(hs, axis=0)


# -- the source motions are what they claim ------------------------------------------------

def test_generated_gaits_have_exact_plants_and_toe_dips(source_skel):
    walk, st = gait(source_skel, "walk")
    assert planted_slide(source_skel, walk, st, _heel, trim=0).max() < 1e-9
    assert planted_slide(source_skel, walk, st, _toe_tip, trim=0).max() < 1e-9
    low = lowest_foot(source_skel, walk)
    H, _ = rest_height(source_skel)
    # the toe dips at toe-off: the lowest 5 % of foot heights lie well under the flat foot
    assert np.percentile(low, 5) < -0.01 * H
    run, st = gait(source_skel, "run")
    assert planted_slide(source_skel, run, st, _toe_tip, trim=0).max() < 1e-9
    # the ankle moves a lot while the toe carries the weight
    assert planted_slide(source_skel, run, st, lambda *a: forward_kinematics(run)[0][
        :, source_skel.index(a[-1] + "Ankle")], trim=0).max() > 0.02 * H


# -- floor ----------------------------------------------------------------------------------

@pytest.mark.parametrize("feet", [None, "lock"])
def test_floor_is_under_the_flat_planted_foot_not_the_toe_dip(source_skel, target_skel, feet):
    """The bug: the floor went under the lowest 5 % of foot heights (the toe tip dipping at
    toe-off), so stance feet floated; now it is under the flat planted foot."""
    walk, st = gait(source_skel, "walk")
    out, rep = retarget(target_skel, walk, feet=feet)
    H, floor = rest_height(target_skel)
    pos, quat = forward_kinematics(out)
    assert rep["floor"]["placed_by"] == "flat feet"
    for s, flags in st.items():
        mid = ndimage.binary_erosion(flags, iterations=3)  # away from the hand-overs
        low = np.minimum(_heel(target_skel, pos, quat, s)[:, 1],
                         _toe_tip(target_skel, pos, quat, s)[:, 1]) - floor
        assert np.percentile(np.abs(low[mid]), 95) < (0.003 if feet else 0.006) * H
    if feet == "lock":  # the dipping toe no longer goes through the floor
        assert (lowest_foot(target_skel, out) - floor).min() > -0.002 * H


def test_flat_source_foot_is_flat_on_the_target(source_skel, target_skel):
    """The target's feet slope differently at rest (an A-pose mannequin with other
    proportions): a flat source foot must still be flat, heel and toe on the floor."""
    walk, st = gait(source_skel, "walk")
    out, rep = retarget(target_skel, walk)
    pos, quat = forward_kinematics(out)
    H, _ = rest_height(target_skel)
    for s, flags in st.items():
        mid = ndimage.binary_erosion(flags, iterations=4)
        dh = _toe_tip(target_skel, pos, quat, s)[mid, 1] - _heel(target_skel, pos, quat, s)[mid, 1]
        assert np.abs(dh).max() < 0.004 * H


# -- lock -----------------------------------------------------------------------------------

def test_lock_pins_the_planted_flat_foot(source_skel, target_skel):
    walk, st = gait(source_skel, "walk")
    free, _ = retarget(target_skel, walk)
    locked, rep = retarget(target_skel, walk, feet="lock")
    H, _ = rest_height(target_skel)
    for point in (_heel, _toe_tip):
        s_free = planted_slide(target_skel, free, st, point)
        s_lock = planted_slide(target_skel, locked, st, point)
        assert np.percentile(s_free, 95) > 0.01 * H  # without the lock it does slide
        assert np.percentile(s_lock, 95) < 0.002 * H
    assert rep["foot_skate"]["after"] < 0.1 * rep["foot_skate"]["before"]


def test_lock_pins_the_toe_when_the_toe_carries_the_weight(source_skel, target_skel):
    """The bug: on a run the lock pinned the ankle while the toe carried the weight, so it
    was worse than no lock. Now the tip (the point that is down) is pinned."""
    run, st = gait(source_skel, "run")
    free, _ = retarget(target_skel, run)
    locked, _ = retarget(target_skel, run, feet="lock")
    H, _ = rest_height(target_skel)
    s_free = planted_slide(target_skel, free, st, _toe_tip)
    s_lock = planted_slide(target_skel, locked, st, _toe_tip)
    assert np.percentile(s_lock, 95) <= np.percentile(s_free, 95)
    assert np.percentile(s_lock, 95) < 0.003 * H
    # and it stays on the floor rather than floating or sinking
    _, floor = rest_height(target_skel)
    pos, quat = forward_kinematics(locked)
    for s, flags in st.items():
        mid = ndimage.binary_erosion(flags, iterations=3)
        tip = _toe_tip(target_skel, pos, quat, s)[mid, 1] - floor
        assert np.abs(tip).max() < 0.003 * H


def test_heel_to_toe_hand_over_is_continuous():
    """Point contacts handed over heel -> toe: the locked ankle track has no jump."""
    F = 60
    ankle = np.zeros((F, 3))
    ankle[:, 2] = np.linspace(0.0, 0.1, F)  # the free foot drifts forward (skates)
    heel = ankle + [0.0, -0.08, -0.05]
    tip = ankle + [0.0, -0.08, 0.2]
    c_heel = np.zeros(F, bool)
    c_heel[10:35] = True
    c_tip = np.zeros(F, bool)
    c_tip[20:50] = True
    lowest = np.minimum(heel[:, 1], tip[:, 1])
    locked, inside = footlock.lock_targets(ankle, {"heel": heel, "tip": tip},
                                           {"heel": c_heel, "tip": c_tip}, -0.08, UP, lowest)
    assert inside[10:50].all() and not inside[:10].any() and not inside[50:].any()
    # the heel stands still while it is the pivot, then the tip, at the hand-over point
    h = locked[10:35, 2] - 0.05
    assert np.ptp(h) < 1e-12
    t = locked[35:50, 2] + 0.2
    assert np.ptp(t) < 1e-12
    assert abs(locked[34, 2] - locked[35, 2]) < 1e-12  # no jump at the hand-over
    goal, w = footlock.blend_goal(ankle, locked, inside, 1 / FPS)
    # faded in and out: no frame-to-frame step near the size of the correction (a pop)
    step = np.abs(np.diff(goal[:, 2])).max() - np.abs(np.diff(ankle[:, 2])).max()
    assert step < 0.3 * np.abs(locked[inside, 2] - ankle[inside, 2]).max()
    assert w[0] == 0.0 and w[-1] == 0.0 and (w[10:50] == 1).all()


def test_lock_has_no_pops_and_no_hyperextension(source_skel, target_skel):
    walk, st = gait(source_skel, "walk")
    free, _ = retarget(target_skel, walk)
    locked, rep = retarget(target_skel, walk, feet="lock")
    pf, _ = forward_kinematics(free)
    pl, _ = forward_kinematics(locked)
    sk = target_skel
    for s in ("Left", "Right"):
        hip, knee, ank = (sk.index(s + n) for n in ("Hip", "Knee", "Ankle"))
        acc_free = np.linalg.norm(np.diff(pf[:, ank], 2, axis=0), axis=1).max()
        acc_lock = np.linalg.norm(np.diff(pl[:, ank], 2, axis=0), axis=1)
        # no pop: the locked ankle accelerates no harder than the free one (up to a margin)
        assert acc_lock.max() < 2.0 * acc_free
        # the knee never bends backwards nor past straight: it stays in front of the
        # hip-ankle line on the side it bends to at rest in the source (forward, +Z)
        l1 = np.linalg.norm(sk.offsets[knee])
        l2 = np.linalg.norm(sk.offsets[ank])
        d = np.linalg.norm(pl[:, ank] - pl[:, hip], axis=1)
        assert (d <= (l1 + l2) * (1 + 1e-9)).all()
        line = pl[:, ank] - pl[:, hip]
        to_knee = pl[:, knee] - pl[:, hip]
        bend = np.cross(line, to_knee)[:, 0]  # about the lateral axis
        bent = np.linalg.norm(np.cross(normalize(line), to_knee), axis=1) > 0.01 * l1
        # a knee bending forward (+Z) gives a negative x component of line x to_knee
        assert (bend[bent] < 0).all()


def normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_out_of_reach_plant_lowers_the_hips_instead_of_sliding(source_skel, monkeypatch):
    """A long-thighed, short-shinned target: pinned where it touched down, its foot is out
    of reach when the leg straightens; the hips come down (smoothly) so the pin holds."""
    sk = mannequin_skeleton("a", height=1.3, leg_length=1.15)
    for s in ("Left", "Right"):
        sk.offsets[sk.index(s + "Knee")] *= 1.3
        sk.offsets[sk.index(s + "Ankle")] *= 0.7
    run, st = gait(source_skel, "run")
    H, _ = rest_height(sk)
    locked, rep = retarget(sk, run, feet="lock")
    assert rep["hip_drop_max"] > 0.005 * H
    assert np.percentile(planted_slide(sk, locked, st, _toe_tip), 95) < 0.0005 * H
    monkeypatch.setattr(footlock, "hip_drop", lambda hips, *a, **k: np.zeros(len(hips[0])))
    stiff, rep = retarget(sk, run, feet="lock")
    assert rep["hip_drop_max"] == 0.0
    # without it the straight leg cannot reach and the foot is dragged along
    assert np.percentile(planted_slide(sk, stiff, st, _toe_tip), 95) > 0.002 * H


def test_detect_contacts_per_point_and_the_raised_leg_is_not_down():
    F = 240
    dt = 1 / 120
    t = np.arange(F) * dt
    heel = np.zeros((F, 3))
    tip = np.zeros((F, 3)) + [0, 0, 0.2]
    heel[120:, 1] = 0.6 * (t[120:] - t[120])  # the heel rises at 0.6 m/s: no longer down
    tip[:, 1] = np.where(t > 1.5, 0.5, 0.0)  # the tip is held still high up: not down
    c = footlock.detect_contacts({"heel": heel, "tip": tip}, UP, 0.9, dt)
    assert c["heel"][:115].all() and not c["heel"][128:].any()
    assert c["tip"][:170].all() and not c["tip"][185:].any()


# -- hands clear of the hips ------------------------------------------------------------------

def _hands_inside(skel, motion):
    """Frames where a wrist or hand tip is inside the hip joints' line, at the hips' height
    and within the hip spacing front to back."""
    pos, quat = forward_kinematics(motion)
    lh, rh = pos[:, skel.index("LeftHip")], pos[:, skel.index("RightHip")]
    mid = 0.5 * (lh + rh)
    half = 0.5 * np.abs(rh[:, 0] - lh[:, 0])
    knee = pos[:, skel.index("LeftKnee")]
    thigh = np.linalg.norm(knee - lh, axis=1)
    inside = np.zeros(len(pos), bool)
    for s in ("Left", "Right"):
        w = skel.index(s + "Wrist")
        for p in (pos[:, w], pos[:, w] + Rotation.from_quat(quat[:, w]).apply(skel.end_sites[w])):
            d = p - mid
            band = (p[:, 1] > mid[:, 1] - 0.1 * thigh) & (p[:, 1] < pos[:, 0, 1] + 0.1 * thigh)
            inside |= band & (np.abs(d[:, 0]) < half) & (np.abs(d[:, 2]) < 2 * half)
    return inside


def _walk_with_hanging_arms(skel):
    walk, st = gait(skel, "walk")
    rot = walk.rotations.copy()
    t = np.arange(walk.num_frames) / FPS
    swing = 15 * np.sin(2 * np.pi * t)
    for s, sign in (("Left", -1), ("Right", 1)):
        down = Rotation.from_euler("z", sign * 88, degrees=True)
        fwd = Rotation.from_rotvec(np.radians(sign * swing)[:, None] * [1.0, 0.0, 0.0])
        rot[:, skel.index(s + "Shoulder")] = (fwd * down).as_quat()
    return Motion(skel, walk.frame_time, rot, walk.translations)


def test_hands_do_not_pass_through_wide_hips(source_skel, monkeypatch):
    """The bug: a wide-hipped, narrow-shouldered character swung its hands through its hips
    on a walk captured with the arms hanging close to the thighs. Now the arms turn outward
    just enough; a character of ordinary build is left alone."""
    walk = _walk_with_hanging_arms(source_skel)
    assert not _hands_inside(source_skel, walk).any()  # the source's hands are clear
    wide = mannequin_skeleton("down", hip_width=2.2, shoulder_width=0.6)
    out, rep = retarget(wide, walk)
    assert not _hands_inside(wide, out).any()
    assert 0 < max(rep["arm_abduction_max_deg"].values()) < 25
    from armature.retarget import arms

    monkeypatch.setattr(arms, "abduction", lambda P, *a, **k: np.zeros(len(P)))
    plain, _ = retarget(wide, walk)
    assert _hands_inside(wide, plain).mean() > 0.2  # without it they go through
    monkeypatch.undo()
    normal = mannequin_skeleton("down", height=1.5)
    _, rep = retarget(normal, walk)
    assert rep["arm_abduction_max_deg"] == {}


def test_flat_planted_foot_that_turns_in_the_source_stays_put(source_skel, target_skel):
    """The bug: the lock pinned one point and let the foot turn about it as the source's
    foot wobbles (a captured flat foot turns a few degrees in place), so the toe slid while
    the heel was pinned. Now a flat planted foot keeps its heading."""
    walk, st = gait(source_skel, "walk")
    rot = walk.rotations.copy()
    t = np.arange(walk.num_frames) / FPS
    for s in ("Left", "Right"):
        a = source_skel.index(s + "Ankle")
        wobble = Rotation.from_rotvec(np.radians(5 * np.sin(2 * np.pi * 3 * t))[:, None]
                                      * [0.0, 1.0, 0.0])
        rot[:, a] = (wobble * Rotation.from_quat(rot[:, a])).as_quat()
    turning = Motion(source_skel, walk.frame_time, rot, walk.translations)
    H, _ = rest_height(target_skel)
    assert np.percentile(planted_slide(source_skel, turning, st, _toe_tip), 95) > 0.005 * H
    locked, _ = retarget(target_skel, turning, feet="lock")
    for point in (_heel, _toe_tip):
        assert np.percentile(planted_slide(target_skel, locked, st, point), 95) < 0.002 * H


def test_a_long_foot_rolls_less_instead_of_hiking_the_leg(source_skel, monkeypatch):
    """A cartoon foot twice as long as the source's: where the source's toe dips, the lock
    turns the foot's toe up rather than bending the knee to lift the ankle."""
    walk, st = gait(source_skel, "walk")
    big = mannequin_skeleton("a", height=1.3)
    for s in ("Left", "Right"):
        a = big.index(s + "Ankle")
        big.end_sites[a] = np.asarray(big.end_sites[a]) * [1.0, 1.0, 2.2]
    H, floor = rest_height(big)

    def shin_error(rep):
        return max(rep["bone_error_deg"][f"{s}Knee->{s}Ankle"]["p95"] for s in ("Left", "Right"))

    locked, rep = retarget(big, walk, feet="lock")
    assert (lowest_foot(big, locked) - floor).min() > -0.002 * H
    monkeypatch.setattr(footlock, "toe_clearance",
                        lambda ankle, *a, **k: (np.zeros(len(ankle)), np.zeros((len(ankle), 3))))
    hiked, rep_hiked = retarget(big, walk, feet="lock")
    assert (lowest_foot(big, hiked) - floor).min() > -0.002 * H  # also clear, but
    assert shin_error(rep) < 0.5 * shin_error(rep_hiked)  # by bending the knee


def test_a_foot_resting_on_a_step_is_not_pulled_down(source_skel, target_skel, monkeypatch):
    """The bug: the lock put every planted foot on the one floor, so a foot the actor rests
    higher (on a step; captures whose two feet stand centimetres apart) was pulled down,
    bending the knees and dropping the hips far from the source's pose."""
    F = 180
    sk = source_skel
    rot = np.zeros((F, sk.num_joints, 4))
    rot[..., 3] = 1.0
    tr = np.broadcast_to(sk.offsets, (F, sk.num_joints, 3)).copy()
    t = np.arange(F) / FPS
    hip, knee = 45.0 + 0 * t, 60.0 + 0 * t  # the right foot up on a step, flat
    rot[:, sk.index("RightHip")] = _rx(-hip)
    rot[:, sk.index("RightKnee")] = _rx(knee)
    rot[:, sk.index("RightAnkle")] = _rx(hip - knee)
    tr[:, 0] = 0.0
    m0 = Motion(sk, 1 / FPS, rot, tr.copy())
    pos, quat = forward_kinematics(m0)
    left = _heel(sk, pos, quat, "Left")
    tr[:, 0] = -left + [0.0, 0.0, 0.0]  # the left foot on the floor (y = 0)
    tr[:, 0, 0] += 0.02 * np.sin(2 * np.pi * 0.5 * t)  # a slow sway
    stand = Motion(sk, 1 / FPS, rot, tr)
    pos, quat = forward_kinematics(stand)
    step = float(_heel(sk, pos, quat, "Right")[:, 1].min())
    H_s, _ = rest_height(sk)
    assert step > 0.08 * H_s  # about a stair step: 0.17 leg lengths
    H, floor = rest_height(target_skel)

    def right_up(motion):
        po, qo = forward_kinematics(motion)
        return np.minimum(_heel(target_skel, po, qo, "Right")[:, 1],
                          _toe_tip(target_skel, po, qo, "Right")[:, 1]) - floor

    free, _ = retarget(target_skel, stand)
    out, rep = retarget(target_skel, stand, feet="lock")
    assert rep["contacts"]["Right"]["frames"] > 0.9 * F  # it is planted, only higher
    assert rep["hip_drop_max"] < 0.002 * H
    assert np.median(right_up(free)) > 0.02 * H
    assert right_up(out).min() > 0.9 * np.median(right_up(free))
    monkeypatch.setattr(footlock, "settled", lambda e: np.ones_like(e))
    pulled, rep = retarget(target_skel, stand, feet="lock")
    assert np.median(right_up(pulled)) < 0.3 * np.median(right_up(free))
