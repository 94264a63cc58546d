// Armature viewer: a skinned, animated glTF (from the Armature API) in three.js.
// Controls: play/pause, scrub, skeleton on/off, playback frame rate, the motion menu (a
// skeleton job: the clips of GET /v1/clips); ?live=MOTION replays a
// recording through WS /v1/live and poses the character live. ?skeleton=ID first reads the
// job (waiting while it runs): a failed job, a quality verdict of check/unusable, or
// ?mode=markers opens marker placement (markers.js) instead of playing. State for tests and
// scripts is on window.armatureViewer and <html data-state="loading|ready|error">.
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { startMarkers } from './markers.js';

const config = JSON.parse(document.getElementById('armature-config').textContent);
const $ = (id) => document.getElementById(id);
const status = $('status');
const state = {
  ready: false, error: null, src: config.src, clipDuration: 0, clipName: null,
  boneCount: 0, jointNames: [], frameCount: 0, nativeFps: 0, fps: 0, playing: false,
  time: 0, renders: 0, vertexCount: 0, mode: 'play',
};
window.armatureViewer = state;

function fail(message) {
  state.error = String(message);
  document.documentElement.dataset.state = 'error';
  status.textContent = 'Error: ' + state.error;
  status.className = 'error';
}
window.addEventListener('error', (e) => fail(e.message || e));
window.addEventListener('unhandledrejection', (e) => fail(e.reason && e.reason.message || e.reason));

const stage = $('stage');
const renderer = new THREE.WebGLRenderer({ antialias: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
stage.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1d2024);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404048, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 1000);
const controls = new OrbitControls(camera, renderer.domElement);

