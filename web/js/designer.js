// The designer: a candidate's poles, predicted response and robustness before Apply; the live controller,
// its adjustments and its history.
import { api, showError } from "./api.js";
import { charts, uUnit } from "./charts.js";
import { emit } from "./events.js";
import { state } from "./state.js";
import { $, DEG, fmt, fmtPct, last } from "./util.js";

export function parsePoles(text) {
  return text.split(",").map((s) => s.trim()).filter(Boolean).map((s) => {
    const m = s.replace(/\s+/g, "").replace("i", "j").match(/^([+-]?[\d.eE+-]*?)([+-][\d.eE]*)j$/);
    if (m) return [Number(m[1] || 0), Number(m[2] === "+" || m[2] === "-" ? m[2] + "1" : m[2])];
    const v = Number(s);
    if (Number.isNaN(v)) throw new Error(`"${s}" is not a pole like 0.65+0.24j`);
    return v;
  });
}

export function designBody() {
  if ($("kind").value === "balance") {
    const body = { kind: "balance", sample_time: Number($("b-sample-time").value), delay: Number($("b-delay").value),
      gearbox: $("b-gearbox").checked };
    if ($("b-poles").value.trim()) { body.poles = parsePoles($("b-poles").value); return body; }
    const weights = {};
    for (const name of ["phi", "phi_dot", "theta", "theta_dot", "theta_integral"]) {
      const v = $(`w-${name}`).value;
      if (v !== "") weights[name] = Number(v);
    }
    if (Object.keys(weights).length) body.weights = weights;
    if ($("b-r").value !== "") body.r = Number($("b-r").value);
    return body;
  }
  const body = { kind: "pid", domain: $("domain").value, model: $("model").value,
    sample_time: Number($("sample-time").value) };
  if ($("poles").value.trim()) body.poles = parsePoles($("poles").value);
  else {
    body.zeta = Number($("zeta").value); body.wn = Number($("wn").value);
    if ($("extra").value.trim()) body.extra = parsePoles($("extra").value);
  }
  return body;
}

export function gainsOf(d) {
  if (d.kind === "balance" || d.k_phi !== undefined) return ["k_phi", "k_phi_dot", "k_theta", "k_theta_dot", "k_i", "k_u1", "k_u2"].filter((k) => d[k] !== undefined);
  return d.domain === "continuous" ? ["kp", "ki", "kd"] : ["q0", "q1", "q2", "gamma"];
}

export function fmtGains(d) {
  return gainsOf(d).map((k) => `${k} = ${fmt(d[k], 6)}`).join("\n") +
    `\nT0 = ${fmt(d.sample_time)} s · stable: ${d.stable}` +
    (d.max_pole_magnitude != null ? ` · max |z| ${fmt(d.max_pole_magnitude, 5)}` : "");
}

export function showSwitch() {
  const balance = $("kind").value === "balance";
  $("pid-fields").hidden = balance; $("balance-fields").hidden = !balance;
}

export function defineMetrics(sim, design, phi0deg) {
  const m = sim.metrics || {}, unit = sim.kind === "balance" ? "V" : uUnit();
  const rows = [];
  if (sim.fell) {
    rows.push(["falls", `at t = ${fmt(sim.fell_at)} s: no settling time or overshoot to report`]);
  } else {
    rows.push(["settling time (2 %)", m.settling_time == null ? "stays outside 2 % of phi0 for the whole preview" : `${fmt(m.settling_time)} s`,
      "the last time |phi| is above 2 % of the initial lean phi0"]);
    rows.push(["overshoot", fmtPct(m.overshoot), `the largest swing past upright, as a fraction of phi0 = ${fmt(phi0deg)} deg ` +
      "(100 % = it leans as far the other way as it started)"]);
  }
  rows.push(["peak |u|", `${fmt(m.peak_abs_u)} ${unit}`, "the largest controller output of the preview"]);
  const pred = design && design.predicted;
  if (pred && pred.dominant_settling_time_2pct != null) {
    rows.push(["dominant pair estimate", `settling ${fmt(pred.dominant_settling_time_2pct)} s, overshoot ${fmtPct(pred.dominant_overshoot)}`,
      "from zeta and wn alone (4 / zeta wn, exp(-pi zeta / sqrt(1 - zeta²))): the second-order figures; the loop has more poles"]);
  }
  rows.push(...limitCycleRows(sim.limit_cycle, unit));
  $("preview-metrics").innerHTML = rows.map(([k, v, why]) => `<dt>${k}</dt><dd>${v}${why ? `<br><small>${why}</small>` : ""}</dd>`).join("");
  $("preview-metrics").dataset.limitCycle = JSON.stringify(sim.limit_cycle || null);
}

