// Driving from the page: arrow keys or WASD, the on-screen pad (touch or mouse), a gamepad's left stick.
// Each source gives a forward and a turn axis in [-1, 1]; the strongest source in use sends
// PUT /api/drive every SEND_MS while the live stream is up (the service's dead-man rule stops the robot if
// the page goes quiet: a closed tab, a lost WebSocket).  Letting go sends one zero command: it stops at once.
import { api } from "./api.js";
import { state } from "./state.js";
import { $, fmt } from "./util.js";

const SEND_MS = 100;              // 10 Hz: well inside the default 0.5 s dead-man time
const STICK_DEADZONE = 0.12;      // a gamepad's sticks rest a little off centre
const KEYS = {
  ArrowUp: [1, 0], KeyW: [1, 0], ArrowDown: [-1, 0], KeyS: [-1, 0],
  ArrowLeft: [0, 1], KeyA: [0, 1], ArrowRight: [0, -1], KeyD: [0, -1],
};

export const drive = { limits: null, available: false, held: new Set(), pad: [0, 0], padActive: false,
  sent: 0, lastCommand: null, sending: false };

function typing(ev) {
  const t = ev.target;
  return t && (t.tagName === "INPUT" || t.tagName === "SELECT" || t.tagName === "TEXTAREA");
}

function keyAxes() {
  let fwd = 0, turn = 0;
  for (const code of drive.held) { fwd += KEYS[code][0]; turn += KEYS[code][1]; }
  return [Math.max(-1, Math.min(1, fwd)), Math.max(-1, Math.min(1, turn))];
}

function gamepadAxes() {
  const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()).filter(Boolean) : [];
  for (const p of pads) {
    const x = p.axes[0] || 0, y = p.axes[1] || 0;       // the standard mapping's left stick; up is negative
    const fwd = Math.abs(y) > STICK_DEADZONE ? -y : 0, turn = Math.abs(x) > STICK_DEADZONE ? -x : 0;
    if (fwd || turn) return [fwd, turn];
  }
  return [0, 0];
}

// the source that drives now: keys first, then the pad, then a gamepad
function command() {
  const sources = [["dashboard", keyAxes()], ["dashboard", drive.padActive ? drive.pad : [0, 0]],
    ["gamepad", gamepadAxes()]];
  for (const [source, [fwd, turn]] of sources) {
    if (fwd || turn) return { source, fwd, turn };
  }
  return null;
}

async function tick() {
  // no live stream, no driving: a page that cannot see the robot says nothing, and its last command lapses
  if (!state.connected || !state.run || !drive.available || !drive.limits || drive.sending) return;
  const c = command();
  if (!c && !drive.lastCommand) return;                      // idle: nothing to say
  const body = c ? { speed: c.fwd * drive.limits.max_speed, turn: c.turn * drive.limits.max_turn, source: c.source }
    : { speed: 0, turn: 0, source: drive.lastCommand.source };  // let go: stop now, then say nothing more
  drive.sending = true;
  try {
    await api("PUT", "/api/drive", body);
    drive.sent += 1;
    drive.lastCommand = c ? body : null;
  } catch (e) {
    drive.lastCommand = null;                                 // refused (shown by api()): do not repeat it
  } finally {
    drive.sending = false;
  }
  showDrive(body);
}

function showDrive(body) {
  const el = $("drive-now");
  el.textContent = body && (body.speed || body.turn)
    ? `speed ${fmt(body.speed, 3)} m/s, turn ${fmt(body.turn, 3)} rad/s (${body.source})` : "standing";
  const card = $("drive-card");
  card.dataset.speed = String(body ? body.speed : 0);
  card.dataset.turn = String(body ? body.turn : 0);
  card.dataset.sent = String(drive.sent);
}

export async function refreshDrive() {
  const s = await api("GET", "/api/drive");
  drive.limits = s.limits; drive.available = s.available;
  $("drive-limits").textContent = s.available
    ? `up to ${fmt(s.limits.max_speed, 3)} m/s and ${fmt(s.limits.max_turn, 3)} rad/s; stops ${fmt(s.deadman, 3)} s after the last command`
    : `the live controller (${s.kind}) cannot drive: it has no wheel loop (design the balancing controller)`;
}

function padFrom(ev) {
  const r = $("drive-pad").getBoundingClientRect();
  const x = (ev.clientX - r.left) / r.width * 2 - 1, y = (ev.clientY - r.top) / r.height * 2 - 1;
  drive.pad = [Math.max(-1, Math.min(1, -y)), Math.max(-1, Math.min(1, -x))];
  const knob = $("drive-knob");
  knob.style.left = `${50 - 50 * drive.pad[1]}%`; knob.style.top = `${50 - 50 * drive.pad[0]}%`;
}

function padRelease() {
  drive.padActive = false; drive.pad = [0, 0];
  const knob = $("drive-knob");
  knob.style.left = "50%"; knob.style.top = "50%";
}

export function wireDrive() {
  document.addEventListener("keydown", (ev) => {
    if (!(ev.code in KEYS) || typing(ev) || !state.run || !drive.available) return;
    ev.preventDefault();                                     // driving: the arrow keys do not scroll the page
    drive.held.add(ev.code);
  });
  document.addEventListener("keyup", (ev) => { drive.held.delete(ev.code); });
  window.addEventListener("blur", () => { drive.held.clear(); padRelease(); });   // a key let go elsewhere
  const pad = $("drive-pad");
  pad.addEventListener("pointerdown", (ev) => { pad.setPointerCapture(ev.pointerId); drive.padActive = true; padFrom(ev); });
  pad.addEventListener("pointermove", (ev) => { if (drive.padActive) padFrom(ev); });
  pad.addEventListener("pointerup", padRelease);
  pad.addEventListener("pointercancel", padRelease);
  setInterval(() => { tick().catch(() => {}); }, SEND_MS);
}
