"""The viewer's marker mode (issue 24 part 3) in headless Chromium, against the real service
(uvicorn on an ephemeral port, SQLite, local storage, API keys; jobs run by the worker's
own function): a skeleton job of a generated mannequin whose stored quality verdict is
``check`` opens in marker mode; markers are placed by clicking at the mannequin's known
joints (projected to the page by the page itself), one is dragged, symmetry fills in the
other side; submit makes a new skeleton job on the same upload, and its marked joints are
within 1 % of the height of the markers (and the markers of the known joints)."""

from __future__ import annotations

import io
import json
import os
import subprocess
import time

import httpx
import numpy as np
import pytest

from app.main import create_app
from app.settings import Settings
from armature.rig.validate import node_modules_dir
from tests.live_support import KEY1, Server
from tests.test_viewer import BROWSER_LAUNCH, BROWSER_REQUIRE, CHROMIUM, needs_browser

#: plan = {url, shot, doneShot, steps: [{select?, click?: [x,y,z], drag?: [[x,y,z], [x,y,z]]}]}
DRIVER = BROWSER_REQUIRE + "const plan = JSON.parse(process.argv[1]);\n" + BROWSER_LAUNCH + r"""
out.requests = [];
try {
  const page = await browser.newPage({ viewport: { width: 1100, height: 760 } });
  page.on('pageerror', (e) => errors.push('pageerror: ' + e.message));
  page.on('console', (m) => { if (m.type() === 'error') errors.push('console: ' + m.text()); });
  page.on('requestfailed', (r) => errors.push('requestfailed: ' + r.url()));
  page.on('response', (r) => { if (r.status() >= 400) errors.push(`http ${r.status()}: ${r.url()}`); });
  page.on('request', (r) => out.requests.push({ url: r.url(), method: r.method(),
    key: r.headers()['x-api-key'] || null }));
  await page.goto(plan.url, { waitUntil: 'load' });
  await page.waitForFunction(() => ['ready', 'error'].includes(document.documentElement.dataset.state),
                             null, { timeout: 120000 });
  const snap = () => page.evaluate(() => JSON.parse(JSON.stringify({
    mode: window.armatureViewer.mode, error: window.armatureViewer.error,
    markers: window.armatureViewer.markers || null,
    status: document.getElementById('status').textContent,
    message: (document.getElementById('markers-status') || {}).textContent })));
  out.initial = await snap();
  if (plan.openMarkers && out.initial.mode === 'play') {  // a good job plays; Markers… opens marking
    out.playState = await page.evaluate(() => ({ ready: window.armatureViewer.ready,
      bones: window.armatureViewer.boneCount, button: !document.getElementById('markers-open').hidden }));
    await page.click('#markers-open');
    await page.waitForURL(/mode=markers/);
    await page.waitForFunction(() => ['ready', 'error'].includes(document.documentElement.dataset.state),
                               null, { timeout: 120000 });
    out.reopened = await snap();
    out.location = await page.evaluate(() => location.href);
    // the user says it faces the other way: the view turns round, the job is told so
    await page.selectOption('#facing-axis', '-z');
    await page.waitForTimeout(100);
    const at = (p) => page.evaluate((q) => window.armatureViewer.toScreen(q), p);
    out.turned = { frame: await page.evaluate(() => window.armatureViewer.markers.frame),
      forced: await page.evaluate(() => window.armatureViewer.markers.forced),
      left: await at(plan.joints.LeftWrist), right: await at(plan.joints.RightWrist) };
    await page.click('[data-marker="chin"]');
    const c = await at(plan.joints.Neck);
    await page.mouse.click(c.x, c.y);
    await page.click('#submit');
    await page.waitForFunction(() => window.armatureViewer.markers.result || window.armatureViewer.markers.error,
                               null, { timeout: 300000 });
    out.after = await snap();
  } else if (out.initial.mode === 'markers' && !out.initial.error) {
    const at = (p) => page.evaluate((q) => window.armatureViewer.toScreen(q), p);
    out.screen = {};
    for (const [n, p] of Object.entries(plan.joints || {})) out.screen[n] = await at(p);
    out.steps = [];
    for (const step of plan.steps) {
      if (step.select) await page.click(`[data-marker="${step.select}"]`);
      if (step.click) {
        const s = await at(step.click);
        await page.mouse.click(s.x, s.y);
      }
      if (step.drag) {
        const a = await at(step.drag[0]), b = await at(step.drag[1]);
        await page.mouse.move(a.x, a.y);
        await page.mouse.down();
        await page.mouse.move(b.x, b.y, { steps: 10 });
        await page.mouse.up();
      }
      await page.waitForTimeout(30);
      out.steps.push(await page.evaluate(() => JSON.parse(JSON.stringify(window.armatureViewer.markers.placed))));
    }
    await page.waitForTimeout(200);
    await page.screenshot({ path: plan.shot });
    out.placed = await snap();
    await page.click('#submit');
    await page.waitForFunction(() => window.armatureViewer.markers.result || window.armatureViewer.markers.error,
                               null, { timeout: 300000 });
    await page.waitForTimeout(300);
    out.after = await snap();
    out.location = await page.evaluate(() => location.pathname + location.search);
    await page.screenshot({ path: plan.doneShot });
  }
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(out));
"""


