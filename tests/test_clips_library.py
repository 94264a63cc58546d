"""The product's own clip library (issue 23): the CMU takes shipped in armature/clips/data,
cleaned, looped and described by armature/clips/build.py.

- every shipped clip parses, has its licence entry and file, and retargets onto the
  generated mannequin;
- the lead-in rule, the loop search and the seam criterion on generated motions (no shared
  data needed), and a loop cut without the blend fails the criterion (the test can fail);
- every loop's seam: position and velocity jump at the wrap within the clip's own 99th
  percentile frame-to-frame change, on its own skeleton and retargeted onto the mannequin;
- the shipped files are exactly what the build makes of ../shared/data/clips;
- `armature rig CHARACTER --motion clip:walk -o walk.glb`, `armature clips`, GET /v1/clips;
- the wheel built from the tree carries the clips, and the installed wheel (not the
  source tree) lists and reads them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("ARMATURE_DATA_DIR", tempfile.mkdtemp(prefix="armature-test-env-"))

from armature import clips as C  # noqa: E402
from armature.bvh import Motion, Skeleton, global_positions, read_bvh  # noqa: E402
from armature.cli import main  # noqa: E402
from armature.clips import build as B  # noqa: E402
from tests.test_rig_weights import skeleton_of_mannequin  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = json.loads((C.BUILTIN / "clips.json").read_text())["clips"]
ENTRIES = {e["name"]: e for e in MANIFEST}
LOOPS = [e["name"] for e in MANIFEST if e["loop"]]
WANTED = ["walk", "run", "jump_forward", "jump_in_place", "dance", "kick", "wave",
          "crouch_idle", "sit"]


@pytest.fixture(autouse=True)
def _product_library_only(monkeypatch):
    monkeypatch.delenv("ARMATURE_CLIPS", raising=False)


@pytest.fixture(scope="module")
def mannequin():
    from armature.synthetic.mannequin import make_mannequin

    return make_mannequin("a", target_vertices=2000, resolution=80)


@pytest.fixture(scope="module")
def target(mannequin) -> Skeleton:
    return skeleton_of_mannequin(mannequin)


# -- what ships -------------------------------------------------------------------------------

def test_the_library_lists_the_wanted_clips_and_their_loops():
    lib = C.library()
    assert set(WANTED) <= set(lib)
    for cyclic in ("walk", "run", "walk_02_01"):
        v = ENTRIES[cyclic]["variants"]
        assert v == {"loop": f"{cyclic}_loop", "in_place": f"{cyclic}_loop_inplace"}
        assert ENTRIES[v["loop"]]["loop"] and not ENTRIES[v["loop"]]["in_place"]
        assert ENTRIES[v["in_place"]]["loop"] and ENTRIES[v["in_place"]]["in_place"]
    assert set(LOOPS) == {"walk_loop", "walk_loop_inplace", "run_loop", "run_loop_inplace",
                          "walk_02_01_loop", "walk_02_01_loop_inplace"}


def test_the_folder_holds_only_the_clips_their_licence_and_the_manifest():
    files = {p.name for p in C.BUILTIN.iterdir()}
    assert files == {e["file"] for e in MANIFEST} | {"clips.json", "LICENSE-CMU.txt", "README.md"}
    text = (C.BUILTIN / "LICENSE-CMU.txt").read_text(encoding="utf-8", errors="replace")
    assert "CMU" in text and len(text) > 5000


@pytest.mark.parametrize("name", sorted(ENTRIES))
def test_every_shipped_clip_parses_and_has_its_licence_entry(name):
    clip = C.library()[name]
    info = clip.info()
    e = ENTRIES[name]
    m = C.load_clip(f"clip:{name}")
    assert m.num_frames == info["frames"] == e["frames"] > 60
    assert info["fps"] == pytest.approx(120.0) and m.fps == pytest.approx(120.0)
    assert info["duration_s"] == pytest.approx(m.num_frames / 120.0, abs=1e-6)
    assert e["licence"] == info["licence"] == "LICENSE-CMU.txt"
    assert clip.licence == (C.BUILTIN / "LICENSE-CMU.txt").resolve() and clip.licence.is_file()
    for key in ("title", "description", "cmu_trial", "cmu_description", "source"):
        assert isinstance(info[key], str) and info[key], key
    assert info["cmu_trial"] == e["cmu_trial"] and "_" in info["cmu_trial"]
    assert isinstance(info["loop"], bool) and isinstance(info["in_place"], bool)
    assert np.isfinite(m.rotations).all() and np.isfinite(m.translations).all()
    # the root keeps its own rotation order (ZYX), the others theirs
    S = m.skeleton
    assert S.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation",
                             "Xrotation")
    assert {S.rotation_order(j) for j in range(1, S.num_joints)} in ({"ZXY"}, {"ZYX"})


@pytest.mark.parametrize("name", sorted(ENTRIES))
def test_every_shipped_clip_retargets_onto_the_generated_mannequin(name, target):
    from armature.retarget import retarget

    src = C.load_clip(f"clip:{name}")
    out, rep = retarget(target, src)
    assert out.num_frames == src.num_frames and out.skeleton.names == target.names
    assert not rep["unmapped_target"] or rep["unmapped_target"] == ["Spine"]
    P = global_positions(out)
    height = float(np.ptp(global_positions(Motion(target, 1, np.tile([0, 0, 0, 1.0], (1, 17, 1)),
                                                   target.offsets[None]))[0][:, 1]))
    assert np.isfinite(P).all()
    # the feet reach the floor: the lowest ankle over the clip is within 20 % of the
    # height of the ground (the mannequin's ankle is ~5 % up), and no bone flies apart
    ankles = P[:, [target.index("LeftAnkle"), target.index("RightAnkle")], 1]
    assert ankles.min() < 0.2 * height
    span = np.ptp(P - P[:, :1], axis=1).max()
    assert span < 2.5 * height


def test_motionless_finger_and_eye_joints_are_dropped():
    walk = C.load_clip("clip:walk")
    names = walk.skeleton.names
    assert not any(n.startswith(("rThumb", "lIndex", "rMid", "lPinky", "leftEye")) for n in names)
    assert {"rCollar", "lButtock", "rHand", "head"} <= set(names)  # in-chain joints stay
    hand = walk.skeleton.index("rHand")
    assert hand in walk.skeleton.end_sites and np.linalg.norm(walk.skeleton.end_sites[hand]) > 1
    still = B.motionless_joints(walk)
    assert not still[[walk.skeleton.index(n) for n in ("rShin", "lThigh", "rShldr")]].any()


# -- the rules on generated motions ------------------------------------------------------------

def _gait(frames=600, fps=120.0, period=1.0, lead_in=True, speed=100.0, noise=0.0, seed=0):
    """A generated walker on a 6-joint leg rig: legs swing with ``period`` (left and right
    in antiphase), the root travels along +Z; with ``lead_in``, frame 0 is a rest pose and
    frames 1-7 jump into the motion 4-7 degrees a frame (the swing moves 1.3), overshooting,
    as cgspeed's converter does."""
    from scipy.spatial.transform import Rotation as R

    names = ["hip", "lThigh", "lShin", "rThigh", "rShin", "chest"]
    parents = [-1, 0, 1, 0, 3, 0]
    offsets = [[0, 90, 0], [10, -5, 0], [0, -42, 0], [-10, -5, 0], [0, -42, 0], [0, 30, 0]]
    ch6 = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    ch3 = ("Zrotation", "Xrotation", "Yrotation")
    S = Skeleton(names, parents, offsets, [ch6] + [ch3] * 5,
                 {2: np.array([0, -42.0, 8]), 4: np.array([0, -42.0, 8]), 5: np.array([0, 20.0, 0])})
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    ph = 2 * np.pi * t / period
    ang = np.zeros((frames, 6, 3))  # x rotations (degrees)
    ang[:, 1, 0] = 25 * np.sin(ph)
    ang[:, 2, 0] = 30 * np.maximum(0, np.sin(ph + 1.2))
    ang[:, 3, 0] = 25 * np.sin(ph + np.pi)
    ang[:, 4, 0] = 30 * np.maximum(0, np.sin(ph + np.pi + 1.2))
    ang[:, 0, 1] = 6 * np.cos(ph)  # pelvis yaw sway, a quarter cycle off the legs
    ang += noise * rng.standard_normal(ang.shape)
    tr = np.broadcast_to(np.asarray(offsets, float), (frames, 6, 3)).copy()
    tr[:, 0, 1] = 90 + 2 * np.cos(2 * ph)
    tr[:, 0, 2] = speed * t
    tr[:, 0, 0] = 2 * np.sin(ph)
    if lead_in:  # off the motion by these fractions: rest, then jumps that overshoot
        d = np.array([1.0, 0.6, 0.25, -0.2, 0.15, -0.15, 0.12, 0.25])
        ang[:8] *= (1 - d)[:, None, None]
    rot = R.from_euler("xyz", ang.reshape(-1, 3), degrees=True).as_quat().reshape(frames, 6, 4)
    return Motion(S, 1 / fps, rot, tr)


