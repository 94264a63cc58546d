"""Facing/up from surface cues, confidence and warnings, and user markers (issue 12)."""

from __future__ import annotations

import json
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from armature.errors import InputFormatError
from armature.skeleton import JOINTS, skeleton_from_curve
from armature.skeleton.frame import decide_facing, surface_frame
from armature.skeleton.markers import parse_markers
from armature.skeleton.placement import sample_surface
from armature.synthetic.mannequin import make_mannequin, transform
from tests.test_skeleton_stress import _mirror as swap
from tests.test_skeleton_synth import bone_curve

LIMBS = [j for j in JOINTS if j.startswith(("Left", "Right"))]


@pytest.fixture(scope="module")
def mannequin():
    return make_mannequin("a")


def frame_of(m):
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    return surface_frame(np.vstack([V, sample_surface(V, F, 20000)]), vertices=V, faces=F)


@pytest.mark.parametrize("angles,up,forward", [
    ((0, 0, 0), "+y", "+z"), ((90, 0, 0), "+z", "-y"), ((0, 180, 0), "+y", "-z"),
    ((0, 90, 0), "+y", "+x"), ((-90, 0, 0), "-z", "+y"),
])
def test_surface_frame_of_an_axis_aligned_character(mannequin, angles, up, forward):
    """Up and facing from the surface alone, in every axis-aligned orientation; every
    cue is reported with its vote."""
    m = transform(mannequin, rotation=Rotation.from_euler("xyz", angles, degrees=True))
    fr = frame_of(m)
    assert (fr.up_axis, fr.forward_axis) == (up, forward)
    assert fr.lateral_asymmetry < 1.5
    toes = next(c for c in fr.cues["forward"] if c.name == "toes")
    assert toes.vote > 0.5 and fr.forward_confidence > 0.5


@pytest.mark.parametrize("axis,deg", [("y", 12.0), ("y", -33.0), ("z", 21.0)])
def test_a_character_turned_about_its_up_axis_finds_its_mirror_plane(mannequin, axis, deg):
    """No axis mirrors a character turned about the axis it stands on (a scan, a posed
    export): its mirror plane is found by turning a normal about each axis, and up stays
    that axis while left and forward turn with the body (before, the frame was taken off
    the axes: of the 24 development characters turned 10 degrees, 7 were refused and the
    rest read 9.8 % off; now none is refused). Standing on +z (the mannequin turned up
    first) works alike."""
    first = Rotation.from_euler("x", 90 if axis == "z" else 0, degrees=True)
    m = transform(mannequin, rotation=Rotation.from_euler(axis, deg, degrees=True) * first)
    fr = frame_of(m)
    assert np.allclose(fr.up, m.up)
    assert np.degrees(np.arccos(min(1.0, float(fr.forward @ m.forward)))) < 1.5
    assert fr.lateral_asymmetry < 1.5


def test_a_turned_character_with_a_known_up_finds_its_mirror_plane(mannequin):
    """The same when up is given (forced, or the file's convention after the cues read
    the body upside down): the mirror plane is turned about it."""
    m = transform(mannequin, rotation=Rotation.from_euler("y", 27, degrees=True))
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    fr = surface_frame(np.vstack([V, sample_surface(V, F, 20000)]), up=np.array(m.up),
                       vertices=V, faces=F)
    assert np.degrees(np.arccos(min(1.0, abs(float(fr.forward @ m.forward))))) < 1.5


def test_curve_skeleton_facing_is_one_vote(mannequin):
    fr = frame_of(mannequin)
    agree = decide_facing(fr, np.array([0.0, 0.0, 1.0]), "feet")
    assert agree.axis == "+z" and agree.confidence > 0.8
    # a broken curve skeleton whose feet point backwards is outvoted by the surface
    against = decide_facing(fr, np.array([0.0, 0.0, -1.0]), "feet")
    assert against.axis == "+z" and against.confidence < agree.confidence
    assert any(c.name.startswith("curve skeleton") and c.vote < 0 for c in against.cues)


