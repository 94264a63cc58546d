"""A real client in the suite (issue 13 item 8): Blender 5 (``bpy`` from the package index,
GPL — a test dependency only) imports every kind of Armature output made from
../shared/data, in a subprocess (tests/blender_probe.py), and what it sees is checked:

- BVH (skeleton of a mesh, Kinect take, retargeted clip): every bone head, frame by frame,
  within 1e-5 of the character's height of our forward kinematics;
- GLB (rigged, static and animated): no importer warning, Y-up (Blender's Z-up) and
  upright, in metres, on the ground, hips above the origin, left at +X, skin deforming with
  the animation as our linear blend skinning says, objects named after input and clip;
- curve-skeleton OBJ and contracted PLY: the counts we wrote;
- every file mode 0644 (umask 022).
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armature.bvh import forward_kinematics, read_bvh
from armature.cli import main

pytestmark = [pytest.mark.slow, pytest.mark.shared]
PROBE = Path(__file__).with_name("blender_probe.py")
TIMES = [0.0, 0.25, 0.5, 0.75]  # seconds into the animation


def _bpy_available() -> bool:
    try:
        r = subprocess.run([sys.executable, "-c", "import bpy"], capture_output=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


@pytest.fixture(scope="module")
def outputs(shared_data, tmp_path_factory):
    if not _bpy_available():
        if os.environ.get("CI"):
            pytest.fail("bpy is not installed (it is in the test extra: pip install -e '.[test]')")
        pytest.skip("bpy (Blender as a Python module) is not installed")
    d = tmp_path_factory.mktemp("blender")
    S = shared_data
    cesium, mh = S / "meshes" / "CesiumMan.glb", S / "meshes" / "makehuman_base.obj"
    walk = S / "bvh" / "cmu" / "cmu_02_01_walk_mb.bvh"
    kinect = S / "kinect" / "v2_csv" / "Ges01_wavehand.csv"
    old = os.umask(0o022)
    try:
        runs = [
            ["skeleton", str(cesium), "-o", str(d / "cesium.bvh"), "--report", str(d / "cesium.json"),
             "--preview", str(d / "cesium.png")],
            ["skeleton", str(mh), "--part", "body", "-o", str(d / "mh.bvh")],
            ["curve-skeleton", str(cesium), "-o", str(d / "cesium_curve.json"), "--obj",
             str(d / "cesium_curve.obj"), "--contracted", str(d / "cesium_contracted.ply")],
            ["motion", str(kinect), "-o", str(d / "kinect.bvh")],
            ["retarget", "--skeleton", str(d / "cesium.bvh"), "--motion", str(walk), "-o",
             str(d / "cesium_walk.bvh")],
            ["rig", str(cesium), "--skeleton", str(d / "cesium.bvh"), "--motion", str(walk),
             "-o", str(d / "CesiumMan.glb"), "--report", str(d / "rig_cesium.json")],
            ["rig", str(cesium), "--skeleton", str(d / "cesium.bvh"), "--height", "1.75",
             "-o", str(d / "cesium175.glb")],
            ["rig", str(mh), "--part", "body", "--skeleton", str(d / "mh.bvh"), "-o",
             str(d / "makehuman.glb"), "--report", str(d / "rig_mh.json")],
            ["rig", str(S / "meshes" / "Quaternius_Adventurer.gltf"), "-o",
             str(d / "adventurer.glb"), "--report", str(d / "rig_adventurer.json")],
        ]
        king = S / "dev" / "raw" / "Quaternius_ModularMen_King.glb"  # Z-up, scale-100 node
        if king.is_file():
            runs.append(["rig", str(king), "-o", str(d / "king.glb")])
        for args in runs:
            assert main(args) == 0, args
    finally:
        os.umask(old)
    jobs = [{"kind": "bvh", "path": str(d / n), "frames": [0, 7, 31, 120]}
            for n in ("cesium.bvh", "mh.bvh", "kinect.bvh", "cesium_walk.bvh")]
    jobs += [{"kind": "glb", "path": str(d / n), "times": TIMES}
             for n in ("CesiumMan.glb", "cesium175.glb", "makehuman.glb", "adventurer.glb",
                       "king.glb") if (d / n).exists()]
    jobs += [{"kind": "obj", "path": str(d / "cesium_curve.obj")},
             {"kind": "ply", "path": str(d / "cesium_contracted.ply")}]
    (d / "jobs.json").write_text(json.dumps(jobs))
    proc = subprocess.run([sys.executable, str(PROBE), str(d / "jobs.json"), str(d / "res.json")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads((d / "res.json").read_text())
    return d, {Path(j["path"]).name: r for j, r in zip(jobs, results, strict=True)}, proc


def test_every_output_is_mode_0644(outputs):
    d, _, _ = outputs
    made = [p for p in d.iterdir() if p.name not in ("jobs.json", "res.json")]
    assert len(made) >= 16
    assert {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in made} == \
        {p.name: "0o644" for p in made}


def test_blender_logged_no_importer_warning(outputs):
    _, res, proc = outputs
    for name, r in res.items():
        assert r["result"] == ["FINISHED"] and r["warnings"] == [], (name, r["warnings"])
    noisy = [ln for ln in (proc.stdout + proc.stderr).splitlines()
             if "WARNING" in ln.upper() or "ERROR" in ln.upper()]
    assert noisy == []


@pytest.mark.parametrize("name", ["cesium.bvh", "mh.bvh", "kinect.bvh", "cesium_walk.bvh"])
def test_bvh_poses_in_blender_are_our_forward_kinematics(outputs, name):
    d, res, _ = outputs
    r = res[name]
    motion = read_bvh(d / name)
    pos, _ = forward_kinematics(motion)
    height = float(np.max(np.ptp(pos[0], axis=0)))
    assert r["bones"] == list(motion.skeleton.names)
    worst = 0.0
    for f, bones in r["frames"].items():
        f = min(int(f), motion.num_frames - 1)
        ours = pos[f]
        theirs = np.array([bones[n] for n in motion.skeleton.names])
        worst = max(worst, float(np.abs(theirs - ours).max()) / height)
    print(f"{name}: Blender bone heads vs our FK, worst {worst:.2e} of height")
    assert worst <= 1e-5, worst


def _expected_glb_vertices(mesh, skeleton, motion_path, part=None, height=None):
    """What the GLB's skin should do, from our own pipeline: (rest, {time: posed}) in
    Blender's world (glTF Y-up → Blender Z-up: (x, y, z) → (x, -z, y))."""
    from armature.rig import pose_vertices, rig_file
    from armature.rig.placement import place_motion, place_skeleton
    from armature.rig.weights import rest_joint_positions

    rig = rig_file(mesh, skeleton=skeleton, motion=motion_path, part=part, height=height)
    p = rig.placement()
    sk = place_skeleton(rig.skeleton, p)
    verts = p.points(rig.vertices)

    def blender(x):
        return np.stack([x[..., 0], -x[..., 2], x[..., 1]], axis=-1)

    posed = {}
    if rig.motion is not None:
        m = place_motion(rig.motion, sk, p)
        gpos, grot = forward_kinematics(m)
        for t in TIMES:
            k = min(int(round(t / m.frame_time)), m.num_frames - 1)
            posed[t] = blender(pose_vertices(verts, rig.indices, rig.weights,
                                             rest_joint_positions(sk), grot[k], gpos[k]))
    return blender(verts), posed


