"""The skeleton's verdict (issue 24): ``good`` / ``check`` / ``unusable`` in the result, the
report and the job; the mirror referee that repairs one misread limb; the CLI's stderr
line and exit status 2; the failed job's problem naming the markers.

The inputs are generated: a mannequin (armature.synthetic) and its curve skeleton along
the true bones (tests/test_skeleton_synth.bone_curve) — or along a body squashed
towards the floor, a curve skeleton that contradicts the surface."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from armature.cli import main
from armature.errors import UnusableSkeletonError
from armature.skeleton import raise_if_unusable, skeleton_from_curve
from armature.skeleton.markers import parse_markers
from armature.skeleton.verdict import (
    ALL_MARKERS,
    CHECK_APART,
    UNUSABLE_APART,
    assess,
)
from armature.synthetic.mannequin import make_mannequin
from tests.test_skeleton_synth import bone_curve

LIMB_GAPS = {"LeftArm": 0.01, "RightArm": 0.01, "LeftLeg": 0.01, "RightLeg": 0.01}


@pytest.fixture(scope="module")
def mannequin():
    return make_mannequin("a")


def squashed(joints: dict, factor: float) -> dict:
    """The joints with their heights (+Y, feet at 0) scaled by ``factor``."""
    return {k: np.asarray(v, float) * np.array([1.0, factor, 1.0]) for k, v in joints.items()}


def _assess(**kw):
    args = dict(method="curve skeleton and surface slices", apart=0.02, limbs={},
                limb_gaps=LIMB_GAPS, asymmetry={"Arm": 0.005, "Leg": 0.005},
                facing_confidence=0.9, facing_body_support=2.0, marked=[])
    args.update(kw)
    return assess(**args)


def test_assess_thresholds_and_reasons():
    assert _assess().verdict == "good"
    q = _assess(apart=CHECK_APART + 0.005,
                limb_gaps={**LIMB_GAPS, "LeftLeg": 0.09, "RightLeg": 0.08})
    assert q.verdict == "check" and "legs" in q.reason
    assert q.markers == ["groin", "left_knee", "right_knee"]
    assert _assess(apart=CHECK_APART - 0.005).verdict == "good"
    q = _assess(apart=UNUSABLE_APART + 0.01)
    assert q.verdict == "unusable" and q.markers == ALL_MARKERS
    assert "chin, groin, left_wrist" in q.reason
    # a limb nobody could referee, asymmetric arms, a facing only the convention favours
    q = _assess(limbs={"RightArm": "disputed"}, limb_gaps={**LIMB_GAPS, "RightArm": 0.3})
    assert q.verdict == "check" and "right arm" in q.reason
    assert q.markers == ["right_elbow", "right_wrist"]
    assert _assess(asymmetry={"Arm": 0.03, "Leg": 0.0}).verdict == "check"
    q = _assess(facing_confidence=0.06, facing_body_support=-0.25)
    assert q.verdict == "check" and "left and right" in q.reason
    assert _assess(facing_confidence=0.06, facing_body_support=1.0).verdict == "good"


def test_markers_settle_the_doubts_they_pin():
    all_joints = ["Neck", "Hips", "LeftWrist", "RightWrist", "LeftElbow", "RightElbow",
                  "LeftKnee", "RightKnee"]
    q = _assess(apart=UNUSABLE_APART + 0.05, marked=all_joints)
    assert q.verdict == "check"
    q = _assess(apart=UNUSABLE_APART + 0.05, marked=["LeftWrist", "RightWrist"])
    assert q.verdict == "unusable" and "left_wrist" not in q.reason and "chin" in q.reason
    q = _assess(limbs={"RightArm": "disputed"}, marked=["RightElbow", "RightWrist"])
    assert q.verdict == "good"


def test_a_clean_reading_is_good(mannequin):
    m = mannequin
    res = skeleton_from_curve(m, bone_curve(m.joints, m.vertices, m.height))
    assert res.quality.verdict == "good", res.quality.reason
    assert res.report["quality"]["verdict"] == "good"
    assert set(res.report["quality"]) >= {"verdict", "reason", "markers", "signals"}
    raise_if_unusable(res)  # nothing to raise


def test_an_ambiguous_curve_skeleton_is_not_good(mannequin):
    """A curve skeleton of the body squashed to 80 % of its height: the readings are
    several per cent apart, the skeleton is written but marked check, naming markers."""
    m = mannequin
    res = skeleton_from_curve(m, bone_curve(squashed(m.joints, 0.8), m.vertices, m.height))
    q = res.report["quality"]
    assert q["verdict"] == "check", q
    assert q["signals"]["readings_apart_pct"] > 100 * CHECK_APART
    assert q["markers"] and "markers" in q["reason"]


def test_contradicting_readings_are_unusable_and_markers_settle_them(mannequin):
    """Squashed to 30 %: the curve skeleton's joints are over a quarter of the height from
    the surface's. Unusable, naming every marker; with the markers placed on the true
    joints the skeleton is usable again and the marked joints sit on them."""
    m = mannequin
    curve = bone_curve(squashed(m.joints, 0.3), m.vertices, m.height)
    res = skeleton_from_curve(m, curve)
    assert res.quality.verdict == "unusable", res.quality.reason
    assert res.quality.markers == ALL_MARKERS
    with pytest.raises(UnusableSkeletonError) as e:
        raise_if_unusable(res, "chibi.ply")
    msg = str(e.value)
    assert msg.startswith("chibi.ply: skeleton unusable:") and "\n" not in msg
    assert all(name in msg for name in ALL_MARKERS)
    assert e.value.quality["verdict"] == "unusable"

    names = {"chin": "Neck", "groin": "Hips", "left_wrist": "LeftWrist",
             "right_wrist": "RightWrist", "left_elbow": "LeftElbow",
             "right_elbow": "RightElbow", "left_knee": "LeftKnee", "right_knee": "RightKnee"}
    marks = parse_markers({k: [float(x) for x in m.joints[j]] for k, j in names.items()})
    fixed = skeleton_from_curve(m, curve, markers=marks)
    assert fixed.quality.verdict != "unusable"
    for j in ("LeftWrist", "RightKnee", "Hips"):
        assert np.linalg.norm(fixed.joints[j] - m.joints[j]) < 1e-9


def test_a_misread_arm_is_refereed_by_the_mirror_of_the_other(mannequin):
    """The curve skeleton reads the right arm reaching forward (an arm merged into
    another branch, as on low-poly chibis); the surface reading has it hanging like the
    left one. The mirror image of the left arm sides with the surface: its right arm is
    used, the other limbs stay blended."""
    m = mannequin
    J = {k: np.asarray(v, float) for k, v in m.joints.items()}
    sh = J["RightShoulder"]
    for j in ("RightElbow", "RightWrist", "RightHandTip"):
        J[j] = sh + np.array([0.0, 0.0, np.linalg.norm(J[j] - sh)])
    res = skeleton_from_curve(m, bone_curve(J, m.vertices, m.height))
    assert res.report["method"] == "curve skeleton and surface slices"
    assert res.report["surface_reading"]["limbs_refereed"] == {"RightArm": "surface"}
    err = np.linalg.norm(res.joints["RightWrist"] - m.joints["RightWrist"]) / m.height
    assert err < 0.03
    assert res.quality.verdict == "good"
    assert any("right arm" in w for w in res.report["warnings"])


@pytest.fixture()
def squashed_curve_skeleton(monkeypatch, mannequin):
    """Make ``armature.curve_skeleton.compute_curve_skeleton`` return the curve skeleton
    of the mannequin squashed by the factor this sets (every resolution alike)."""
    import armature.curve_skeleton as cs

    factor = {"f": 0.3}

    def fake(mesh, **kw):
        c = bone_curve(squashed(mannequin.joints, factor["f"]), np.asarray(mesh.vertices),
                       mannequin.height)
        c.stats = {"proxy_vertices": len(mesh.vertices)}
        return c

    monkeypatch.setattr(cs, "compute_curve_skeleton", fake)
    return factor


@pytest.fixture()
def mannequin_ply(tmp_path, mannequin):
    path = tmp_path / "chibi.ply"
    mannequin.to_trimesh().export(path)
    return path


def test_cli_unusable_exits_2_naming_the_markers(squashed_curve_skeleton, mannequin_ply,
                                                 tmp_path, capsys):
    out, rep = tmp_path / "out.bvh", tmp_path / "r.json"
    code = main(["skeleton", str(mannequin_ply), "-o", str(out), "--report", str(rep)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and err.startswith("armature skeleton: error: ")
    assert "skeleton unusable" in err and "place chin, groin" in err and err.endswith("markers")
    assert not out.exists()  # no BVH for an unusable skeleton
    assert json.loads(rep.read_text())["quality"]["verdict"] == "unusable"


def test_cli_check_writes_the_bvh_and_says_why_on_stderr(squashed_curve_skeleton,
                                                         mannequin_ply, tmp_path, capsys):
    squashed_curve_skeleton["f"] = 0.8
    out, rep = tmp_path / "out.bvh", tmp_path / "r.json"
    code = main(["skeleton", str(mannequin_ply), "-o", str(out), "--report", str(rep)])
    err = capsys.readouterr().err.strip()
    assert code == 0 and out.exists()
    q = json.loads(rep.read_text())["quality"]
    assert q["verdict"] == "check"
    assert err == f"armature skeleton: check: {q['reason']}"


def test_cli_good_prints_nothing(mannequin_ply, tmp_path, capsys, monkeypatch, mannequin):
    import armature.curve_skeleton as cs

    def fake(mesh, **kw):
        return bone_curve(mannequin.joints, np.asarray(mesh.vertices), mannequin.height)

    monkeypatch.setattr(cs, "compute_curve_skeleton", fake)
    out = tmp_path / "out.bvh"
    assert main(["skeleton", str(mannequin_ply), "-o", str(out)]) == 0
    assert capsys.readouterr().err == "" and out.exists()


def test_failed_job_problem_names_the_markers(squashed_curve_skeleton, mannequin, tmp_path):
    """An unusable skeleton fails its job: the problem (422, skeleton-unusable) names the
    markers in its detail and lists them; the job's result still carries the verdict."""
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.settings import Settings
    from workers.tasks import execute

    settings = Settings(data_dir=tmp_path / "var", heartbeat_interval=0.2,
                        heartbeat_timeout=1.0, queued_grace=0.0)
    buf = io.BytesIO()
    mannequin.to_trimesh().export(buf, file_type="ply")
    with TestClient(create_app(settings)) as client:
        r = client.post("/v1/skeletons", files={"mesh": ("chibi.ply", buf.getvalue())})
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        assert execute(job_id, settings) == "failed"
        job = client.get(f"/v1/skeletons/{job_id}").json()
    assert job["status"] == "failed"
    problem = job["error"]
    assert problem["status"] == 422 and problem["type"].endswith(":skeleton-unusable")
    assert problem["detail"].startswith("chibi.ply: skeleton unusable:")
    assert "place chin, groin, left_wrist" in problem["detail"]
    assert problem["markers"] == ALL_MARKERS
    assert job["result"]["quality"]["verdict"] == "unusable"
    assert job["result"]["quality"]["reason"] in problem["detail"]


