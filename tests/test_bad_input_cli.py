"""Every bad input on the command line: non-zero exit, one line on stderr that names the
file and says what is wrong, no traceback, no output file (issue 9, item 1)."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
import time
from pathlib import Path

import pytest

from armature.cli import main
from tests.test_bad_input_corpus import (
    BVH_OK,
    BVHS,
    BVHS3,
    MESHES,
    MESHES3,
    RECORDINGS,
    RECORDINGS3,
    REFUSAL_MB,
    TRI_OBJ,
    Bad,
    ids,
    slow_bvh,
    v2_csv,
)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse
            rc = e.code
    return rc, out.getvalue(), err.getvalue()


def check_refused(rc, stderr: str, case: Bad, path: Path, outputs: list[Path]):
    lines = [ln for ln in stderr.splitlines() if ln.strip() and "Warning" not in ln
             and not ln.startswith("  ")]
    assert rc not in (0, None), f"{case.name}: accepted"
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1, f"{case.name}: expected one error line, got {stderr!r}"
    line = lines[0].lower()
    assert ": error: " in line
    assert path.name.lower() in line, f"{case.name}: the error does not name the file: {line}"
    assert any(w in line for w in case.words), f"{case.name}: imprecise error: {line}"
    for o in outputs:
        assert not o.exists(), f"{case.name}: left {o.name} behind"
    assert not [p for p in path.parent.iterdir() if p.name.startswith((".tmp", "tmp"))]


def _write(tmp_path: Path, case: Bad) -> Path:
    p = tmp_path / case.name
    p.write_bytes(case.data)
    return p


@pytest.mark.parametrize("case", MESHES, ids=ids(MESHES))
def test_skeleton_refuses_bad_mesh(tmp_path, case):
    p = _write(tmp_path, case)
    out, rep = tmp_path / "out.bvh", tmp_path / "r.json"
    t0 = time.perf_counter()
    rc, _, err = run_cli(["skeleton", str(p), "-o", str(out), "--report", str(rep)])
    check_refused(rc, err, case, p, [out, rep])
    assert time.perf_counter() - t0 < 30


@pytest.mark.parametrize("case", [c for c in MESHES if c.name.startswith(("index", "uri", "archive", "two"))],
                         ids=lambda c: c.name)
def test_curve_skeleton_and_rig_refuse_bad_mesh(tmp_path, case):
    p = _write(tmp_path, case)
    out, obj = tmp_path / "out.json", tmp_path / "out.obj"
    rc, _, err = run_cli(["curve-skeleton", str(p), "-o", str(out), "--obj", str(obj)])
    check_refused(rc, err, case, p, [out, obj])
    glb = tmp_path / "out.glb"
    rc, _, err = run_cli(["rig", str(p), "-o", str(glb)])
    check_refused(rc, err, case, p, [glb])


@pytest.mark.parametrize("case", RECORDINGS + BVHS[:1], ids=ids(RECORDINGS + BVHS[:1]))
def test_motion_refuses_bad_recording(tmp_path, case):
    p = _write(tmp_path, case)
    out, rep = tmp_path / "out.bvh", tmp_path / "r.json"
    rc, _, err = run_cli(["motion", str(p), "-o", str(out), "--report", str(rep)])
    check_refused(rc, err, case, p, [out, rep])


@pytest.mark.parametrize("case", BVHS + BVHS3, ids=ids(BVHS + BVHS3))
def test_retarget_refuses_bad_bvh_on_either_side(tmp_path, case):
    p = _write(tmp_path, case)
    good = tmp_path / "good.bvh"
    good.write_text(BVH_OK)
    out = tmp_path / "out.bvh"
    for argv in (["--skeleton", str(p), "--motion", str(good)],
                 ["--skeleton", str(good), "--motion", str(p)]):
        rc, _, err = run_cli(["retarget", *argv, "-o", str(out)])
        check_refused(rc, err, case, p, [out])


def test_missing_file_and_missing_or_wrong_arguments(tmp_path):
    out = tmp_path / "o.bvh"
    rc, _, err = run_cli(["skeleton", str(tmp_path / "nope.obj"), "-o", str(out)])
    assert rc == 2 and "nope.obj" in err and len(err.strip().splitlines()) == 1 and not out.exists()
    rc, _, err = run_cli(["motion", str(tmp_path / "nope.csv"), "-o", str(out)])
    assert rc == 2 and "nope.csv" in err and not out.exists()
    obj = tmp_path / "m.obj"
    obj.write_text(TRI_OBJ)
    rc, _, err = run_cli(["skeleton", str(obj)])  # no -o
    assert rc == 2 and "-o" in err
    rc, _, err = run_cli(["skeleton", str(obj), "-o", str(out), "--up", "sideways"])
    assert rc == 2 and "--up" in err and not out.exists()
    rc, _, err = run_cli(["motion", str(obj), "-o", str(out), "--fps", "nan"])
    assert rc == 2 and not out.exists()
    rc, _, err = run_cli(["skeleton", str(tmp_path / "m.docx"), "-o", str(out)])
    assert rc == 2 and not out.exists()


def test_unwritable_output_is_one_line(tmp_path):
    good = tmp_path / "g.bvh"
    good.write_text(BVH_OK)
    rc, _, err = run_cli(["retarget", "--skeleton", str(good), "--motion", str(good),
                          "-o", str(tmp_path / "no" / "such" / "dir" / "o.bvh")])
    assert rc != 0 and "Traceback" not in err and len(err.strip().splitlines()) <= 2


def test_a_real_process_exits_2_with_one_line(tmp_path):
    """The same through the installed entry point (no Python-level catching by pytest)."""
    p = tmp_path / "index_far.obj"
    p.write_text(TRI_OBJ + "f 1 2 999999999999\n")
    out = tmp_path / "o.bvh"
    r = subprocess.run([str(Path(sys.executable).with_name("armature")), "skeleton", str(p), "-o", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "999999999999" in r.stderr
    assert not out.exists()


def _seed(tmp_path: Path, fmt: str) -> str:
    from armature.kinect import read_recording
    from armature.kinect.writers import format_recording
    from tests.test_bad_input_corpus import v2_csv

    src = tmp_path / "seed.csv"
    src.write_text(v2_csv(40))
    return format_recording(read_recording(src), fmt)


def test_found_by_fuzzing_recordings(tmp_path):
    """Regressions found by tests/test_fuzz_parsers.py (each used to escape as a raw
    ValueError/OverflowError traceback)."""
    import json

    from tests.test_bad_input_corpus import v2_csv

    gcsv = _seed(tmp_path, "generic-csv")
    gjson = json.loads(_seed(tmp_path, "generic-json"))
    ntu = _seed(tmp_path, "ntu-skeleton").splitlines()
    ntu[2] = "x" + ntu[2][1:]  # the first body's id
    rows = v2_csv(40).splitlines()
    cases = {
        "fps_blank.csv": (gcsv.replace("# fps: 30", "# fps:"), "fps"),
        "fps_words.csv": (gcsv.replace("# fps: 30", "# fps: fast"), "fps"),
        "up_null.csv": (gcsv.replace("# up: +y", "# up: \0+y"), "up axis"),
        "frame_inf.csv": (gcsv.replace("\n0,", "\n1e999,", 1), "line"),
        "fps_list.json": (json.dumps({**gjson, "fps": [30]}), "fps"),
        "time_text.json": (json.dumps({**gjson, "fps": None, "frames": [
            {**fr, "time": "soon"} for fr in gjson["frames"]]}), "time"),
        "conf_short.json": (json.dumps({**gjson, "frames": [
            {**fr, "bodies": [{**b, "confidence": [1.0]} for b in fr["bodies"]]}
            for fr in gjson["frames"]]}), "confidence"),
        "body_id.json": (json.dumps({**gjson, "frames": [
            {**fr, "bodies": [{**b, "id": 1.5} for b in fr["bodies"]]}
            for fr in gjson["frames"]]}), "id"),
        "body_id.skeleton": ("\n".join(ntu) + "\n", "body id"),
        "stamp_inf.csv": ("\n".join([rows[0], "inf" + rows[1][rows[1].index(","):], *rows[2:]]) + "\n",
                          "timestamp"),
        "stamp_jump.csv": ("\n".join([*rows[:20], *("9" * 15 + r[r.index(","):] for r in rows[20:])]) + "\n",
                           "limit"),
    }
    for name, (text, word) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        out = tmp_path / "o.bvh"
        rc, _, err = run_cli(["motion", str(p), "-o", str(out)])
        check_refused(rc, err, Bad(name, b"", (word,), "recording"), p, [out])


def test_obj_index_beyond_int64(tmp_path):
    case = Bad("huge_index.obj", (TRI_OBJ + "f 1 2 99999999999999999999\n").encode(),
               ("99999999999999999999", "vertices", "index"), "mesh")
    p = _write(tmp_path, case)
    out = tmp_path / "o.bvh"
    rc, _, err = run_cli(["skeleton", str(p), "-o", str(out)])
    check_refused(rc, err, case, p, [out])


# -- round 3 (issue 25): sizes derived from the input, in a real process, peak memory measured

CLI = "import sys; from armature.cli import main; sys.exit(main(sys.argv[1:]))"


def run_process(argv: list[str], tmp_path: Path, timeout: float = 300) -> tuple[int, str, float]:
    """(exit status, stderr, peak resident MB) of ``armature ARGV`` in its own process
    (``wait4``'s ru_maxrss: the child's own peak, whatever the test process holds)."""
    import os

    err = tmp_path / "stderr.txt"
    with open(err, "wb") as e:
        proc = subprocess.Popen([sys.executable, "-c", CLI, *argv], stdout=subprocess.DEVNULL,
                                stderr=e, stdin=subprocess.DEVNULL)
        t0 = time.monotonic()
        while True:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.monotonic() - t0 > timeout:
                proc.kill()
                raise AssertionError(f"armature {argv[0]} still running after {timeout} s")
            time.sleep(0.02)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, err.read_text(), ru.ru_maxrss / 1024.0


@pytest.fixture(scope="module")
def baseline_mb(tmp_path_factory) -> dict[str, float]:
    """Peak resident size of a small good job per command (the interpreter, numpy and the
    readers loaded): a refusal may add at most REFUSAL_MB to it."""
    d = tmp_path_factory.mktemp("baseline")
    rec = d / "ok.csv"
    rec.write_text(v2_csv(40))
    mesh = d / "ok.obj"
    mesh.write_text(TRI_OBJ)
    bvh = d / "ok.bvh"
    bvh.write_text(BVH_OK)
    out = {}
    _, _, out["motion"] = run_process(["motion", str(rec), "-o", str(d / "o.bvh")], d)
    _, _, out["skeleton"] = run_process(["skeleton", str(mesh), "-o", str(d / "o.bvh")], d)
    _, _, out["retarget"] = run_process(["retarget", "--skeleton", str(bvh), "--motion",
                                         str(bvh), "-o", str(d / "r.bvh")], d)
    return out


def _refused_in_bounded_memory(tmp_path, case, command, argv, baseline):
    p = _write(tmp_path, case)
    out = tmp_path / "out.bvh"
    rc, err, peak = run_process([command, *[str(p) if a == "{input}" else a for a in argv],
                                 "-o", str(out)], tmp_path)
    check_refused(rc, err, case, p, [out])
    assert peak <= baseline[command] + REFUSAL_MB, \
        f"{case.name}: peak {peak:.0f} MB, a good small job {baseline[command]:.0f} MB"


@pytest.mark.parametrize("case", MESHES3, ids=ids(MESHES3))
def test_meshes_declaring_too_much_are_refused_before_allocating(tmp_path, case, baseline_mb):
    """Polygon fans counted as triangles, glTF skin arrays with no data, an FBX array that
    would inflate to 2.4 GiB: one line, in the memory of a small good job."""
    _refused_in_bounded_memory(tmp_path, case, "skeleton", ["{input}"], baseline_mb)


@pytest.mark.parametrize("case", RECORDINGS3, ids=ids(RECORDINGS3))
def test_recordings_declaring_too_much_are_refused_before_allocating(tmp_path, case,
                                                                      baseline_mb):
    """Gap-filled grids, empty frames, sparse rows, joint counts, JSON values, rootless
    joint trees: one line, in the memory of a small good job."""
    _refused_in_bounded_memory(tmp_path, case, "motion", ["{input}"], baseline_mb)


def test_resampling_beyond_the_limit_is_refused_before_allocating(tmp_path, baseline_mb):
    """A 5-row BVH 60 s per frame resampled to 1000 fps would be 240,001 frames (4 M frames
    × joints for ``bvh convert``, 8 M for ``retarget``): one line naming the file."""
    from tests.live_support import generated_target_bvh

    slow = tmp_path / "slow.bvh"
    slow.write_text(slow_bvh(60.0, 5))
    skel = tmp_path / "skel.bvh"
    skel.write_text(generated_target_bvh())
    case = Bad("slow.bvh", b"", ("frames × joints", "limit"), "bvh")
    for argv in (["retarget", "--skeleton", str(skel), "--motion", str(slow), "--fps", "1000"],
                 ["bvh", "convert", str(slow), "--fps", "1000"]):
        out = tmp_path / "out.bvh"
        rc, err, peak = run_process([*argv, "-o", str(out)], tmp_path)
        check_refused(rc, err, case, slow, [out])
        assert peak <= baseline_mb["retarget"] + REFUSAL_MB, (argv[0], peak)


@pytest.mark.parametrize("value", ["1e400", "inf", "-inf", "nan", "0", "-30", "1e-300", "1001"])
@pytest.mark.parametrize("command", ["motion", "retarget", "rig", "bvh convert"])
def test_fps_options_must_be_finite_and_in_range(tmp_path, command, value):
    """Every --fps goes through one check (armature.limits.check_fps): 1e400 is infinity
    to float(), and was let through; one line naming the option, nothing written."""
    good = tmp_path / "g.bvh"
    good.write_text(BVH_OK)
    rec = tmp_path / "r.csv"
    rec.write_text(v2_csv(40))
    out = tmp_path / "o.out"
    argv = {"motion": ["motion", str(rec)], "retarget": ["retarget", "--skeleton", str(good),
                                                         "--motion", str(good)],
            "rig": ["rig", str(tmp_path / "m.obj"), "--motion", str(good)],
            "bvh convert": ["bvh", "convert", str(good)]}[command]
    rc, _, err = run_cli([*argv, "-o", str(out), "--fps", value])
    assert rc == 2 and not out.exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--fps" in lines[0] and "Traceback" not in err, err


def test_other_numeric_options_must_be_finite(tmp_path):
    rec = tmp_path / "r.csv"
    rec.write_text(v2_csv(40))
    out = tmp_path / "o.bvh"
    for argv in (["motion", str(rec), "--max-gap", "nan"], ["motion", str(rec), "--max-gap", "-1"],
                 ["rig", str(tmp_path / "m.obj"), "--height", "1e400"],
                 ["rig", str(tmp_path / "m.obj"), "--height", "nan"]):
        rc, _, err = run_cli([*argv, "-o", str(out)])
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and argv[-2] in lines[0], err


# -- issue 25 class 5: clip folders do not read outside themselves ------------------------

from tests.test_bad_input_corpus import CLIP_FOLDERS, SECRET, BadClipFolder, clip_folder  # noqa: E402


@pytest.mark.parametrize("case", CLIP_FOLDERS, ids=lambda c: c.name)
def test_a_clip_folder_that_reads_outside_itself_is_refused(tmp_path, monkeypatch, case: BadClipFolder):
    """`armature clips` (or the retarget that reads the clip) fails with one line naming the
    folder, and never prints the secret beside (or inside) it."""
    folder = clip_folder(tmp_path, case)
    monkeypatch.setenv("ARMATURE_CLIPS", str(folder))
    skel = tmp_path / "skel.bvh"
    skel.write_text(BVH_OK)
    out = tmp_path / "out.bvh"
    runs = [run_cli(["clips"]), run_cli(["clips", "--json"]),
            run_cli(["retarget", "--skeleton", str(skel), "--motion", "clip:walk", "-o", str(out)])]
    if case.use == "load":
        assert runs[0][0] == 0 and "clip:walk" in runs[0][1]  # listed, refused when read
        runs = runs[2:]
    for rc, stdout, err in runs:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert rc == 2 and len(lines) == 1, (case.name, rc, err)
        line = lines[0].lower()
        assert "Traceback" not in err and ": error: " in line
        assert folder.name in line or "walk.bvh" in line, line
        assert any(w in line for w in case.words), f"{case.name}: imprecise error: {line}"
        assert SECRET not in err + stdout and "root:x" not in err + stdout
        assert not out.exists()


def test_links_that_stay_inside_a_clip_folder_are_followed(tmp_path, monkeypatch):
    d = tmp_path / "lib"
    (d / "takes").mkdir(parents=True)
    (d / "takes" / "take1.bvh").write_text(BVH_OK)
    (d / "walk.bvh").symlink_to(d / "takes" / "take1.bvh")
    (d / "LICENSE.txt").write_text("the licence\n")
    monkeypatch.setenv("ARMATURE_CLIPS", str(d))
    rc, out, err = run_cli(["clips", "--json"])
    import json

    assert rc == 0, err
    clip = {c["name"]: c for c in json.loads(out)}["walk"]  # replaces the product's walk
    assert (clip["licence"], clip["frames"]) == ("LICENSE.txt", 2)
