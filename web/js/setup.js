// The guided setup (POST/GET/DELETE /api/robot/setup, .../continue, .../skip): every step's instructions in
// words and a small drawing, always visible (a touch screen shows no tooltips), its progress and what it
// found; "setup" messages on the WebSocket keep it current.
import { api } from "./api.js";
import { emit } from "./events.js";
import { $, fmt } from "./util.js";

// a small drawing per step: the robot as a box on two wheels, and what the person does with it
const ROBOT = '<rect x="40" y="18" width="20" height="44" rx="3" fill="#cbd5e1" stroke="#334155"/>'
  + '<circle cx="50" cy="66" r="9" fill="#475569"/>';
const DRAWINGS = {
  usb: '<rect x="10" y="25" width="34" height="44" rx="4" fill="#f59e0b" stroke="#334155"/>'
    + '<rect x="19" y="34" width="16" height="12" fill="#fff"/><path d="M44 50 C60 50 60 30 78 30" stroke="#334155"'
    + ' fill="none" stroke-width="3"/><rect x="76" y="22" width="18" height="16" fill="#94a3b8"/>',
  on_back: '<rect x="22" y="52" width="56" height="18" rx="3" fill="#cbd5e1" stroke="#334155"/>'
    + '<circle cx="34" cy="42" r="9" fill="#475569"/><circle cx="66" cy="42" r="9" fill="#475569"/>'
    + '<path d="M30 26 a8 8 0 1 1 8 0" stroke="#2563eb" fill="none" stroke-width="2"/>',
  tilt: `<g transform="rotate(20 50 66)">${ROBOT}</g><path d="M70 20 q10 10 6 22" stroke="#2563eb" fill="none"`
    + ' stroke-width="2" marker-end="url(#arrow)"/>',
  held_top: `${ROBOT}<path d="M44 10 l6 8 l6 -8" stroke="#b45309" fill="none" stroke-width="3"/>`
    + '<line x1="10" y1="75" x2="90" y2="75" stroke="#334155"/>',
  turn: `${ROBOT}<path d="M50 6 a36 36 0 1 1 -30 16" stroke="#2563eb" fill="none" stroke-width="2"/>`,
  hang: '<circle cx="50" cy="18" r="9" fill="#475569"/><g transform="rotate(35 50 18)"><rect x="40" y="18"'
    + ' width="20" height="44" rx="3" fill="#cbd5e1" stroke="#334155"/></g><path d="M36 10 h-14 M64 10 h14"'
    + ' stroke="#b45309" stroke-width="4"/>',
  hang_mass: '<circle cx="50" cy="18" r="9" fill="#475569"/><g transform="rotate(35 50 18)"><rect x="40" y="18"'
    + ' width="20" height="44" rx="3" fill="#cbd5e1" stroke="#334155"/><rect x="42" y="56" width="16" height="10"'
    + ' fill="#dc2626"/></g><path d="M36 10 h-14 M64 10 h14" stroke="#b45309" stroke-width="4"/>',
  upright: `${ROBOT}<line x1="10" y1="75" x2="90" y2="75" stroke="#334155"/><path d="M70 30 h14" stroke="#b45309"`
    + ' stroke-width="3"/>',
  fit: '<polyline points="10,60 25,40 40,48 55,25 70,32 88,15" stroke="#7c3aed" fill="none" stroke-width="2"/>'
    + '<polyline points="10,62 25,43 40,45 55,28 70,30 88,18" stroke="#94a3b8" fill="none" stroke-dasharray="3 2"/>',
  apply: '<rect x="22" y="14" width="56" height="60" rx="4" fill="#f1f5f9" stroke="#334155"/>'
    + '<path d="M34 44 l10 10 l22 -24" stroke="#16a34a" fill="none" stroke-width="4"/>',
};
const ARROW = '<defs><marker id="arrow" viewBox="0 0 10 10" refX="5" refY="5" markerWidth="5" markerHeight="5"'
  + ' orient="auto"><path d="M0 0 L10 5 L0 10 z" fill="#2563eb"/></marker></defs>';

let job = null;

function drawing(name) {
  return `<svg viewBox="0 0 100 80" width="120" height="96" role="img" aria-label="${name}">${ARROW}`
    + `${DRAWINGS[name] || ""}</svg>`;
}