function resize() {
  const w = stage.clientWidth || 1, h = stage.clientHeight || 1;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();

let mixer = null, action = null, clip = null, helper = null, last = performance.now();
let rootBone = null, lastRoot = null;
const followBox = $('follow');

// Follow: move the camera with the root bone so a travelling character stays in view.
function follow() {
  if (!rootBone || !lastRoot) return;
  const now = rootBone.getWorldPosition(new THREE.Vector3());
  if (followBox.checked) {
    const d = now.clone().sub(lastRoot);
    camera.position.add(d);
    controls.target.add(d);
  }
  lastRoot = now;
}
const scrub = $('scrub'), frameLabel = $('frame'), playBtn = $('play');

function frameOf(t) { return state.nativeFps ? Math.round(t * state.nativeFps) : 0; }
function showTime() {
  scrub.value = String(state.time);
  frameLabel.textContent = clip
    ? `frame ${frameOf(state.time) + 1} / ${state.frameCount}  ${state.time.toFixed(2)} s`
    : 'no animation';
}
function setTime(t) {
  if (!clip) return;
  const d = clip.duration;
  state.time = d > 0 ? ((t % d) + d) % d : 0;
  // Shown at the chosen frame rate: the pose is sampled on that frame grid.
  const shown = state.fps > 0 ? Math.floor(state.time * state.fps + 1e-6) / state.fps : state.time;
  action.time = Math.min(shown, d);
  mixer.update(0);
  showTime();
}
function setPlaying(p) {
  state.playing = !!p && !!clip;
  playBtn.textContent = state.playing ? 'Pause' : 'Play';
}

playBtn.addEventListener('click', () => setPlaying(!state.playing));
scrub.addEventListener('input', () => { setPlaying(false); setTime(parseFloat(scrub.value)); });
$('skeleton').addEventListener('change', (e) => { if (helper) helper.visible = e.target.checked; });
$('fps').addEventListener('change', (e) => { state.fps = parseFloat(e.target.value) || state.nativeFps; setTime(state.time); });
window.addEventListener('keydown', (e) => { if (e.code === 'Space') { e.preventDefault(); setPlaying(!state.playing); } });

state.play = () => setPlaying(true);
state.pause = () => setPlaying(false);
state.seek = (t) => { setPlaying(false); setTime(t); };

function frame(now) {
  const dt = Math.min((now - last) / 1000, 0.25);
  last = now;
  if (state.playing) setTime(state.time + dt);
  follow();
  controls.update();
  for (const hook of frameHooks) hook();
  renderer.render(scene, camera);
  state.renders += 1;
  if (!state.ready && state.renders > 1 && !state.error && loaded) {
    const gl = renderer.getContext();
    if (gl && !gl.isContextLost()) {
      state.ready = true;
      document.documentElement.dataset.state = 'ready';
      if (state.mode === 'play') status.textContent = `${state.boneCount} bones` + (clip ? `, ${state.frameCount} frames at ${state.nativeFps.toFixed(1)} fps` : '');
    }
  }
  requestAnimationFrame(frame);
}
let loaded = false;
const frameHooks = [];

// The character's facing in the shown pose: forward = left × up, with "left" from the
// hip (else shoulder) joints named Left*/Right* — the camera is put in front of it.
function facing(bones) {
  const byName = (n) => bones.find((b) => b.name === n);
  for (const [l, r] of [['LeftHip', 'RightHip'], ['LeftShoulder', 'RightShoulder']]) {
    const bl = byName(l), br = byName(r);
    if (!bl || !br) continue;
    const left = bl.getWorldPosition(new THREE.Vector3()).sub(br.getWorldPosition(new THREE.Vector3()));
    left.y = 0;
    if (left.lengthSq() < 1e-12) continue;
    return left.normalize().cross(new THREE.Vector3(0, 1, 0)).normalize();
  }
  return new THREE.Vector3(0, 0, 1);
}

function frameCamera(object, bones) {
  const box = new THREE.Box3().setFromObject(object, true);  // precise: the skinned pose
  const size = box.getSize(new THREE.Vector3()), center = box.getCenter(new THREE.Vector3());
  const radius = Math.max(size.length() / 2, 1e-6);
  const dist = radius / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2));
  camera.near = dist / 100; camera.far = dist * 100; camera.updateProjectionMatrix();
  const fwd = facing(bones);
  const side = new THREE.Vector3(0, 1, 0).cross(fwd);
  const dir = fwd.clone().add(side.multiplyScalar(0.35)).add(new THREE.Vector3(0, 0.2, 0)).normalize();
  camera.position.copy(center).add(dir.multiplyScalar(dist));
  controls.target.copy(center);
  sun.position.copy(center).add(new THREE.Vector3(1, 2, 0).add(fwd.clone().multiplyScalar(3)).multiplyScalar(radius));
  const grid = new THREE.GridHelper(radius * 4, 20, 0x555a60, 0x3a3e44);
  grid.position.set(center.x, box.min.y, center.z);
  scene.add(grid);
  return grid;
}

const loader = new GLTFLoader();
const key = new URLSearchParams(location.hash.slice(1)).get('key');
// The API key goes with one request only: ours, for the model, to this page's origin, with
// no redirect followed (fetch keeps custom headers across one). The loader itself gets no
// header, so nothing the model refers to carries the key anywhere.
const sameOrigin = (u) => { try { return new URL(u, location.href).origin === location.origin; } catch { return false; } };
function loadModel(src, onLoad, onError) {
  if (!sameOrigin(src)) { onError(new Error('only a path on this server is loaded')); return; }
  const url = new URL(src, location.href);
  fetch(url, { headers: key ? { 'X-API-Key': key } : {}, credentials: 'same-origin', redirect: 'error' })
    .then((r) => { if (!r.ok) throw new Error(`${r.status} ${r.statusText}`); return r.arrayBuffer(); })
    .then((buf) => loader.parse(buf, new URL('./', url).href, onLoad, onError))
    .catch(onError);
}
// The shown model: replaced when another motion is picked from the menu.
let current = null;
function clearModel() {
  if (!current) return;
  if (mixer) mixer.stopAllAction();
  for (const o of [current.root, current.helper, current.grid]) if (o) scene.remove(o);
  current.root.traverse((o) => {
    if (o.geometry) o.geometry.dispose();
    if (o.material) [].concat(o.material).forEach((m) => m.dispose());
  });
  current = null; mixer = null; action = null; clip = null; helper = null;
  rootBone = null; lastRoot = null; loaded = false;
  Object.assign(state, { ready: false, clipDuration: 0, clipName: null, frameCount: 0,
    nativeFps: 0, fps: 0, time: 0, boneCount: 0, jointNames: [], vertexCount: 0 });
  setPlaying(false);
  scrub.disabled = true; playBtn.disabled = true; $('fps').disabled = true;
}

