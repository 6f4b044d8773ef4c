// nxt-balance dashboard: talks to the service only through /api and /ws/telemetry.
const DEG = 180 / Math.PI;
const WINDOW_S = 10;
const $ = (id) => document.getElementById(id);

// ------------------------------------------------------------------ API and errors
function describeError(status, body) {
  if (body && Array.isArray(body.detail)) {
    return body.detail.map((d) => `${(d.loc || []).filter((x) => x !== "body").join(".") || "request"}: ${d.msg}`).join("; ");
  }
  if (body && typeof body.detail === "string") return body.detail;
  return `the service answered ${status}`;
}

function showError(text) {
  const el = $("error");
  el.textContent = text;
  el.hidden = false;
  clearTimeout(showError.timer);
  showError.timer = setTimeout(() => { el.hidden = true; }, 8000);
}

async function api(method, path, body) {
  let res;
  try {
    // always JSON: the service refuses state changes of any other type (a cross-site form could send those)
    res = await fetch(path, { method, headers: method === "GET" ? {} : { "content-type": "application/json" },
                              body: method === "GET" ? undefined : JSON.stringify(body || {}) });
  } catch (e) {
    showError(`Cannot reach the service (${e.message}).`);
    throw e;
  }
  const type = res.headers.get("content-type") || "";
  const data = type.includes("json") ? await res.json() : await res.text();
  if (!res.ok) {
    const msg = describeError(res.status, data);
    showError(`${method} ${path} failed: ${msg}`);
    throw new Error(msg);
  }
  return data;
}

// ------------------------------------------------------------------ charts
// Without the chart library (a checkout where `npm ci --prefix web` never ran) the page still
// works: charts become no-ops and a banner says what to run; EMERGENCY STOP never depends on them.
const CHARTS_AVAILABLE = typeof uPlot === "function";
const NO_CHART = { setData() {}, setSize() {} };

function makeChart(el, series, opts = {}) {
  if (!CHARTS_AVAILABLE) return NO_CHART;
  const width = Math.max(240, el.clientWidth || 300);
  const data = [[], ...series.map(() => [])];
  const plot = new uPlot({
    width, height: opts.height || 180, legend: { show: series.length > 1 },
    scales: { x: { time: false } },
    series: [{ label: "t (s)" }, ...series.map((s) => ({ stroke: s.color, label: s.label, width: 1.5, ...(s.extra || {}) }))],
    axes: [{ size: 30 }, { size: 50 }],
  }, data, el);
  new ResizeObserver(() => plot.setSize({ width: Math.max(240, el.clientWidth), height: opts.height || 180 })).observe(el);
  return plot;
}

const live = { t: [], phi: [], phi_dot: [], u: [], theta: [], theta_dot: [], count: 0, limit: null, dirty: false };
let charts = {};

function initCharts() {
  charts.phi = makeChart($("chart-phi"), [{ label: "phi", color: "#2563eb" }]);
  charts.phidot = makeChart($("chart-phidot"), [{ label: "phi_dot", color: "#0891b2" }]);
  charts.u = makeChart($("chart-u"), [{ label: "u", color: "#c2410c" },
    { label: "+limit", color: "#dc2626", extra: { dash: [4, 4], points: { show: false } } },
    { label: "-limit", color: "#dc2626", extra: { dash: [4, 4], points: { show: false } } }]);
  charts.theta = makeChart($("chart-theta"), [{ label: "theta", color: "#7c3aed" }, { label: "theta_dot", color: "#16a34a" }]);
  charts.preview = makeChart($("chart-preview"), [{ label: "predicted phi", color: "#2563eb" }]);
  charts.runs = makeChart($("chart-runs"), [{ label: "run A", color: "#2563eb" }, { label: "run B", color: "#dc2626" }]);
}