function foundText(step) {
  const f = step.found;
  if (!f) return step.message || "";
  if (step.name === "fit" && f.values) {
    return f.values.map((r) => `${r.name}: ${fmt(r.value)}`
      + (r.interval ? ` [${fmt(r.interval[0])}, ${fmt(r.interval[1])}]` : "")
      + ` (default ${fmt(r.default)}${r.truth !== undefined ? `, hidden truth ${fmt(r.truth)}` : ""}) from ${r.from}`)
      .join("\n");
  }
  return Object.entries(f).filter(([k]) => k !== "checks")
    .map(([k, v]) => `${k}: ${typeof v === "number" ? fmt(v) : JSON.stringify(v)}`).join("\n");
}

function showStep(step) {
  $("setup-step-title").textContent = `${step.title} (${step.state})`;
  $("setup-drawing").innerHTML = drawing(step.drawing);
  $("setup-instructions").textContent = step.instructions;
  $("setup-prompt").textContent = step.prompt || "";
  $("setup-progress").value = step.progress || 0;
  $("setup-found").textContent = (step.message && step.state === "failed" ? `${step.message}\n` : "")
    + (step.state === "failed" ? "" : foundText(step));
  const inputs = $("setup-inputs");
  // what the person typed survives a new message about the same step
  const typed = inputs.dataset.step === step.name
    ? Object.fromEntries([...inputs.querySelectorAll("input")].map((i) => [i.name, i.value])) : {};
  inputs.dataset.step = step.name;
  inputs.replaceChildren();
  for (const [name, what] of Object.entries(step.inputs || {})) {
    const label = document.createElement("label");
    label.textContent = `${what} `;
    const input = document.createElement("input");
    input.type = "number";
    input.step = "any";
    input.name = name;
    input.id = `setup-input-${name}`;
    input.value = typed[name] || "";
    label.append(input);
    inputs.append(label);
  }
  const running = step.state === "running";
  $("setup-continue").disabled = running;
  $("setup-continue").textContent = step.state === "failed" ? "Try again" : "Continue: done, go";
  $("setup-skip").disabled = running;
}

export function showSetup(j) {
  // a request's answer may arrive after a newer WebSocket message: the newer snapshot stays
  if (j && job && j.id === job.id && j.version < job.version) return;
  job = j;
  $("setup-status").textContent = !j || j.state === "none" ? "not started: the steps it takes are below"
    : `${j.state}${j.message ? `: ${j.message}` : ""} (robot busy ${fmt(j.robot_seconds)} s)`;
  const list = $("setup-steps");
  list.replaceChildren();
  for (const s of j ? j.steps : []) {
    const li = document.createElement("li");
    li.dataset.step = s.name;
    li.className = `step-${s.state}`;
    const head = document.createElement("b");
    head.textContent = `${s.title}: ${s.state}`;
    const words = document.createElement("div");
    words.className = "hint";
    words.textContent = s.instructions;
    li.append(head, words);
    if (j.state === "running" && ["passed", "failed", "skipped"].includes(s.state)) {
      const again = document.createElement("button");
      again.textContent = "repeat";
      again.onclick = () => proceed(s.name).catch(() => {});
      li.append(" ", again);
    }
    const found = document.createElement("pre");
    found.className = "setup-found-line";
    found.textContent = s.state === "passed" || s.state === "failed" ? foundText(s) : "";
    li.append(found);
    list.append(li);
  }
  const running = j && j.state === "running";
  $("setup-current").hidden = !(running && j.current);
  if (running && j.current) showStep(j.current);
  $("setup-start").disabled = running;
  $("setup-cancel").disabled = !running;
  if (j && ["done", "cancelled", "failed"].includes(j.state)) emit("robot-changed");
}

export async function refreshSetup() {
  try {
    showSetup(await api("GET", "/api/robot/setup"));
  } catch {
    showSetup(null);
  }
}

export async function startSetup() {
  showSetup(await api("POST", "/api/robot/setup", {}));
}

export async function proceed(step) {
  const inputs = {};
  for (const input of $("setup-inputs").querySelectorAll("input")) {
    if (input.value !== "") inputs[input.name] = Number(input.value);
  }
  const body = step ? { step } : (Object.keys(inputs).length ? { inputs } : {});
  showSetup(await api("POST", "/api/robot/setup/continue", body));
}

export async function skipStep() {
  showSetup(await api("POST", "/api/robot/setup/skip", {}));
}

export async function cancelSetup() {
  showSetup(await api("DELETE", "/api/robot/setup"));
}

export function onSetup(j) {
  showSetup(j);
}
