// colorglove browser viewer: the tracked hand in 3-D from the WebSocket stream, Canvas 2D, no libraries.
//
// Projection (tests/apps/test_viewer.py repeats it to find the hand's pixels):
//   p = keypoints_mm - mean(keypoints_mm)              camera frame: x right, y down, z forward, mm
//   yaw about +y, then pitch about +x:                 x1 = cos(yaw) x + sin(yaw) z;  z1 = -sin(yaw) x + cos(yaw) z
//                                                      y2 = cos(pitch) y - sin(pitch) z1; z2 = sin(pitch) y + cos(pitch) z1
//   perspective from DISTANCE mm behind the centre:    u = W/2 + F x1 / (z2 + DISTANCE),  v = H/2 + F y2 / (z2 + DISTANCE)
//   with F = FOCAL * min(W, H) px (zooming changes DISTANCE); defaults in DEFAULT_VIEW.
// yaw = pitch = 0 looks from the webcam, as in its image.  Drag to orbit, wheel to zoom, double-click
// resets the view, space pauses.  window.colorgloveViewer exposes the state (for tests and the console).
"use strict";

const DEFAULT_VIEW = { yaw: 0.6, pitch: -0.35, distance: 600, focal: 1.8 };
// MediaPipe Hands' colours (BGR there, RGB here): palm grey, thumb peach, index purple,
// middle yellow, ring green, little blue; palm landmarks red.
const FINGER_RGB = ["rgb(255,229,180)", "rgb(128,64,128)", "rgb(255,204,0)", "rgb(48,255,48)", "rgb(21,101,192)"];
const PALM_RGB = "rgb(128,128,128)";
const PALM_DOT_RGB = "rgb(255,48,48)";
const PALM_CONNECTIONS = [[0, 1], [0, 5], [9, 13], [13, 17], [5, 9], [0, 17]];
const CONNECTIONS = [];
PALM_CONNECTIONS.forEach(([a, b]) => CONNECTIONS.push({ a, b, color: PALM_RGB, width: 6 }));
[1, 5, 9, 13, 17].forEach((base, f) => {
  for (let i = 0; i < 3; i++) CONNECTIONS.push({ a: base + i, b: base + i + 1, color: FINGER_RGB[f], width: 5 });
});
const PALM_POINTS = new Set([0, 1, 5, 9, 13, 17]);

const state = {
  view: Object.assign({}, DEFAULT_VIEW),
  frames: 0, lastIndex: null, lastFound: false, keypoints: null, header: null,
  spelling: null, connected: false, paused: false, fps: null, times: [],
};
window.colorgloveViewer = state;

const canvas = document.getElementById("view");
const ctx = canvas.getContext("2d");

function mean(kp) {
  const c = [0, 0, 0];
  for (const p of kp) for (let i = 0; i < 3; i++) c[i] += p[i] / kp.length;
  return c;
}

function project(kp, [cx, cy, cz], view, W, H) {
  const cyaw = Math.cos(view.yaw), syaw = Math.sin(view.yaw);
  const cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
  const F = view.focal * Math.min(W, H);
  return kp.map(([x0, y0, z0]) => {
    const x = x0 - cx, y = y0 - cy, z = z0 - cz;
    const x1 = cyaw * x + syaw * z, z1 = -syaw * x + cyaw * z;
    const y2 = cp * y - sp * z1, z2 = sp * y + cp * z1;
    const d = z2 + view.distance;
    return { u: W / 2 + F * x1 / d, v: H / 2 + F * y2 / d, depth: d };
  });
}

function drawGrid(W, H, view) {
  // A floor grid 120 mm below the hand's centre (camera y is down) for a sense of depth.
  const lines = [];
  for (let i = -4; i <= 4; i++) {
    lines.push([[i * 50, 120, -200], [i * 50, 120, 200]]);
    lines.push([[-200, 120, i * 50], [200, 120, i * 50]]);
  }
  ctx.strokeStyle = "rgba(150,160,170,0.35)";
  ctx.lineWidth = 1;
  for (const [a, b] of lines) {
    const [pa, pb] = project([a, b], [0, 0, 0], view, W, H);  // grid coordinates are relative to the hand
    ctx.beginPath(); ctx.moveTo(pa.u, pa.v); ctx.lineTo(pb.u, pb.v); ctx.stroke();
  }
}