function showModel(src) {
  clearModel();
  state.src = src;
  document.documentElement.dataset.state = 'loading';
  status.className = '';
  status.textContent = 'Loading ' + src + ' …';
  loadModel(src, (gltf) => {
  if (state.src !== src) return;  // another motion was picked meanwhile
  const root = gltf.scene;
  if (config.up === 'z') root.rotation.x = -Math.PI / 2;  // show a Z-up mesh upright
  scene.add(root);
  let skinned = null;
  root.traverse((o) => {
    if (o.isSkinnedMesh) {
      if (!skinned) skinned = o;
      o.frustumCulled = false;  // its bind-pose bounds do not follow the animation
    }
  });
  if (skinned) {
    state.boneCount = skinned.skeleton.bones.length;
    state.jointNames = skinned.skeleton.bones.map((b) => b.name);
    state.vertexCount = skinned.geometry.attributes.position.count;
  }
  helper = new THREE.SkeletonHelper(root);
  helper.material.depthTest = false;
  helper.visible = $('skeleton').checked;
  scene.add(helper);
  rootBone = skinned ? skinned.skeleton.bones.find((b) => !b.parent || !b.parent.isBone) : null;
  if (gltf.animations.length) {
    clip = gltf.animations[0];
    mixer = new THREE.AnimationMixer(root);
    action = mixer.clipAction(clip);
    action.play();
    const n = Math.max(...clip.tracks.map((t) => t.times.length));
    state.clipDuration = clip.duration;
    state.clipName = clip.name;
    state.frameCount = n;
    state.nativeFps = clip.duration > 0 ? (n - 1) / clip.duration : 0;
    state.fps = state.nativeFps;
    scrub.max = String(clip.duration);
    scrub.step = String(state.nativeFps ? 1 / state.nativeFps : 0.01);
    const sel = $('fps');
    sel.options[0].textContent = `native (${state.nativeFps.toFixed(1)} fps)`;
    sel.options[0].value = String(state.nativeFps);
    sel.value = sel.options[0].value;
    sel.disabled = false; scrub.disabled = false; playBtn.disabled = false;
    setTime(0);
    setPlaying(config.autoplay);
  } else {
    showTime();
  }
  // Frame the first pose (a recording's root may sit far from the mesh's rest position).
  root.updateMatrixWorld(true);
  const grid = frameCamera(root, skinned ? skinned.skeleton.bones : []);
  current = { root, helper, grid };
  if (rootBone) lastRoot = rootBone.getWorldPosition(new THREE.Vector3());
  loaded = true;
  if (config.live) startLive(root, skinned ? skinned.skeleton.bones : []).catch((e) => fail(e.message || e));
  }, (err) => { if (state.src === src) fail(`could not load ${src}: ${err && err.message || err}`); });
}

