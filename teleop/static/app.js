// vlink teleop page: screens, status, and the operator's input over one websocket.
// Protocol: vlink/teleop/server.py. window.vlink holds what tests and the benchmark read.
"use strict";
const SCREENS = {0: "kinect", 1: "hand_left", 2: "hand_right", 3: "experimenter"};
const V = window.vlink = {state: null, role: null, frames: {0: 0, 1: 0, 2: 0, 3: 0},
  latency: [], refused: false, closed: false, seq: 0, rumbles: 0};
const $ = (id) => document.getElementById(id);
const ws = new WebSocket(`ws://${location.host}/ws`);
ws.binaryType = "arraybuffer";
const urls = {};
const sentAt = new Map();   // input seq -> performance.now() of a key change
let waitingSeq = 0;         // the oldest key change not yet seen on a screen

function send(obj) { if (ws.readyState === 1) ws.send(JSON.stringify(obj)); }

ws.onmessage = (ev) => {
  if (typeof ev.data !== "string") return onFrame(ev.data);
  const m = JSON.parse(ev.data);
  if (m.type === "role") { V.role = m.role; $("role").textContent = m.role; $("role").className = "badge " + m.role; }
  else if (m.type === "refused") { V.refused = true; $("role").textContent = "refused: " + m.why; }
  else if (m.type === "state") onState(m);
};
ws.onclose = () => { V.closed = true; $("mode").textContent = "disconnected"; };

function onFrame(buf) {
  const dv = new DataView(buf);
  const sid = dv.getUint8(0), inputSeq = dv.getUint32(4, true);
  const name = SCREENS[sid];
  if (!name) return;
  const url = URL.createObjectURL(new Blob([new Uint8Array(buf, 16)], {type: "image/jpeg"}));
  const img = $(name);
  if (urls[name]) URL.revokeObjectURL(urls[name]);
  urls[name] = url;
  img.src = url;
  V.frames[sid] += 1;
  if (waitingSeq && inputSeq >= waitingSeq && sid !== 0 && sid !== 3) {
    const now = performance.now();
    for (const [seq, t] of sentAt) {
      if (seq <= inputSeq) { V.latency.push(now - t); sentAt.delete(seq); }
    }
    waitingSeq = sentAt.size ? Math.min(...sentAt.keys()) : 0;
    const l = V.latency.slice(-30).sort((a, b) => a - b);
    $("latency").textContent = `input to screen ${l[Math.floor(l.length / 2)].toFixed(0)} ms (median of ${l.length})`;
  }
}

function fmt(x, d = 3) { return x === null || x === undefined ? "-" : Number(x).toFixed(d); }

function onState(s) {
  V.state = s;
  $("mode").textContent = s.mode; $("mode").className = "badge " + s.mode;
  $("message").textContent = s.message || (s.mode === "idle" ? "press Start (Enter) to begin" : "");
  const t = s.trial;
  $("trial_index").textContent = t.index;
  $("goal_name").textContent = t.goal.replace("_ball", "");
  $("goal_swatch").style.background = `rgb(${t.goal_rgb.join(",")})`;
  $("timer").textContent = t.elapsed_s.toFixed(1) + " s";
  $("collisions").textContent = t.collisions;
  $("outcome").textContent = t.outcome;
  const a = s.avoidance;
  $("avoid_enabled").textContent = a.enabled ? "on" : "off";
  $("avoid_active").textContent = a.active ? "ACTIVE" : "inactive";
  $("avoid_active").className = "lamp" + (a.active ? " on" : "");
  $("avoid_obstacle").textContent = a.obstacle === null ? "-" : "#" + a.obstacle;
  $("avoid_distance").textContent = a.distance_m === null ? "-" : `${(a.distance_m * 100).toFixed(1)} cm (d = ${(a.threshold_m * 100).toFixed(1)} cm)`;
  const frac = a.distance_m === null ? 0 : Math.max(0, Math.min(1, 1 - (a.distance_m - a.threshold_m) / 0.3));
  $("distance_bar").style.width = (100 * frac) + "%";
  $("force_bar").style.width = (100 * Math.min(1, s.force_n / s.f_max_n)) + "%";
  $("force_n").textContent = s.force_n.toFixed(1) + " N";
  $("device").textContent = s.device; $("perception").textContent = s.perception;
  $("kinect_caption").textContent = s.perception === "detector" ? "Kinect, detector boxes" : "Kinect, oracle outline";
  $("loop").textContent = `${s.loop.rate_hz} Hz, ${s.loop.overruns} overruns in ${s.loop.steps} steps`;
  const ctl = V.role === "control";
  for (const id of ["start", "stop", "reset"]) $(id).disabled = !ctl;
  if (!s.experimenter_view) $("experimenter_box").classList.add("hidden");
  if (s.rumble > 0) rumble(s.rumble);
}

