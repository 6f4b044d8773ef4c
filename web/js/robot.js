// The robot profile: every parameter with its unit and provenance (editable), the bring-up check, the
// identification experiments, a fit of them and applying it.  Everything goes through /api/robot.
import { api } from "./api.js";
import { makeChart } from "./charts.js";
import { $, fmt } from "./util.js";

let fitChart = null;

function showResiduals(fits) {
  const withResiduals = fits.find((f) => f.residuals && Object.keys(f.residuals).length);
  if (!withResiduals) return;
  const [name, values] = Object.entries(withResiduals.residuals)[0];
  if (!fitChart) fitChart = makeChart($("chart-fit"), [{ label: name, color: "#7c3aed" }], { yLabel: name, window: false, height: 180 });
  fitChart.setData([values.map((_, i) => i * 0.01), values.map((v) => -v)]);
  $("chart-fit").dataset.points = String(values.length);
  $("fit-caption").textContent = `${withResiduals.kind} ${name}: measured minus fitted, per sample (the last fifth held out)`;
}

const edits = {};           // parameter -> the value typed, until saved

function cell(text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  return td;
}

function provenance(p) {
  if (p.source === "identified") {
    const iv = p.interval ? ` [${fmt(p.interval[0])}, ${fmt(p.interval[1])}]` : "";
    return `identified${iv}${p.run ? ` from ${p.run}` : ""}`;
  }
  return p.source === "user" ? `entered${p.note ? `: ${p.note}` : ""}` : "default (Table 1 / NXTway-GS)";
}

export function showRobot(robot) {
  $("robot-name").textContent = robot.name + (robot.file ? ` (${robot.file})` : "");
  const body = $("robot-table").querySelector("tbody");
  body.replaceChildren();
  for (const [name, p] of Object.entries(robot.parameters)) {
    const tr = document.createElement("tr");
    tr.dataset.param = name;
    tr.append(cell(name), cell(p.unit));
    const td = document.createElement("td");
    const input = document.createElement("input");
    input.type = "number";
    input.step = "any";
    input.value = name in edits ? edits[name] : String(Number(p.value.toPrecision(6)));
    input.setAttribute("aria-label", name);
    input.oninput = () => { edits[name] = input.value; $("robot-save").disabled = false; };
    td.append(input);
    tr.append(td, cell(provenance(p), `source-${p.source}`), cell(p.description, "hint"));
    body.append(tr);
  }
  const w = robot.wiring;
  $("robot-wiring").textContent = `gyro ${w.gyro} (${w.gyro_sign > 0 ? "as NXTway-GS" : "mounted reversed"}), `
    + `right wheel ${w.right_motor}${w.right_sign < 0 ? " (backwards)" : ""}, `
    + `left wheel ${w.left_motor}${w.left_sign < 0 ? " (backwards)" : ""}`;
  const b = robot.bring_up;
  $("bring-up-result").textContent = !b.checked ? "not checked yet"
    : (b.passed ? `passed (${b.at})` : `not passed: ${b.reasons.join("; ") || `steps done: ${b.done.join(", ")}`}`);
  $("bring-up-result").className = b.checked && !b.passed && b.reasons.length ? "error-text" : "hint";
  $("robot-save").disabled = Object.keys(edits).length === 0;
}

export async function refreshRobot() {
  showRobot(await api("GET", "/api/robot"));
  await refreshExperiments();
}

const KIND_NAMES = { motor_test: "motor test", balance_prbs: "balancing test" };

// the experiments recorded on this robot to choose from, the latest of each kind chosen (no ids to type)
export async function refreshExperiments() {
  const ex = await api("GET", "/api/robot/experiments");
  const select = $("fit-runs");
  select.replaceChildren();
  for (const [kind, runs] of Object.entries(ex.runs)) {
    for (const r of runs) {
      const opt = document.createElement("option");
      opt.value = r.id;
      const when = r.started_at ? new Date(r.started_at * 1000).toLocaleString() : r.id;
      opt.textContent = `${KIND_NAMES[kind] || kind}, ${when} (${r.end_reason})`;
      opt.selected = ex.latest[kind] === r.id;
      select.append(opt);
    }
  }
  for (const b of ex.body_tests) {
    const opt = document.createElement("option");
    opt.disabled = true;
    opt.textContent = `body test${b.added_mass_kg ? ` with ${fmt(b.added_mass_kg)} kg taped` : ""}, ${b.at}`;
    select.append(opt);
  }
}

export async function saveRobot() {
  const parameters = {};
  for (const [k, v] of Object.entries(edits)) parameters[k] = Number(v);
  const out = await api("PUT", "/api/robot", { parameters, note: $("robot-note").value || "entered in the dashboard" });
  for (const k of Object.keys(edits)) delete edits[k];
  showRobot(out.profile);
}

export async function undoRobot() {
  showRobot((await api("POST", "/api/robot/undo")).profile);
}

export async function bringUp(step) {
  const prompts = {
    gyro_sign: "tilt the robot forward (nose down) now...",
    gyro_scale: "hold the robot still, then turn it one full turn about its axle, slowly, and hold it as it was...",
    motors: "each motor turns for a moment (robot on its back, wheels free)...",
    directions: "each wheel is pushed forward for a moment (robot on the floor, held lightly)...",
  };
  $("bring-up-result").textContent = prompts[step];
  const out = await api("POST", "/api/robot/bring-up", { step, robot_lying: step === "motors" });
  showRobot(out.profile);
}

export async function startExperiment(kind) {
  const run = await api("POST", "/api/robot/experiments", { kind, robot_lying: kind === "motor_test" });
  const box = $("fit-runs");
  box.value = box.value ? `${box.value}, ${run.id}` : run.id;
}

let lastFit = null;

export async function fitRobot() {
  const runs = [...$("fit-runs").selectedOptions].map((o) => o.value).filter(Boolean);
  $("fit-out").textContent = "fitting...";
  lastFit = await api("POST", "/api/robot/fit", { runs });
  const lines = [];
  for (const f of lastFit.fits) {
    lines.push(`${f.kind}${f.run ? ` (run ${f.run})` : ""}: nrmse ${JSON.stringify(f.nrmse)}, held out ${JSON.stringify(f.held_out_nrmse)}`);
    for (const [k, p] of Object.entries(f.parameters)) {
      const range = p.interval ? `[${fmt(p.interval[0])}, ${fmt(p.interval[1])}]` : "(not pinned by the run)";
      lines.push(`  ${k} = ${fmt(p.value)}  ${range}  (was ${fmt(p.start)})`);
    }
    if (f.fixed && f.fixed.not_pinned) lines.push(`  ${f.fixed.not_pinned}`);
  }
  $("fit-out").textContent = lines.join("\n");
  showResiduals(lastFit.fits);
  $("fit-apply").disabled = false;
}

export async function applyFit() {
  if (!lastFit) return;
  const out = await api("POST", `/api/robot/fit/${lastFit.id}/apply`, { redesign: $("fit-redesign").checked });
  showRobot(out.profile);
  $("fit-apply").disabled = true;
}