def test_the_lead_in_rule_finds_the_first_continuous_frame():
    assert B.continuous_start(_gait(lead_in=True)) == 8
    assert B.continuous_start(_gait(lead_in=False)) == 0
    assert B.continuous_start(_gait(lead_in=False, noise=0.05)) == 0


def test_the_lead_in_rule_on_the_shipped_clips_cut_the_converters_frames():
    for e in MANIFEST:
        c = e["cleaning"]
        skeleton = "mb2" if e["cmu_trial"].startswith(("02_", "140_", "141_", "143_")) else "daz"
        # Daz release: rest frame + 7-frame ease-in; mb2: the T-pose frame only
        assert c["first_frame_kept"] == (8 if skeleton == "daz" else 1), (e["name"], c)
        if not e["loop"]:
            assert e["frames"] == c["source_frames"] - c["first_frame_kept"]


def test_the_gait_period_and_the_loop_of_a_generated_walker():
    m = _gait(lead_in=False, period=1.0, noise=0.2)
    assert abs(B.gait_period(m) - 120) <= 2
    loop, info = B.make_loop(m)
    assert info["cycles"] >= 1 and abs(info["frames"] - 120 * info["cycles"]) <= 4
    assert np.allclose(info["travel_per_cycle"], [0, 0, 100.0 * info["frames"] / 120], atol=3)
    seam = B.seam_report(loop, m, info["travel_per_cycle"])
    assert seam["position_jump"] <= seam["position_p99"]
    assert seam["velocity_jump"] <= seam["velocity_p99"]
    flat, _ = B.make_loop(m, in_place=True)
    root = flat.translations[:, 0]
    assert np.ptp(root[:, 2]) < 10 and np.ptp(root[:, 1]) == pytest.approx(np.ptp(loop.translations[:, 0, 1]))


