"""The viewer's live mode, ``/v1/view?skeleton=ID&live=MOTION_ID``, in headless Chromium: an
uploaded recording is replayed through ``WS /v1/live`` at its own rate and the rigged
character is posed with the answers; the page shows the round-trip latency. Real service
(uvicorn on an ephemeral port, API keys), real jobs (run by the worker's task function)."""

from __future__ import annotations

import json
import os
import subprocess

import httpx
import numpy as np
import pytest

from app.main import create_app
from app.settings import Settings
from armature.rig.validate import node_modules_dir
from tests.live_support import KEY1, Server
from tests.test_viewer import BROWSER_LAUNCH, BROWSER_REQUIRE, CHROMIUM, SCREENSHOTS, needs_browser

DRIVER = BROWSER_REQUIRE + "const [url, shot, midShot] = process.argv.slice(1);\n" + BROWSER_LAUNCH + r"""
try {
  const page = await browser.newPage({ viewport: { width: 960, height: 720 } });
  page.on('pageerror', (e) => errors.push('pageerror: ' + e.message));
  page.on('console', (m) => { if (m.type() === 'error') errors.push('console: ' + m.text()); });
  page.on('response', (r) => { if (r.status() >= 400) errors.push(`http ${r.status()}: ${r.url()}`); });
  await page.goto(url, { waitUntil: 'load' });
  await page.waitForFunction(() => ['ready', 'error'].includes(document.documentElement.dataset.state),
                             null, { timeout: 120000 });
  await page.waitForFunction(() => (window.armatureViewer.live && window.armatureViewer.live.posed > 60)
                             || window.armatureViewer.error, null, { timeout: 60000 });
  out.mid = await page.evaluate(() => {
    const v = window.armatureViewer;
    return { posed: v.live.posed, label: document.getElementById('live').textContent,
             bones: v.jointNames.length };
  });
  await page.screenshot({ path: midShot });
  await page.waitForFunction(() => (window.armatureViewer.live && window.armatureViewer.live.done)
                             || window.armatureViewer.error, null, { timeout: 60000 });
  out.live = await page.evaluate(() => {
    const l = window.armatureViewer.live;
    return { frames: l.frames, sent: l.sent, posed: l.posed, skipped: l.skipped,
             latencies: l.latencies, done: l.done, session: l.session, links: l.links };
  });
  out.final = await page.evaluate(() => ({ state: document.documentElement.dataset.state,
    error: window.armatureViewer.error, label: document.getElementById('live').textContent }));
  await page.screenshot({ path: shot });
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(out));
"""


def _run_job(settings, job_id):
    from workers.tasks import execute

    assert execute(job_id, settings) == "succeeded"


@needs_browser
def test_viewer_replays_a_recording_live_and_poses_the_character(shared_data, tmp_path):
    settings = Settings(data_dir=tmp_path / "var", api_keys=[KEY1])
    app = create_app(settings)
    h = {"X-API-Key": KEY1}
    with Server(app) as srv:
        with httpx.Client(base_url=srv.http, headers=h, timeout=120) as c:
            mesh = shared_data / "cases/makehuman/mesh.ply"
            skel = c.post("/v1/skeletons", files={"mesh": (mesh.name, mesh.read_bytes())}).json()
            take = shared_data / "kinect/v2_csv/Ges01_wavehand.csv"
            mot = c.post("/v1/motions", files={"recording": (take.name, take.read_bytes())}).json()
            _run_job(settings, skel["id"])
            _run_job(settings, mot["id"])
            assert c.get(f"/v1/skeletons/{skel['id']}/rigged.glb").status_code == 200  # warm
            frames = c.get(f"/v1/live/frames?motion={mot['id']}").json()
            assert frames["format"] == "kinect-v2-csv" and len(frames["frames"]) > 100
        url = f"{srv.http}/v1/view?skeleton={skel['id']}&live={mot['id']}#key={KEY1}"
        shot = SCREENSHOTS / "viewer-live.png"
        mid = SCREENSHOTS / "viewer-live-mid.png"
        shot.parent.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, ARMATURE_NODE_MODULES=str(node_modules_dir()), CHROMIUM=CHROMIUM)
        proc = subprocess.run(["node", "--input-type=module", "-e", DRIVER, url, str(shot),
                               str(mid)], capture_output=True, timeout=300, env=env, check=False)
        assert proc.returncode == 0, proc.stderr.decode(errors="replace")[-2000:]
        out = json.loads(proc.stdout)
        assert out["errors"] == [], out["errors"]
        assert out["final"]["state"] == "ready" and out["final"]["error"] is None, out["final"]
        live = out["live"]
        n = len(frames["frames"])
        assert live["done"] and live["frames"] == n == live["sent"]
        # every frame is accounted for; under SwiftShader's rendering load the page reads
        # poses late and the server skips the frames it could not pose in time
        assert live["posed"] + live["skipped"] == n and live["posed"] >= 0.3 * n
        lat = np.array(live["latencies"])
        assert np.all(np.isfinite(lat)) and np.all(lat >= 0)
        assert "latency" in out["mid"]["label"] and "ms" in out["mid"]["label"]
        assert "done" in out["final"]["label"]
        # the session it made is the caller's, with both BVHs
        r = httpx.get(srv.http + live["links"]["retarget.bvh"], headers=h)
        assert r.status_code == 200 and r.text.startswith("HIERARCHY")
    from PIL import Image

    img = np.asarray(Image.open(mid).convert("L"), dtype=np.int16)[:-56]
    # the lit character: 2.9-4 % of a 960x720 frame with the arms down (the background,
    # the grid and the label stay under 140); none at all when it fails to load
    assert (img > 140).mean() > 0.015, "the character is on screen"


def test_live_view_poses_a_skeleton_rig_and_is_ignored_without_one():
    from fastapi.testclient import TestClient

    from tests.test_viewer import make_app

    def config(r):
        return json.loads(r.text.split('id="armature-config">')[1].split("</script>")[0])

    with TestClient(make_app()) as c:
        r = c.get("/v1/view?skeleton=s1&motion=m1&live=m-2")
        if r.status_code == 503:  # three.js not installed
            return
        cfg = config(r)
        assert cfg["live"] == "m-2" and cfg["src"] == "/v1/skeletons/s1/rigged.glb"
        assert config(c.get("/v1/view?live=abc"))["live"] is None
        assert config(c.get("/v1/view?skeleton=s1&src=/x.glb&live=abc"))["live"] is None


@pytest.mark.parametrize("bad", ["x y", "a" * 65])
def test_live_view_rejects_bad_ids(bad):
    from fastapi.testclient import TestClient

    from tests.test_viewer import make_app

    with TestClient(make_app()) as c:
        assert c.get("/v1/view", params={"skeleton": "s1", "live": bad}).status_code == 422