#: Y-up, facing +Z, metres -> Z-up, facing -X, centimetres: the page must turn the file
#: front-on by the frame it reads (the job's, else the surface's), not by glTF's convention.
TURN = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]) * 100.0


def _mannequin(turned: bool = False):
    """(joints in the file's coordinates, height, PLY bytes) of a generated mannequin."""
    import trimesh

    from armature.synthetic.mannequin import make_mannequin

    m = make_mannequin("a", target_vertices=3000, resolution=100)
    R = TURN if turned else np.eye(3)
    V = m.vertices @ R.T
    buf = io.BytesIO()
    trimesh.Trimesh(V, m.faces, process=False).export(buf, file_type="ply")
    joints = {k: (R @ v).tolist() for k, v in m.joints.items()}
    return joints, float(np.ptp(m.vertices[:, 1]) * abs(np.linalg.det(R)) ** (1 / 3)), buf.getvalue()


def _set_quality(settings, job_id: str, verdict: str, reason: str) -> None:
    """Write the verdict into the stored job result through the real DB layer."""
    from app.db.models import Job
    from app.db.session import session_scope

    with session_scope(settings.resolved_database_url) as s:
        job = s.get(Job, job_id)
        job.result = {**(job.result or {}), "quality": {"verdict": verdict, "reason": reason}}
        s.commit()


def _set_unusable(settings, job_id: str) -> None:
    """The job failed as an ``unusable`` verdict fails it (issue 24 part 1): no result, no
    artifacts, a problem naming the markers that would settle it — written through the
    real DB layer."""
    from app import jobs as Jb
    from app.db.models import Job
    from app.db.session import session_scope

    with session_scope(settings.resolved_database_url) as s:
        job = s.get(Job, job_id)
        job.status, job.finished_at, job.stage, job.dedupe_key = "failed", Jb.utcnow(), "failed", None
        job.result, job.artifacts = None, {}
        job.error = {"type": "tag:armature,2026:problem:skeleton-unusable", "title": "Unusable skeleton",
                     "status": 422, "detail": "the readings contradict each other: place the "
                                              "groin, knee and wrist markers",
                     "quality": {"verdict": "unusable", "reason": "the readings contradict "
                                                                 "each other"}}
        s.commit()