def test_a_loop_cut_at_the_wrong_frames_fails_the_seam_criterion():
    """The criterion can fail: 0.7 of a gait cycle, cut without matching or blending."""
    m = _gait(lead_in=False, period=1.0)
    bad = B.cut(m, 100, 184)
    travel = m.translations[184, 0] - m.translations[100, 0]
    travel[1] = 0
    seam = B.seam_report(bad, m, travel)
    assert seam["position_jump"] > seam["position_p99"] or seam["velocity_jump"] > seam["velocity_p99"]


# -- the shipped loops' seams -----------------------------------------------------------------

def _loop_travel(name):
    return np.asarray(ENTRIES[name]["loop_info"]["travel_per_cycle"], float)


@pytest.mark.parametrize("name", LOOPS)
def test_loop_seam_is_within_the_clips_own_change(name):
    loop = C.load_clip(f"clip:{name}")
    clean = C.load_clip(f"clip:{ENTRIES[name]['of']}")
    seam = B.seam_report(loop, clean, _loop_travel(name))
    print(name, {k: round(v, 4) for k, v in seam.items()})
    assert seam["position_jump"] <= seam["position_p99"], seam
    assert seam["velocity_jump"] <= seam["velocity_p99"], seam
    info = ENTRIES[name]["loop_info"]
    assert info["cycles"] >= 1 and loop.num_frames == info["frames"]