function cycleText(c, unit) {
  return `phi ±${fmt(c.phi_amplitude_deg)} deg, u ±${fmt(c.u_amplitude_v)} ${unit} at ${fmt(c.frequency_hz)} Hz`;
}

// what the gear play will keep the robot doing: simulated, and the describing function of the play beside it
export function limitCycleRows(lc, unit) {
  if (!lc) return [];
  const rows = [];
  const s = lc.simulated || {};
  rows.push(["limit cycle (simulated)", s.measured ? cycleText(s, unit) : (s.reason || "not simulated"),
    s.measured ? `the ${fmt(s.from_s)} s after the start left out; p95 |phi| ${fmt(s.p95_abs_phi_deg)} deg, p99 |u| ` +
      `${fmt(s.p99_abs_u)} ${unit} (the nxt physics: gear play, friction, quantization)` : ""]);
  const df = lc.describing_function || {};
  if (df.applies && df.limit_cycle) {
    rows.push(["limit cycle (describing function)", cycleText(df, unit),
      `the play as a dead zone in the mesh: deflection ±${fmt(df.deflection_amplitude_deg)} deg (play and Coulomb ` +
      "friction of the simulation aside: the backlash alone)"]);
  } else {
    const alone = df.linear_law_alone;
    rows.push(["limit cycle (describing function)", df.applies ? (df.reason || "none") : `does not apply: ${df.reason}`,
      alone && alone.limit_cycle ? `the linear law without its gearbox part would keep ${cycleText(alone, unit)}` : ""]);
  }
  return rows;
}

export async function showPreview(sim, design, source) {
  charts.preview.setData([sim.t, sim.phi.map((x) => x * DEG)]);
  $("chart-preview").dataset.points = String(sim.t.length);
  $("legend-preview").textContent = sim.fell ? "falls" : `phi at 5 s ${fmt(last(sim.phi) * DEG)} deg`;
  defineMetrics(sim, design, Number($("phi0").value) || 0.6);
  $("designer-source").textContent = source;
}

export async function showRobustness(body) {
  const el = $("robustness");
  if ($("kind").value !== "balance") { el.textContent = "Robustness: estimated for the balancing controller (on the NXT physics)."; return; }
  if (state.run) { el.textContent = "Robustness: not estimated while a run keeps its deadlines."; return; }
  el.textContent = "Robustness: estimating (200 runs x 10 s over battery, mass, delay and sensor spreads)...";
  const r = await api("POST", "/api/robustness", { runs: 200, duration: 10, ...(body ? { design: body } : {}) });
  const e = r.robustness;
  const s = e.spread;
  el.textContent = `Robustness (${e.runs} runs x ${fmt(e.duration)} s on the NXT physics, gear play ` +
    `${fmt(s.gap_deg[0])}-${fmt(s.gap_deg[1])} deg, Coulomb ${fmt(s.coulomb[0])}-${fmt(s.coulomb[1])} N m): ` +
    `${fmtPct(e.stayed_up)} stay up; 95 % of them keep p95 |phi| under ${fmt(e.p95_abs_phi_deg)} deg ` +
    `after 2 s, wheel travel under ${fmt(100 * e.p95_travel_m)} cm, p99 |volts| under ${fmt(e.p99_abs_volts)} V ` +
    `(the median robot's ${fmt(e.median_p99_volts)} V). By region of play and friction:`;
  el.dataset.stayedUp = String(e.stayed_up);
  showRegions(e.regions || []);
}

