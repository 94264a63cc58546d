"""FBX input: meshes in the bind pose as stored, takes as BVH motions, errors as one line."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from armature.bvh import forward_kinematics, read_bvh, rest_positions
from armature.errors import InputFormatError, LimitExceededError, UnsupportedFormatError
from armature.fbx import read_fbx, read_fbx_motion
from armature.mesh import load_mesh
from tests.fbx_gen import fbx_text

TETRA_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]) * 10
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
CHAIN = (("Hips", None, (0, 90, 0)), ("Spine", "Hips", (0, 10, 0)), ("Head", "Spine", (0, 10, 0)))


def cli(argv):
    from armature.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
    return rc, err.getvalue()


@pytest.fixture
def zup_fbx(tmp_path):
    """Z-up geometry in metres under a Y-up centimetre scene (node: -90° about X, scale 100)."""
    p = tmp_path / "zup.fbx"
    p.write_text(fbx_text(TETRA_V, TETRA_F, mesh_rotation=(-90, 0, 0), mesh_scale=100,
                          bones=CHAIN, spin=("Spine", 90)))
    return p


# -- generated files ---------------------------------------------------------------------

def test_mesh_is_the_geometry_as_stored_and_the_frame_is_reported(zup_fbx):
    m = load_mesh(zup_fbx)
    np.testing.assert_array_equal(m.vertices, TETRA_V)
    assert sorted(map(tuple, np.sort(m.faces, axis=1))) == sorted(map(tuple, np.sort(TETRA_F, 1)))
    assert m.frame.up == "+z" and m.frame.unit_meters == pytest.approx(1.0)
    # geometry (x, y, z) -> metres Y-up: the scene has y_scene = 100 z, z_scene = -100 y (cm)
    to = m.frame.to_metres_y_up
    np.testing.assert_allclose(to[:3, :3] @ [0, 0, 1.0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(to[:3, :3] @ [0, 1.0, 0], [0, 0, -1], atol=1e-12)
    assert m.frame.report["fbx"]["unit_meters"] == pytest.approx(0.01)


def test_unskinned_meshes_are_placed_by_their_nodes(tmp_path):
    p = tmp_path / "static.fbx"
    p.write_text(fbx_text(TETRA_V, TETRA_F, mesh_scale=2.0, skin=False))
    m = load_mesh(p)
    np.testing.assert_array_equal(m.vertices, TETRA_V)  # the first mesh's own space
    assert m.frame.unit_meters == pytest.approx(0.02)   # 2 x 1 cm
    assert m.frame.report["space"].startswith("first mesh")


def test_take_becomes_a_motion_whose_fk_matches_the_curves(zup_fbx):
    motion, report = read_fbx_motion(zup_fbx)
    assert motion.skeleton.names == ["Hips", "Spine", "Head"]
    assert motion.num_frames == 31 and motion.fps == pytest.approx(30.0)
    pos, _ = forward_kinematics(motion)
    np.testing.assert_allclose(pos[0], [[0, 90, 0], [0, 100, 0], [0, 110, 0]], atol=1e-9)
    # the spine turns 90° about Z, linearly: the head goes round it
    for f in (0, 15, 30):
        a = np.radians(90 * f / 30)
        np.testing.assert_allclose(pos[f, 2], [-10 * np.sin(a), 100 + 10 * np.cos(a), 0],
                                   atol=1e-6)
    assert report["take"] == "Take 001" and report["units"] == "cm"
    m2, _ = read_fbx_motion(zup_fbx, units="m", fps=10)
    assert m2.num_frames == 11
    np.testing.assert_allclose(forward_kinematics(m2)[0][-1, 2], [-0.1, 1.0, 0], atol=1e-8)


def test_cli_motion_and_retarget_read_fbx(zup_fbx, tmp_path):
    out = tmp_path / "m.bvh"
    rc, err = cli(["motion", str(zup_fbx), "-o", str(out), "--report", str(tmp_path / "r.json")])
    assert rc == 0, err
    m = read_bvh(out)
    assert m.num_frames == 31
    assert json.loads((tmp_path / "r.json").read_text())["format"] == "fbx"


def test_errors_are_one_line_and_leave_nothing(tmp_path):
    junk = tmp_path / "junk.fbx"
    junk.write_bytes(b"Kaydara FBX Binary  \x00\x1a\x00" + bytes(range(256)) * 4)
    with pytest.raises(InputFormatError, match="junk.fbx"):
        load_mesh(junk)
    text = tmp_path / "text.fbx"
    text.write_text("hello\n")
    with pytest.raises(InputFormatError, match="not an FBX file"):
        load_mesh(text)
    z = tmp_path / "a.fbx"
    z.write_bytes(b"PK\x03\x04" + b"\0" * 64)
    with pytest.raises(UnsupportedFormatError, match="archives"):
        read_fbx(z)
    out = tmp_path / "o.bvh"
    rc, err = cli(["skeleton", str(junk), "-o", str(out)])
    assert rc == 2 and err.count("\n") == 1 and "junk.fbx" in err and not out.exists()
    rc, err = cli(["motion", str(text), "-o", str(out)])
    assert rc == 2 and err.count("\n") == 1 and not out.exists()


def test_truncated_files_fail_cleanly(zup_fbx, tmp_path):
    data = zup_fbx.read_bytes()
    for cut in (len(data) // 3, len(data) // 2, len(data) - 40):
        p = tmp_path / f"cut{cut}.fbx"
        p.write_bytes(data[:cut])
        try:
            m = load_mesh(p)
        except (InputFormatError, LimitExceededError) as e:
            assert "\n" not in str(e) and str(p) in str(e)
        else:  # ufbx may recover a prefix; then it must still be a valid mesh
            assert m.n_faces > 0


def test_limits(zup_fbx):
    with pytest.raises(LimitExceededError, match="vertices exceed the limit of 3"):
        load_mesh(zup_fbx, max_vertices=3)
    with pytest.raises(LimitExceededError, match="bytes exceed"):
        load_mesh(zup_fbx, max_bytes=100)
    with pytest.raises(LimitExceededError, match="frames exceed the limit of 10"):
        read_fbx_motion(zup_fbx, max_frames=10)


def test_no_take_no_skeleton(tmp_path):
    p = tmp_path / "still.fbx"
    p.write_text(fbx_text(TETRA_V, TETRA_F, bones=CHAIN))
    with pytest.raises(InputFormatError, match="no animation take"):
        read_fbx_motion(p)
    with pytest.raises(InputFormatError, match="no take named 'Walk'"):
        read_fbx_motion(_with_take(tmp_path), take="Walk")


def _with_take(tmp_path):
    p = tmp_path / "take.fbx"
    p.write_text(fbx_text(TETRA_V, TETRA_F, bones=CHAIN, spin=("Spine", 45)))
    return p


# -- the development files (../shared/data/dev/fbx) -----------------------------------------

CASES = {"fbx_mixamo_minicris_xfwd": "Mixamo_minicris_character.fbx",
         "fbx_unity_defaultmale_maya": "Unity_DefaultMale_Maya2017.fbx",
         "fbx_rpm_avatar_blender_zup": "RPM_avatar_Blender33.fbx",
         "fbx_kenney_character_maya_zup": "Kenney_characterMedium_Maya2023.fbx",
         "fbx_unity_simpleman_ascii": "Unity_SimpleMan_ascii_Maya2018.fbx",
         "fbx_mixamo_boxman_zup": "Mixamo_boxman_Idle_withskin.fbx"}


@pytest.mark.shared
@pytest.mark.parametrize("case", sorted(CASES))
def test_characters_load_in_the_cases_mesh_space(shared_data, case):
    from scipy.spatial import cKDTree

    d = shared_data / "dev" / "fbx"
    if not (d / CASES[case]).exists():
        pytest.skip("no FBX development files")
    gt = json.loads((d / "cases" / case / "gt.json").read_text())
    m = load_mesh(d / CASES[case])
    ref = load_mesh(d / "cases" / case / "mesh.ply")  # welded, same space
    dist, _ = cKDTree(m.vertices).query(ref.vertices)
    assert dist.max() < 1e-4 * gt["height"]
    assert m.n_faces == gt["faces"]
    assert m.frame.up == gt["up"] or case == "fbx_mixamo_minicris_xfwd"


@pytest.mark.shared
def test_mocap_clip_rest_is_the_bind_skeleton_and_fk_is_the_take(shared_data):
    d = shared_data / "dev" / "fbx"
    clip = d / "Unity_DefaultMale_DyingHitFromBack_mocap120.fbx"
    if not clip.exists():
        pytest.skip("no FBX development files")
    motion, report = read_fbx_motion(clip)
    # 285 frames at 120 fps: the curves run one frame past the take's LocalStop
    assert motion.num_frames == 285 and motion.fps == pytest.approx(120)
    gt = json.loads((d / "cases" / "fbx_unity_defaultmale_maya" / "gt.json").read_text())
    rest = rest_positions(motion.skeleton)
    for k, name in gt["joint_names"].items():
        np.testing.assert_allclose(rest[motion.skeleton.index(name)], gt["joints"][k], atol=1e-3)
    pos, _ = forward_kinematics(motion)
    hips = pos[:, motion.skeleton.index("Hips")]
    assert hips[-1, 2] - hips[0, 2] > 150 and hips[0, 1] > 90 and hips[-1, 1] < 20  # he falls
    scene = read_fbx(clip, sample=True, geometry=False)
    j = scene.node_names.index("Hips")
    np.testing.assert_allclose(hips, scene.take_world[:, j, :3, 3], atol=1e-4)


@pytest.mark.shared
def test_mixamo_clip_retargets_onto_a_generated_skeleton(shared_data, tmp_path):
    d = shared_data / "dev" / "fbx"
    clip = d / "Mixamo_minicris_Walking_noskin.fbx"
    if not clip.exists():
        pytest.skip("no FBX development files")
    from armature.retarget import retarget
    from tests.test_retarget import body

    motion, _ = read_fbx_motion(clip)
    assert motion.num_frames == 32 and len(motion.skeleton.names) == 33
    out, report = retarget(body(), motion)
    assert out.num_frames == 32 and not report.get("unmapped_target")
    # every target bone points where the clip's bone points (the retarget aims them)
    src, _ = forward_kinematics(motion)
    dst, _ = forward_kinematics(out)
    for a, b, sa, sb in (("LeftKnee", "LeftAnkle", "mixamorig:LeftLeg", "mixamorig:LeftFoot"),
                         ("RightShoulder", "RightElbow", "mixamorig:RightArm",
                          "mixamorig:RightForeArm")):
        u = dst[:, out.skeleton.index(b)] - dst[:, out.skeleton.index(a)]
        w = src[:, motion.skeleton.index(sb)] - src[:, motion.skeleton.index(sa)]
        cos = np.sum(u * w, 1) / np.linalg.norm(u, axis=1) / np.linalg.norm(w, axis=1)
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 3


def test_api_accepts_an_fbx_take_and_an_fbx_character(tmp_path, zup_fbx):
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings
    from workers.tasks import execute

    settings = Settings(data_dir=tmp_path / "var", heartbeat_interval=0.2,
                        heartbeat_timeout=1.0, queued_grace=0.0)
    with TestClient(create_app(settings)) as client:
        r = client.post("/v1/motions", files={"recording": ("clip.fbx", zup_fbx.read_bytes())})
        assert r.status_code == 202, r.text
        job = r.json()
        assert execute(job["id"], settings) == "succeeded"
        done = client.get(f"/v1/motions/{job['id']}").json()
        assert done["result"]["frames"] == 31 and done["result"]["joints"] == 3
        bvh = client.get(f"/v1/motions/{job['id']}/motion.bvh")
        assert bvh.status_code == 200 and bvh.content.startswith(b"HIERARCHY")
        r = client.post("/v1/skeletons", files={"mesh": ("tetra.fbx", zup_fbx.read_bytes())})
        assert r.status_code == 202, r.text  # accepted (a tetrahedron is then not a human)


def test_skeleton_report_names_the_fbx_frame(zup_fbx, tmp_path):
    from armature.mesh.fbx import source_frame_report

    load_mesh(zup_fbx)
    rep = source_frame_report(zup_fbx)  # remembered: no second read
    assert rep["up"] == "+z" and rep["fbx"]["unit_meters"] == pytest.approx(0.01)
    zup_fbx.write_text(zup_fbx.read_text().replace('"UnitScaleFactor", "double", "Number", "",1',
                                                   '"UnitScaleFactor", "double", "Number", "",100'))
    assert source_frame_report(zup_fbx)["fbx"]["unit_meters"] == pytest.approx(1.0)  # re-read


@pytest.mark.shared
def test_a_take_without_curves_is_refused(shared_data):
    clip = shared_data / "dev" / "fbx" / "Unity_SimpleMan_ascii_Maya2018.fbx"
    if not clip.exists():
        pytest.skip("no FBX development files")
    with pytest.raises(InputFormatError, match="'Take 001' animates nothing"):
        read_fbx_motion(clip)


def test_non_finite_transforms_are_refused(tmp_path):
    p = tmp_path / "nan.fbx"
    p.write_text(fbx_text(TETRA_V, TETRA_F, bones=(("Hips", None, (0, 90, 0)),
                                                   ("Spine", "Hips", (0, float("nan"), 0))),
                          spin=("Hips", 10)))
    with pytest.raises(InputFormatError, match="non-finite"):
        read_fbx_motion(p)