// The motion menu (a skeleton job's page): no motion, the page's own motion job, and every
// clip of GET /v1/clips; picking one loads the rigged GLB playing it and keeps the choice
// in the address (the #key fragment stays where it is).
const motionSel = $('motion');
function rigUrl(motion) {
  return `/v1/skeletons/${encodeURIComponent(config.skeleton)}/rigged.glb` +
    (motion ? `?motion=${encodeURIComponent(motion)}` : '');
}
state.selectMotion = (motion) => {
  motionSel.value = motion || '';
  state.motion = motion || null;
  const q = new URLSearchParams(location.search);
  if (motion) q.set('motion', motion); else q.delete('motion');
  history.replaceState(null, '', `${location.pathname}?${q}${location.hash}`);
  showModel(rigUrl(motion));
};
async function motionMenu() {
  const add = (value, text) => { const o = document.createElement('option'); o.value = value; o.textContent = text; motionSel.appendChild(o); };
  add('', 'rest pose (no motion)');
  if (config.motion && !config.motion.startsWith('clip:')) add(config.motion, `motion job ${config.motion.slice(0, 8)}`);
  const r = await fetch('/v1/clips', { headers: key ? { 'X-API-Key': key } : {}, credentials: 'same-origin', redirect: 'error' });
  if (!r.ok) throw new Error(`${r.status} ${r.statusText}`);
  const clips = await r.json();
  for (const c of clips) {
    const kind = c.loop ? (c.in_place ? ', loop in place' : ', loop') : '';
    add(`clip:${c.name}`, `${c.title} (${c.duration_s.toFixed(1)} s${kind})`);
  }
  state.clips = clips.map((c) => c.name);
  motionSel.value = config.motion || '';
  motionSel.disabled = false;
  motionSel.addEventListener('change', () => state.selectMotion(motionSel.value));
}
state.motion = config.motion || null;
state.clips = null;
// Play mode: the motion menu (a skeleton job's page) and the model.
function startPlay() {
  if (config.skeleton && !config.live) {
    $('motion-menu').hidden = false;
    motionMenu().catch((e) => { state.clipsError = String(e.message || e); motionSel.title = 'clip list: ' + state.clipsError; });
  }
  if (!config.src) {
    document.documentElement.dataset.state = 'empty';
    status.textContent = 'Nothing to show: open /v1/view?skeleton=JOB_ID&motion=JOB_ID (or ?src=/file.glb)';
  } else {
    showModel(config.src);
  }
}
requestAnimationFrame(frame);

// -- API requests: the key (if any) as X-API-Key, to this origin only, no redirect -------
async function apiFetch(path, init = {}) {
  if (!sameOrigin(path)) throw new Error('only a path on this server is requested');
  const r = await fetch(new URL(path, location.href), { ...init, credentials: 'same-origin',
    redirect: 'error', headers: { ...(key ? { 'X-API-Key': key } : {}), ...(init.headers || {}) } });
  if (!r.ok) {
    let problem = null;
    try { problem = await r.json(); } catch { problem = null; }
    const e = new Error(problem && problem.detail ? problem.detail : `${r.status} ${r.statusText}`);
    e.status = r.status; e.problem = problem;
    throw e;
  }
  return r;
}
async function apiJson(path, init) { const r = await apiFetch(path, init); return { body: await r.json(), response: r }; }
async function loadGLB(path) {
  const buf = await (await apiFetch(path)).arrayBuffer();
  return loader.parseAsync(buf, new URL('./', new URL(path, location.href)).href);
}
const FINISHED = ['succeeded', 'failed', 'canceled'];
/** Poll a job until it is finished (Retry-After paced); onProgress(job) in between. */
async function waitForJob(path, onProgress) {
  for (;;) {
    const { body, response } = await apiJson(path);
    if (FINISHED.includes(body.status)) return body;
    if (onProgress) onProgress(body);
    const wait = Math.min(5, Math.max(0.25, parseFloat(response.headers.get('Retry-After')) || 1));
    await new Promise((res) => setTimeout(res, wait * 1000));
  }
}
/** The job's quality verdict {verdict, reason} (result, or a failed job's problem), or null. */
function qualityOf(job) {
  const q = (job.result && job.result.quality) || (job.error && job.error.quality) || null;
  return q && typeof q.verdict === 'string' ? q : null;
}
const jobLine = (j) => `skeleton job ${j.status}` + (j.stage ? ` (${j.stage}, ${Math.round(100 * (j.progress || 0))} %)` : '');

async function start() {
  if (config.skeleton && config.mode !== 'play') {
    status.textContent = 'Reading skeleton job ' + config.skeleton + ' …';
    const job = await waitForJob(config.jobSrc, (j) => { status.textContent = jobLine(j); });
    const q = qualityOf(job);
    if (config.mode === 'markers' || job.status !== 'succeeded' || (q && q.verdict !== 'good')) {
      state.mode = 'markers';
      await startMarkers({ THREE, scene, camera, controls, renderer, stage, sun, state, status, config,
        fail, apiFetch, apiJson, loadGLB, waitForJob, qualityOf, jobLine, frameHooks, resize,
        setLoaded: () => { loaded = true; } }, job);
      return;
    }
  }
  startPlay();
  if (config.skeleton) {
    const b = $('markers-open');
    b.hidden = false;
    b.addEventListener('click', () => {
      const u = new URL(location.href);
      u.searchParams.set('mode', 'markers');
      location.assign(u.href);  // the fragment (#key=…) stays in the browser
    });
  }
}
start().catch((e) => fail(e && e.message || e));