// the estimate per region of gear play (rows) x Coulomb friction (columns): where the design is weak
function showRegions(regions) {
  const table = $("robustness-map");
  table.replaceChildren();
  table.hidden = !regions.length;
  if (!regions.length) return;
  const key = (r) => r.join("-");
  const gaps = [...new Map(regions.map((c) => [key(c.gap_deg), c.gap_deg])).values()];
  const frictions = [...new Map(regions.map((c) => [key(c.coulomb), c.coulomb])).values()];
  const head = table.insertRow();
  head.insertCell().textContent = "play \\ Coulomb";
  for (const f of frictions) head.insertCell().textContent = `${fmt(f[0], 2)}-${fmt(f[1], 2)} N m`;
  for (const g of gaps) {
    const row = table.insertRow();
    row.insertCell().textContent = `${fmt(g[0], 2)}-${fmt(g[1], 2)} deg`;
    for (const f of frictions) {
      const c = regions.find((x) => key(x.gap_deg) === key(g) && key(x.coulomb) === key(f));
      const cell = row.insertCell();
      if (!c || !c.runs) { cell.textContent = "-"; continue; }
      const fell = c.stayed_up < 1;
      cell.className = fell ? "bad" : (c.p95_abs_phi_deg > 0.6 ? "fair" : "good");
      cell.textContent = fell ? `${fmtPct(c.stayed_up)} up` : `${fmt(c.p95_abs_phi_deg, 2)} deg`;
      cell.title = `${c.runs} robots: ${fmtPct(c.stayed_up)} stayed up; p95 |phi| ${fmt(c.p95_abs_phi_deg)} deg ` +
        `(95th percentile robot), ${fmt(c.median_abs_phi_deg)} (median); p99 |volts| ${fmt(c.median_p99_volts)} V ` +
        "(median robot)";
      cell.dataset.stayedUp = String(c.stayed_up);
    }
  }
}

// a field the user has typed into keeps what they typed: the live design fills only the others
const edited = new Set();
document.addEventListener("input", (ev) => { if (ev.target.closest && ev.target.closest("#designer")) edited.add(ev.target.id); });

function fill(id, value) {
  if (value != null && !edited.has(id)) $(id).value = value;
}

export async function loadLiveDesign() {
  const c = await api("GET", "/api/controller");
  state.controller = c;
  const d = c.design || {};
  if (!edited.has("kind")) { $("kind").value = c.kind; showSwitch(); }
  if (c.kind === "balance") {
    fill("b-sample-time", c.sample_time);
    fill("b-delay", d.delay);
    for (const [name, v] of Object.entries(d.weights || {})) if ($(`w-${name}`)) fill(`w-${name}`, v);
    if (d.weights && d.weights.r !== undefined) fill("b-r", d.weights.r);
  } else {
    fill("sample-time", c.sample_time);
    fill("zeta", d.zeta);
    fill("wn", d.wn);
    fill("domain", d.domain);
    fill("model", d.model);
  }
  $("gains-out").textContent = "live\n" + fmtGains({ ...d, ...c });
  if (d.closed_loop_poles) drawPoles(d.closed_loop_poles, "discrete");
  const sim = await api("POST", "/api/simulate", { phi0_deg: Number($("phi0").value) || 0.6, duration: 5 });
  await showPreview(sim, d, "(showing the live design)");
  await showRobustness(null).catch(() => {});
}

export async function preview() {
  let body;
  try { body = designBody(); } catch (e) { showError(e.message); return; }
  const d = await api("POST", "/api/design", body);
  $("gains-out").textContent = "candidate (not applied)\n" + fmtGains(d);
  drawPoles(d.closed_loop_poles, d.domain === "continuous" ? "continuous" : "discrete");
  if (d.domain === "continuous") {
    $("preview-metrics").innerHTML = "<dt>continuous design</dt><dd>It cannot drive the sampled loop; switch to discrete to preview it on the plant.</dd>";
    return;
  }
  const phi0 = Number($("phi0").value) || 0.6;
  const sim = body.kind === "balance"
    ? await api("POST", "/api/simulate", { design: body, phi0_deg: phi0, duration: 5 })
    : await api("POST", "/api/simulate", { q0: d.q0, q1: d.q1, q2: d.q2, gamma: d.gamma, sample_time: d.sample_time,
      phi0_deg: phi0, duration: 5 });
  await showPreview(sim, d, "(showing a candidate: Apply makes it live)");
  await showRobustness(body.kind === "balance" ? body : null).catch(() => {});
}