@pytest.mark.parametrize("name", LOOPS)
def test_loop_seam_is_within_the_clips_own_change_retargeted(name, target):
    from armature.retarget import retarget

    loop = C.load_clip(f"clip:{name}")
    clean = C.load_clip(f"clip:{ENTRIES[name]['of']}")
    out_loop, rep = retarget(target, loop)
    out_clean, _ = retarget(target, clean)
    travel = rep["scale"] * np.asarray(rep["source_to_target"]) @ _loop_travel(name)
    seam = B.seam_report(out_loop, out_clean, travel)
    print(name, "retargeted", {k: round(v, 5) for k, v in seam.items()})
    assert seam["position_jump"] <= seam["position_p99"], seam
    assert seam["velocity_jump"] <= seam["velocity_p99"], seam


@pytest.mark.parametrize("name", ["walk", "run", "walk_02_01"])
def test_the_in_place_loop_stays_put_and_the_loop_goes_straight(name):
    loop = C.load_clip(f"clip:{name}_loop")
    flat = C.load_clip(f"clip:{name}_loop_inplace")
    root = loop.skeleton.roots[0]
    travel = _loop_travel(f"{name}_loop")
    assert np.linalg.norm(travel) > 10  # file units: it walks
    assert np.allclose(_loop_travel(f"{name}_loop_inplace"), 0)
    sway = np.ptp(flat.translations[:, root, [0, 2]], axis=0).max()
    assert sway < 0.1 * np.linalg.norm(travel), sway
    np.testing.assert_allclose(flat.translations[:, root, 1], loop.translations[:, root, 1], atol=1e-3)
    np.testing.assert_allclose(flat.rotations, loop.rotations, atol=1e-3)
    # the heading after a cycle is the heading at its start: repeated, it walks straight
    both = B.looped(loop, travel, 2)
    yaw = B._yaw(both.rotations[:, root])
    n = loop.num_frames
    assert abs(np.degrees(yaw[n] - yaw[0])) < 1.0


# -- the files are the build's output ---------------------------------------------------------