def test_mirrored_copy_gives_mirrored_joints(mannequin):
    """A mirror image of a character (x → -x) is the same body with left and right
    exchanged: its joints are the mirrored ground truth with Left and Right swapped
    (the character's own left), never the plain mirror of the original's names."""
    M = np.diag([-1.0, 1.0, 1.0])
    V = mannequin.vertices @ M
    F = mannequin.faces[:, ::-1]
    J = {swap(k): v @ M for k, v in mannequin.joints.items()}
    mirrored = SimpleNamespace(vertices=V, faces=F)
    b = skeleton_from_curve(mirrored, bone_curve(J, V, mannequin.height))
    assert b.report["forward"]["axis"] == "+z"
    h = mannequin.height
    err = {j: np.linalg.norm(b.joints[j] - J[j]) / h for j in JOINTS}
    assert np.mean([err[j] for j in LIMBS]) < 0.025, err
    for j in LIMBS:
        if not j.endswith("Hip"):
            assert err[j] < np.linalg.norm(b.joints[j] - J[swap(j)]) / h, j


def test_ambiguous_facing_has_low_confidence_and_a_warning(mannequin):
    """No toes, no heels, no face and no file convention (the character faces +X): the
    facing cannot be read, and the report says so instead of guessing silently."""
    m = transform(mannequin, rotation=Rotation.from_euler("y", 90, degrees=True))
    V = m.vertices.copy()
    # cut the feet back to the shins' depth: no toe sticks out either way
    for side in ("Left", "Right"):
        ankle = m.joints[f"{side}Ankle"]
        low = V[:, 1] < ankle[1] + 0.05 * m.height
        near = low & (np.abs(V[:, 2] - ankle[2]) < 0.08 * m.height)
        V[near, 0] = ankle[0] + np.clip(V[near, 0] - ankle[0], -0.01, 0.01) * m.height
    flat = SimpleNamespace(vertices=V, faces=m.faces)
    res = skeleton_from_curve(flat, bone_curve(m.joints, V, m.height))
    fw = res.report["forward"]
    assert fw["confidence"] < 0.5, fw
    assert any("facing" in w and "uncertain" in w for w in res.report["warnings"])


@pytest.mark.parametrize("deg", [0.0, 10.0, 25.0])
def test_a_cap_brim_does_not_turn_a_footless_character_round(mannequin, deg):
    """Feet that tell nothing (cut back to the shins) and a cap whose brim reaches 10 % of
    the height forward: the face cue reads the head's bulk behind its extent's middle and
    votes backwards at full strength. It must not outvote the file's convention, also
    when a turn about up shrinks the convention's vote (cos 10 deg): before, the copies
    turned 10 and 25 deg faced backwards, mirrored, as the turned development bunny did."""
    V = mannequin.vertices.copy()
    h = mannequin.height
    for side in ("Left", "Right"):
        a = mannequin.joints[f"{side}Ankle"]
        near = (V[:, 1] < a[1] + 0.05 * h) & (np.abs(V[:, 0] - a[0]) < 0.08 * h)
        V[near, 2] = a[2] + np.clip(V[near, 2] - a[2], -0.01, 0.01) * h
    top = V[:, 1].max()
    front = V[V[:, 1] > top - 0.1 * h, 2].max()
    brim = trimesh.creation.box(extents=[0.1 * h, 0.008 * h, 0.1 * h])
    brim.apply_translation([0.0, top - 0.05 * h, front + 0.03 * h])
    V = np.vstack([V, brim.vertices])
    F = np.vstack([mannequin.faces, brim.faces + len(mannequin.vertices)])
    R = Rotation.from_euler("y", deg, degrees=True)
    fr = frame_of(SimpleNamespace(vertices=R.apply(V), faces=F))
    cues = {c.name: c for c in fr.cues["forward"]}
    assert cues["toes"].vote == 0 and cues["heels"].vote == 0
    assert cues["face"].vote == pytest.approx(-1.0)  # against the facing it gave way to
    assert fr.forward @ R.apply([0.0, 0.0, 1.0]) > 0.99
    assert fr.forward_confidence < 0.5


