// Marker placement (issue 24): the job's uploaded mesh (GET /v1/skeletons/ID/mesh.glb, in
// the mesh's own coordinates, so a picked point is what `markers` takes) shown front-on —
// turned so that the skeleton's up is the screen's up and its facing looks at the camera —
// with the job's skeleton over it. The user picks chin, groin, wrists, elbows and knees;
// a click is ray-cast onto the surface and moved to the middle of the limb along the ray
// (the midpoint of where the ray enters and leaves it): the core snaps a marked joint to
// its point as given (armature.skeleton.markers), so the point sent must already be
// inside. Markers can be dragged; with symmetry on, a left/right marker's partner follows,
// mirrored across the character's sagittal plane and centred in its own limb. Submit posts
// a new skeleton job on the same upload (POST /v1/skeletons, mesh_from=ID), polls it and
// shows its skeleton. State for tests: window.armatureViewer.markers.

/** The markers, in the order a click places them (the active one moves on to the next
 * unplaced one). joint: the canonical joint it pins; mirror: its partner. */
export const MARKERS = [
  { name: 'chin', label: 'Chin', joint: 'Neck' },
  { name: 'left_wrist', label: 'Left wrist', joint: 'LeftWrist', mirror: 'right_wrist' },
  { name: 'left_elbow', label: 'Left elbow', joint: 'LeftElbow', mirror: 'right_elbow' },
  { name: 'groin', label: 'Groin', joint: 'Hips' },
  { name: 'left_knee', label: 'Left knee', joint: 'LeftKnee', mirror: 'right_knee' },
  { name: 'right_wrist', label: 'Right wrist', joint: 'RightWrist', mirror: 'left_wrist' },
  { name: 'right_elbow', label: 'Right elbow', joint: 'RightElbow', mirror: 'left_elbow' },
  { name: 'right_knee', label: 'Right knee', joint: 'RightKnee', mirror: 'left_knee' },
];
const BY_NAME = new Map(MARKERS.map((m) => [m.name, m]));
const BONES = [['Hips', 'Spine'], ['Spine', 'Chest'], ['Chest', 'Neck'], ['Neck', 'Head'],
  ['Chest', 'LeftShoulder'], ['LeftShoulder', 'LeftElbow'], ['LeftElbow', 'LeftWrist'],
  ['Chest', 'RightShoulder'], ['RightShoulder', 'RightElbow'], ['RightElbow', 'RightWrist'],
  ['Hips', 'LeftHip'], ['LeftHip', 'LeftKnee'], ['LeftKnee', 'LeftAnkle'],
  ['Hips', 'RightHip'], ['RightHip', 'RightKnee'], ['RightKnee', 'RightAnkle']];
const COLOR = { left: 0x4fc3f7, right: 0xff8a65, centre: 0xffd54f };
const sideOf = (name) => (name.startsWith('left') ? 'left' : name.startsWith('right') ? 'right' : 'centre');
const DRAG_PX = 5, PICK_PX = 14;

const AXES = { '+x': [1, 0, 0], '-x': [-1, 0, 0], '+y': [0, 1, 0], '-y': [0, -1, 0], '+z': [0, 0, 1], '-z': [0, 0, -1] };
/** The axis name of a unit vector ('+z'), or null when it is off the axes (nearest: the
 * axis closest to it). */
function axisOf(v, nearest = false) {
  let best = null, bestDot = nearest ? -2 : 0.999;
  for (const [n, a] of Object.entries(AXES)) {
    const d = v.x * a[0] + v.y * a[1] + v.z * a[2];
    if (d > bestDot) { best = n; bestDot = d; }
  }
  return best;
}