def _run_driver(plan: dict) -> subprocess.Popen:
    env = dict(os.environ, ARMATURE_NODE_MODULES=str(node_modules_dir()), CHROMIUM=CHROMIUM)
    return subprocess.Popen(["node", "--input-type=module", "-e", DRIVER, json.dumps(plan)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)


def _run_new_jobs(settings, known: set[str], proc: subprocess.Popen, deadline: float) -> list[str]:
    """While the page runs: execute each skeleton job it submits (there is no worker)."""
    from app.db.models import Job
    from app.db.session import session_scope
    from workers.tasks import execute

    ran = []
    while proc.poll() is None and time.time() < deadline:
        with session_scope(settings.resolved_database_url) as s:
            new = [j.id for j in s.query(Job).filter(Job.status == "queued") if j.id not in known]
        for jid in new:
            known.add(jid)
            ran.append(jid)
            execute(jid, settings)
        time.sleep(0.2)
    return ran


@needs_browser
@pytest.mark.parametrize("verdict", ["check", "unusable"])
def test_markers_placed_in_the_browser_make_the_new_skeleton(tmp_path, verdict):
    """check: a succeeded job with its skeleton shown; unusable: a failed job with no
    skeleton and no frame of its own (the mesh GLB's surface reading turns it front-on)."""
    from workers.tasks import execute

    J, height, ply = _mannequin(turned=True)
    settings = Settings(data_dir=tmp_path / "var", api_keys=[KEY1])
    app = create_app(settings)
    with Server(app) as srv:
        with httpx.Client(base_url=srv.http, headers={"X-API-Key": KEY1}, timeout=120) as c:
            job = c.post("/v1/skeletons", files={"mesh": ("mannequin.ply", ply)}).json()
            if verdict == "check":
                assert execute(job["id"], settings) == "succeeded"
                _set_quality(settings, job["id"], "check", "the curve skeleton's reading is "
                                                           "31 % of the height away from the surface's")
            else:
                _set_unusable(settings, job["id"])
            job = c.get(f"/v1/skeletons/{job['id']}").json()
        mid_thigh = ((np.array(J["LeftHip"]) + np.array(J["LeftKnee"])) / 2).tolist()
        plan = {
            "url": f"{srv.http}/v1/view?skeleton={job['id']}#key={KEY1}",
            "joints": {n: J[n] for n in ("Head", "Hips", "LeftKnee", "LeftWrist", "RightWrist")},
            "shot": str(tmp_path / f"markers-{verdict}-placed.png"),
            "doneShot": str(tmp_path / f"markers-{verdict}-new-skeleton.png"),
            "steps": [
                {"select": "chin", "click": J["Neck"]},
                {"select": "left_wrist", "click": J["LeftWrist"]},
                {"select": "left_elbow", "click": J["LeftElbow"]},
                {"select": "groin", "click": J["Hips"]},
                # the knee first put on the thigh, then dragged onto the knee
                {"select": "left_knee", "click": mid_thigh},
                {"drag": [mid_thigh, J["LeftKnee"]]},
            ],
        }
        proc = _run_driver(plan)
        ran = _run_new_jobs(settings, {job["id"]}, proc, time.time() + 400)
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 0, stderr.decode(errors="replace")[-3000:]
        out = json.loads(stdout)
        print("marker screenshots:", plan["shot"], plan["doneShot"])
        assert out["errors"] == [], out["errors"]
        init = out["initial"]
        assert init["mode"] == "markers", init  # the check verdict opened marker mode
        assert init["markers"]["quality"]["verdict"] == verdict
        if verdict == "check":
            assert init["markers"]["frame"]["source"] == "skeleton job"
            assert init["markers"]["skeleton"] is not None  # the current skeleton is shown
        else:  # no skeleton to show; turned front-on by the surface's own reading
            assert init["markers"]["jobStatus"] == "failed"
            assert init["markers"]["frame"]["source"].startswith("surface cues")
            assert init["markers"]["skeleton"] is None
            # the problem's "place the groin, knee and wrist markers", highlighted
            assert init["markers"]["suggested"] == ["left_wrist", "groin", "left_knee",
                                                    "right_wrist", "right_knee"]
        assert init["markers"]["frame"]["up"] == [0, 0, 1]  # Z-up, facing -X (TURN)
        assert init["markers"]["frame"]["forward"] == [-1, 0, 0]
        sc = out["screen"]  # front-on: head above hips, the character's left on our right
        assert sc["Head"]["y"] < sc["Hips"]["y"] < sc["LeftKnee"]["y"]
        assert sc["RightWrist"]["x"] < sc["Hips"]["x"] < sc["LeftWrist"]["x"]
        assert abs(sc["Head"]["x"] - sc["Hips"]["x"]) < 5

        # every step did what it says: symmetry placed the partner, the drag moved the knee
        steps = out["steps"]
        assert set(steps[1]) == {"chin", "left_wrist", "right_wrist"}
        assert np.linalg.norm(np.subtract(steps[4]["left_knee"], mid_thigh)) < 0.02 * height
        placed = out["placed"]["markers"]["placed"]
        assert sorted(placed) == sorted(["chin", "groin", "left_wrist", "right_wrist",
                                         "left_elbow", "right_elbow", "left_knee",
                                         "right_knee"])
        # each marker sits in the middle of the limb at the clicked joint (the truth)
        truth = {"chin": "Neck", "groin": "Hips", "left_wrist": "LeftWrist",
                 "right_wrist": "RightWrist", "left_elbow": "LeftElbow",
                 "right_elbow": "RightElbow", "left_knee": "LeftKnee", "right_knee": "RightKnee"}
        to_truth = {k: float(np.linalg.norm(np.subtract(placed[k], J[v]))) / height
                    for k, v in truth.items()}
        print("marker to mannequin joint, % of height:",
              {k: round(100 * v, 2) for k, v in to_truth.items()})
        # (the surface hit itself would be 1.4-6 % off: wrist, neck and pelvis radii)
        assert max(to_truth.values()) < 0.01, to_truth

        # the new job: same upload, these markers, finished, shown in the page
        assert len(ran) == 1, ran
        after = out["after"]["markers"]
        assert after["error"] is None and after["result"]["status"] == "succeeded", after
        new_id = after["result"]["id"]
        assert new_id == ran[0] and out["location"].startswith(f"/v1/view?skeleton={new_id}")
        with httpx.Client(base_url=srv.http, headers={"X-API-Key": KEY1}, timeout=60) as c:
            new = c.get(f"/v1/skeletons/{new_id}").json()
            rep = c.get(f"/v1/skeletons/{new_id}/report.json").json()
        assert new["input"] == job["input"]
        sent = after["submitted"]["markers"]
        assert set(sent) == set(placed)
        assert new["parameters"]["markers"] == {k.replace("_", ""): v for k, v in sent.items()}
        joints = rep["joints"]
        assert after["result"]["joints"] == joints  # the page shows the new skeleton
        dist = {}
        for k, v in truth.items():
            d = np.subtract(joints[v], sent[k])
            if k == "chin":  # the chin gives the neck its height only (up: +Z)
                d = d[2:3]
            dist[k] = float(np.linalg.norm(d)) / height
        print("new joint to its marker, % of height:",
              {k: round(100 * v, 3) for k, v in dist.items()})
        assert max(dist.values()) < 0.01, dist
        # ... and so within 1 % of the mannequin's joints where the clicks were made
        end_to_end = {}
        for k, v in truth.items():
            d = np.subtract(joints[v], J[v])
            end_to_end[k] = float(np.linalg.norm(d[2:3] if k == "chin" else d)) / height
        print("new joint to the clicked mannequin joint, % of height:",
              {k: round(100 * v, 3) for k, v in end_to_end.items()})
        assert max(end_to_end.values()) < 0.01, end_to_end
        # the key never went into a URL; every API request carried it as a header
        for r in out["requests"]:
            assert KEY1 not in r["url"], r
            if "/v1/skeletons" in r["url"]:
                assert r["key"] == KEY1, r
        assert any(r["method"] == "POST" and r["url"].endswith("/v1/skeletons")
                   for r in out["requests"])
    from PIL import Image

    img = np.asarray(Image.open(plan["shot"]).convert("RGB"), dtype=np.int16)
    assert img.shape[:2] == (760, 1100)
    assert (img.mean(axis=2) > 140).mean() > 0.02, "the mesh is on screen"


@needs_browser
def test_a_good_job_plays_and_its_markers_button_opens_marking(tmp_path):
    """A good verdict plays; Markers… opens marking; up/facing set by hand turn the view
    and are sent with the markers."""
    from workers.tasks import execute

    J, _, ply = _mannequin()
    settings = Settings(data_dir=tmp_path / "var", api_keys=[KEY1])
    with Server(create_app(settings)) as srv:
        with httpx.Client(base_url=srv.http, headers={"X-API-Key": KEY1}, timeout=120) as c:
            job = c.post("/v1/skeletons", files={"mesh": ("mannequin.ply", ply)}).json()
            assert execute(job["id"], settings) == "succeeded"
        _set_quality(settings, job["id"], "good", "")
        plan = {"url": f"{srv.http}/v1/view?skeleton={job['id']}#key={KEY1}",
                "openMarkers": True, "steps": [],
                "joints": {n: J[n] for n in ("Neck", "LeftWrist", "RightWrist")}}
        proc = _run_driver(plan)
        ran = _run_new_jobs(settings, {job["id"]}, proc, time.time() + 400)
        stdout, stderr = proc.communicate(timeout=300)
        with httpx.Client(base_url=srv.http, headers={"X-API-Key": KEY1}, timeout=60) as c:
            new = c.get(f"/v1/skeletons/{ran[0]}").json() if ran else None
    assert proc.returncode == 0, stderr.decode(errors="replace")[-3000:]
    out = json.loads(stdout)
    assert out["errors"] == [], out["errors"]
    assert out["initial"]["mode"] == "play", out["initial"]
    assert out["playState"] == {"ready": True, "bones": 17, "button": True}
    assert out["reopened"]["mode"] == "markers" and out["reopened"]["error"] is None
    assert out["reopened"]["markers"]["quality"]["verdict"] == "good"
    assert out["location"].endswith(f"mode=markers#key={KEY1}")  # the key stays in the fragment
    turned = out["turned"]
    assert turned["frame"]["forward"] == [0, 0, -1] and turned["frame"]["up"] == [0, 1, 0]
    assert turned["forced"] == {"up": "+y", "forward": "-z"}
    assert turned["left"]["x"] < turned["right"]["x"]  # seen from behind now
    assert out["after"]["markers"]["result"]["status"] == "succeeded", out["after"]
    assert len(ran) == 1 and new["parameters"]["up"] == "+y" and new["parameters"]["forward"] == "-z"
    assert new["result"]["forward"]["axis"] == "-z"
    assert list(new["parameters"]["markers"]) == ["chin"]
    for r in out["requests"]:
        assert KEY1 not in r["url"], r


GT_NAMES = {"chin": "Neck", "groin": "Hip", "left_wrist": "LWrist", "right_wrist": "RWrist",
            "left_elbow": "LElbow", "right_elbow": "RElbow", "left_knee": "LKnee",
            "right_knee": "RKnee"}
CANONICAL = {"chin": "Neck", "groin": "Hips", "left_wrist": "LeftWrist",
             "right_wrist": "RightWrist", "left_elbow": "LeftElbow", "right_elbow": "RightElbow",
             "left_knee": "LeftKnee", "right_knee": "RightKnee"}


@needs_browser
@pytest.mark.shared
@pytest.mark.parametrize("case", ["cases/cesiumman", "cases/quaternius_adventurer",
                                  "dev/cases/mixamo_custom_chibi_warrior"])
def test_markers_on_artist_meshes_land_near_the_artists_joints(shared_data, tmp_path, case):
    """Artist meshes (Z-up; open and multi-piece; a low-poly chibi): clicks at the artist's
    own joints, with symmetry for the right side, make markers near those joints, and the
    new skeleton's marked joints sit on the markers."""
    from workers.tasks import execute

    d = shared_data / case
    gt = json.loads((d / "gt.json").read_text())
    mesh = next(p for p in sorted(d.glob("mesh.*")))
    G, height = gt["joints"], float(gt["height"])
    up = "xyz".index(gt.get("up", "+y")[1])
    settings = Settings(data_dir=tmp_path / "var", api_keys=[KEY1])
    with Server(create_app(settings)) as srv:
        with httpx.Client(base_url=srv.http, headers={"X-API-Key": KEY1}, timeout=120) as c:
            job = c.post("/v1/skeletons", files={"mesh": (mesh.name, mesh.read_bytes())}).json()
            status = execute(job["id"], settings)
            if status == "succeeded":
                _set_quality(settings, job["id"], "check", "generated for the test")
            else:
                _set_unusable(settings, job["id"])
        plan = {"url": f"{srv.http}/v1/view?skeleton={job['id']}#key={KEY1}",
                "shot": str(tmp_path / "placed.png"), "doneShot": str(tmp_path / "done.png"),
                "steps": [{"select": k, "click": G[GT_NAMES[k]]}
                          for k in ("chin", "left_wrist", "left_elbow", "groin", "left_knee")]}
        proc = _run_driver(plan)
        _run_new_jobs(settings, {job["id"]}, proc, time.time() + 400)
        stdout, stderr = proc.communicate(timeout=60)
        assert proc.returncode == 0, stderr.decode(errors="replace")[-3000:]
        out = json.loads(stdout)
        print(case, "screenshots:", plan["shot"], plan["doneShot"])
        assert out["errors"] == [], out["errors"]
        placed = out["placed"]["markers"]["placed"]
        assert len(placed) == 8, placed
        to_gt = {}
        for k, g in GT_NAMES.items():
            dv = np.subtract(placed[k], G[g])
            to_gt[k] = float(np.linalg.norm(dv[up:up + 1] if k == "chin" else dv)) / height
        print(case, "marker to the artist's joint, % of height:",
              {k: round(100 * v, 2) for k, v in to_gt.items()})
        after = out["after"]["markers"]
        assert after["result"] and after["result"]["status"] == "succeeded", after
        joints = after["result"]["joints"]
        sent = after["submitted"]["markers"]
        dist = {}
        for k, j in CANONICAL.items():
            dv = np.subtract(joints[j], sent[k])
            dist[k] = float(np.linalg.norm(dv[up:up + 1] if k == "chin" else dv)) / height
        print(case, "new joint to its marker, % of height:",
              {k: round(100 * v, 3) for k, v in dist.items()})
        assert max(dist.values()) < 0.01, dist
        # the clicked side lands in its limb, near the artist's joint; the mirrored side
        # as near as the character is symmetric
        clicked = [k for k in to_gt if not k.startswith("right")]
        assert max(to_gt[k] for k in clicked) < 0.03, to_gt
        assert max(to_gt.values()) < 0.05, to_gt