function draw() {
  const W = canvas.width = canvas.clientWidth;
  const H = canvas.height = canvas.clientHeight;
  ctx.fillStyle = "#202428";
  ctx.fillRect(0, 0, W, H);
  drawGrid(W, H, state.view);
  if (state.keypoints && state.lastFound) {
    const P = project(state.keypoints, mean(state.keypoints), state.view, W, H);
    // Painter's order: far bones first.
    const items = CONNECTIONS.map(c => ({ c, depth: (P[c.a].depth + P[c.b].depth) / 2 }));
    items.sort((p, q) => q.depth - p.depth);
    ctx.lineCap = "round";
    for (const { c } of items) {
      ctx.strokeStyle = c.color;
      ctx.lineWidth = c.width * state.view.distance / ((P[c.a].depth + P[c.b].depth) / 2);
      ctx.beginPath(); ctx.moveTo(P[c.a].u, P[c.a].v); ctx.lineTo(P[c.b].u, P[c.b].v); ctx.stroke();
    }
    P.forEach((p, k) => {
      const r = 5 * state.view.distance / p.depth;
      ctx.fillStyle = "rgb(224,224,224)";
      ctx.beginPath(); ctx.arc(p.u, p.v, r + 1.5, 0, 2 * Math.PI); ctx.fill();
      ctx.fillStyle = PALM_POINTS.has(k) ? PALM_DOT_RGB : FINGER_RGB[Math.floor((k - 1) / 4)];
      ctx.beginPath(); ctx.arc(p.u, p.v, r, 0, 2 * Math.PI); ctx.fill();
    });
  }
  ctx.fillStyle = "#e0e0e0";
  ctx.font = "14px sans-serif";
  const status = [state.connected ? "connected" : "connecting...",
    `frame ${state.lastIndex === null ? "-" : state.lastIndex}`,
    state.fps === null ? "-- fps" : `${state.fps.toFixed(1)} fps`,
    state.lastIndex === null ? "" : (state.lastFound ? "found" : "no hand"),
    state.paused ? "paused (space)" : ""].filter(Boolean).join("   ");
  ctx.fillText(status, 12, 22);
  ctx.fillStyle = "#9aa0a6";
  ctx.fillText("drag: orbit   wheel: zoom   double-click: reset   space: pause", 12, H - 12);
  if (state.spelling) {
    ctx.fillStyle = "#ffffff";
    ctx.font = "bold 40px sans-serif";
    if (state.spelling.letter) ctx.fillText(state.spelling.letter, 12, 80);
    ctx.font = "28px monospace";
    ctx.fillText(state.spelling.text.slice(-40), 12, H - 40);
  }
}

function onMessage(ev) {
  const msg = JSON.parse(ev.data);
  if (msg.type === "header") { state.header = msg; return; }
  if (state.paused) return;
  state.frames += 1;
  state.lastIndex = msg.index;
  state.lastFound = !!msg.found;
  if (msg.found) state.keypoints = msg.keypoints_mm;
  if (typeof msg.text === "string") state.spelling = { letter: msg.letter, text: msg.text };
  const now = performance.now();
  state.times.push(now);
  if (state.times.length > 30) state.times.shift();
  if (state.times.length > 1) state.fps = 1000 * (state.times.length - 1) / (now - state.times[0]);
  requestAnimationFrame(draw);
}

function connect() {
  // ?ws=HOST:PORT points a page opened elsewhere at a stream; by default the server that served it.
  const target = new URLSearchParams(location.search).get("ws") || location.host;
  const ws = new WebSocket(`ws://${target}/stream`);
  ws.onopen = () => { state.connected = true; draw(); };
  ws.onmessage = onMessage;
  ws.onclose = () => { state.connected = false; draw(); setTimeout(connect, 1000); };
}

let drag = null;
canvas.addEventListener("mousedown", e => { drag = { x: e.clientX, y: e.clientY }; canvas.style.cursor = "grabbing"; });
window.addEventListener("mouseup", () => { drag = null; canvas.style.cursor = "grab"; });
window.addEventListener("mousemove", e => {
  if (!drag) return;
  state.view.yaw += (e.clientX - drag.x) * 0.01;
  state.view.pitch = Math.max(-1.5, Math.min(1.5, state.view.pitch - (e.clientY - drag.y) * 0.01));
  drag = { x: e.clientX, y: e.clientY };
  draw();
});
canvas.addEventListener("wheel", e => {
  e.preventDefault();
  state.view.distance = Math.max(200, Math.min(3000, state.view.distance * Math.exp(e.deltaY * 0.001)));
  draw();
}, { passive: false });
canvas.addEventListener("dblclick", () => { state.view = Object.assign({}, DEFAULT_VIEW); draw(); });
window.addEventListener("keydown", e => { if (e.code === "Space") { state.paused = !state.paused; draw(); } });
window.addEventListener("resize", draw);

draw();
connect();