// Live: replay motion job config.live's recording through WS /v1/live at its own rate and
// pose the character with the answers (docs/live.md); the latency is the round trip from
// sending a frame to receiving its pose.
async function startLive(model, bones) {
  const byName = new Map(bones.map((b) => [b.name, b]));
  const live = state.live = { frames: 0, sent: 0, posed: 0, skipped: 0, latencyMs: null,
    latencies: [], done: false, session: null, links: null, framed: false };
  const label = $('live');
  const r = await fetch(`/v1/live/frames?motion=${encodeURIComponent(config.live)}`,
                        { headers: key ? { 'X-API-Key': key } : {} });
  const doc = await r.json();
  if (!r.ok) throw new Error(`recording of motion ${config.live}: ${doc.detail || r.status}`);
  live.frames = doc.frames.length;
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  const q = new URLSearchParams({ skeleton: config.skeleton, format: doc.format, filter: config.filter || 'one-euro' });
  const ws = new WebSocket(`${proto}://${location.host}/v1/live?${q}`);
  const sent = new Map();
  const pct = (a, p) => { const s = [...a].sort((x, y) => x - y); return s.length ? s[Math.min(s.length - 1, Math.floor(p / 100 * s.length))] : NaN; };
  const show = () => {
    const lat = live.latencyMs == null ? '–' : live.latencyMs.toFixed(1);
    label.textContent = `live: frame ${live.posed + live.skipped}/${live.frames}, latency ${lat} ms` +
      (live.latencies.length ? ` (p50 ${pct(live.latencies, 50).toFixed(1)}, p99 ${pct(live.latencies, 99).toFixed(1)})` : '') +
      (live.skipped ? `, ${live.skipped} skipped` : '') + (live.done ? ' — done' : '');
  };
  ws.onopen = () => {
    ws.send(JSON.stringify(key ? { ...doc.start, key } : doc.start));
    const t0 = performance.now(), first = doc.frames.length ? doc.frames[0].t : 0;
    let i = 0;
    const tick = () => {
      while (i < doc.frames.length && t0 + (doc.frames[i].t - first) * 1000 <= performance.now()) {
        sent.set(i, performance.now());
        ws.send(JSON.stringify(doc.frames[i]));
        i += 1;
        live.sent = i;
      }
      if (i < doc.frames.length) setTimeout(tick, Math.max(0, t0 + (doc.frames[i].t - first) * 1000 - performance.now()));
      else ws.send(JSON.stringify({ type: 'end' }));
    };
    tick();
  };
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type === 'pose') {
      for (const [name, qv] of Object.entries(m.rotations)) {
        const b = byName.get(name);
        if (b) b.quaternion.set(qv[0], qv[1], qv[2], qv[3]);
      }
      if (rootBone) rootBone.position.set(m.root[0], m.root[1], m.root[2]);
      if (m.tracked && !live.framed) {  // face the performer, not the rest pose
        live.framed = true;
        model.updateMatrixWorld(true);
        frameCamera(model, bones);
        if (rootBone) lastRoot = rootBone.getWorldPosition(new THREE.Vector3());
      }
      live.posed += 1;
      live.skipped += (m.skipped || []).length;
      live.latencyMs = performance.now() - sent.get(m.frame);
      live.latencies.push(live.latencyMs);
      show();
    } else if (m.type === 'end') {
      live.done = true; live.session = m.session; live.links = m.links;
      show();
    } else if (m.type === 'error') {
      fail(`live: ${m.detail}`);
    }
  };
  ws.onclose = (e) => { if (!live.done && !state.error) fail(`live stream closed (${e.code}) ${e.reason}`); };
  show();
}
