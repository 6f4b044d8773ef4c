// nxt-balance dashboard: talks to the service only through /api and /ws/telemetry.
const DEG = 180 / Math.PI;
const WINDOW_S = 10;
const $ = (id) => document.getElementById(id);
const BAD_ENDS = new Set(["fell", "saturated", "link_lost", "deadline_misses", "error", "emergency_stop",
  "calibration_failed", "crashed"]);

// ------------------------------------------------------------------ one number format for the whole page
// 4 significant digits; exponent outside [1e-3, 1e5); the minus sign always kept
function fmt(v, digits = 4) {
  if (v == null || (typeof v === "number" && Number.isNaN(v))) return "–";
  if (typeof v !== "number") return String(v);
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "-∞";
  const a = Math.abs(v);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(Math.max(1, digits - 2));
  return String(Number(v.toPrecision(digits)));
}
const fmtPct = (v) => (v == null ? "–" : `${fmt(100 * v, 3)} %`);

// ------------------------------------------------------------------ state shared by the page
const state = {
  connected: false, run: null, lastEnd: null, plant: null, controller: null, timing: null,
  token: sessionStorage.getItem("nxt-balance-token"), tokenRequired: false,
};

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
  const headers = {};
  // always JSON: the service refuses state changes of any other type (a cross-site form could send those)
  if (method !== "GET") headers["content-type"] = "application/json";
  if (state.token) headers.authorization = `Bearer ${state.token}`;
  let res;
  try {
    res = await fetch(path, { method, headers, body: method === "GET" ? undefined : JSON.stringify(body || {}) });
  } catch (e) {
    showError(`Cannot reach the service (${e.message}).`);
    throw e;
  }
  if (res.status === 401) {
    askToken(state.token ? "The token was not accepted. Check NXT_BALANCE_TOKEN and enter it again." : "");
    throw new Error("a token is required");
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

// ------------------------------------------------------------------ token (services bound beyond loopback)
function askToken(message) {
  state.tokenRequired = true;
  $("token-form").hidden = false;
  $("token-message").textContent = message;
  $("token").focus();
}

function submitToken(ev) {
  ev.preventDefault();
  state.token = $("token").value.trim();
  sessionStorage.setItem("nxt-balance-token", state.token);
  $("token-form").hidden = true;
  $("token-message").textContent = "";
  if (ws) ws.close();                        // reconnects with the token
  refreshAll();
}

// ------------------------------------------------------------------ charts
// Without the chart library (a checkout where `npm ci --prefix web` never ran) the page still
// works: charts become no-ops and a banner says what to run; EMERGENCY STOP never depends on them.
const CHARTS_AVAILABLE = typeof uPlot === "function";
const NO_CHART = { setData() {}, setSize() {}, redraw() {}, axes: [{}, {}] };
let markers = [];                          // gain changes and pushes of the live run: {t, label, color}

// tick labels with as many decimals as the tick spacing needs (0.0002 is not "0"); recorded for tests
function tickValues(el) {
  return (u, splits, axisIdx, space, incr) => {
    const tiny = Math.abs(incr) > 0 && Math.abs(incr) < 1e-3;
    const dec = Math.max(0, Math.min(6, -Math.floor(Math.log10(Math.abs(incr) || 1))));
    const vals = splits.map((v) => (tiny || Math.abs(v) >= 1e5 ? v.toExponential(1) : v.toFixed(dec)));
    if (axisIdx === 1) el.dataset.yticks = JSON.stringify(vals);
    return vals;
  };
}

// the y axis as wide as its longest label (a fixed 50 px cut "-0.002" to "0.002")
function axisSize(el) {
  return (u, values, axisIdx, cycleNum) => {
    const axis = u.axes[axisIdx];
    if (cycleNum > 1) return axis._size;
    let size = axis.ticks.size + axis.gap + (axis.labelSize || 0);
    const longest = (values || []).reduce((a, v) => (v.length > a.length ? v : a), "");
    if (longest) {
      u.ctx.font = axis.font[0];
      const width = u.ctx.measureText(longest).width / devicePixelRatio;
      size += width;
      el.dataset.ylabelWidth = String(Math.ceil(width));
    }
    el.dataset.ysize = String(Math.ceil(size));
    return Math.ceil(size) + 4;
  };
}

function markersPlugin(el) {
  return { hooks: { draw: [(u) => {
    let shown = 0;
    const ctx = u.ctx;
    for (const m of markers) {
      if (u.scales.x.min == null || m.t < u.scales.x.min || m.t > u.scales.x.max) continue;
      const x = u.valToPos(m.t, "x", true);
      ctx.save();
      ctx.strokeStyle = m.color; ctx.fillStyle = m.color; ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.moveTo(x, u.bbox.top); ctx.lineTo(x, u.bbox.top + u.bbox.height); ctx.stroke();
      ctx.font = `${11 * devicePixelRatio}px system-ui`;
      ctx.fillText(m.label, x + 3, u.bbox.top + 12 * devicePixelRatio);
      ctx.restore();
      shown += 1;
    }
    el.dataset.markers = String(shown);
  }] } };
}

function makeChart(el, series, opts = {}) {
  if (!CHARTS_AVAILABLE) return NO_CHART;
  const height = () => (window.innerWidth >= 1000 ? (opts.height || 240) : 180);
  const width = () => Math.max(240, el.clientWidth || 300);
  const data = [[], ...series.map(() => [])];
  const windowed = opts.window !== false;
  const plot = new uPlot({
    width: width(), height: height(), legend: { show: false },
    scales: { x: { time: false, range: (u, min, max) => {
      if (min == null || max == null) return [0, windowed ? WINDOW_S : 5];          // empty: axes still drawn
      if (windowed) return [Math.max(min, max - WINDOW_S), Math.max(max, min + 1e-3)];
      return [min, Math.max(max, min + 1e-3)];
    } } },
    series: [{ label: "t (s)" }, ...series.map((s) => ({ label: s.label, stroke: s.color, width: 1.5, dash: s.dash,
                                                        spanGaps: true, points: { show: false } }))],
    axes: [{ label: "t (s)", labelSize: 16, size: 28 },
           { label: opts.yLabel || "", labelSize: 16, size: axisSize(el), values: tickValues(el) }],
    plugins: [markersPlugin(el)],
  }, data, el);
  new ResizeObserver(() => plot.setSize({ width: width(), height: height() })).observe(el);
  return plot;
}

function setAxisLabel(chart, label) {
  if (!chart.axes || !chart.axes[1] || chart.axes[1].label === label) return;
  chart.axes[1].label = label;
  if (chart.redraw) chart.redraw(false, true);
}

const live = { k: [], t: [], phi: [], phi_dot: [], u: [], theta: [], theta_dot: [], shadow: new Map(), count: 0,
  lastT: null, gap: null, dirty: false };
let charts = {};

function uUnit() {
  const c = state.controller, p = state.plant;
  if ((c && c.kind === "balance") || (p && p.input_mode === "volts")) return "V";
  return "rad/s²";
}

function initCharts() {
  charts.phi = makeChart($("chart-phi"), [{ label: "phi", color: "#2563eb" },
    { label: "model", color: "#2563eb", dash: [6, 4] }], { yLabel: "phi (deg)" });
  charts.u = makeChart($("chart-u"), [{ label: "u", color: "#c2410c" }, { label: "model", color: "#c2410c", dash: [6, 4] },
    { label: "+limit", color: "#dc2626", dash: [2, 3] }, { label: "-limit", color: "#dc2626", dash: [2, 3] }],
  { yLabel: `u (${uUnit()})` });
  charts.phidot = makeChart($("chart-phidot"), [{ label: "phi_dot", color: "#0891b2" }], { yLabel: "phi_dot (deg/s)" });
  charts.theta = makeChart($("chart-theta"), [{ label: "theta", color: "#7c3aed" }, { label: "theta_dot", color: "#16a34a" }],
    { yLabel: "rad, rad/s" });
  charts.preview = makeChart($("chart-preview"), [{ label: "predicted phi", color: "#2563eb" }],
    { yLabel: "phi (deg)", window: false, height: 200 });
  charts.runs = makeChart($("chart-runs"), [{ label: "run A", color: "#2563eb" }, { label: "run B", color: "#dc2626" }],
    { yLabel: "phi (deg)", window: false });
}

const LIVE_KEYS = ["k", "t", "phi", "phi_dot", "u", "theta", "theta_dot"];

function pushSamples(samples) {
  for (const s of samples) {
    live.k.push(s.k); live.t.push(s.t); live.phi.push(s.phi * DEG); live.phi_dot.push(s.phi_dot * DEG);
    live.u.push(s.u); live.theta.push(s.theta); live.theta_dot.push(s.theta_dot);
    live.count += 1;
  }
  const tEnd = live.t[live.t.length - 1];
  live.lastT = tEnd;
  let cut = 0;
  while (cut < live.t.length && live.t[cut] < tEnd - WINDOW_S) cut++;
  if (cut) {
    const oldest = live.k[cut];
    for (const k of LIVE_KEYS) live[k].splice(0, cut);
    for (const k of live.shadow.keys()) if (k < oldest) live.shadow.delete(k);
  }
  const last = samples[samples.length - 1];
  mimic.phi = last.phi; mimic.theta = last.theta;
  live.dirty = true;
}

function pushShadow(records) {
  for (const r of records) live.shadow.set(r.k, r);
  const last = records[records.length - 1];
  live.gap = last.gap_rms;
  live.dirty = true;
}

function clearLive() {
  for (const k of LIVE_KEYS) live[k] = [];
  live.shadow = new Map(); live.count = 0; live.gap = null; live.lastT = null; live.dirty = true;
}

function last(arr) { return arr.length ? arr[arr.length - 1] : null; }

function redraw() {
  if (live.dirty) {
    live.dirty = false;
    const sh = live.k.map((k) => live.shadow.get(k));
    const shPhi = sh.map((r) => (r ? r.phi * DEG : null)), shU = sh.map((r) => (r ? r.u : null));
    charts.phi.setData([live.t, live.phi, shPhi]);
    $("chart-phi").dataset.points = String(live.t.length);
    $("chart-phi").dataset.shadowPoints = String(shPhi.filter((v) => v != null).length);
    const lim = state.controller ? state.controller.u_limit : null;
    charts.u.setData([live.t, live.u, shU, live.t.map(() => lim), live.t.map(() => (lim == null ? null : -lim))]);
    charts.phidot.setData([live.t, live.phi_dot]);
    charts.theta.setData([live.t, live.theta, live.theta_dot]);
    const unit = uUnit();
    setAxisLabel(charts.u, `u (${unit})`);
    $("legend-phi").textContent = `phi ${fmt(last(live.phi))} deg · model ${fmt(last(shPhi))} deg`;
    $("legend-u").textContent = `u ${fmt(last(live.u))} ${unit} · model ${fmt(last(shU))} ${unit}` +
      (lim == null ? " · no limit" : ` · limit ±${fmt(lim)}`);
    $("legend-phidot").textContent = `${fmt(last(live.phi_dot))} deg/s`;
    $("legend-theta").textContent = `theta ${fmt(last(live.theta))} rad · theta_dot ${fmt(last(live.theta_dot))} rad/s`;
    $("gap").textContent = live.gap == null ? "gap -" : `gap (RMS of phi - model, last 2 s) ${fmt(live.gap * DEG)} deg`;
    $("gap").dataset.gap = live.gap == null ? "" : String(live.gap * DEG);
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
  g.save(); g.translate(x, axleY); g.rotate(mimic.phi);          // phi > 0 leans forward (+x)
  g.fillStyle = "#f5b70a"; g.strokeStyle = "#6b4e00";
  g.fillRect(-14, -bodyLen, 28, bodyLen); g.strokeRect(-14, -bodyLen, 28, bodyLen);
  g.restore();
  g.fillStyle = "#333"; g.beginPath(); g.arc(x, axleY, r, 0, 2 * Math.PI); g.fill();
  g.strokeStyle = "#eee"; g.lineWidth = 3; g.beginPath(); g.moveTo(x, axleY);
  g.lineTo(x + r * Math.cos(mimic.theta), axleY + r * Math.sin(mimic.theta)); g.stroke(); g.lineWidth = 1;
  $("mimic-phi").textContent = fmt(mimic.phi * DEG);
  $("mimic-theta").textContent = fmt(mimic.theta);
  c.dataset.phi = String(mimic.phi); c.dataset.theta = String(mimic.theta);
}

// ------------------------------------------------------------------ telemetry
let ws;
function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}/ws/telemetry`);
  ws.onopen = () => {
    if (state.token) ws.send(JSON.stringify({ type: "auth", token: state.token }));
    state.connected = true; render();
  };
  ws.onclose = (ev) => {
    state.connected = false; render();
    if (ev.code === 1008 && state.tokenRequired) askToken("The token was not accepted for the live stream.");
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "samples") {
      if (msg.samples && msg.samples.length) pushSamples(msg.samples);
      if (msg.shadow && msg.shadow.length) pushShadow(msg.shadow);
    }
    else if (msg.type === "status") showStatus(msg.status);
    else if (msg.type === "event") onEvent(msg.event);
    else if (msg.type === "controller") refreshController().catch(() => {});
  };
}

function setPill(id, text, cls, title) {
  const el = $(id); el.textContent = text; el.className = `pill ${cls || ""}`; el.title = title || "";
}

// the pinned bar and the controls, from the state (nothing else enables or disables them)
function render() {
  setPill("conn", state.connected ? "connected" : "disconnected", state.connected ? "on" : "off");
  const p = state.plant;
  if (p) setPill("plant-status", `plant ${p.kind}${p.kind === "sim" ? "/" + p.fidelity : ""} (${p.input_mode})`);
  if (!state.connected) setPill("run-status", "run unknown: service unreachable", "off");
  else if (state.run) setPill("run-status", `running ${state.run.id} · ${fmt(state.run.duration || 0, 3)} s`, "running");
  else if (state.lastEnd) {
    setPill("run-status", `ended: ${state.lastEnd.reason}`, BAD_ENDS.has(state.lastEnd.reason) ? "off" : "",
      state.lastEnd.message);
  } else setPill("run-status", "idle");
  const tm = state.timing;
  $("timing").textContent = tm ? `p99 lateness ${fmt(tm.lateness_ms_p99_recent, 3)} ms · missed ${tm.missed}` : "timing -";
  const running = Boolean(state.run);
  $("start").disabled = !state.connected || running;
  $("stop").disabled = !running;
  $("push").disabled = !running || (p && p.kind === "nxt");
  $("plant").disabled = running;
  $("run-hint").textContent = running ? "Stop (or EMERGENCY STOP) before starting another run or changing the plant." : "";
}

function showStatus(st) {
  state.plant = st.plant;
  state.run = st.run;
  state.timing = st.timing;
  if (st.controller) state.controller = st.controller;
  $("plant").value = `${st.plant.kind}:${st.plant.kind === "sim" ? st.plant.fidelity : "nxt"}`;
  render();
  updateLiveRunRow();
}

function onEvent(ev) {
  if (ev.type === "run_started") {
    clearLive(); markers = []; state.lastEnd = null; state.run = { id: ev.run, duration: 0 };
    render(); refreshRuns().catch(() => {});
  } else if (ev.type === "run_ended") {
    state.lastEnd = { reason: ev.reason || ev.message.split(":")[0], message: ev.message };
    state.run = null; render(); refreshRuns().catch(() => {});
  } else if (ev.type === "gains_changed") {
    markers.push({ t: ev.t, label: `${ev.source}`, color: "#7c3aed" }); live.dirty = true;
    refreshController().catch(() => {});
  } else if (ev.type === "push") {
    markers.push({ t: ev.t, label: "push", color: "#b45309" }); live.dirty = true;
  }
}

async function refreshStatus() {
  showStatus(await api("GET", "/api/status"));
  const plant = await api("GET", "/api/plant");
  $("nxt-found").textContent = plant.available.nxt_found ? "A real NXT is connected." : "No real NXT found on USB.";
}

// ------------------------------------------------------------------ controls
async function startRun() {
  const duration = $("duration").value;
  const body = { phi0_deg: Number($("phi0").value) };
  if (duration) body.duration = Number(duration);
  // nothing is cleared here: the charts restart on the server's run_started event, if it accepts
  await api("POST", "/api/runs", body);
}

async function stopRun() {
  if (!state.run) { showError("No run is active."); return; }
  await api("POST", `/api/runs/${state.run.id}/stop`);
}

async function emergencyStop() {
  const out = await api("POST", "/api/estop");
  if (!out.stopped) { state.lastEnd = { reason: "emergency_stop", message: "motors off (no run was active)" }; render(); }
}

async function changePlant() {
  const [kind, fidelity] = $("plant").value.split(":");
  try {
    await api("PUT", "/api/plant", { kind, fidelity });
  } finally {
    await refreshStatus().catch(() => {});
    await refreshController().catch(() => {});
    loadLiveDesign().catch(() => {});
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

function designBody() {
  if ($("kind").value === "balance") {
    const body = { kind: "balance", sample_time: Number($("b-sample-time").value), delay: Number($("b-delay").value) };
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

function gainsOf(d) {
  if (d.kind === "balance" || d.k_phi !== undefined) return ["k_phi", "k_phi_dot", "k_theta", "k_theta_dot", "k_i", "k_u1", "k_u2"].filter((k) => d[k] !== undefined);
  return d.domain === "continuous" ? ["kp", "ki", "kd"] : ["q0", "q1", "q2", "gamma"];
}

function fmtGains(d) {
  return gainsOf(d).map((k) => `${k} = ${fmt(d[k], 6)}`).join("\n") +
    `\nT0 = ${fmt(d.sample_time)} s · stable: ${d.stable}` +
    (d.max_pole_magnitude != null ? ` · max |z| ${fmt(d.max_pole_magnitude, 5)}` : "");
}

function showSwitch() {
  const balance = $("kind").value === "balance";
  $("pid-fields").hidden = balance; $("balance-fields").hidden = !balance;
}

function defineMetrics(sim, design, phi0deg) {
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
  $("preview-metrics").innerHTML = rows.map(([k, v, why]) => `<dt>${k}</dt><dd>${v}${why ? `<br><small>${why}</small>` : ""}</dd>`).join("");
}

async function showPreview(sim, design, source) {
  charts.preview.setData([sim.t, sim.phi.map((x) => x * DEG)]);
  $("chart-preview").dataset.points = String(sim.t.length);
  $("legend-preview").textContent = sim.fell ? "falls" : `phi at 5 s ${fmt(last(sim.phi) * DEG)} deg`;
  defineMetrics(sim, design, Number($("phi0").value) || 0.6);
  $("designer-source").textContent = source;
}

async function showRobustness(body) {
  const el = $("robustness");
  if ($("kind").value !== "balance") { el.textContent = "Robustness: estimated for the balancing controller (on the NXT physics)."; return; }
  if (state.run) { el.textContent = "Robustness: not estimated while a run keeps its deadlines."; return; }
  el.textContent = "Robustness: estimating (200 runs x 10 s over battery, mass, delay and sensor spreads)...";
  const r = await api("POST", "/api/robustness", { runs: 200, duration: 10, ...(body ? { design: body } : {}) });
  const e = r.robustness;
  el.textContent = `Robustness (${e.runs} runs x ${fmt(e.duration)} s on the NXT physics): ${fmtPct(e.stayed_up)} stay up; ` +
    `p95 |phi| ${fmt(e.p95_abs_phi_deg)} deg after 2 s, p95 wheel travel ${fmt(100 * e.p95_travel_m)} cm.`;
  el.dataset.stayedUp = String(e.stayed_up);
}

async function loadLiveDesign() {
  const c = await api("GET", "/api/controller");
  state.controller = c;
  const d = c.design || {};
  $("kind").value = c.kind; showSwitch();
  if (c.kind === "balance") {
    $("b-sample-time").value = c.sample_time;
    if (d.delay != null) $("b-delay").value = d.delay;
    for (const [name, v] of Object.entries(d.weights || {})) if ($(`w-${name}`)) $(`w-${name}`).value = v;
  } else {
    $("sample-time").value = c.sample_time;
    if (d.zeta != null) $("zeta").value = d.zeta;
    if (d.wn != null) $("wn").value = d.wn;
    if (d.domain) $("domain").value = d.domain;
    if (d.model) $("model").value = d.model;
  }
  $("gains-out").textContent = "live\n" + fmtGains({ ...d, ...c });
  if (d.closed_loop_poles) drawPoles(d.closed_loop_poles, "discrete");
  const sim = await api("POST", "/api/simulate", { phi0_deg: Number($("phi0").value) || 0.6, duration: 5 });
  await showPreview(sim, d, "(showing the live design)");
  await showRobustness(null).catch(() => {});
}

async function preview() {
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

async function applyDesign() {
  let body;
  try { body = designBody(); } catch (e) { showError(e.message); return; }
  const d = await api("POST", "/api/design", { ...body, apply: true });
  $("gains-out").textContent = "applied\n" + fmtGains(d);
  await refreshController();
  $("designer-source").textContent = "(applied: now the live design)";
}

function drawPoles(poles, domain) {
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

async function refreshController() {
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
  render();
}

async function adjust(gain, percent) {
  await api("POST", "/api/controller/adjust", { gain, percent });
  await refreshController();
}

// ------------------------------------------------------------------ runs
const overlay = [];
function metric(s, side, key) {
  const v = s && s[side] && s[side][key];
  return fmt(v);
}

async function refreshRuns() {
  const runs = await api("GET", "/api/runs");
  if (!state.run && !state.lastEnd && runs.length && runs[0].status === "ended") {
    state.lastEnd = { reason: runs[0].end_reason, message: runs[0].end_message || "" }; render();
  }
  const body = $("runs-table").querySelector("tbody");
  if (!runs.length) {
    body.innerHTML = '<tr class="empty"><td colspan="8">No runs yet. Press Start: each run is recorded (MCAP, CSV) and listed here.</td></tr>';
    return;
  }
  body.innerHTML = runs.map((r) => {
    const s = r.summary || {};
    const active = r.status === "running" || r.status === "ending";
    const files = r.status === "ended" && r.recording !== "failed"
      ? `<a href="/api/runs/${r.id}/mcap" download>MCAP</a> <a href="/api/runs/${r.id}/csv" download>CSV</a>`
      : (r.recording === "failed" ? `recording failed` : "");
    return `<tr data-run="${r.id}"><td data-label="overlay"><input type="checkbox" class="overlay" value="${r.id}" ${overlay.includes(r.id) ? "checked" : ""} ${active ? "disabled" : ""} aria-label="overlay ${r.id}"></td>` +
      `<td data-label="run"><button class="link details" data-run="${r.id}">${r.id}</button></td><td data-label="status">${r.status}</td>` +
      `<td data-label="duration" class="${active ? "live-duration" : ""}">${fmt(r.duration, 3)} s</td>` +
      `<td data-label="end">${r.end_reason ?? "–"}</td><td data-label="settling meas. / pred.">${metric(s, "measured", "settling_time")} / ${metric(s, "predicted", "settling_time")} s</td>` +
      `<td data-label="peak |u| meas. / pred.">${metric(s, "measured", "peak_abs_u")} / ${metric(s, "predicted", "peak_abs_u")}</td>` +
      `<td data-label="files">${files}</td></tr>`;
  }).join("");
  for (const box of document.querySelectorAll("input.overlay")) box.onchange = () => toggleOverlay(box.value, box.checked).catch(() => {});
  for (const b of document.querySelectorAll("button.details")) b.onclick = () => showDetails(b.dataset.run).catch(() => {});
  updateLiveRunRow();
}

function updateLiveRunRow() {
  const cell = document.querySelector("#runs-table td.live-duration");
  if (cell && state.run) cell.textContent = `${fmt(state.run.duration || 0, 3)} s`;
}

async function showDetails(id) {
  const r = await api("GET", `/api/runs/${id}`);
  const s = r.summary || {}, m = s.measured || {}, p = s.predicted || {}, tm = m.timing || {};
  const row = (k) => `<tr><td>${k}</td><td>${fmt(m[k])}</td><td>${fmt(p[k])}</td></tr>`;
  $("run-details").innerHTML = `<b>${r.id}</b> · ${r.status} · ${r.end_reason ?? ""} ${r.end_message ? `(${r.end_message})` : ""}` +
    `<table><thead><tr><th></th><th>measured</th><th>predicted</th></tr></thead><tbody>` +
    ["settling_time", "overshoot", "peak_abs_u", "iae"].map(row).join("") + "</tbody></table>" +
    `<p>timing: ${tm.ticks ?? "–"} ticks, missed ${tm.missed ?? "–"}, lateness p50 ${fmt(tm.lateness_ms_p50)} / p99 ${fmt(tm.lateness_ms_p99)} ms, ` +
    `read-to-write p50 ${fmt(tm.read_to_write_ms_p50)} ms</p>` +
    `<p>model gap (shadow): max ${fmt(s.shadow && s.shadow.gap_rms_deg_max)} deg · gain changes: ${(r.gain_changes || []).length}` +
    (p.note ? ` · ${p.note}` : "") + `</p>` +
    `<p>calibration: ${Object.entries(r.calibration || {}).map(([k, v]) => `${k} ${fmt(v)}`).join(", ") || "none (simulated)"}` +
    ` · recording: ${r.recording}${r.recording_error ? ` (${r.recording_error})` : ""}</p>`;
  $("run-details").hidden = false;
}

async function toggleOverlay(id, on) {
  const i = overlay.indexOf(id);
  if (on && i < 0) { overlay.push(id); if (overlay.length > 2) overlay.shift(); }
  if (!on && i >= 0) overlay.splice(i, 1);
  const traces = [];
  for (const rid of overlay) {
    const cols = await api("GET", `/api/runs/${rid}/samples?fields=t,phi`);
    traces.push({ id: rid, t: cols.t, phi: cols.phi.map((x) => (x == null ? null : x * DEG)) });
  }
  const ts = [...new Set(traces.flatMap((tr) => tr.t))].sort((a, b) => a - b);        // one time axis for both
  const series = [0, 1].map((j) => {
    const tr = traces[j]; if (!tr) return ts.map(() => null);
    const m = new Map(tr.t.map((t, k) => [t, tr.phi[k]]));
    return ts.map((t) => (m.has(t) ? m.get(t) : null));
  });
  charts.runs.setData([ts, ...series]);
  $("chart-runs").dataset.runs = String(traces.length);
  $("legend-runs").textContent = traces.map((tr, j) => `${j ? "red" : "blue"}: ${tr.id}`).join(" · ");
  refreshRuns().catch(() => {});
}

// ------------------------------------------------------------------ wiring
function refreshAll() {
  refreshStatus().catch(() => {});
  refreshController().catch(() => {});
  refreshRuns().catch(() => {});
  loadLiveDesign().catch(() => {});
}

function wire() {
  $("estop").onclick = () => emergencyStop().catch(() => {});
  document.addEventListener("keydown", (e) => { if (e.key === "Escape") emergencyStop().catch(() => {}); });
  $("start").onclick = () => startRun().catch(() => {});
  $("stop").onclick = () => stopRun().catch(() => {});
  $("push").onclick = () => api("POST", "/api/plant/disturb", { phi_dot_change: 0.1 }).catch(() => {});
  $("plant").onchange = () => changePlant().catch(() => {});
  $("kind").onchange = showSwitch;
  $("preview").onclick = () => preview().catch(() => {});
  $("apply").onclick = () => applyDesign().catch(() => {});
  $("q0plus3").onclick = () => adjust("q0", 3).catch(() => {});
  $("adjust").onclick = () => adjust($("adjust-gain").value, Number($("adjust-percent").value)).catch(() => {});
  $("undo").onclick = () => api("POST", "/api/controller/undo").then(refreshController).catch(() => {});
  $("token-form").onsubmit = submitToken;
}

wire();                 // first: EMERGENCY STOP and Escape work whatever fails below
if (!CHARTS_AVAILABLE) $("no-charts").hidden = false;
initCharts();
drawMimic();
render();
connect();
refreshAll();
requestAnimationFrame(redraw);
// the loop's timing figures and the run's duration, once a second while a run is active
setInterval(() => { if (state.run) api("GET", "/api/status").then(showStatus).catch(() => {}); }, 1000);
