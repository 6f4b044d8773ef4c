// The recorded runs: the table (live duration, files), details, the two-run overlay.
import { api } from "./api.js";
import { charts, trustText } from "./charts.js";
import { emit } from "./events.js";
import { state } from "./state.js";
import { $, DEG, fmt } from "./util.js";

const overlay = [];
function metric(s, side, key) {
  const v = s && s[side] && s[side][key];
  return fmt(v);
}

export async function refreshRuns() {
  const runs = await api("GET", "/api/runs");
  if (!state.run && !state.lastEnd && runs.length && runs[0].status === "ended") {
    state.lastEnd = { reason: runs[0].end_reason, message: runs[0].end_message || "" }; emit("state-changed");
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
    return `<tr data-run="${r.id}" data-status="${r.status}"><td data-label="overlay"><input type="checkbox" class="overlay" value="${r.id}" ${overlay.includes(r.id) ? "checked" : ""} ${active ? "disabled" : ""} aria-label="overlay ${r.id}"></td>` +
      `<td data-label="run"><button class="link details" data-run="${r.id}">${r.id}</button>` +
      `${r.request && r.request.replay_of ? ` <small class="hint replay-of">replay of ${r.request.replay_of}</small>` : ""}</td><td data-label="status">${r.status}</td>` +
      `<td data-label="duration" class="${active ? "live-duration" : ""}">${fmt(r.duration, 3)} s</td>` +
      `<td data-label="end">${r.end_reason ?? "–"}</td><td data-label="settling meas. / pred.">${metric(s, "measured", "settling_time")} / ${metric(s, "predicted", "settling_time")} s</td>` +
      `<td data-label="peak |u| meas. / pred.">${metric(s, "measured", "peak_abs_u")} / ${metric(s, "predicted", "peak_abs_u")}</td>` +
      `<td data-label="files">${files}</td></tr>`;
  }).join("");
  for (const box of document.querySelectorAll("input.overlay")) box.onchange = () => toggleOverlay(box.value, box.checked).catch(() => {});
  for (const b of document.querySelectorAll("button.details")) b.onclick = () => showDetails(b.dataset.run).catch(() => {});
  updateLiveRunRow();
}

export function updateLiveRunRow() {
  const cell = document.querySelector("#runs-table td.live-duration");
  if (cell && state.run) cell.textContent = `${fmt(state.run.duration || 0, 3)} s`;
}

export async function showDetails(id) {
  const r = await api("GET", `/api/runs/${id}`);
  const s = r.summary || {}, m = s.measured || {}, p = s.predicted || {}, tm = m.timing || {};
  const row = (k) => `<tr><td>${k}</td><td>${fmt(m[k])}</td><td>${fmt(p[k])}</td></tr>`;
  $("run-details").innerHTML = `<b>${r.id}</b> · ${r.status} · ${r.end_reason ?? ""} ${r.end_message ? `(${r.end_message})` : ""}` +
    `<table><thead><tr><th></th><th>measured</th><th>predicted</th></tr></thead><tbody>` +
    ["settling_time", "overshoot", "peak_abs_u", "iae"].map(row).join("") + "</tbody></table>" +
    `<p>timing: ${tm.ticks ?? "–"} ticks, missed ${tm.missed ?? "–"}, lateness p50 ${fmt(tm.lateness_ms_p50)} / p99 ${fmt(tm.lateness_ms_p99)} ms, ` +
    `read-to-write p50 ${fmt(tm.read_to_write_ms_p50)} ms</p>` +
    `<p class="run-trust">${runTrust(s.model_trust)}</p>` +
    `<p>model gap (shadow): max ${fmt(s.shadow && s.shadow.gap_rms_deg_max)} deg · gain changes: ${(r.gain_changes || []).length}` +
    (p.note ? ` · ${p.note}` : "") + `</p>` +
    `<p>calibration: ${Object.entries(r.calibration || {}).map(([k, v]) => `${k} ${fmt(v)}`).join(", ") || "none (simulated)"}` +
    ` · recording: ${r.recording}${r.recording_error ? ` (${r.recording_error})` : ""}</p>` +
    (r.status === "ended" ? `<p><button id="replay-adjust" data-run="${r.id}">Replay with ${$("adjust-gain").value} ` +
      `${fmt(Number($("adjust-percent").value))} %</button> <span class="hint">the same start, pushes and gain ` +
      `changes on the robot profile's model, overlaid</span></p>` : "");
  $("run-details").hidden = false;
  const button = $("replay-adjust");
  if (button) button.onclick = () => replayRun(button.dataset.run).catch(() => {});
}

export async function replayRun(id) {
  const gain = $("adjust-gain").value, percent = Number($("adjust-percent").value);
  const rep = await api("POST", `/api/runs/${id}/replay`, { adjust: { gain, percent } });
  for (let i = 0; i < 100; i++) {            // an offline run: done in well under a second
    const r = await api("GET", `/api/runs/${rep.id}`);
    if (r.status === "ended") break;
    await new Promise((res) => setTimeout(res, 100));
  }
  overlay.splice(0, overlay.length);
  await toggleOverlay(id, true);
  await toggleOverlay(rep.id, true);
}

export async function toggleOverlay(id, on) {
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

// The run's model-trust figure (its summary's model_trust: over every window of the run).
function runTrust(t) {
  if (!t) return "model error: not measured (a plant without a gyro and motors, or the motor test)";
  if (t.figure_counts == null) return `model error: no window fitted${t.stopped ? ` (${t.stopped})` : ""}`;
  return trustText(t).replace("last 10 s", `the whole run, ${t.windows} windows`);
}