function pushSamples(samples) {
  for (const s of samples) {
    live.t.push(s.t); live.phi.push(s.phi * DEG); live.phi_dot.push(s.phi_dot * DEG);
    live.u.push(s.u); live.theta.push(s.theta); live.theta_dot.push(s.theta_dot);
    live.count += 1;
  }
  const tEnd = live.t[live.t.length - 1];
  let cut = 0;
  while (cut < live.t.length && live.t[cut] < tEnd - WINDOW_S) cut++;
  if (cut) for (const k of ["t", "phi", "phi_dot", "u", "theta", "theta_dot"]) live[k].splice(0, cut);
  const last = samples[samples.length - 1];
  mimic.phi = last.phi; mimic.theta = last.theta;
  live.dirty = true;
}

function clearLive() {
  for (const k of ["t", "phi", "phi_dot", "u", "theta", "theta_dot"]) live[k] = [];
  live.count = 0; live.dirty = true;
}

function redraw() {
  if (live.dirty) {
    live.dirty = false;
    charts.phi.setData([live.t, live.phi]);
    $("chart-phi").dataset.points = String(live.t.length);
    charts.phidot.setData([live.t, live.phi_dot]);
    const lim = live.limit;
    const hi = live.t.map(() => (lim == null ? null : lim));
    const lo = live.t.map(() => (lim == null ? null : -lim));
    charts.u.setData([live.t, live.u, hi, lo]);
    charts.theta.setData([live.t, live.theta, live.theta_dot]);
    $("sample-count").textContent = String(live.count);
    drawMimic();
  }
  requestAnimationFrame(redraw);
}

// ------------------------------------------------------------------ mimic (paper's figure 7)
const mimic = { phi: 0, theta: 0, R: 0.04, L: 0.072 };
function drawMimic() {
  const c = $("mimic"), g = c.getContext("2d");
  const W = c.width, H = c.height, scale = 900;           // px per metre
  g.clearRect(0, 0, W, H);
  const groundY = H - 20;
  g.strokeStyle = "#999"; g.beginPath(); g.moveTo(0, groundY); g.lineTo(W, groundY); g.stroke();
  const travel = mimic.R * mimic.theta * scale;
  const x = ((W / 2 + travel) % W + W) % W;
  const r = mimic.R * scale, axleY = groundY - r;
  const bodyLen = 2 * mimic.L * scale;
  // body: leans forward (+x) for phi > 0
  g.save(); g.translate(x, axleY); g.rotate(mimic.phi);
  g.fillStyle = "#f5b70a"; g.strokeStyle = "#6b4e00";
  g.fillRect(-14, -bodyLen, 28, bodyLen); g.strokeRect(-14, -bodyLen, 28, bodyLen);
  g.restore();
  // wheel with a spoke that turns with theta
  g.fillStyle = "#333"; g.beginPath(); g.arc(x, axleY, r, 0, 2 * Math.PI); g.fill();
  g.strokeStyle = "#eee"; g.lineWidth = 3; g.beginPath(); g.moveTo(x, axleY);
  g.lineTo(x + r * Math.cos(mimic.theta), axleY + r * Math.sin(mimic.theta)); g.stroke(); g.lineWidth = 1;
  $("mimic-phi").textContent = (mimic.phi * DEG).toFixed(2);
  $("mimic-theta").textContent = mimic.theta.toFixed(2);
  c.dataset.phi = String(mimic.phi); c.dataset.theta = String(mimic.theta);
}