def test_stilt_tips_are_no_feet(mannequin):
    """Legs ending in thin pointed tips (stilts, a mech's legs) have no foot whose slant
    tells the facing: tips slanted backwards must not vote the character round (before
    the foot-length rule this read -z at confidence 0.69: a silent mirror)."""
    V = mannequin.vertices.copy()
    h = mannequin.height
    for side in ("Left", "Right"):
        a = mannequin.joints[f"{side}Ankle"]
        low = (V[:, 1] < a[1] + 0.01 * h) & (np.abs(V[:, 0] - a[0]) < 0.08 * h)
        V[low, 2] = a[2] - 0.02 * h + 0.1 * (V[low, 2] - a[2])
        V[low, 0] = a[0] + 0.1 * (V[low, 0] - a[0])
    fr = frame_of(SimpleNamespace(vertices=V, faces=mannequin.faces))
    cues = {c.name: c for c in fr.cues["forward"]}
    assert cues["toes"].value < 0 and cues["toes"].vote == 0 and cues["heels"].vote == 0
    assert fr.forward_axis == "+z" and fr.forward_confidence < 0.5


# --- markers -------------------------------------------------------------------------

def test_parse_markers_names_and_errors():
    got = parse_markers({"Chin": [0, 1.5, 0], "left-wrist": [0.7, 1.4, 0],
                         "RightAnkle": [-0.1, 0.05, 0]})
    assert set(got) == {"Neck", "LeftWrist", "RightAnkle"}
    for bad, msg in [({"nose": [0, 0, 0]}, "unknown marker"),
                     ({"chin": [0, 0]}, "three finite numbers"),
                     ({"chin": [0, float("nan"), 0]}, "three finite numbers"),
                     ({"chin": [0, True, 0]}, "three finite numbers"),
                     ({"left_wrist": [0, 0, 0], "LeftWrist": [1, 1, 1]}, "both place"),
                     ([1, 2, 3], "JSON object")]:
        with pytest.raises(InputFormatError, match=msg):
            parse_markers(bad, "m.json")


def test_markers_snap_joints_and_settle_the_facing(mannequin):
    m = mannequin
    curve = bone_curve(m.joints, m.vertices, m.height)
    base = skeleton_from_curve(m, curve)
    target = m.joints["LeftElbow"] + np.array([0.0, 0.03, 0.01])
    chin_y = float(m.joints["Neck"][1] + 0.02)
    res = skeleton_from_curve(m, curve, markers=parse_markers(
        {"left_elbow": target.tolist(), "chin": [5.0, chin_y, 5.0]}))
    assert np.allclose(res.joints["LeftElbow"], target)
    # the chin gives the neck its height only
    assert res.joints["Neck"][1] == pytest.approx(chin_y)
    assert np.allclose(res.joints["Neck"][[0, 2]], base.joints["Neck"][[0, 2]])
    assert set(res.report["markers"]) == {"LeftElbow", "Neck"}
    # markers naming the wrists on the other sides: the user says it faces -Z
    swapped = parse_markers({"left_wrist": m.joints["RightWrist"].tolist(),
                             "right_wrist": m.joints["LeftWrist"].tolist()})
    res = skeleton_from_curve(m, curve, markers=swapped)
    assert res.report["forward"]["axis"] == "-z"
    assert res.joints["LeftShoulder"][0] < 0 < res.joints["RightShoulder"][0]
    # the report stays strict JSON (a browser's JSON.parse refuses Infinity and NaN)
    json.dumps(res.report["forward"], allow_nan=False)
    assert res.report["forward"]["cues"][-1]["cue"] == "markers"


def test_cli_markers(tmp_path, mannequin):
    mesh = tmp_path / "m.ply"
    import trimesh

    trimesh.Trimesh(mannequin.vertices, mannequin.faces, process=False).export(mesh)
    target = (mannequin.joints["RightKnee"] + [0.0, 0.02, 0.0]).tolist()
    mk = tmp_path / "markers.json"
    mk.write_text(json.dumps({"right_knee": target}))
    out, rep = tmp_path / "s.bvh", tmp_path / "r.json"
    cmd = [sys.executable, "-c", "import sys; from armature.cli import main; sys.exit(main())", "skeleton", str(mesh), "-o", str(out),
           "--report", str(rep), "--markers", str(mk)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    r = json.loads(rep.read_text())
    assert np.allclose(r["joints"]["RightKnee"], target)
    assert r["markers"] == ["RightKnee"]
    assert {"confidence", "cues"} <= set(r["forward"]) and "warnings" in r
    # a bad markers file: one line, exit 2, no output
    mk.write_text('{"elbow": [0, 0, 0]}')
    out.unlink()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "unknown marker 'elbow'" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not out.exists()


# --- refusals of non-humans through the whole pipeline (curve skeleton + surface) ------

def _capsule(a, b, r):
    import trimesh

    a, b = np.asarray(a, float), np.asarray(b, float)
    c = trimesh.creation.capsule(height=float(np.linalg.norm(b - a)), radius=r, count=[12, 12])
    c.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], (b - a) / np.linalg.norm(b - a)))
    c.apply_translation((a + b) / 2)
    return c