export async function applyDesign() {
  let body;
  try { body = designBody(); } catch (e) { showError(e.message); return; }
  const d = await api("POST", "/api/design", { ...body, apply: true });
  $("gains-out").textContent = "applied\n" + fmtGains(d);
  await refreshController();
  $("designer-source").textContent = "(applied: now the live design)";
}

export function drawPoles(poles, domain) {
  const c = $("pzmap"), g = c.getContext("2d"), W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  const span = domain === "discrete" ? Math.max(1.3, ...poles.map(([re, im]) => Math.hypot(re, im) * 1.1))
    : Math.max(5, ...poles.map(([re, im]) => Math.max(Math.abs(re), Math.abs(im)))) * 1.2;
  const sx = (x) => W / 2 + (x / span) * (W / 2), sy = (y) => H / 2 - (y / span) * (H / 2);
  g.strokeStyle = "#bbb"; g.beginPath(); g.moveTo(0, H / 2); g.lineTo(W, H / 2); g.moveTo(W / 2, 0); g.lineTo(W / 2, H); g.stroke();
  if (domain === "discrete") { g.strokeStyle = "#2563eb"; g.beginPath(); g.arc(sx(0), sy(0), W / 2 / span, 0, 2 * Math.PI); g.stroke(); }
  g.strokeStyle = "#c0262d"; g.lineWidth = 2;
  for (const [re, im] of poles) {
    const x = sx(re), y = sy(im);
    g.beginPath(); g.moveTo(x - 5, y - 5); g.lineTo(x + 5, y + 5); g.moveTo(x + 5, y - 5); g.lineTo(x - 5, y + 5); g.stroke();
  }
  g.lineWidth = 1; g.fillStyle = "#666";
  const worst = Math.max(...poles.map(([re, im]) => Math.hypot(re, im)));
  g.fillText(domain === "discrete" ? `z-plane: unit circle, max |z| ${fmt(worst)}` : "s-plane", 6, 14);
  $("pz-caption").textContent = `${poles.length} poles`;
  c.dataset.poles = String(poles.length);
}

export async function refreshController() {
  const c = await api("GET", "/api/controller");
  state.controller = c;
  const names = gainsOf(c);
  $("controller-out").textContent = `${c.kind === "balance" ? "balancing controller" : "PID"}: ` +
    names.map((k) => `${k} = ${fmt(c[k], 6)}`).join(", ") + `\nT0 = ${fmt(c.sample_time)} s, u limit = ${c.u_limit == null ? "none" : fmt(c.u_limit)}`;
  const sel = $("adjust-gain");
  if (sel.dataset.names !== names.join(",")) {
    sel.innerHTML = names.map((k) => `<option>${k}</option>`).join(""); sel.dataset.names = names.join(",");
  }
  $("q0plus3").disabled = c.kind !== "pid";
  const hist = await api("GET", "/api/controller/history");
  $("history").querySelector("tbody").innerHTML = hist.slice().reverse().map((e) => {
    const changed = Object.keys(e.after).filter((k) => e.before[k] !== e.after[k]);
    const text = changed.map((k) => `${k} ${fmt(e.before[k], 5)} → <b>${fmt(e.after[k], 5)}</b>`).join(", ") || "same gains";
    return `<tr><td>${e.id}</td><td>${e.source}</td><td>${e.kind_after}</td><td>${e.k ?? "–"}</td><td>${text}</td></tr>`;
  }).join("");
  emit("state-changed");
}

export async function adjust(gain, percent) {
  await api("POST", "/api/controller/adjust", { gain, percent });
  await refreshController();
}