// ------------------------------------------------------------------ telemetry
let ws;
function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}/ws/telemetry`);
  ws.onopen = () => { setPill("conn", "connected", "on"); };
  ws.onclose = () => { setPill("conn", "disconnected", "off"); setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "samples") pushSamples(msg.samples);
    else if (msg.type === "status") showStatus(msg.status);
    else if (msg.type === "event") onEvent(msg.event);
    else if (msg.type === "controller") refreshController();
  };
}

function setPill(id, text, cls) {
  const el = $(id); el.textContent = text; el.className = `pill ${cls || ""}`;
}

function showStatus(st) {
  const p = st.plant;
  setPill("plant-status", `plant ${p.kind}${p.kind === "sim" ? "/" + p.fidelity : ""} (${p.input_mode})`);
  if (st.run) setPill("run-status", `run ${st.run.id}`, "running");
  else setPill("run-status", "idle");
  if (st.timing) $("timing").textContent = `p99 lateness ${st.timing.lateness_ms_p99_recent.toFixed(2)} ms, misses ${st.timing.missed}`;
  live.limit = st.controller ? st.controller.u_limit : null;
  $("limit-label").textContent = live.limit == null ? "(no limit)" : `(limit ±${live.limit})`;
  $("plant").value = `${p.kind}:${p.kind === "sim" ? p.fidelity : "nxt"}`;
}

function onEvent(ev) {
  if (ev.type === "run_started") { clearLive(); setPill("run-status", `run ${ev.run}`, "running"); }
  if (ev.type === "run_ended") {
    setPill("run-status", `ended: ${ev.message}`);
    refreshRuns();
  }
  if (ev.type === "gains_changed") { refreshController(); }
}

async function refreshStatus() {
  const st = await api("GET", "/api/status");
  showStatus(st);
  const plant = await api("GET", "/api/plant");
  $("nxt-found").textContent = plant.available.nxt_found ? "A real NXT is connected." : "No real NXT found on USB.";
}

// ------------------------------------------------------------------ controls
async function startRun() {
  const duration = $("duration").value;
  const body = { phi0_deg: Number($("phi0").value) };
  if (duration) body.duration = Number(duration);
  clearLive();
  await api("POST", "/api/runs", body);
  refreshRuns();
}

async function stopRun() {
  const st = await api("GET", "/api/status");
  if (!st.run) { showError("No run is active."); return; }
  await api("POST", `/api/runs/${st.run.id}/stop`);
}

async function emergencyStop() {
  await api("POST", "/api/estop");
  setPill("run-status", "EMERGENCY STOP", "off");
}

async function changePlant() {
  const [kind, fidelity] = $("plant").value.split(":");
  try {
    await api("PUT", "/api/plant", { kind, fidelity });
  } finally {
    refreshStatus(); refreshController();
  }
}

// ------------------------------------------------------------------ designer
function parsePoles(text) {
  return text.split(",").map((s) => s.trim()).filter(Boolean).map((s) => {
    const m = s.replace(/\s+/g, "").replace("i", "j").match(/^([+-]?[\d.eE+-]*?)([+-][\d.eE]*)j$/);
    if (m) return [Number(m[1] || 0), Number(m[2] === "+" || m[2] === "-" ? m[2] + "1" : m[2])];
    const v = Number(s);
    if (Number.isNaN(v)) throw new Error(`"${s}" is not a pole like 0.65+0.24j`);
    return v;
  });
}

function designBody(apply) {
  const body = { domain: $("domain").value, model: $("model").value, sample_time: Number($("sample-time").value), apply };
  if ($("poles").value.trim()) body.poles = parsePoles($("poles").value);
  else {
    body.zeta = Number($("zeta").value); body.wn = Number($("wn").value);
    if ($("extra").value.trim()) body.extra = parsePoles($("extra").value);
  }
  return body;
}

function fmtGains(d) {
  const keys = d.domain === "continuous" ? ["kp", "ki", "kd"] : ["q0", "q1", "q2", "gamma"];
  return keys.map((k) => `${k} = ${Number(d[k]).toPrecision(6)}`).join("\n") + `\nstable: ${d.stable}`;
}

async function preview() {
  let body;
  try { body = designBody(false); } catch (e) { showError(e.message); return; }
  const d = await api("POST", "/api/design", body);
  $("gains-out").textContent = fmtGains(d) + "\npoles: " + d.closed_loop_poles.map(([re, im]) => `${re.toFixed(4)}${im >= 0 ? "+" : ""}${im.toFixed(4)}j`).join(", ");
  drawPoles(d.closed_loop_poles, d.domain);
  if (d.domain === "discrete") {
    const sim = await api("POST", "/api/simulate", { q0: d.q0, q1: d.q1, q2: d.q2, gamma: d.gamma, sample_time: d.sample_time,
      phi0_deg: Number($("phi0").value) || 0.6, duration: 5 });
    charts.preview.setData([sim.t, sim.phi.map((x) => x * DEG)]);
    const m = sim.metrics;
    $("preview-metrics").textContent = `settling ${m.settling_time == null ? "-" : m.settling_time.toFixed(2) + " s"}, ` +
      `overshoot ${(m.overshoot * 100).toFixed(0)} %, peak |u| ${m.peak_abs_u.toFixed(2)}, ${sim.fell ? "FALLS" : "stays up"}`;
    $("chart-preview").dataset.points = String(sim.t.length);
  } else {
    $("preview-metrics").textContent = "A continuous design cannot drive the sampled loop; switch to discrete to preview it on the plant.";
  }
}

async function applyDesign() {
  let body;
  try { body = designBody(true); } catch (e) { showError(e.message); return; }
  const d = await api("POST", "/api/design", body);
  $("gains-out").textContent = "applied\n" + fmtGains(d);
  refreshController();
}

function drawPoles(poles, domain) {
  const c = $("pzmap"), g = c.getContext("2d"), W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  let span;
  if (domain === "discrete") span = 1.3;
  else span = Math.max(5, ...poles.map(([re, im]) => Math.max(Math.abs(re), Math.abs(im)))) * 1.2;
  const sx = (x) => W / 2 + (x / span) * (W / 2), sy = (y) => H / 2 - (y / span) * (H / 2);
  g.strokeStyle = "#bbb"; g.beginPath(); g.moveTo(0, H / 2); g.lineTo(W, H / 2); g.moveTo(W / 2, 0); g.lineTo(W / 2, H); g.stroke();
  if (domain === "discrete") {
    g.strokeStyle = "#2563eb"; g.beginPath(); g.arc(sx(0), sy(0), W / 2 / span, 0, 2 * Math.PI); g.stroke();
  }
  g.strokeStyle = "#c0262d"; g.lineWidth = 2;
  for (const [re, im] of poles) {
    const x = sx(re), y = sy(im);
    g.beginPath(); g.moveTo(x - 5, y - 5); g.lineTo(x + 5, y + 5); g.moveTo(x + 5, y - 5); g.lineTo(x - 5, y + 5); g.stroke();
  }
  g.lineWidth = 1; g.fillStyle = "#666";
  g.fillText(domain === "discrete" ? "z-plane (unit circle)" : "s-plane", 6, 14);
  c.dataset.poles = String(poles.length);
}

async function refreshController() {
  const c = await api("GET", "/api/controller");
  $("controller-out").textContent = `q0 = ${c.q0}\nq1 = ${c.q1}\nq2 = ${c.q2}\ngamma = ${c.gamma}\nsample_time = ${c.sample_time} s, u limit = ${c.u_limit ?? "none"}`;
  live.limit = c.u_limit;
  const hist = await api("GET", "/api/controller/history");
  $("history").querySelector("tbody").innerHTML = hist.slice().reverse().map((e) =>
    `<tr><td>${e.id}</td><td>${e.source}</td><td>${e.k ?? "-"}</td>` +
    ["q0", "q1", "q2", "gamma"].map((k) => `<td>${fmtChange(e.before[k], e.after[k])}</td>`).join("") + "</tr>").join("");
}

function fmtChange(a, b) { return a === b ? Number(b).toPrecision(5) : `${Number(a).toPrecision(5)} → <b>${Number(b).toPrecision(5)}</b>`; }

async function adjust(gain, percent) {
  await api("POST", "/api/controller/adjust", { gain, percent });
  refreshController();
}

// ------------------------------------------------------------------ runs
const overlay = [];
function metric(s, side, key) {
  const v = s && s[side] && s[side][key];
  return v == null ? "-" : Number(v).toFixed(2);
}

async function refreshRuns() {
  const runs = await api("GET", "/api/runs");
  $("runs-table").querySelector("tbody").innerHTML = runs.map((r) => {
    const s = r.summary || {};
    return `<tr data-run="${r.id}"><td><input type="checkbox" class="overlay" value="${r.id}" ${overlay.includes(r.id) ? "checked" : ""} aria-label="overlay ${r.id}"></td>` +
      `<td>${r.id}</td><td>${r.status}</td><td>${r.duration == null ? "-" : r.duration.toFixed(1) + " s"}</td>` +
      `<td>${r.end_reason ?? "-"}</td><td>${metric(s, "measured", "settling_time")} / ${metric(s, "predicted", "settling_time")}</td>` +
      `<td>${metric(s, "measured", "peak_abs_u")} / ${metric(s, "predicted", "peak_abs_u")}</td>` +
      `<td>${r.status === "ended" ? `<a href="/api/runs/${r.id}/mcap" download>MCAP</a> <a href="/api/runs/${r.id}/csv" download>CSV</a>` : ""}</td></tr>`;
  }).join("");
  for (const box of document.querySelectorAll("input.overlay")) box.onchange = () => toggleOverlay(box.value, box.checked);
}

async function toggleOverlay(id, on) {
  const i = overlay.indexOf(id);
  if (on && i < 0) { overlay.push(id); if (overlay.length > 2) overlay.shift(); }
  if (!on && i >= 0) overlay.splice(i, 1);
  const traces = [];
  for (const rid of overlay) {
    const cols = await api("GET", `/api/runs/${rid}/samples?fields=t,phi`);
    traces.push({ t: cols.t, phi: cols.phi.map((x) => (x == null ? null : x * DEG)) });
  }
  // align the two runs on one time axis (union of instants)
  const ts = [...new Set(traces.flatMap((tr) => tr.t))].sort((a, b) => a - b);
  const series = [0, 1].map((j) => {
    const tr = traces[j]; if (!tr) return ts.map(() => null);
    const m = new Map(tr.t.map((t, k) => [t, tr.phi[k]]));
    return ts.map((t) => (m.has(t) ? m.get(t) : null));
  });
  charts.runs.setData([ts, ...series]);
  $("chart-runs").dataset.runs = String(traces.length);
  refreshRuns();
}

// ------------------------------------------------------------------ wiring
function wire() {
  $("start").onclick = () => startRun().catch(() => {});
  $("stop").onclick = () => stopRun().catch(() => {});
  $("estop").onclick = () => emergencyStop().catch(() => {});
  $("push").onclick = () => api("POST", "/api/plant/disturb", { phi_dot_change: 0.1 }).catch(() => {});
  $("plant").onchange = () => changePlant().catch(() => {});
  $("preview").onclick = () => preview().catch(() => {});
  $("apply").onclick = () => applyDesign().catch(() => {});
  $("q0plus3").onclick = () => adjust("q0", 3).catch(() => {});
  $("adjust").onclick = () => adjust($("adjust-gain").value, Number($("adjust-percent").value)).catch(() => {});
  $("undo").onclick = () => api("POST", "/api/controller/undo").then(refreshController).catch(() => {});
  document.addEventListener("keydown", (e) => { if (e.key === "Escape") emergencyStop().catch(() => {}); });
}

wire();                 // first: EMERGENCY STOP and Escape work whatever fails below
if (!CHARTS_AVAILABLE) $("no-charts").hidden = false;
initCharts();
drawMimic();
connect();
refreshStatus().catch(() => {});
refreshController().catch(() => {});
refreshRuns().catch(() => {});
requestAnimationFrame(redraw);
// the loop's timing figures, once a second while a run is active
setInterval(() => {
  if ($("run-status").classList.contains("running")) api("GET", "/api/status").then(showStatus).catch(() => {});
}, 1000);