def _approx(value):
    """``value`` with every float compared at a relative 1e-3 (absolute 1e-5)."""
    if isinstance(value, dict):
        return {k: _approx(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_approx(v) for v in value]
    if isinstance(value, float):
        return pytest.approx(value, rel=1e-3, abs=1e-5)
    return value


@pytest.mark.shared
def test_the_shipped_files_are_what_the_build_makes(shared_data, tmp_path):
    src = shared_data / "clips"
    if not (src / "walk.bvh").is_file():
        pytest.skip("../shared/data/clips is not here")
    B.build(src, tmp_path)
    for e in MANIFEST:
        assert (tmp_path / e["file"]).read_bytes() == (C.BUILTIN / e["file"]).read_bytes(), e["file"]
    # the manifest's measured figures (seam jumps, match distances, timings) may differ in
    # their last rounded digit with the process's BLAS state; everything else is exact
    assert _approx(json.loads((tmp_path / "clips.json").read_text())["clips"]) == MANIFEST
    assert (tmp_path / "LICENSE-CMU.txt").read_bytes() == (src / "LICENSE-CMU.txt").read_bytes()


@pytest.mark.shared
def test_the_cut_keeps_the_takes_frames_and_channels(shared_data):
    for name, src_name, start in (("walk", "walk.bvh", 8), ("wave", "wave.bvh", 1)):
        ours = C.load_clip(f"clip:{name}")
        raw = read_bvh(shared_data / "clips" / src_name)
        idx = [raw.skeleton.index(n) for n in ours.skeleton.names]
        P_ours = global_positions(ours)
        P_raw = global_positions(raw)[start:start + ours.num_frames][:, idx]
        assert np.abs(P_ours - P_raw).max() < 1e-2  # file units (cm, CMU units): 4 decimals


@pytest.mark.shared
def test_dropping_motionless_joints_retargets_as_keeping_them(shared_data, target):
    raw = read_bvh(shared_data / "clips" / "walk.bvh")
    cmp = B.compare_motionless(B.cut(raw, B.continuous_start(raw)), target)
    assert cmp["drop"]["max_difference_from_keep_pct_height"] < 1e-6
    assert cmp["drop"]["joints"] < cmp["keep"]["joints"] and cmp["drop"]["bytes"] < 0.6 * cmp["keep"]["bytes"]


# -- the shells -------------------------------------------------------------------------------

def test_armature_clips_lists_them_with_their_facts(capsys):
    assert main(["clips"]) == 0
    out = capsys.readouterr().out
    for name in WANTED + LOOPS:
        assert f"clip:{name} " in out
    assert "loop, in place" in out and "16_15" in out and "LICENSE-CMU.txt" in out
    assert main(["clips", "--json"]) == 0
    listed = {c["name"]: c for c in json.loads(capsys.readouterr().out)}
    w = listed["walk_loop"]
    assert (w["loop"], w["in_place"], w["of"], w["cmu_trial"], w["licence"]) == \
        (True, False, "walk", "16_15", "LICENSE-CMU.txt")
    assert w["loop_info"]["seam"]["velocity_jump"] <= w["loop_info"]["seam"]["velocity_p99"]


def test_get_v1_clips_describes_them(tmp_path):
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings

    with TestClient(create_app(Settings(data_dir=tmp_path / "var"))) as client:
        r = client.get("/v1/clips")
        assert r.status_code == 200
        got = {c["name"]: c for c in r.json()}
        assert set(WANTED + LOOPS) <= set(got)
        w = got["run_loop_inplace"]
        assert (w["loop"], w["in_place"], w["of"], w["cmu_trial"]) == (True, True, "run", "16_36")
        assert w["duration_s"] == pytest.approx(w["frames"] / 120, abs=1e-6)
        assert got["walk"]["variants"]["in_place"] == "walk_loop_inplace"
        lic = client.get(w["links"]["licence"])
        assert lic.status_code == 200 and lic.content == (C.BUILTIN / "LICENSE-CMU.txt").read_bytes()


@pytest.fixture(scope="module")
def body_ply(mannequin, tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("character")
    trimesh.Trimesh(mannequin.vertices, mannequin.faces, process=False).export(d / "body.ply")
    return d / "body.ply"


def test_rig_a_character_with_clip_walk(body_ply, tmp_path):
    """`armature rig CHARACTER --motion clip:walk -o walk.glb`: the whole pipeline (skeleton
    from the mesh, weights, the clip retargeted), the animation named after the clip."""
    from tests.test_gltf_export import read_back

    glb = tmp_path / "walk.glb"
    rep = tmp_path / "walk.json"
    assert main(["rig", str(body_ply), "--motion", "clip:walk", "-o", str(glb),
                 "--report", str(rep)]) == 0
    g, acc = read_back(glb.read_bytes())
    (anim,) = g.animations
    assert anim.name == "walk"
    times = acc(anim.samplers[0].input)
    assert len(times) == ENTRIES["walk"]["frames"]
    assert times[-1] == pytest.approx((ENTRIES["walk"]["frames"] - 1) / 120, abs=1e-4)
    assert json.loads(rep.read_text())["motion"]["retargeted"] is True


# -- the wheel --------------------------------------------------------------------------------

@pytest.mark.slow
def test_the_installed_wheel_carries_the_clips(tmp_path):
    """Built with pip (no network) from the files git tracks, installed into a folder of
    its own and imported from there (not from the source tree): the clips, their manifest
    and licence are package data, and the library lists and reads them."""
    import shutil

    tree = tmp_path / "tree"  # a copy: the build writes build/ and *.egg-info beside it
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        if (ROOT / rel).is_file():
            (tree / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, tree / rel)
    wheels = tmp_path / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                        "-q", "-w", str(wheels), str(tree)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (whl,) = wheels.glob("armature-*.whl")
    names = set(zipfile.ZipFile(whl).namelist())
    want = {f"armature/clips/data/{e['file']}" for e in MANIFEST} | {
        "armature/clips/data/clips.json", "armature/clips/data/LICENSE-CMU.txt",
        "armature/clips/build.py"}
    assert want <= names, sorted(want - names)
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q",
                        "--target", str(site), str(whl)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    probe = ("import json, armature, armature.clips as C\n"
             "lib = C.library()\n"
             "m = C.load_clip('clip:walk_loop')\n"
             "print(json.dumps({'file': armature.__file__, 'names': sorted(lib), 'frames': m.num_frames,"
             " 'licence': str(lib['walk'].licence)}))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ARMATURE_CLIPS")}
    env["PYTHONPATH"] = str(site)
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=tmp_path,
                       env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout)
    assert got["file"].startswith(str(site)), got["file"]
    assert got["names"] == sorted(ENTRIES)
    assert got["frames"] == ENTRIES["walk_loop"]["frames"]
    assert got["licence"].startswith(str(site)) and got["licence"].endswith("LICENSE-CMU.txt")


