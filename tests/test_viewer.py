"""The browser viewer (app/api/routes/view.py + app/static/viewer): route behaviour, and a
headless-Chromium run (Debian chromium driven by npm playwright-core) that loads a rigged,
animated GLB, waits for WebGL, checks the clip and the bones, scrubs, toggles the skeleton,
changes the frame rate and saves a screenshot; any page error fails the test."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.responses import Response
from fastapi.testclient import TestClient

from app import problems
from app.api.routes import view
from armature.rig.validate import node_modules_dir

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
HAVE_BROWSER = (shutil.which("node") is not None and node_modules_dir() is not None
                and (node_modules_dir() / "playwright-core").is_dir() and Path(CHROMIUM).exists())
needs_browser = pytest.mark.skipif(
    not HAVE_BROWSER and not os.environ.get("CI"),
    reason="chromium / playwright-core not installed (make node-deps browser)",
)
SCREENSHOTS = Path(os.environ.get("ARMATURE_SCREENSHOTS", "var/screenshots"))

#: The start of every headless-Chromium driver: playwright-core from our node_modules,
#: Debian's chromium with software WebGL; ``errors`` collects page errors, ``out`` the result.
BROWSER_REQUIRE = r"""
import { createRequire } from 'module';
const require = createRequire(process.env.ARMATURE_NODE_MODULES + '/');
const { chromium } = require('playwright-core');
"""
BROWSER_LAUNCH = r"""
const errors = [];
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM, headless: true,
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync',
         '--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
});
const out = { errors };
"""

DRIVER = BROWSER_REQUIRE + "const [url, shot] = process.argv.slice(1);\n" + BROWSER_LAUNCH + r"""
try {
  const page = await browser.newPage({ viewport: { width: 960, height: 720 } });
  page.on('pageerror', (e) => errors.push('pageerror: ' + e.message));
  page.on('console', (m) => { if (m.type() === 'error') errors.push('console: ' + m.text()); });
  page.on('requestfailed', (r) => errors.push('requestfailed: ' + r.url()));
  page.on('response', (r) => { if (r.status() >= 400) errors.push(`http ${r.status()}: ${r.url()}`); });
  await page.goto(url, { waitUntil: 'load' });
  await page.waitForFunction(() => ['ready', 'error'].includes(document.documentElement.dataset.state),
                             null, { timeout: 60000 });
  out.webgl = await page.evaluate(() => !!document.querySelector('canvas').getContext('webgl2'));
  out.initial = await page.evaluate(() => JSON.parse(JSON.stringify(window.armatureViewer)));
  // Playing advances time; pause stops it; scrub lands on a frame; skeleton toggles.
  if (out.initial.ready) {
  await page.waitForTimeout(700);
  out.playingTime = await page.evaluate(() => window.armatureViewer.time);
  await page.click('#play');
  const t1 = await page.evaluate(() => window.armatureViewer.time);
  await page.waitForTimeout(300);
  out.pausedDrift = (await page.evaluate(() => window.armatureViewer.time)) - t1;
  await page.evaluate(() => window.armatureViewer.seek(window.armatureViewer.clipDuration / 2));
  out.afterSeek = await page.evaluate(() => ({ time: window.armatureViewer.time,
    label: document.getElementById('frame').textContent }));
  await page.uncheck('#skeleton');
  await page.selectOption('#fps', '10');
  out.fpsAfter = await page.evaluate(() => window.armatureViewer.fps);
  await page.check('#skeleton');
  await page.waitForTimeout(200);
  }
  out.final = await page.evaluate(() => ({ state: document.documentElement.dataset.state,
    renders: window.armatureViewer.renders, error: window.armatureViewer.error }));
  await page.screenshot({ path: shot });
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(out));
"""


def make_app(glb: bytes | None = None) -> FastAPI:
    app = FastAPI()
    problems.install(app)
    app.include_router(view.router)
    if glb is not None:
        @app.get("/test/rigged.glb")
        def rigged():
            return Response(glb, media_type="model/gltf-binary")
    return app


class Server:
    """uvicorn on a free localhost port in a thread."""

    def __init__(self, app):
        import uvicorn

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port,
                                                    log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self):
        self.thread.start()
        deadline = time.time() + 20
        while not self.server.started:
            if time.time() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.05)
        return f"http://127.0.0.1:{self.port}"

    def __exit__(self, *exc):
        self.server.should_exit = True
        self.thread.join(10)


def run_browser(url: str, shot: Path) -> dict:
    shot.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, ARMATURE_NODE_MODULES=str(node_modules_dir()), CHROMIUM=CHROMIUM)
    proc = subprocess.run(["node", "--input-type=module", "-e", DRIVER, url, str(shot)],
                          capture_output=True, timeout=180, env=env, check=False)
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")[-2000:]
    return json.loads(proc.stdout)


def check_viewer_run(out: dict, *, bones: int, duration: float, frames: int, shot: Path):
    assert out["errors"] == [], out["errors"]
    init = out["initial"]
    assert init["ready"] and init["error"] is None, init
    assert out["webgl"] and init["renders"] > 1
    assert init["boneCount"] == bones
    assert init["clipDuration"] == pytest.approx(duration, abs=1e-3)
    assert init["frameCount"] == frames
    assert out["playingTime"] > 0.1, "autoplay advances the clock"
    assert abs(out["pausedDrift"]) < 1e-9, "pause stops the clock"
    assert out["afterSeek"]["time"] == pytest.approx(duration / 2, abs=1e-3)
    assert f"/ {frames}" in out["afterSeek"]["label"]
    assert out["fpsAfter"] == 10
    assert out["final"]["state"] == "ready" and out["final"]["error"] is None
    assert shot.stat().st_size > 5000
    # The screenshot shows the mesh: its light-grey surface is much brighter than the dark
    # background and the grid lines (both below 110 of 255).
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("L"), dtype=np.int16)[:-56]
    lit = (img > 140).mean()
    assert lit > 0.03, f"only {lit:.1%} of the canvas shows the mesh"


# -- routes ---------------------------------------------------------------------------


def test_view_page_points_at_the_rigged_glb_and_escapes_input():
    client = TestClient(make_app())
    r = client.get("/v1/view", params={"skeleton": "abc-123", "motion": "m_9"})
    if view.three_dir() is None:
        assert r.status_code == 503
        pytest.skip("three.js not installed")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    cfg = r.text.split('id="armature-config">')[1].split("</script>")[0]
    assert json.loads(cfg)["src"] == "/v1/skeletons/abc-123/rigged.glb?motion=m_9"
    assert '"three": "/v1/view/vendor/three/build/three.module.js"' in r.text
    r = client.get("/v1/view", params={"src": "/x.glb?a=</script><b>"})
    assert r.status_code == 200 and "</script><b>" not in r.text


def test_view_without_a_model_explains_itself():
    r = TestClient(make_app()).get("/v1/view")
    if view.three_dir() is None:
        pytest.skip("three.js not installed")
    assert r.status_code == 200
    cfg = r.text.split('id="armature-config">')[1].split("</script>")[0]
    assert json.loads(cfg)["src"] is None


@pytest.mark.parametrize("params", [{"skeleton": "../etc"}, {"skeleton": "a", "motion": "b c"},
                                    {"src": "//evil.example/x.glb"}, {"src": "http://x/y.glb"},
                                    {"src": "/a.glb", "up": "w"}])
def test_view_rejects_bad_parameters(params):
    r = TestClient(make_app()).get("/v1/view", params=params)
    assert r.status_code == 422
    assert r.headers["content-type"].startswith("application/problem+json")


def test_assets_and_vendor_files_are_served_and_confined():
    client = TestClient(make_app())
    r = client.get("/v1/view/assets/viewer.js")
    assert r.status_code == 200 and "armatureViewer" in r.text
    assert client.get("/v1/view/assets/..%2Fview.py").status_code == 404
    assert client.get("/v1/view/assets/missing.js").status_code == 404
    if view.three_dir() is None:
        pytest.skip("three.js not installed")
    r = client.get("/v1/view/vendor/three/build/three.module.js")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/javascript")
    assert client.get("/v1/view/vendor/three/examples/jsm/loaders/GLTFLoader.js").status_code == 200
    assert client.get("/v1/view/vendor/three/package.json").status_code == 404
    assert client.get("/v1/view/vendor/three/build/../../gltf-validator/index.js").status_code == 404


# -- headless Chromium ----------------------------------------------------------------


@needs_browser
def test_viewer_plays_a_generated_rig_in_headless_chromium():
    from armature.rig.gltf import build_glb
    from armature.rig.weights import skin_weights
    from armature.synthetic.mannequin import make_mannequin
    from tests.test_gltf_export import wave_motion
    from tests.test_rig_weights import skeleton_of_mannequin

    m = make_mannequin("a", target_vertices=2500, resolution=90)
    sk = skeleton_of_mannequin(m)
    idx, w = skin_weights(m.vertices, m.faces, sk)
    motion = wave_motion(sk, frames=90, fps=30.0)
    glb = build_glb(m.vertices, m.faces, sk, idx, w, motion=motion)
    shot = SCREENSHOTS / "viewer_mannequin.png"
    with Server(make_app(glb)) as base:
        out = run_browser(f"{base}/v1/view?src=/test/rigged.glb", shot)
    check_viewer_run(out, bones=sk.num_joints, duration=89 / 30, frames=90, shot=shot)


@needs_browser
def test_viewer_reports_a_missing_glb_as_an_error():
    with Server(make_app()) as base:
        shot = SCREENSHOTS / "viewer_missing.png"
        env = dict(os.environ, ARMATURE_NODE_MODULES=str(node_modules_dir()), CHROMIUM=CHROMIUM)
        proc = subprocess.run(["node", "--input-type=module", "-e", DRIVER,
                               f"{base}/v1/view?src=/nothing.glb", str(shot)],
                              capture_output=True, timeout=180, env=env, check=False)
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")[-2000:]
    out = json.loads(proc.stdout)
    assert out["initial"]["ready"] is False and "nothing.glb" in out["initial"]["error"]
    assert any("404" in e for e in out["errors"])


@needs_browser
@pytest.mark.shared
def test_viewer_plays_a_real_mesh_with_a_kinect_recording(shared_data):
    """MakeHuman body (shared case mesh) rigged by the whole pipeline — skeleton built from
    the mesh, bone-heat weights, the Kinect v2 recording converted and retargeted — then
    played in headless Chromium."""
    from armature.rig import rig_file
    from armature.rig.validate import validate_glb

    mesh = shared_data / "cases" / "makehuman" / "mesh.ply"
    rec = shared_data / "kinect" / "v2_csv" / "Ges01_wavehand.csv"
    rig = rig_file(mesh, motion=rec)
    glb = rig.glb_bytes()
    issues = validate_glb(glb)["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"][:5]
    frames = rig.motion.num_frames
    shot = SCREENSHOTS / "viewer_makehuman_kinect.png"
    with Server(make_app(glb)) as base:
        out = run_browser(f"{base}/v1/view?src=/test/rigged.glb", shot)
    check_viewer_run(out, bones=17, duration=(frames - 1) * rig.motion.frame_time,
                     frames=frames, shot=shot)
    assert out["initial"]["jointNames"] == list(rig.skeleton.names)


#: Open a skeleton job's page with no motion, then pick a clip from the motion menu.
MENU_DRIVER = BROWSER_REQUIRE + "const [url, pick, shot] = process.argv.slice(1);\n" + BROWSER_LAUNCH + r"""
try {
  const page = await browser.newPage({ viewport: { width: 960, height: 720 } });
  page.on('pageerror', (e) => errors.push('pageerror: ' + e.message));
  page.on('console', (m) => { if (m.type() === 'error') errors.push('console: ' + m.text()); });
  page.on('response', (r) => { if (r.status() >= 400) errors.push(`http ${r.status()}: ${r.url()}`); });
  await page.goto(url, { waitUntil: 'load' });
  const settled = () => page.waitForFunction(
    () => ['ready', 'error'].includes(document.documentElement.dataset.state), null, { timeout: 120000 });
  await settled();
  await page.waitForFunction(() => window.armatureViewer.clips !== null || window.armatureViewer.clipsError,
                             null, { timeout: 30000 });
  out.before = await page.evaluate(() => ({ clipName: window.armatureViewer.clipName,
    ready: window.armatureViewer.ready, clipsError: window.armatureViewer.clipsError || null,
    options: [...document.querySelectorAll('#motion option')].map((o) => [o.value, o.textContent]),
    disabled: document.getElementById('motion').disabled }));
  await page.selectOption('#motion', pick);
  await page.waitForFunction((p) => window.armatureViewer.src.includes(encodeURIComponent(p)), pick);
  await settled();
  out.after = await page.evaluate(() => JSON.parse(JSON.stringify(window.armatureViewer)));
  out.address = await page.evaluate(() => location.search);
  const t0 = out.after.time;
  await page.waitForTimeout(600);
  out.advanced = (await page.evaluate(() => window.armatureViewer.time)) !== t0;
  await page.screenshot({ path: shot });
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(out));
"""


@needs_browser
def test_viewer_offers_the_clips_in_a_menu_for_a_skeleton_job(tmp_path):
    """Issue 23: the real app's viewer page of a skeleton job lists every built-in clip
    (GET /v1/clips) in its motion menu; picking the walk loop loads the rigged GLB playing
    it, in headless Chromium."""
    import io

    import trimesh

    from app.main import create_app
    from app.settings import Settings
    from armature.clips import library
    from armature.synthetic.mannequin import make_mannequin
    from workers.tasks import execute

    settings = Settings(data_dir=tmp_path / "var")
    m = make_mannequin("a", target_vertices=2500, resolution=90)
    ply = io.BytesIO()
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(ply, file_type="ply")
    app = create_app(settings)
    with TestClient(app) as client:
        s = client.post("/v1/skeletons", files={"mesh": ("body.ply", ply.getvalue())})
        assert s.status_code == 202, s.text
        sid = s.json()["id"]
        assert execute(sid, settings) == "succeeded"
    clips = library()
    shot = SCREENSHOTS / "viewer_clip_menu.png"
    env = dict(os.environ, ARMATURE_NODE_MODULES=str(node_modules_dir()), CHROMIUM=CHROMIUM)
    with Server(create_app(settings)) as base:
        proc = subprocess.run(["node", "--input-type=module", "-e", MENU_DRIVER,
                               f"{base}/v1/view?skeleton={sid}", "clip:walk_loop", str(shot)],
                              capture_output=True, timeout=300, env=env, check=False)
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")[-2000:]
    out = json.loads(proc.stdout)
    assert out["errors"] == [], out["errors"]
    before = out["before"]
    assert before["ready"] and before["clipName"] is None and not before["disabled"], before
    values = [v for v, _ in before["options"]]
    assert values == [""] + [f"clip:{n}" for n in clips], values
    labels = dict(before["options"])
    assert "loop in place" in labels["clip:walk_loop_inplace"]
    after = out["after"]
    loop = clips["walk_loop"].info()
    assert after["ready"] and after["error"] is None and after["clipName"] == "walk_loop", after
    assert after["frameCount"] == loop["frames"]
    assert after["clipDuration"] == pytest.approx((loop["frames"] - 1) / loop["fps"], abs=1e-3)
    assert after["motion"] == "clip:walk_loop" and "motion=clip%3Awalk_loop" in out["address"]
    assert out["advanced"], "the picked clip plays"
