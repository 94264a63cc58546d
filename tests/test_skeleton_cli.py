"""`armature skeleton` end to end: mesh file → curve skeleton → joints → BVH (issue 5)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from armature.bvh import read_bvh, rest_positions
from armature.cli import main
from armature.skeleton import JOINTS, build_skeleton
from armature.synthetic.mannequin import make_mannequin

LIMBS = [j for j in JOINTS if j.startswith(("Left", "Right"))]


@pytest.fixture(scope="module")
def mannequin_file(tmp_path_factory):
    m = make_mannequin("a")
    path = tmp_path_factory.mktemp("mq") / "mannequin.ply"
    m.to_trimesh().export(path)
    return m, path


def joints_of(bvh_path):
    motion = read_bvh(bvh_path)
    pos = rest_positions(motion.skeleton)
    return motion, {n: pos[i] for i, n in enumerate(motion.skeleton.names)}


def test_cli_mannequin_bvh_report_preview(mannequin_file, tmp_path):
    m, path = mannequin_file
    out, rep, png = tmp_path / "s.bvh", tmp_path / "r.json", tmp_path / "p.png"
    assert main(["skeleton", str(path), "-o", str(out), "--report", str(rep),
                 "--preview", str(png)]) == 0
    motion, J = joints_of(out)
    assert motion.num_frames == 1 and motion.skeleton.names[0] == "Hips"
    err = [100 * np.linalg.norm(J[j] - m.joints[j]) / m.height for j in LIMBS]
    assert np.mean(err) <= 2.5, err
    r = json.loads(rep.read_text())
    assert r["up"]["axis"] == "+y" and r["forward"]["axis"] == "+z"
    assert set(r["joints"]) == set(JOINTS) and len(r["bone_lengths"]) == 16
    assert {"load_s", "curve_skeleton_s", "recognize_s", "place_joints_s", "total_s"} <= \
        set(r["timings"])
    assert r["curve_skeleton"]["nodes"] > 10
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_forced_forward_and_mixamo(mannequin_file, tmp_path):
    m, path = mannequin_file
    out = tmp_path / "back.bvh"
    assert main(["skeleton", str(path), "-o", str(out), "--up", "+y", "--forward", "-z",
                 "--naming", "mixamo"]) == 0
    _, J = joints_of(out)
    # facing -Z makes the character's left the -X side
    assert J["mixamorig:LeftArm"][0] < 0 < J["mixamorig:RightArm"][0]


def test_cli_bad_input(tmp_path, capsys):
    out = tmp_path / "x.bvh"
    assert main(["skeleton", str(tmp_path / "missing.obj"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.obj" in err
    assert not out.exists()


@pytest.mark.shared
def test_horse_is_refused(shared_data, tmp_path, capsys):
    out = tmp_path / "horse.bvh"
    code = main(["skeleton", str(shared_data / "meshes" / "libigl_horse_quad.obj"),
                 "-o", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not a recognizable human" in err and "extremities" in err
    assert not out.exists()


@pytest.mark.shared
def test_rotated_real_mesh_gives_rotated_joints(shared_data, tmp_path):
    """CesiumMan is Z-up; turned to Y-up (an exact rotation) its joints turn with it."""
    import trimesh

    src = shared_data / "cases" / "cesiumman" / "mesh.ply"
    mesh = trimesh.load(src, process=False)
    R = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # +Z up -> +Y up
    rotated = trimesh.Trimesh(mesh.vertices @ R.T, mesh.faces, process=False)
    rpath = tmp_path / "cesium_yup.ply"
    rotated.export(rpath)
    a = build_skeleton(src)
    b = build_skeleton(rpath)
    assert a.report["up"]["axis"] == "+z" and b.report["up"]["axis"] == "+y"
    np.testing.assert_allclose(R @ a.report["forward"]["vector"], b.report["forward"]["vector"],
                               atol=1e-9)
    height = a.report["height"]
    for j in JOINTS:
        d = np.linalg.norm(R @ a.joints[j] - b.joints[j]) / height
        assert d < 0.01, (j, d)
    gt = json.loads((shared_data / "cases" / "cesiumman" / "gt.json").read_text())
    # left/right follow the character, not the axes
    assert a.joints["LeftWrist"] @ np.array([0, 1, 0]) > 0
    assert np.linalg.norm(a.joints["LeftWrist"] - gt["joints"]["LWrist"]) < 0.06 * height


def test_build_skeleton_progress_and_errors(mannequin_file):
    m, path = mannequin_file
    seen = []
    res = build_skeleton(path, progress=lambda stage, f: seen.append((stage, f)))
    fractions = [f for _, f in seen]
    assert seen and all(0.0 <= f <= 1.0 for f in fractions)
    assert fractions == sorted(fractions)
    assert res.motion.num_frames == 1 and res.skeleton.num_joints == 17
    assert res.curve is not None and len(res.curve.vertex_node) == len(m.vertices)
    from armature.errors import ArmatureError

    with pytest.raises(ArmatureError):
        build_skeleton(path, up="+w")