/** Unit vectors (mesh coordinates) up, forward, left of the job, else of the surface. */
function frameOf(THREE, job, extras) {
  const vec = (v) => (Array.isArray(v) && v.length === 3 && v.every(Number.isFinite) ? new THREE.Vector3(...v) : null);
  const r = job.result || {};
  let up = vec(r.up && r.up.vector), fw = vec(r.forward && r.forward.vector), source = 'skeleton job';
  if (!up || !fw) {
    const f = (extras && extras.frame) || {};
    up = vec(f.up); fw = vec(f.forward); source = 'surface cues (the job has no frame)';
  }
  if (!up || !fw) { up = new THREE.Vector3(0, 1, 0); fw = new THREE.Vector3(0, 0, 1); source = 'glTF convention'; }
  up.normalize();
  fw.addScaledVector(up, -fw.dot(up));
  if (fw.lengthSq() < 1e-12) fw = Math.abs(up.z) < 0.9 ? new THREE.Vector3(0, 0, 1) : new THREE.Vector3(1, 0, 0);
  fw.addScaledVector(up, -fw.dot(up)).normalize();
  const left = new THREE.Vector3().crossVectors(up, fw).normalize();
  return { up, forward: fw, left, source };
}

export async function startMarkers(ctx, job) {
  const { THREE, scene, camera, controls, renderer, state, status, config } = ctx;
  const $ = (id) => document.getElementById(id);
  document.body.classList.add('marking');
  ctx.resize();
  const panel = $('markers'), list = $('marker-list'), why = $('markers-why'), msg = $('markers-status');
  panel.hidden = false;
  const quality = ctx.qualityOf(job);
  const m = state.markers = {
    job: job.id, jobStatus: job.status, quality, active: 'chin', placed: {}, symmetry: true,
    frame: null, height: 0, skeleton: null, submitted: null, result: null, error: null,
    busy: false,
  };
  // The markers the job's verdict or problem asks for ("place the groin and knee markers";
  // or a quality.markers list): highlighted in the list, the first one active.
  const asked = [quality && quality.reason, job.error && job.error.detail,
    ...((quality && Array.isArray(quality.markers)) ? quality.markers : [])].filter(Boolean).join(' ').toLowerCase();
  m.suggested = MARKERS.map((x) => x.name).filter((n) => {
    const part = n.replace(/^(left|right)_/, '');
    return new RegExp(`\\b${part}s?\\b`).test(asked.replace(/[-_]/g, ' '));  // both sides
  });
  if (m.suggested.length) m.active = m.suggested[0];
  why.textContent = job.status === 'failed'
    ? `The skeleton could not be made: ${(job.error && job.error.detail) || 'the job failed'}. Mark the joints to try again.`
    : job.status === 'canceled' ? 'The job was canceled; mark the joints to make the skeleton.'
      : quality && quality.verdict !== 'good' ? `Check the skeleton (${quality.verdict}): ${quality.reason || ''}`
        : 'Place markers where the skeleton is wrong.';
  status.textContent = 'Loading the mesh …';

  // -- the mesh, front-on --------------------------------------------------------------
  const gltf = await ctx.loadGLB(config.meshSrc);
  const extras = (gltf.scene.userData && gltf.scene.userData.armature) || (gltf.userData && gltf.userData.armature) || null;
  const fr = frameOf(THREE, job, extras);
  // holder: mesh coordinates -> display (left = +X, up = +Y, forward = +Z: facing the camera)
  const holder = new THREE.Group();
  holder.add(gltf.scene);
  scene.add(holder);
  const box = new THREE.Box3(), size = new THREE.Vector3(), centre = new THREE.Vector3();
  /** Show the mesh with `up` (unit, mesh coordinates) up and `forward` towards the camera. */
  function orient(up, forward, source) {
    const left = new THREE.Vector3().crossVectors(up, forward).normalize();
    holder.quaternion.setFromRotationMatrix(new THREE.Matrix4().makeBasis(left, up, forward).transpose());
    holder.updateMatrixWorld(true);
    box.setFromObject(holder); box.getSize(size); box.getCenter(centre);
    m.height = size.y;
    m.frame = { up: up.toArray(), forward: forward.toArray(), left: left.toArray(), source,
      upAxis: axisOf(up), forwardAxis: axisOf(forward) };
  }
  const surfaces = [];
  gltf.scene.traverse((o) => {
    if (o.isMesh) {
      surfaces.push(o);
      o.material.side = THREE.DoubleSide;  // the rays must see the far side of a limb
      o.material.transparent = true; o.material.opacity = 0.85;
      o.material.depthWrite = true;
    }
  });
  orient(fr.up, fr.forward, fr.source);
  const extent = Math.max(size.x, size.y, size.z);  // the same whichever way it is turned
  const markerRadius = Math.max(extent * 0.01, 1e-6);
  const decimals = Math.max(0, Math.min(6, 3 - Math.floor(Math.log10(Math.max(extent, 1e-9)))));

  function frontView() {
    const half = Math.max(size.y / 2, size.x / 2 / Math.max(camera.aspect, 1e-3)) * 1.08;
    const dist = half / Math.tan(THREE.MathUtils.degToRad(camera.fov / 2)) + size.z / 2;
    camera.near = dist / 100; camera.far = dist * 100;
    camera.position.set(centre.x, centre.y, centre.z + dist);
    camera.up.set(0, 1, 0);
    camera.lookAt(centre);
    camera.updateProjectionMatrix();
    controls.target.copy(centre);
    controls.update();
    camera.updateMatrixWorld(true);
  }
  frontView();
  ctx.sun.position.copy(centre).add(new THREE.Vector3(0.5, 1.5, 3).multiplyScalar(size.y));

  // Up and facing can be corrected by hand (a job that read them wrong shows the mesh
  // lying down or from behind); a corrected axis is sent as up / forward with the markers.
  const upSel = $('up-axis'), fwSel = $('facing-axis');
  const detected = { up: fr.up.clone(), forward: fr.forward.clone() };
  const detectedUp = m.frame.upAxis || 'detected', detectedFw = m.frame.forwardAxis || 'detected';
  for (const [sel, own] of [[upSel, detectedUp], [fwSel, detectedFw]]) {
    if (own === 'detected') sel.add(new Option('detected (off the axes)', 'detected'));
    for (const n of Object.keys(AXES)) sel.add(new Option(n, n));
    sel.value = own;
  }
  const vecOf = (sel, which) => (sel.value === 'detected' ? detected[which].clone() : new THREE.Vector3(...AXES[sel.value]));
  /** The axis perpendicular to `keep` nearest `prefer`. */
  function perpendicularAxis(keep, prefer) {
    for (const c of [prefer, new THREE.Vector3(0, 0, 1), new THREE.Vector3(1, 0, 0), new THREE.Vector3(0, 1, 0)]) {
      const p = c.clone().addScaledVector(keep, -c.dot(keep));
      if (p.lengthSq() > 1e-6) {
        const n = axisOf(p.normalize(), true);
        if (Math.abs(new THREE.Vector3(...AXES[n]).dot(keep)) < 0.5) return n;
      }
    }
    return '+z';
  }
  m.forced = {};
  function reorient(changed) {
    let up = vecOf(upSel, 'up'), fw = vecOf(fwSel, 'forward');
    if (Math.abs(up.dot(fw)) > 0.5) {  // keep them perpendicular: the other one gives way
      if (changed === 'up') fwSel.value = perpendicularAxis(up, new THREE.Vector3(...m.frame.forward));
      else upSel.value = perpendicularAxis(fw, new THREE.Vector3(...m.frame.up));
      up = vecOf(upSel, 'up'); fw = vecOf(fwSel, 'forward');
    }
    fw.addScaledVector(up, -fw.dot(up)).normalize();
    // what the new job is told: both axes once either differs from the detected frame
    const byHand = upSel.value !== detectedUp || fwSel.value !== detectedFw;
    m.forced = byHand && upSel.value !== 'detected' && fwSel.value !== 'detected'
      ? { up: upSel.value, forward: fwSel.value } : {};
    orient(up, fw, byHand ? 'set by hand' : fr.source);
    frontView();
    refresh();
  }
  upSel.addEventListener('change', () => reorient('up'));
  fwSel.addEventListener('change', () => reorient('forward'));
  // Left button: markers. Right: turn the view; middle: pan; wheel: zoom.
  controls.mouseButtons = { LEFT: null, MIDDLE: THREE.MOUSE.PAN, RIGHT: THREE.MOUSE.ROTATE };
  controls.touches = { ONE: null, TWO: THREE.TOUCH.DOLLY_ROTATE };  // one finger: markers

  // -- the skeleton (mesh coordinates, inside holder) ----------------------------------
  const skeletonGroup = new THREE.Group();
  holder.add(skeletonGroup);
  function showSkeleton(joints, color) {
    skeletonGroup.clear();
    if (!joints) return;
    const pts = [];
    for (const [a, b] of BONES) if (joints[a] && joints[b]) pts.push(new THREE.Vector3(...joints[a]), new THREE.Vector3(...joints[b]));
    const mat = new THREE.LineBasicMaterial({ color, depthTest: false, transparent: true });
    const lines = new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(pts), mat);
    lines.renderOrder = 10;
    skeletonGroup.add(lines);
    const dots = new THREE.Points(new THREE.BufferGeometry().setFromPoints(Object.values(joints).map((p) => new THREE.Vector3(...p))),
      new THREE.PointsMaterial({ color, size: 6, sizeAttenuation: false, depthTest: false, transparent: true }));
    dots.renderOrder = 10;
    skeletonGroup.add(dots);
    skeletonGroup.visible = $('show-skeleton').checked;
  }
  async function jointsOf(j) {
    if (j.status !== 'succeeded' || !j.links || !j.links['report.json']) return null;
    const { body } = await ctx.apiJson(j.links['report.json']);
    return body && body.joints ? body.joints : null;
  }
  m.skeleton = await jointsOf(job);
  showSkeleton(m.skeleton, 0x9ccc65);
  $('show-skeleton').addEventListener('change', (e) => { skeletonGroup.visible = e.target.checked; });

  // -- markers: spheres + labels ---------------------------------------------------------
  const spheres = new Map(), labels = new Map(), items = new Map();
  const overlay = document.createElement('div');
  overlay.id = 'marker-labels';
  ctx.stage.appendChild(overlay);
  for (const mk of MARKERS) {
    const s = new THREE.Mesh(new THREE.SphereGeometry(markerRadius, 16, 12),
      new THREE.MeshBasicMaterial({ color: COLOR[sideOf(mk.name)], depthTest: false, transparent: true, opacity: 0.95 }));
    s.renderOrder = 20; s.visible = false;
    scene.add(s);
    spheres.set(mk.name, s);
    const lab = document.createElement('span');
    lab.className = 'marker-label ' + sideOf(mk.name);
    lab.textContent = mk.label; lab.hidden = true;
    overlay.appendChild(lab);
    labels.set(mk.name, lab);
    const li = document.createElement('li');
    const b = document.createElement('button');
    b.type = 'button'; b.dataset.marker = mk.name; b.className = sideOf(mk.name);
    b.addEventListener('click', () => setActive(mk.name));
    const coords = document.createElement('span'); coords.className = 'coords';
    const rm = document.createElement('button');
    rm.type = 'button'; rm.className = 'remove'; rm.title = 'remove'; rm.textContent = '×';
    rm.dataset.remove = mk.name;
    rm.addEventListener('click', () => { remove(mk.name); });
    li.append(b, coords, rm);
    list.appendChild(li);
    items.set(mk.name, { b, coords, rm });
  }
  const toWorld = (p) => holder.localToWorld(new THREE.Vector3(...p));
  const toMesh = (v) => holder.worldToLocal(v.clone()).toArray();
  function refresh() {
    for (const mk of MARKERS) {
      const p = m.placed[mk.name], it = items.get(mk.name);
      it.b.textContent = mk.label;
      it.b.classList.toggle('active', m.active === mk.name);
      it.b.classList.toggle('asked', m.suggested.includes(mk.name));
      it.b.title = m.suggested.includes(mk.name) ? 'the job asks for this marker' : '';
      it.b.setAttribute('aria-pressed', String(m.active === mk.name));
      it.coords.textContent = p ? p.map((x) => (Math.abs(x) < 0.5 * 10 ** -decimals ? 0 : x).toFixed(decimals)).join(', ') : '—';
      it.coords.title = p ? 'mesh coordinates' : 'not placed';
      it.rm.hidden = !p;
      const s = spheres.get(mk.name);
      s.visible = !!p;
      if (p) s.position.copy(toWorld(p));
      s.scale.setScalar(m.active === mk.name ? 1.35 : 1);
    }
    $('submit').disabled = m.busy || Object.keys(m.placed).length === 0;
  }
  function setActive(name) { m.active = name; refresh(); }
  function remove(name) {
    delete m.placed[name];
    const mk = BY_NAME.get(name);
    if (m.symmetry && mk.mirror) delete m.placed[mk.mirror];
    refresh();
  }
  ctx.frameHooks.push(() => {  // labels follow their spheres
    const rect = renderer.domElement.getBoundingClientRect();
    for (const mk of MARKERS) {
      const lab = labels.get(mk.name), p = m.placed[mk.name];
      lab.hidden = !p;
      if (!p) continue;
      const v = toWorld(p).project(camera);
      // right-side labels to the left of their marker (the character's right is the
      // screen's left), the others to the right: the two sides' labels never overlap
      // wrists' labels a line below, elbows' a line above: in a T-pose they are in a row
      const dy = mk.name.endsWith('wrist') ? 6 : mk.name.endsWith('elbow') ? -22 : -8;
      const x = ((v.x + 1) / 2) * rect.width, y = ((1 - v.y) / 2) * rect.height + dy;
      lab.style.transform = sideOf(mk.name) === 'right'
        ? `translate(calc(${x - 10}px - 100%), ${y}px)` : `translate(${x + 10}px, ${y}px)`;
    }
  });

  // -- picking: ray -> the limb's middle -------------------------------------------------
  const raycaster = new THREE.Raycaster();
  function rayAt(clientX, clientY) {
    const rect = renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1, -((clientY - rect.top) / rect.height) * 2 + 1);
    raycaster.setFromCamera(ndc, camera);
    return raycaster.ray.clone();
  }
  /** The stretches [entry, exit] (distances along the ray) where it is inside the mesh:
   * a front face (its normal against the ray) enters, a back face leaves; a surface wound
   * inside out is read the other way round (its first hit decides). */
  function insideStretches(ray) {
    raycaster.set(ray.origin, ray.direction);
    const hits = raycaster.intersectObjects(surfaces, false);
    if (!hits.length) return [];
    const facing = (h) => h.face.normal.clone().transformDirection(h.object.matrixWorld).dot(ray.direction) < 0;
    const sense = facing(hits[0]);
    const out = [];
    let depth = 0, start = null;
    for (const h of hits) {
      if (facing(h) === sense) { if (depth === 0) start = h.distance; depth += 1; }
      else if (start !== null) { depth -= 1; if (depth <= 0) { out.push([start, h.distance]); depth = 0; start = null; } }
    }
    if (start !== null) out.push([start, start]);  // an open surface: no way out, stay on it
    return out;
  }
  /** The middle of the first limb the ray goes through (world), or null when it misses. */
  function centreOnRay(ray, near = null) {
    const st = insideStretches(ray);
    if (!st.length) return null;
    let best = st[0];
    if (near !== null) {  // the stretch holding `near` (else the closest one to it)
      const gap = ([a, b]) => (near < a ? a - near : near > b ? near - b : 0);
      best = st.reduce((x, y) => (gap(y) < gap(x) ? y : x));
    }
    return ray.at((best[0] + best[1]) / 2, new THREE.Vector3());
  }
  /** The sagittal plane's lateral coordinate (display X): the groin's, else the chin's,
   * else the skeleton's hips', else the middle of the mesh's bounds. */
  function midline() {
    for (const n of ['groin', 'chin']) if (m.placed[n]) return toWorld(m.placed[n]).x;
    if (m.skeleton && m.skeleton.Hips) return toWorld(m.skeleton.Hips).x;
    return centre.x;
  }
  function mirrorInto(name, world) {
    const mk = BY_NAME.get(name);
    if (!m.symmetry || !mk.mirror) return;
    const p = world.clone();
    p.x = 2 * midline() - p.x;
    const dir = p.clone().sub(camera.position);
    const ray = new THREE.Ray(camera.position.clone(), dir.clone().normalize());
    const c = centreOnRay(ray, dir.length());
    m.placed[mk.mirror] = toMesh(c || p);
  }
  function put(name, world) {
    m.placed[name] = toMesh(world);
    mirrorInto(name, world);
  }
  function nextActive(after) {
    const order = MARKERS.map((x) => x.name);
    for (let k = 1; k <= order.length; k += 1) {
      const n = order[(order.indexOf(after) + k) % order.length];
      if (!m.placed[n]) return n;
    }
    return after;
  }
  function screenOf(world) {
    const rect = renderer.domElement.getBoundingClientRect();
    const v = world.clone().project(camera);
    return { x: rect.left + ((v.x + 1) / 2) * rect.width, y: rect.top + ((1 - v.y) / 2) * rect.height, depth: v.z };
  }
  function pickMarker(clientX, clientY) {
    let best = null, bestD = PICK_PX;
    for (const [name, p] of Object.entries(m.placed)) {
      const s = screenOf(toWorld(p));
      const d = Math.hypot(s.x - clientX, s.y - clientY);
      if (d <= bestD) { best = name; bestD = d; }
    }
    return best;
  }

  const el = renderer.domElement;
  let press = null;  // {x, y, drag: marker name | null, depth}
  el.addEventListener('pointerdown', (e) => {
    if (e.button !== 0 || m.busy) return;
    const drag = pickMarker(e.clientX, e.clientY);
    press = { x: e.clientX, y: e.clientY, drag, moved: false,
      depth: drag ? toWorld(m.placed[drag]).distanceTo(camera.position) : 0 };
    if (drag) { setActive(drag); el.setPointerCapture(e.pointerId); }
  });
  // A drag ray-casts at most once a frame (a dense mesh costs milliseconds a cast); the
  // last position is applied on release.
  let pendingMove = null;
  function applyDrag() {
    if (!pendingMove || !press || !press.drag) return;
    const ray = rayAt(pendingMove.x, pendingMove.y);
    pendingMove = null;
    // over the mesh: the limb under the pointer; off it, the marker keeps its depth
    put(press.drag, centreOnRay(ray) || ray.at(press.depth, new THREE.Vector3()));
    refresh();
  }
  ctx.frameHooks.push(applyDrag);
  el.addEventListener('pointermove', (e) => {
    if (!press || !press.drag) return;
    if (!press.moved && Math.hypot(e.clientX - press.x, e.clientY - press.y) < DRAG_PX) return;
    press.moved = true;
    pendingMove = { x: e.clientX, y: e.clientY };
  });
  el.addEventListener('pointerup', (e) => {
    if (!press || e.button !== 0) return;
    if (press.drag && press.moved) { pendingMove = { x: e.clientX, y: e.clientY }; applyDrag(); }
    const p = press;
    press = null;
    if (p.drag) { if (p.moved) msg.textContent = `${BY_NAME.get(p.drag).label} moved`; return; }
    if (Math.hypot(e.clientX - p.x, e.clientY - p.y) >= DRAG_PX) return;
    const c = centreOnRay(rayAt(e.clientX, e.clientY));
    if (!c) { msg.textContent = 'Click on the mesh to place ' + BY_NAME.get(m.active).label.toLowerCase(); return; }
    const placedName = m.active;
    put(placedName, c);
    m.active = nextActive(placedName);
    msg.textContent = `${BY_NAME.get(placedName).label} placed`;
    refresh();
  });
  window.addEventListener('keydown', (e) => {  // Delete / Backspace: remove the active marker
    if ((e.key === 'Delete' || e.key === 'Backspace') && !m.busy && m.placed[m.active]
        && !(e.target && ['INPUT', 'SELECT', 'TEXTAREA'].includes(e.target.tagName))) {
      e.preventDefault();
      remove(m.active);
    }
  });
  $('symmetry').addEventListener('change', (e) => { m.symmetry = e.target.checked; });
  $('front').addEventListener('click', frontView);
  $('clear').addEventListener('click', () => { m.placed = {}; m.active = 'chin'; refresh(); });
  $('submit').addEventListener('click', () => { submit().catch((err) => { m.busy = false; m.error = String(err.message || err); msg.textContent = 'Error: ' + m.error; refresh(); }); });

  // -- submit: a new skeleton job on the same upload ------------------------------------
  async function submit() {
    m.busy = true; m.error = null; m.result = null;
    refresh();
    const form = new FormData();
    form.append('mesh_from', job.id);
    const params = { ...(job.parameters || {}), ...m.forced };
    for (const k of ['up', 'forward', 'part', 'target_vertices', 'naming']) {
      if (params[k] !== undefined && params[k] !== null) form.append(k, String(params[k]));
    }
    const sent = {};
    for (const mk of MARKERS) if (m.placed[mk.name]) sent[mk.name] = m.placed[mk.name].map((x) => +x.toPrecision(7));
    form.append('markers', JSON.stringify(sent));
    msg.textContent = 'Submitting …';
    const { body: created } = await ctx.apiJson('/v1/skeletons', { method: 'POST', body: form });
    m.submitted = { id: created.id, markers: sent };
    const done = await ctx.waitForJob(`/v1/skeletons/${encodeURIComponent(created.id)}`, (j) => { msg.textContent = ctx.jobLine(j); });
    m.busy = false;
    if (done.status !== 'succeeded') {
      m.result = { id: done.id, status: done.status, joints: null, quality: ctx.qualityOf(done), error: done.error };
      m.error = (done.error && done.error.detail) || `the job ${done.status}`;
      msg.textContent = 'The new skeleton failed: ' + m.error;
      refresh();
      return;
    }
    const joints = await jointsOf(done);
    m.result = { id: done.id, status: done.status, joints, quality: ctx.qualityOf(done), error: null };
    m.skeleton = joints;
    showSkeleton(joints, 0xffffff);
    const u = new URL(location.href);  // a reload shows the new job (the fragment stays)
    u.searchParams.set('skeleton', done.id);
    u.searchParams.set('mode', 'markers');
    history.replaceState(null, '', u.href);
    const q = m.result.quality;
    msg.textContent = `New skeleton ${done.id.slice(0, 8)} ready` + (q ? ` — ${q.verdict}${q.reason ? ': ' + q.reason : ''}` : '') + '.';
    const play = document.createElement('button');
    play.type = 'button'; play.id = 'play-new'; play.textContent = 'Play it';
    play.addEventListener('click', () => { u.searchParams.set('mode', 'play'); location.assign(u.href); });
    msg.append(' ', play);
    refresh();
  }

  // For scripts and tests: a point in mesh coordinates -> where it is on the page.
  state.toScreen = (p) => screenOf(toWorld(p));
  state.markersFrontView = frontView;
  refresh();
  status.textContent = `Marker mode — ${job.status}${quality ? ', ' + quality.verdict : ''} (front view from the ${fr.source})`;
  ctx.setLoaded();
}