@pytest.mark.parametrize("name, height", [("CesiumMan.glb", "cesiumman"), ("cesium175.glb", 1.75),
                                          ("makehuman.glb", "makehuman"),
                                          ("adventurer.glb", "quaternius_adventurer"),
                                          ("king.glb", (1.6, 2.0))])
def test_glb_stands_upright_in_metres_on_the_ground(outputs, shared_data, name, height):
    _, res, _ = outputs
    if name not in res:
        pytest.skip(f"{name}: its source is not in the shared data")
    r = res[name]
    if isinstance(height, str):  # the artist's height, in the file's unit (MakeHuman: dm)
        gt = json.loads((shared_data / "cases" / height / "gt.json").read_text())
        height = gt["height"] * (0.1 if height == "makehuman" else 1.0)
    v = np.array(r["rest"])
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = hi - lo
    if isinstance(height, tuple):  # a human of unknown height: plausible, in metres
        print(f"{name}: {ext[2]:.4f} m tall (expected {height}), lowest z {lo[2]:.1e}")
        assert height[0] <= ext[2] <= height[1]
    else:
        print(f"{name}: {ext[2]:.4f} m tall (expected {height:.4f}), lowest z {lo[2]:.1e}")
        assert abs(ext[2] - height) <= 0.01 * height, (ext, height)  # metres, Blender's up
    assert ext[2] > ext[0] and ext[2] > 2 * ext[1]  # standing, not lying
    assert abs(lo[2]) <= 1e-4  # feet on the ground
    bones = r["bones_rest"]
    hips = np.array(bones["Hips"])
    np.testing.assert_allclose(hips[:2], 0.0, atol=1e-4)  # hips above the origin
    assert bones["Head"][2] > hips[2] > bones["LeftKnee"][2]
    assert bones["LeftShoulder"][0] > 0 > bones["RightShoulder"][0]  # faces -Y: front view


def test_glb_objects_are_named_after_input_and_clip(outputs):
    _, res, _ = outputs
    r = res["CesiumMan.glb"]
    assert r["mesh_object"] == "CesiumMan" and r["mesh"] == "CesiumMan"
    assert r["armatures"] == ["CesiumMan_skeleton"]
    assert r["actions"] == ["cmu_02_01_walk_mb"]
    assert res["makehuman.glb"]["mesh_object"] == "makehuman_base"