def test_succeeded_job_result_carries_the_verdict(monkeypatch, mannequin, tmp_path):
    """What the viewer reads: ``result["quality"]["verdict"]`` and ``["reason"]`` of a
    finished skeleton job (here a check: the curve skeleton squashed to 80 %)."""
    from fastapi.testclient import TestClient

    import armature.curve_skeleton as cs
    from app.main import create_app
    from app.settings import Settings
    from workers.tasks import execute

    def fake(mesh, **kw):
        c = bone_curve(squashed(mannequin.joints, 0.8), np.asarray(mesh.vertices),
                       mannequin.height)
        c.to_json = lambda: json.dumps({"nodes": c.nodes.tolist(), "edges": c.edges.tolist()})
        return c

    monkeypatch.setattr(cs, "compute_curve_skeleton", fake)
    settings = Settings(data_dir=tmp_path / "var", heartbeat_interval=0.2,
                        heartbeat_timeout=1.0, queued_grace=0.0)
    buf = io.BytesIO()
    mannequin.to_trimesh().export(buf, file_type="ply")
    with TestClient(create_app(settings)) as client:
        r = client.post("/v1/skeletons", files={"mesh": ("m.ply", buf.getvalue())})
        job_id = r.json()["id"]
        assert execute(job_id, settings) == "succeeded"
        job = client.get(f"/v1/skeletons/{job_id}").json()
    q = job["result"]["quality"]
    assert q["verdict"] == "check" and q["reason"] and q["markers"]
