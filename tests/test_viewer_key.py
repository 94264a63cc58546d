"""The viewer never sends the API key to another origin (issue 25, class 4), in headless
Chromium: a same-origin .gltf whose buffer lives on another origin is loaded with the key
in the page's fragment; the page's own server gets the key with the model request, the
other origin never sees it (not as X-API-Key, nor announced in a CORS preflight). The
server side (``src`` read as a browser reads it) is tested in test_bad_input_api.py."""

from __future__ import annotations

import base64
import json

import numpy as np
from fastapi import FastAPI, Request
from fastapi.responses import Response

from tests.test_viewer import (
    BROWSER_LAUNCH,
    BROWSER_REQUIRE,
    CHROMIUM,
    Server,
    make_app,
    needs_browser,
)

KEY = "viewer-key-0123456789"

#: Open the page, wait for the viewer to be ready or to fail, report its state and errors.
DRIVER = BROWSER_REQUIRE + "const [url] = process.argv.slice(1);\n" + BROWSER_LAUNCH + r"""
try {
  const page = await browser.newPage();
  page.on('pageerror', (e) => errors.push('pageerror: ' + e.message));
  page.on('requestfailed', (r) => errors.push('requestfailed: ' + r.url()));
  page.on('request', (r) => errors.push('request: ' + r.url()));
  await page.goto(url, { waitUntil: 'load' });
  await page.waitForFunction(() => ['ready', 'error'].includes(document.documentElement.dataset.state),
                             null, { timeout: 60000 });
  out.initial = await page.evaluate(() => JSON.parse(JSON.stringify(window.armatureViewer)));
} finally {
  await browser.close();
}
process.stdout.write(JSON.stringify(out));
"""


def run_page(url: str) -> dict:
    import os
    import subprocess

    from armature.rig.validate import node_modules_dir

    env = dict(os.environ, ARMATURE_NODE_MODULES=str(node_modules_dir()), CHROMIUM=CHROMIUM)
    proc = subprocess.run(["node", "--input-type=module", "-e", DRIVER, url],
                          capture_output=True, timeout=180, env=env, check=False)
    assert proc.returncode == 0, proc.stderr.decode(errors="replace")[-2000:]
    return json.loads(proc.stdout)


def _gltf(buffer_uri: str) -> bytes:
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    return json.dumps({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": buffer_uri, "byteLength": len(tri)}],
        "bufferViews": [{"buffer": 0, "byteLength": len(tri)}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0}).encode(), tri


@needs_browser
def test_the_key_goes_to_this_origin_only():
    seen_other: list[dict] = []
    other = FastAPI()

    @other.api_route("/buffer.bin", methods=["GET", "OPTIONS"])
    def buffer(request: Request):
        seen_other.append({k.lower(): v for k, v in request.headers.items()})
        tri = _gltf("")[1]
        return Response(tri, media_type="application/octet-stream",
                        headers={"Access-Control-Allow-Origin": "*",
                                 "Access-Control-Allow-Headers": "*"})

    seen_here: list[dict] = []
    with Server(other) as other_base:
        doc, _ = _gltf(f"{other_base}/buffer.bin")
        app = make_app()

        @app.get("/test/scene.gltf")
        def scene(request: Request):
            seen_here.append({k.lower(): v for k, v in request.headers.items()})
            return Response(doc, media_type="model/gltf+json")

        with Server(app) as base:
            out = run_page(f"{base}/v1/view?src=/test/scene.gltf#key={KEY}")
    assert seen_here and seen_here[0].get("x-api-key") == KEY, seen_here
    assert seen_other, "the model's buffer was never requested: the test proves nothing"
    for h in seen_other:
        assert "x-api-key" not in h and KEY not in json.dumps(h), h
        assert "x-api-key" not in h.get("access-control-request-headers", "").lower(), h
    assert out["initial"]["ready"], out


@needs_browser
def test_a_src_on_another_origin_is_refused_by_the_page_too():
    """Even if a page were served with another origin's src (not by this server, which
    answers 422), the viewer does not request it."""
    app = make_app()
    from app.api.routes import view

    with Server(app) as base:
        real = view.glb_url
        try:  # what an older server, or a proxy rewriting the page, might hand the viewer
            view.glb_url = lambda *a: "//127.0.0.1:9/evil.glb"
            out = run_page(f"{base}/v1/view?src=/x.glb#key={KEY}")
        finally:
            view.glb_url = real
    assert out["initial"]["ready"] is False
    assert "only a path on this server" in out["initial"]["error"], out["initial"]
    assert not any("127.0.0.1:9" in e for e in out["errors"]), out


def test_fixture_is_self_consistent():
    doc, tri = _gltf("data:application/octet-stream;base64," + base64.b64encode(b"x").decode())
    assert json.loads(doc)["buffers"][0]["byteLength"] == len(tri) == 36