def test_glb_skin_deforms_with_the_animation_as_ours_does(outputs, shared_data):
    d, res, _ = outputs
    r = res["CesiumMan.glb"]
    rest, posed = _expected_glb_vertices(shared_data / "meshes" / "CesiumMan.glb",
                                         d / "cesium.bvh",
                                         shared_data / "bvh" / "cmu" / "cmu_02_01_walk_mb.bvh")
    height = float(np.ptp(rest[:, 2]))
    theirs_rest = np.array(r["rest"])
    assert theirs_rest.shape == rest.shape
    assert np.abs(theirs_rest - rest).max() <= 1e-5 * height + 1e-6
    for t in TIMES:
        theirs = np.array(r["poses"][str(t)])
        err = np.abs(theirs - posed[t]).max() / height
        print(f"t={t}s: Blender's skinned vertices vs our LBS, worst {err:.2e} of height")
        assert err <= 1e-4, (t, err)
    moved = np.linalg.norm(np.array(r["poses"]["0.5"]) - np.array(r["poses"]["0.0"]), axis=1)
    assert moved.max() > 0.05 * height  # the skin moves with the walk


def test_glb_materials_arrive_in_blender(outputs):
    d, res, _ = outputs
    ours = json.loads((d / "rig_adventurer.json").read_text())["materials"]
    assert ours >= 5
    assert len(res["adventurer.glb"]["materials"]) == ours
    # CesiumMan's one textured material keeps its name and its image
    assert res["CesiumMan.glb"]["images"] == ["CesiumMan_texture_0"]
    assert res["CesiumMan.glb"]["materials"] == ["Cesium_Man-effect"]


def test_the_product_never_imports_bpy():
    root = Path(__file__).resolve().parents[1]
    offenders = [str(p) for top in ("armature", "app", "workers", "api_schemas")
                 for p in (root / top).rglob("*.py")
                 if "import bpy" in p.read_text(encoding="utf-8")]
    assert offenders == []


def test_curve_skeleton_files_import_with_their_counts(outputs):
    d, res, _ = outputs
    curve = json.loads((d / "cesium_curve.json").read_text())
    obj = res["cesium_curve.obj"]
    assert obj["vertices"] == len(curve["nodes"]) and obj["edges"] == len(curve["edges"])
    import trimesh

    ply = trimesh.load(d / "cesium_contracted.ply", process=False)
    assert (res["cesium_contracted.ply"]["vertices"], res["cesium_contracted.ply"]["faces"]) == \
        (len(ply.vertices), len(ply.faces))


def test_a_rigged_glb_playing_clip_walk_stays_on_the_floor_in_blender(tmp_path):
    """Issue 23: `armature rig CHARACTER --motion clip:walk --feet lock` (the generated
    mannequin, the whole pipeline) imported by Blender: the walk arrives as the armature's action, spans
    the clip, moves the skin along +Y (glTF +Z, the walk's direction) and keeps the character
    on the floor: the lowest skinned vertex, sampled through the walk, is near 0 at every
    sample (one foot is always down in a walk) and never far below it."""
    import trimesh

    from armature.clips import library
    from armature.synthetic.mannequin import make_mannequin

    if not _bpy_available():
        pytest.skip("bpy (Blender as a Python module) is not installed")
    m = make_mannequin("a", target_vertices=2500, resolution=90)
    ply = tmp_path / "body.ply"
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(ply)
    glb = tmp_path / "walk.glb"
    assert main(["rig", str(ply), "--motion", "clip:walk", "--feet", "lock", "--height", "1.75",
                 "-o", str(glb)]) == 0
    walk = library()["walk"].info()
    duration = (walk["frames"] - 1) / walk["fps"]
    times = [round(float(t), 4) for t in np.linspace(0.0, duration, 24)]
    jobs = [{"kind": "glb", "path": str(glb), "times": times}]
    (tmp_path / "jobs.json").write_text(json.dumps(jobs))
    proc = subprocess.run([sys.executable, str(PROBE), str(tmp_path / "jobs.json"),
                           str(tmp_path / "res.json")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (r,) = json.loads((tmp_path / "res.json").read_text())
    assert r["result"] == ["FINISHED"] and r["warnings"] == [], r["warnings"]
    assert r["actions"] == ["walk"], r["actions"]
    assert (r["frame_end"] - r["frame_start"]) / r["fps"] == pytest.approx(duration, abs=2 / r["fps"])
    rest = np.array(r["rest"])
    height = float(np.ptp(rest[:, 2]))
    assert height == pytest.approx(1.75, rel=0.01)
    lows, travel = [], []
    for t in times:
        v = np.array(r["poses"][str(t)])
        lows.append(v[:, 2].min())
        travel.append(v[:, 1].mean())
    lows = np.array(lows) / height
    print("lowest vertex over the walk, % of height:", np.round(100 * lows, 2))
    # with the feet locked (issue 23 part 4: the floor under the flat planted foot), the
    # lowest vertex is on the floor at every sample: never more than 0.5 % of the height
    # (9 mm) above it (without the lock the stance float was up to 2 %), and below it at
    # most the skin's bulge under a rolling foot (measured -0.51 % at toe-off; the foot's
    # joints themselves stay on the floor, bench/foot_contact.py)
    assert lows.max() <= 0.005 and lows.min() >= -0.0075, lows
    assert abs(travel[-1] - travel[0]) > 2.5, travel  # metres: it walks (~4 m in the take)
