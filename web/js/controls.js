// The pinned bar and the run's controls, from the state (nothing else enables or disables them); the
// events of a run.
import { api, showError } from "./api.js";
import { clearLive, live, markers } from "./charts.js";
import { loadLiveDesign, refreshController } from "./designer.js";
import { renderLink } from "./link.js";
import { refreshRuns, updateLiveRunRow } from "./runs.js";
import { state } from "./state.js";
import { $, BAD_ENDS, fmt } from "./util.js";

export function setPill(id, text, cls, title) {
  const el = $(id); el.textContent = text; el.className = `pill ${cls || ""}`; el.title = title || "";
}

// the pinned bar and the controls, from the state (nothing else enables or disables them)
export function render() {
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

export function showStatus(st) {
  state.plant = st.plant;
  state.run = st.run;
  state.timing = st.timing;
  if (st.controller) state.controller = st.controller;
  $("plant").value = `${st.plant.kind}:${st.plant.kind === "sim" ? st.plant.fidelity : "nxt"}`;
  renderLink(st.plant, state.available);
  render();
  updateLiveRunRow();
  if (runsTableIsStale(st.run)) refreshRuns().catch(() => {});
}

// run_ended arrives when the motors are off, while the run still finishes its file ("ending"): the table fetched
// then may show it unfinished.  The status message after the file is done says so: fetch the table again.
function runsTableIsStale(run) {
  const active = document.querySelectorAll('#runs-table tr[data-status="running"], #runs-table tr[data-status="ending"]');
  return [...active].some((tr) => !run || tr.dataset.run !== run.id || tr.dataset.status !== run.status);
}

export function onEvent(ev) {
  if (ev.type === "run_started") {
    clearLive(); markers.length = 0; state.lastEnd = null; state.run = { id: ev.run, duration: 0 };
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

export async function refreshStatus() {
  showStatus(await api("GET", "/api/status"));
  const plant = await api("GET", "/api/plant");
  state.available = plant.available;
  renderLink(plant, plant.available);
}

// ------------------------------------------------------------------ controls
export async function startRun() {
  const duration = $("duration").value;
  const body = { phi0_deg: Number($("phi0").value) };
  if (duration) body.duration = Number(duration);
  // nothing is cleared here: the charts restart on the server's run_started event, if it accepts
  await api("POST", "/api/runs", body);
}

export async function stopRun() {
  if (!state.run) { showError("No run is active."); return; }
  await api("POST", `/api/runs/${state.run.id}/stop`);
}

// EMERGENCY STOP itself is estop.js (a plain script that works whatever fails here); this is what the page
// shows once it answered
export function emergencyStopped(out) {
  if (out && !out.stopped) {
    state.lastEnd = { reason: "emergency_stop", message: "motors off (no run was active)" };
    render();
  }
}

export async function changePlant() {
  const [kind, fidelity] = $("plant").value.split(":");
  try {
    await api("PUT", "/api/plant", { kind, fidelity });
  } finally {
    await refreshStatus().catch(() => {});
    await refreshController().catch(() => {});
    loadLiveDesign().catch(() => {});
  }
}
