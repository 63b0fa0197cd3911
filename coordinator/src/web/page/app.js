// The AUC browser client: the live robot in 3D (three.js, from the poses the simulator
// publishes), each PDP over the episode, and partial feedback. Everything it knows comes over
// one WebSocket; `window.auc` holds it for a person's console and for the headless test.

import * as THREE from 'three';

const token = location.pathname.split('/')[2];
const auc = (window.auc = {
  ready: false, frames: 0, rendered: 0, episode: 0, step: 0, t: 0, source: null,
  references: [], news: [], sent: [], said: {}, selected: 0, paused: false, ended: false,
});

const $ = (id) => document.getElementById(id);
let hello = null;
let socket = null;
let history = [];          // [t, applied...] of the episode under way
let reference = null;      // the latest reference message

// ---------------------------------------------------------------- 3D
const view = $('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x202833);
const camera = new THREE.PerspectiveCamera(45, 1, 0.05, 500);
camera.up.set(0, 0, 1);
scene.add(new THREE.HemisphereLight(0xffffff, 0x444455, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(3, -4, 8);
scene.add(sun);
const moving = [];         // mesh per moving geom, by slot
let follow = null;
let arena = 5;
const target = new THREE.Vector3();

function geometry(part) {
  const [a, b, c] = part.size;
  let g;
  switch (part.shape) {
    case 'plane': {
      const w = a > 0 ? 2 * a : 40, h = b > 0 ? 2 * b : 40;
      g = new THREE.PlaneGeometry(w, h);
      break;
    }
    case 'sphere': g = new THREE.SphereGeometry(a, 24, 16); break;
    case 'capsule': g = new THREE.CapsuleGeometry(a, 2 * b, 8, 16); g.rotateX(Math.PI / 2); break;
    case 'cylinder': g = new THREE.CylinderGeometry(a, a, 2 * b, 32); g.rotateX(Math.PI / 2); break;
    case 'ellipsoid': g = new THREE.SphereGeometry(1, 24, 16); g.scale(a, b, c); break;
    default: g = new THREE.BoxGeometry(2 * a, 2 * b, 2 * c);
  }
  return g;
}

function place(object, p, q) {
  object.position.set(p[0], p[1], p[2]);
  object.quaternion.set(q[1], q[2], q[3], q[0]);
}

function build(sceneInfo) {
  for (const part of sceneInfo.parts) {
    const [r, g, b, alpha] = part.rgba;
    const material = new THREE.MeshLambertMaterial({
      color: new THREE.Color(r, g, b), transparent: alpha < 1, opacity: alpha,
      side: part.shape === 'plane' ? THREE.DoubleSide : THREE.FrontSide,
    });
    const mesh = new THREE.Mesh(geometry(part), material);
    place(mesh, part.position, part.orientation);
    if (part.shape === 'plane') {
      arena = part.size[0] > 0 ? part.size[0] : arena;
      const grid = new THREE.GridHelper(part.size[0] > 0 ? 2 * part.size[0] : 40, part.size[0] > 0 ? 2 * Math.round(part.size[0]) : 40, 0x6b7787, 0x3c4654);
      grid.rotateX(Math.PI / 2);
      grid.position.set(part.position[0], part.position[1], part.position[2] + 0.002);
      scene.add(grid);
    }
    if (part.moving !== null) moving[part.moving] = mesh;
    scene.add(mesh);
  }
  follow = sceneInfo.follow;
  overview();
}

// The swarm's arena seen whole, from the south and above.
function overview() {
  if (follow !== null) return;
  const half = Math.atan(Math.tan((camera.fov * Math.PI) / 360) * Math.min(camera.aspect, 1));
  const d = (1.15 * arena) / Math.tan(half);
  camera.position.set(0, -0.6 * d, 0.8 * d);
  camera.lookAt(0, 0, 0);
}

function pose(p, q) {
  for (let i = 0; i < moving.length && 3 * i + 2 < p.length; i++) {
    if (!moving[i]) continue;
    moving[i].position.set(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
    moving[i].quaternion.set(q[4 * i + 1], q[4 * i + 2], q[4 * i + 3], q[4 * i]);
  }
  if (follow !== null && moving[follow]) {
    const m = moving[follow].position;
    // The camera rides beside the robot, looking at its torso from the side.
    target.set(m.x, m.y, Math.max(m.z * 0.7, 0.4));
    camera.position.set(m.x + 0.8, m.y - 3.6, 1.3);
    camera.lookAt(target);
  }
}

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
  overview();
  redraw();
}
window.addEventListener('resize', resize);

// Drawn when something changed (a frame, a resize), at most once per display refresh: a page
// left open costs the machine nothing between frames (a CPU-rendered WebGL page redrawn 60 times
// a second slowed an unpaced run by a fifth on two cores).
let dirty = false;
function redraw() {
  if (dirty) return;
  dirty = true;
  requestAnimationFrame(() => {
    dirty = false;
    renderer.render(scene, camera);
    auc.rendered++;
  });
}

// A hash of the 3D canvas's pixels: the test sees whether two frames differ.
auc.pixels = () => {
  const text = renderer.domElement.toDataURL('image/png');
  let h = 2166136261;
  for (let i = 0; i < text.length; i++) { h ^= text.charCodeAt(i); h = Math.imul(h, 16777619); }
  return (h >>> 0).toString(16);
};

// ---------------------------------------------------------------- PDPs
const symbols = { '+': 'more', '-': 'less', '=': 'keep' };

function meanAt(r, t, i) {
  const ts = r.times;
  if (t <= ts[0]) return r.mean[0][i];
  for (let k = 1; k < ts.length; k++) {
    if (t <= ts[k]) {
      const w = (t - ts[k - 1]) / (ts[k] - ts[k - 1]);
      return r.mean[k - 1][i] + w * (r.mean[k][i] - r.mean[k - 1][i]);
    }
  }
  return r.mean[ts.length - 1][i];
}
auc.meanAt = (t, i) => (reference ? meanAt(reference, t, i) : null);

function rows() {
  const box = $('pdps');
  box.innerHTML = '';
  hello.pdps.forEach((p, i) => {
    const row = document.createElement('div');
    row.className = 'pdp';
    row.id = `pdp-${i}`;
    row.innerHTML = `<div class="head"><span class="name">${p.symbol} · ${p.name}${p.unit ? ` (${p.unit})` : ''}</span>
      <span><button id="dec-${i}" title="less">−</button> <button id="keep-${i}" title="keep">=</button> <button id="inc-${i}" title="more">+</button></span>
      <span class="said" id="said-${i}"></span></div><canvas id="plot-${i}"></canvas>`;
    box.appendChild(row);
    row.addEventListener('click', () => { auc.selected = i; mark(); });
    $(`dec-${i}`).onclick = () => say(i, '-');
    $(`keep-${i}`).onclick = () => say(i, '=');
    $(`inc-${i}`).onclick = () => say(i, '+');
  });
  mark();
}

function say(i, what) {
  auc.selected = i;
  if (auc.said[i] === what || what === null) delete auc.said[i]; else auc.said[i] = what;
  mark();
}

function mark() {
  hello.pdps.forEach((_, i) => {
    $(`pdp-${i}`).classList.toggle('selected', i === auc.selected);
    const s = auc.said[i];
    $(`said-${i}`).textContent = s ? symbols[s] : '';
    for (const [id, w] of [['dec', '-'], ['keep', '='], ['inc', '+']]) $(`${id}-${i}`).classList.toggle('on', s === w);
  });
  $('send').disabled = Object.keys(auc.said).length === 0 || auc.ended;
}

function plot(i) {
  const canvas = $(`plot-${i}`);
  if (!canvas) return;
  const w = canvas.clientWidth, h = canvas.clientHeight, dpr = window.devicePixelRatio || 1;
  if (canvas.width !== w * dpr) { canvas.width = w * dpr; canvas.height = h * dpr; }
  const g = canvas.getContext('2d');
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, w, h);
  const p = hello.pdps[i];
  const x = (t) => (t / hello.duration) * (w - 2) + 1;
  const y = (v) => h - 2 - ((v - p.low) / (p.high - p.low)) * (h - 4);
  g.fillStyle = '#1b2027'; g.fillRect(0, 0, w, h);
  if (reference) {
    const r = reference, n = r.times.length;
    g.fillStyle = 'rgba(122,162,247,0.22)';
    g.beginPath();
    for (let k = 0; k < n; k++) g.lineTo(x(r.times[k]), y(r.mean[k][i] + 2 * Math.sqrt(Math.max(r.var[k][i], 0))));
    for (let k = n - 1; k >= 0; k--) g.lineTo(x(r.times[k]), y(r.mean[k][i] - 2 * Math.sqrt(Math.max(r.var[k][i], 0))));
    g.fill();
    g.strokeStyle = '#7aa2f7'; g.lineWidth = 1.5; g.beginPath();
    for (let k = 0; k < n; k++) g.lineTo(x(r.times[k]), y(r.mean[k][i]));
    g.stroke();
    g.strokeStyle = '#9ece6a'; g.setLineDash([3, 3]); g.beginPath();
    g.moveTo(x(r.arrived), 0); g.lineTo(x(r.arrived), h); g.stroke(); g.setLineDash([]);
  }
  g.strokeStyle = '#ffb454'; g.lineWidth = 1.5; g.beginPath();
  for (const row of history) g.lineTo(x(row[0]), y(row[1 + i]));
  g.stroke();
  g.strokeStyle = '#dde3ea'; g.lineWidth = 1; g.beginPath();
  g.moveTo(x(auc.t), 0); g.lineTo(x(auc.t), h); g.stroke();
  g.fillStyle = '#8b98a8'; g.font = '11px system-ui';
  g.fillText(String(p.high), 4, 11); g.fillText(String(p.low), 4, h - 4);
}

function plots() { if (hello) hello.pdps.forEach((_, i) => plot(i)); }

// ---------------------------------------------------------------- messages
function news(line) {
  auc.news.push(line);
  const box = $('news');
  box.textContent = auc.news.slice(-40).join('\n');
  box.scrollTop = box.scrollHeight;
}

function status() {
  $('status').textContent = `episode ${auc.episode} · t = ${auc.t.toFixed(1)} s · ` +
    (reference ? `reference v${reference.version} (arrived at t = ${reference.arrived.toFixed(1)} s)` : 'no reference yet');
  $('paused').textContent = auc.paused ? 'PAUSED' : '';
  $('pause').textContent = auc.paused ? 'Resume' : 'Pause';
}

function send() {
  const pdps = { ...auc.said };
  if (!Object.keys(pdps).length || !socket || socket.readyState !== 1) return;
  const moment = { episode: auc.episode, t: auc.t };
  const before = {};
  for (const k of Object.keys(pdps)) before[k] = auc.meanAt(moment.t, Number(k));
  auc.sent.push({ ...moment, pdps, before, sequence: null, status: null, after: null, version: null });
  socket.send(JSON.stringify({ type: 'feedback', token, episode: moment.episode, t: moment.t, pdps }));
  const names = Object.keys(pdps).map((k) => `${hello.pdps[k].symbol} ${symbols[pdps[k]]}`).join(', ');
  news(`sent: ${names} at t = ${moment.t.toFixed(2)} s of episode ${moment.episode}`);
  auc.said = {};
  mark();
}

function pending(sequence) {
  return auc.sent.find((s) => s.sequence === sequence) || auc.sent.find((s) => s.sequence === null);
}

// Each accepted message's PDPs in the first reference that takes it in, at its moment.
function taken() {
  if (!reference) return;
  for (const s of auc.sent) {
    if (s.status === 'accepted' && s.after === null && reference.version >= s.version) {
      s.after = {};
      for (const k of Object.keys(s.pdps)) s.after[k] = meanAt(reference, s.t, Number(k));
    }
  }
}

function onMessage(m) {
  switch (m.type) {
    case 'hello':
      hello = m;
      auc.source = m.source;
      $('title').textContent = `run ${m.run} · ${m.domain}`;
      build(m.scene);
      rows();
      resize();
      auc.ready = true;
      redraw();
      break;
    case 'history':
      history = m.rows.map(([t, a]) => [t, ...a]);
      break;
    case 'frame':
      if (m.episode !== auc.episode || m.step < auc.step) history = [];
      auc.episode = m.episode; auc.step = m.step; auc.t = m.t; auc.frames++;
      history.push([m.t, ...m.applied]);
      if (m.p.length) pose(m.p, m.q);
      status(); plots(); redraw();
      break;
    case 'reference':
      reference = m;
      auc.references.push({ version: m.version, arrived: m.arrived });
      taken();
      news(`reference v${m.version} arrived at t = ${m.arrived.toFixed(2)} s`);
      status(); plots();
      break;
    case 'sent': {
      const s = auc.sent.find((x) => x.sequence === null);
      if (s) s.sequence = m.sequence;
      break;
    }
    case 'ack': {
      const s = pending(m.sequence);
      if (s) { s.status = m.status; s.version = m.version; }
      // The reference that takes it in may have come first.
      taken();
      news(m.status === 'accepted'
        ? `feedback ${m.sequence} accepted: the learner holds ${m.items} items; reference v${m.version} takes it in`
        : `feedback ${m.sequence} ${m.status === 'rate-limited' ? 'refused: over the learner\'s rate limit' : m.status}`);
      break;
    }
    case 'refused': {
      const s = auc.sent.find((x) => x.sequence === null);
      if (s && m.reason.startsWith('not sent')) s.status = 'refused';
      news(`refused: ${m.reason}`);
      break;
    }
    case 'control':
      auc.paused = m.paused; status();
      break;
    case 'ended':
      auc.ended = true; news('the run has ended'); $('status').textContent = 'the run has ended'; mark();
      break;
  }
}

function connect() {
  const url = `${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/r/${token}/ws`;
  socket = new WebSocket(url);
  socket.onmessage = (e) => onMessage(JSON.parse(e.data));
  socket.onclose = (e) => {
    auc.closed = { code: e.code, reason: e.reason };
    if (!auc.ended) news(`connection closed (${e.code}${e.reason ? `: ${e.reason}` : ''})`);
    $('status').textContent = auc.ended ? 'the run has ended' : 'disconnected';
  };
}

$('send').onclick = send;
$('clear').onclick = () => say(auc.selected, null);
$('pause').onclick = () => {
  if (socket && socket.readyState === 1) socket.send(JSON.stringify({ type: auc.paused ? 'resume' : 'pause', token }));
};
window.addEventListener('keydown', (e) => {
  if (!hello) return;
  const n = hello.pdps.length;
  const keys = {
    ArrowUp: () => { auc.selected = (auc.selected + n - 1) % n; mark(); },
    ArrowDown: () => { auc.selected = (auc.selected + 1) % n; mark(); },
    Tab: () => { auc.selected = (auc.selected + 1) % n; mark(); },
    '+': () => say(auc.selected, '+'), '-': () => say(auc.selected, '-'), '=': () => say(auc.selected, '='),
    Backspace: () => say(auc.selected, null), Enter: send, p: () => $('pause').click(),
  };
  if (keys[e.key]) { e.preventDefault(); keys[e.key](); }
});
connect();