def test_readme_acknowledges_cmu():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert ("The data used in this project was obtained from mocap.cs.cmu.edu. The database "
            "was created with funding from NSF EIA-0196217.") in " ".join(text.split())
    assert "clip:walk_loop" in text


def test_pyproject_ships_the_clip_data():
    text = (ROOT / "pyproject.toml").read_text()
    assert '"armature.clips" = ["data/*.bvh", "data/*.json", "data/*.md", "data/LICENSE*"]' in text





def _dev_cases():
    from armature.shared_data import shared_data_dir

    root = shared_data_dir()
    cases = sorted((root / "dev" / "cases").glob("*/gt.json")) if root else []
    return [p.parent for p in cases if not json.loads(p.read_text()).get("negative")]


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("case", _dev_cases(), ids=lambda p: p.name)
def test_every_development_character_walks_with_a_seamless_loop(case, tmp_path):
    """`armature skeleton` of each development character, then `armature rig ... --motion
    clip:walk`, and the walk and run loops' seams retargeted onto its skeleton within
    the retargeted clip's own change."""
    from armature.retarget import retarget
    from tests.test_gltf_export import read_back

    skel, glb = tmp_path / "skel.bvh", tmp_path / "walk.glb"
    assert main(["skeleton", str(case / "mesh.ply"), "-o", str(skel)]) == 0
    assert main(["rig", str(case / "mesh.ply"), "--skeleton", str(skel), "--motion", "clip:walk",
                 "-o", str(glb)]) == 0
    g, _ = read_back(glb.read_bytes())
    assert [a.name for a in g.animations] == ["walk"]
    target = read_bvh(skel).skeleton
    for name in ("walk_loop", "run_loop"):
        out_loop, rep = retarget(target, C.load_clip(f"clip:{name}"))
        out_clean, _ = retarget(target, C.load_clip(f"clip:{ENTRIES[name]['of']}"))
        travel = rep["scale"] * np.asarray(rep["source_to_target"]) @ _loop_travel(name)
        seam = B.seam_report(out_loop, out_clean, travel)
        assert seam["position_jump"] <= seam["position_p99"], (name, seam)
        assert seam["velocity_jump"] <= seam["velocity_p99"], (name, seam)