for (const id of ["start", "stop", "reset"]) $(id).onclick = () => send({type: "cmd", name: id});

// keyboard: the physical keys held (KeyboardEvent.code), sent on every change and every
// 100 ms (the heartbeat)
const held = new Set();
function sendKeys(changed) {
  V.seq += 1;
  if (changed) { sentAt.set(V.seq, performance.now()); if (!waitingSeq) waitingSeq = V.seq; }
  send({type: "keys", down: [...held], seq: V.seq});
}
const OURS = new Set(["ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight", "PageUp", "PageDown"]);
document.addEventListener("keydown", (e) => {
  if (OURS.has(e.code)) e.preventDefault();
  if (held.has(e.code)) return;
  held.add(e.code); sendKeys(true);
});
document.addEventListener("keyup", (e) => { held.delete(e.code); sendKeys(true); });
window.addEventListener("blur", () => { held.clear(); sendKeys(true); });
setInterval(() => sendKeys(false), 100);

// gamepad: the first pad's axes and buttons at 60 Hz; rumble as the force cue
let pad = null, lastRumble = 0;
setInterval(() => {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  pad = null;
  for (const p of pads) if (p && p.connected) { pad = p; break; }
  if (!pad) return;
  V.seq += 1;
  const axes = Array.from(pad.axes);
  if (axes.some((x, i) => Math.abs(x) > 0.12)) { sentAt.set(V.seq, performance.now()); if (!waitingSeq) waitingSeq = V.seq; }
  send({type: "gamepad", axes: axes.map((x) => (Number.isFinite(x) ? x : null)),
        buttons: Array.from(pad.buttons, (b) => b.value), seq: V.seq, connected: true});
}, 16);
function rumble(r) {
  const now = performance.now();
  if (!pad || !pad.vibrationActuator || now - lastRumble < 100) return;
  lastRumble = now; V.rumbles += 1;
  pad.vibrationActuator.playEffect("dual-rumble", {duration: 120, strongMagnitude: r, weakMagnitude: r});
}

// experimenter view: drag to orbit, wheel to zoom, and the checkbox hides it
const orbit = {yaw: 0.6, pitch: 0.5, dist: 2.2};
let drag = null;
$("experimenter").addEventListener("mousedown", (e) => { drag = [e.clientX, e.clientY]; e.preventDefault(); });
window.addEventListener("mouseup", () => { drag = null; });
window.addEventListener("mousemove", (e) => {
  if (!drag) return;
  orbit.yaw -= (e.clientX - drag[0]) * 0.01; orbit.pitch += (e.clientY - drag[1]) * 0.01;
  orbit.pitch = Math.max(-0.2, Math.min(1.45, orbit.pitch)); drag = [e.clientX, e.clientY];
  send({type: "orbit", ...orbit});
});
$("experimenter").addEventListener("wheel", (e) => {
  orbit.dist = Math.max(0.5, Math.min(5, orbit.dist * (e.deltaY > 0 ? 1.1 : 0.9)));
  send({type: "orbit", ...orbit}); e.preventDefault();
});
$("show_experimenter").addEventListener("change", (e) => {
  $("experimenter").classList.toggle("hidden", !e.target.checked);
  send({type: "experimenter", show: e.target.checked});
});
ws.onopen = () => send({type: "experimenter", show: $("show_experimenter").checked});
