"""The GLB in glTF's frame (issue 13 item 1): Y-up, metres (``height`` or an inferred unit),
feet on the ground, hips above the origin, facing +Z, rest pose = bind pose, objects named
after the input and the clip — on generated characters in other axes and units."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from armature.bvh import forward_kinematics, write_bvh
from armature.bvh.model import Motion
from armature.cli import main
from armature.errors import ArmatureError
from armature.rig import rig_arrays
from armature.rig.placement import (
    UNITS,
    gltf_placement,
    infer_unit,
    place_motion,
    place_skeleton,
    skeleton_axes,
)
from armature.rig.validate import validate_glb, validator_available
from armature.rig.weights import rest_joint_positions
from tests.test_gltf_export import read_back, wave_motion
from tests.test_rig_weights import skeleton_of_mannequin

# Y-up facing +Z  →  Z-up facing -Y (Blender's convention: front view looks along +Y)
Z_UP = Rotation.from_euler("x", 90, degrees=True)


@pytest.fixture(scope="module")
def mannequin():
    from armature.synthetic.mannequin import make_mannequin

    return make_mannequin("a", target_vertices=2000, resolution=80)


def extent(m) -> float:
    """The mesh's height along its up axis (its own units; metres for the generated one)."""
    return float(np.ptp(m.vertices @ m.up))


def moved(m, rotation, scale):
    from armature.synthetic.mannequin import transform

    return transform(m, rotation=rotation, scale=scale, translation=(3.0 * scale, -2.0 * scale, 5.0 * scale))


@pytest.mark.parametrize("extent, unit", [(1.8, "m"), (0.9, "m"), (17.5, "dm"), (175.0, "cm"),
                                          (1600.0, "mm"), (70.0, "inch"), (120.0, "cm")])
def test_unit_is_the_one_giving_a_human_height(extent, unit):
    assert infer_unit(extent) == (unit, UNITS[unit])


def test_skeleton_axes_of_a_z_up_character(mannequin):
    m = moved(mannequin, Z_UP, 1.0)
    up, forward = skeleton_axes(skeleton_of_mannequin(m))
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(forward, [0, -1, 0], atol=1e-9)


@pytest.mark.parametrize("rotation, scale, unit", [(None, 1.0, "m"), (Z_UP, 100.0, "cm"),
                                                   (Z_UP, 10.0, "dm"),
                                                   (Rotation.from_euler("y", 90, degrees=True), 1000.0, "mm")])
def test_placement_stands_the_character_upright_in_metres(mannequin, rotation, scale, unit):
    m = moved(mannequin, rotation, scale)
    sk = skeleton_of_mannequin(m)
    p = gltf_placement(m.vertices, sk)
    assert p.report["unit"] == unit and p.report["scale_source"] == "inferred"
    v = p.points(m.vertices)
    np.testing.assert_allclose(v[:, 1].min(), 0.0, atol=1e-9)  # feet on the ground
    np.testing.assert_allclose(np.ptp(v[:, 1]), extent(mannequin), rtol=1e-9)  # metres
    placed = place_skeleton(sk, p)
    rest = rest_joint_positions(placed)
    np.testing.assert_allclose(rest[0, [0, 2]], 0.0, atol=1e-9)  # hips above the origin
    # upright and facing +Z: head above hips, the character's left at +X
    names = list(placed.names)
    assert rest[names.index("Head"), 1] > rest[0, 1]
    assert rest[names.index("LeftShoulder"), 0] > 0 > rest[names.index("RightShoulder"), 0]
    # the joints are the mannequin's own, moved by the same map (rest pose = bind pose)
    true = p.points(np.array([m.joints[n] for n in names]))
    np.testing.assert_allclose(rest, true, atol=1e-9)


def test_height_option_scales_to_it(mannequin):
    m = moved(mannequin, Z_UP, 10.0)
    p = gltf_placement(m.vertices, skeleton_of_mannequin(m), height=1.75)
    assert p.report["scale_source"] == "height" and p.report["unit"] is None
    np.testing.assert_allclose(np.ptp(p.points(m.vertices)[:, 1]), 1.75, rtol=1e-12)
    with pytest.raises(ArmatureError, match="height"):
        gltf_placement(m.vertices, skeleton_of_mannequin(m), height=0.0)


def test_placed_motion_is_the_same_motion_moved(mannequin):
    m = moved(mannequin, Z_UP, 100.0)
    sk = skeleton_of_mannequin(m)
    motion = wave_motion(sk, frames=30)
    motion.translations[:, 0] += np.linspace(0, 150, 30)[:, None] * [0.0, -1.0, 0.0]  # walks forward
    p = gltf_placement(m.vertices, sk)
    placed = place_motion(motion, place_skeleton(sk, p), p)
    before, _ = forward_kinematics(motion)
    after, _ = forward_kinematics(placed)
    expected = p.points(before)
    shift = after[0, 0] - expected[0, 0]
    np.testing.assert_allclose(shift[1], 0.0, atol=1e-9)  # only a horizontal shift to start
    np.testing.assert_allclose(after, expected + shift, atol=1e-9)
    np.testing.assert_allclose(after[0, 0, [0, 2]], 0.0, atol=1e-9)  # starts above the origin
    assert after[-1, 0, 2] > 1.4  # and walks towards +Z (1.5 m)


