// The live charts (uPlot), the designer's and the runs' charts, and the live samples they draw.
import { addPose, clearPath, drawMimic, mimic } from "./mimic.js";
import { state } from "./state.js";
import { $, DEG, WINDOW_S, fmt, last } from "./util.js";

// Without the chart library (a checkout where `npm ci --prefix web` never ran) the page still
// works: charts become no-ops and a banner says what to run; EMERGENCY STOP never depends on them.
export const CHARTS_AVAILABLE = typeof uPlot === "function";
const NO_CHART = { setData() {}, setSize() {}, redraw() {}, axes: [{}, {}] };
export const markers = [];                 // gain changes and pushes of the live run: {t, label, color}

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

export function makeChart(el, series, opts = {}) {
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

export function setAxisLabel(chart, label) {
  if (!chart.axes || !chart.axes[1] || chart.axes[1].label === label) return;
  chart.axes[1].label = label;
  if (chart.redraw) chart.redraw(false, true);
}

export const live = { k: [], t: [], phi: [], phi_dot: [], u: [], theta: [], theta_dot: [], shadow: new Map(), count: 0,
  lastT: null, gap: null, trust: null, dirty: false };
export const charts = {};

export function uUnit() {
  const c = state.controller, p = state.plant;
  if ((c && c.kind === "balance") || (p && p.input_mode === "volts")) return "V";
  return "rad/s²";
}

export function initCharts() {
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

export function pushSamples(samples) {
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
  for (const s of samples) addPose(s.x, s.y, s.heading);
  live.dirty = true;
}

export function pushShadow(records) {
  for (const r of records) live.shadow.set(r.k, r);
  const last = records[records.length - 1];
  live.gap = last.gap_rms;
  live.dirty = true;
}

export function clearLive() {
  for (const k of LIVE_KEYS) live[k] = [];
  live.shadow = new Map(); live.count = 0; live.gap = null; live.trust = null; live.lastT = null; live.dirty = true;
  clearPath();
}


export function redraw() {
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
    showTrust(live.trust);
    $("sample-count").textContent = String(live.count);
    drawMimic();
  }
  requestAnimationFrame(redraw);
}

// The model-trust figure (service/runs/trust.py): the live one, a few times a second.
export function pushTrust(record) {
  live.trust = record;
  live.dirty = true;
}

export function trustText(t) {
  if (!t || t.ratio == null) return "model error -";
  return `model error ${fmt(t.ratio)}x its floor (${fmt(t.figure_counts)} gyro counts, last 10 s; ` +
    `exact model: 1x = ${fmt(t.floor_counts)} counts)`;
}

function showTrust(t) {
  const el = $("trust");
  el.textContent = trustText(t);
  el.dataset.ratio = t && t.ratio != null ? String(t.ratio) : "";
  el.classList.toggle("warn", !!(t && t.ratio != null && t.ratio >= 2));
}