def _fox():
    """A fox-like quadruped on all fours, Y-up, facing +Z: body, four legs, neck, head
    with a snout and two ears, a long tail (overlapping capsules, as game animals are)."""
    import trimesh

    parts = [_capsule([0, 0.5, -0.45], [0, 0.55, 0.45], 0.16)]
    parts += [_capsule([x, 0.45, z], [x, 0.05, z + 0.05], 0.05)
              for x in (-0.1, 0.1) for z in (-0.4, 0.38)]
    parts += [_capsule([0, 0.6, 0.45], [0, 0.8, 0.65], 0.08),
              _capsule([0, 0.82, 0.65], [0, 0.8, 0.85], 0.09),
              _capsule([0, 0.55, -0.5], [0, 0.35, -1.0], 0.07)]
    parts += [_capsule([x, 0.88, 0.62], [x, 0.98, 0.6], 0.03) for x in (-0.05, 0.05)]
    return trimesh.util.concatenate(parts)


def _table():
    import trimesh

    top = trimesh.creation.box([1, 0.05, 0.6])
    top.apply_translation([0, 0.7, 0])
    return trimesh.util.concatenate(
        [top] + [_capsule([x, 0, z], [x, 0.7, z], 0.03) for x in (-0.45, 0.45) for z in (-0.25, 0.25)])


@pytest.mark.parametrize("name", ["fox", "fox_zup", "table", "box"])
def test_animals_and_objects_are_refused(tmp_path, name):
    import trimesh

    from armature.errors import NotHumanError
    from armature.skeleton import build_skeleton

    mesh = {"fox": _fox, "fox_zup": _fox, "table": _table,
            "box": lambda: trimesh.creation.box([1.0, 0.5, 0.3])}[name]()
    if name == "fox_zup":  # the same animal in a Z-up file
        mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    path = tmp_path / f"{name}.ply"
    mesh.export(path)
    with pytest.raises(NotHumanError, match="not a recognizable human"):
        build_skeleton(path)


def test_standing_human_problem_on_a_mannequin(mannequin):
    """The plausibility tests pass a textbook body and catch a tail read as a leg."""
    from armature.skeleton.plausibility import standing_human_problem

    m = mannequin
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    S = np.vstack([V, sample_surface(V, F, 20000)])
    up, fw = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    J = {k: np.asarray(v, float) for k, v in m.joints.items()}
    assert standing_human_problem(J, S, up, fw, mirrored=True) is None
    bad = dict(J, RightAnkle=J["RightAnkle"] + np.array([0.0, 0.1, -0.6]),
               RightKnee=J["RightKnee"] + np.array([0.0, 0.0, -0.3]))
    assert "mirrored pair" in standing_human_problem(bad, S, up, fw, mirrored=True)
    short = dict(J, LeftKnee=J["LeftHip"] + 0.01, LeftAnkle=J["LeftHip"] + 0.02)
    assert "leg is" in standing_human_problem(short, S, up, fw, mirrored=False)


@pytest.mark.shared
@pytest.mark.parametrize("how", ["rotated", "scaled", "mirrored"])
def test_transformed_copies_of_a_dev_character(shared_data, tmp_path, how):
    """A real character by another artist, rotated (Y-up → Z-up facing -Y, as Blender
    exports), scaled ×100 (centimetres) or mirrored: the joints come out transformed
    the same way (mirrored: Left and Right exchanged)."""
    import trimesh

    from armature.skeleton import build_skeleton

    case = shared_data / "dev" / "cases" / "mixamo_quaternius_cleric"
    if not case.exists():
        pytest.skip("development case absent")
    base = build_skeleton(case / "mesh.ply")
    m = trimesh.load(case / "mesh.ply", process=False)
    T = {"rotated": trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]),
         "scaled": np.diag([100.0, 100.0, 100.0, 1.0]),
         "mirrored": np.diag([-1.0, 1.0, 1.0, 1.0])}[how]
    m.apply_transform(T)
    if how == "mirrored":
        m.invert()  # keep the faces outward
    path = tmp_path / f"{how}.ply"
    m.export(path)
    res = build_skeleton(path)
    h = base.report["height"] * (100.0 if how == "scaled" else 1.0)
    for j in JOINTS:
        want = trimesh.transform_points([base.joints[swap(j) if how == "mirrored" else j]], T)[0]
        assert np.linalg.norm(res.joints[j] - want) / h < 0.02, (how, j)
    assert not res.report["warnings"], res.report["warnings"]