@pytest.fixture(scope="module")
def z_up_files(mannequin, tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("zup")
    m = moved(mannequin, Z_UP, 100.0)  # Z-up, centimetres, off the origin
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(d / "Zed Body.ply")
    sk = skeleton_of_mannequin(m)
    write_bvh(Motion(sk, 1 / 30, np.tile([0.0, 0, 0, 1], (1, 17, 1)), sk.offsets[None]),
              d / "skel.bvh")
    write_bvh(wave_motion(sk, frames=20), d / "wave.bvh")
    return d, m


@pytest.mark.parametrize("height", [None, 1.75])
def test_rig_cli_writes_a_z_up_cm_character_upright_in_metres(z_up_files, mannequin, height, capsys):
    d, m = z_up_files
    out, rep = d / f"out{height}.glb", d / f"r{height}.json"
    args = ["rig", str(d / "Zed Body.ply"), "--skeleton", str(d / "skel.bvh"), "--motion",
            str(d / "wave.bvh"), "-o", str(out), "--report", str(rep)]
    if height:
        args += ["--height", str(height)]
    assert main(args) == 0, capsys.readouterr().err
    gl = json.loads(rep.read_text())["gltf"]
    assert gl["up"] == "+z" and gl["forward"] == "-y"
    assert gl["unit"] == (None if height else "cm")
    g, acc = read_back(out.read_bytes())
    pos = acc(g.meshes[0].primitives[0].attributes.POSITION)
    np.testing.assert_allclose(pos[:, 1].min(), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.ptp(pos[:, 1]), height or extent(mannequin), rtol=1e-5)
    hips = g.nodes[g.skins[0].joints[0]]
    np.testing.assert_allclose(np.asarray(hips.translation)[[0, 2]], 0.0, atol=1e-6)
    assert (g.scenes[0].name, g.nodes[0].name, g.meshes[0].name, g.skins[0].name,
            g.animations[0].name) == ("Zed Body", "Zed Body", "Zed Body", "Zed Body_skeleton",
                                      "wave")
    placed = g.scenes[0].extras["armature_placement"]
    assert placed.get("unit") == gl["unit"] and placed["scale"] == pytest.approx(gl["scale"])
    if validator_available():
        issues = validate_glb(out)["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def test_rig_cli_map_and_fps(z_up_files, capsys):
    d, _ = z_up_files
    (d / "map.json").write_text('{"LeftElbow": null}')
    out = d / "mapped.glb"
    assert main(["rig", str(d / "Zed Body.ply"), "--skeleton", str(d / "skel.bvh"), "--motion",
                 str(d / "wave.bvh"), "--map", str(d / "map.json"), "--fps", "15", "-o",
                 str(out)]) == 0, capsys.readouterr().err
    g, acc = read_back(out.read_bytes())
    times = acc(g.animations[0].samplers[0].input)
    np.testing.assert_allclose(np.diff(times), 1 / 15, atol=1e-6)
    assert main(["rig", str(d / "Zed Body.ply"), "--skeleton", str(d / "skel.bvh"), "--motion",
                 str(d / "wave.bvh"), "--fps", "0", "-o", str(d / "x.glb")]) == 2
    assert "--fps" in capsys.readouterr().err and not (d / "x.glb").exists()


def test_rig_cli_bad_height_is_one_line(z_up_files, capsys):
    d, _ = z_up_files
    out = d / "bad.glb"
    assert main(["rig", str(d / "Zed Body.ply"), "--skeleton", str(d / "skel.bvh"), "-o",
                 str(out), "--height", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--height" in err and "\n" not in err and not out.exists()


def test_rig_arrays_glb_is_placed(mannequin):
    m = moved(mannequin, Z_UP, 100.0)
    sk = skeleton_of_mannequin(m)
    rig = rig_arrays(m.vertices, m.faces, sk)
    g, acc = read_back(rig.glb_bytes())
    pos = acc(g.meshes[0].primitives[0].attributes.POSITION)
    np.testing.assert_allclose(np.ptp(pos, axis=0)[1], extent(mannequin), rtol=1e-5)
    assert rig.report["gltf"]["unit"] == "cm"


def test_a_file_scale_is_applied_unless_it_gives_an_implausible_height(mannequin):
    """The file's own scale (FBX units and bind matrices) comes first; a file that
    misstates it (a 1-unit figure in a 'centimetre' file) is sized by inference."""
    m = moved(mannequin, Z_UP, 100.0)  # 175 units, as a file in centimetres would store it
    skel = skeleton_of_mannequin(m)
    p = gltf_placement(m.vertices, skel, up="+z", forward="-y", file_scale=0.01)
    assert p.report["height_m"] == pytest.approx(extent(mannequin), rel=1e-6)
    assert p.report["scale_source"] == "file+inferred"
    one = moved(mannequin, Z_UP, 1.0 / extent(mannequin))  # 1 unit tall, file says cm
    p = gltf_placement(one.vertices, skeleton_of_mannequin(one), up="+z", forward="-y",
                       file_scale=0.01)
    assert p.report["height_m"] == pytest.approx(1.0, rel=1e-6)
    assert p.report["scale_source"].startswith("inferred")


@pytest.mark.shared
def test_fbx_characters_are_scaled_by_their_file(shared_data, tmp_path):
    from armature.rig import rig_file

    fbx = shared_data / "dev" / "fbx"
    for name, height in [("Unity_DefaultMale_Maya2017.fbx", 1.770),
                         ("Mixamo_minicris_character.fbx", 1.000)]:
        if not (fbx / name).exists():
            pytest.skip("development FBX absent")
        rig = rig_file(fbx / name)
        g = rig.report["gltf"]
        assert g["height_m"] == pytest.approx(height, abs=0.01), (name, g)
        assert rig.report["source_frame"]["unit_meters"] == pytest.approx(0.01)