def test_agreeing_readings_are_averaged(mannequin):
    """The curve skeleton's and the surface's readings of the mannequin agree: its limb
    joints are their weighted average (README), the surface's joints are in the report,
    and the result stays close to the mannequin's joints."""
    from armature.skeleton.stages import BLEND

    m = mannequin
    res = skeleton_from_curve(m, bone_curve(m.joints, m.vertices, m.height))
    sr = res.report["surface_reading"]
    assert res.report["method"] == "curve skeleton and surface slices"
    assert sr["blend"] == BLEND and sr["disagreement_pct"] < 10
    err = [np.linalg.norm(res.joints[j] - m.joints[j]) / m.height for j in sr["limb_joints"]]
    assert np.mean(err) < 0.02
    # every limb joint lies BLEND of the way from the curve reading to the surface's:
    # the remaining part is the curve reading, which lies inside the body
    for j, q in sr["limb_joints"].items():
        w = BLEND[j.removeprefix("Left").removeprefix("Right")]
        curve = (res.joints[j] - w * np.asarray(q)) / (1 - w)
        assert np.linalg.norm(curve - m.joints[j]) / m.height < 0.05, j


def test_mirror_mismatch_measures_a_misread_side():
    """Mirror-image limb joints read 0; one wrist moved by half the height reads 1/12 (half
    the height over the six pairs)."""
    from armature.skeleton.plausibility import LIMB_JOINTS, mirror_mismatch

    rng = np.random.default_rng(0)
    surface = rng.uniform(-0.5, 0.5, (2000, 3)) * [1.0, 2.0, 0.3]  # 2 high, centred
    J = {}
    for j in LIMB_JOINTS:
        if j.startswith("Left"):
            p = rng.uniform(-0.5, 0.5, 3) * [0.4, 2.0, 0.2] + [0.3, 0.0, 0.0]
            J[j], J["Right" + j[4:]] = p, p * [-1.0, 1.0, 1.0]
    up, fw = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    h = float(np.ptp(surface[:, 1]))
    assert mirror_mismatch(J, surface, up, fw) == pytest.approx(0.0, abs=1e-3)
    J["RightWrist"] = J["RightWrist"] + [0.0, 0.5 * h, 0.0]
    assert mirror_mismatch(J, surface, up, fw) == pytest.approx(0.5 / 6, rel=0.05)


def test_a_curve_reading_that_misread_a_side_gives_way_to_the_surface(shared_data, tmp_path):
    """Turned 10 degrees about its up axis, a Mixamo chibi's curve skeleton merges its right
    arm (wrist 55 % of the height off, limb joints 19.6 % from mirror images, 14 % from the
    surface reading, whose sides mirror within 1.2 %): the surface reading is used, with a
    warning (limb error 13.6 -> 3.0 %)."""
    import trimesh

    from armature.skeleton import build_skeleton

    case = shared_data / "dev" / "cases" / "mixamo_custom_chibi_warrior"
    if not case.exists():
        pytest.skip("development case absent")
    gt = json.loads((case / "gt.json").read_text())
    rot = Rotation.from_euler("y", 10, degrees=True)
    m = trimesh.load(case / "mesh.ply", process=False)
    path = tmp_path / "turned.ply"
    trimesh.Trimesh(rot.apply(np.asarray(m.vertices)), m.faces, process=False).export(path)
    res = build_skeleton(path)
    assert res.report["method"] == "surface slices"
    assert any("no mirror images" in w for w in res.report["warnings"])
    names = {"L": "Left", "R": "Right"}
    err = [np.linalg.norm(res.joints[names[k[0]] + k[1:]] - rot.apply(np.array(v)))
           / gt["height"] for k, v in gt["joints"].items() if k[0] in "LR" and k[1:] in
           ("Shoulder", "Elbow", "Wrist", "Hip", "Knee", "Ankle")]
    assert np.mean(err) < 0.04
