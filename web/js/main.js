// nxt-balance dashboard: talks to the service only through /api and /ws/telemetry.  This module wires the
// sections together; EMERGENCY STOP is estop.js, wired before any of this.
import { api } from "./api.js";
import { CHARTS_AVAILABLE, initCharts, pushSamples, pushShadow, pushTrust, redraw } from "./charts.js";
import { changePlant, emergencyStopped, onEvent, refreshStatus, render, showStatus, startRun,
  stopRun } from "./controls.js";
import { adjust, applyDesign, loadLiveDesign, preview, refreshController, showSwitch } from "./designer.js";
import { refreshDrive, wireDrive } from "./drive.js";
import { on } from "./events.js";
import { drawMimic } from "./mimic.js";
import { applyFit, bringUp, fitRobot, refreshRobot, saveRobot, startExperiment, undoRobot } from "./robot.js";
import { refreshRuns } from "./runs.js";
import { state } from "./state.js";
import { connect, reconnect } from "./telemetry.js";
import { submitToken, whenTokenChanges } from "./token.js";
import { cancelSetup, onSetup, proceed, refreshSetup, skipStep, startSetup } from "./setup.js";
import { cancelTune, onTune, refreshTune, startTune } from "./tune.js";
import { $ } from "./util.js";

function refreshAll() {
  refreshStatus().catch(() => {});
  refreshController().catch(() => {});
  refreshRuns().catch(() => {});
  loadLiveDesign().catch(() => {});
  refreshRobot().catch(() => {});
  refreshDrive().catch(() => {});
  refreshTune().catch(() => {});
  refreshSetup().catch(() => {});
}

function wire() {
  document.addEventListener("estop", (ev) => emergencyStopped(ev.detail));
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
  $("robot-save").onclick = () => saveRobot().then(refreshController).catch(() => {});
  $("robot-undo").onclick = () => undoRobot().then(refreshController).catch(() => {});
  $("bu-motors").onclick = () => bringUp("motors").catch(() => refreshRobot().catch(() => {}));
  $("bu-gyro").onclick = () => bringUp("gyro_sign").catch(() => refreshRobot().catch(() => {}));
  $("bu-directions").onclick = () => bringUp("directions").catch(() => refreshRobot().catch(() => {}));
  $("bu-gyro-scale").onclick = () => bringUp("gyro_scale").catch(() => refreshRobot().catch(() => {}));
  $("exp-motor").onclick = () => startExperiment("motor_test").catch(() => {});
  $("exp-balance").onclick = () => startExperiment("balance_prbs").catch(() => {});
  $("fit").onclick = () => fitRobot().catch(() => { $("fit-out").textContent = ""; });
  $("fit-apply").onclick = () => applyFit().then(refreshController).catch(() => {});
  $("token-form").onsubmit = submitToken;
  whenTokenChanges(() => { reconnect(); refreshAll(); });
  $("tune-start").onclick = () => startTune().catch(() => {});
  $("tune-cancel").onclick = () => cancelTune().catch(() => {});
  $("setup-start").onclick = () => startSetup().catch(() => {});
  $("setup-cancel").onclick = () => cancelSetup().catch(() => {});
  $("setup-continue").onclick = () => proceed().catch(() => {});
  $("setup-skip").onclick = () => skipStep().catch(() => {});
  wireDrive();
}

let connectedOnce = false;
on("state-changed", render);
on("robot-changed", () => { refreshRobot().catch(() => {}); refreshController().catch(() => {}); });               // the controller or the last run's end changed what the header shows
wire();
if (!CHARTS_AVAILABLE) $("no-charts").hidden = false;
initCharts();
drawMimic();
render();
connect({
  samples: (msg) => {
    if (msg.samples && msg.samples.length) pushSamples(msg.samples);
    if (msg.shadow && msg.shadow.length) pushShadow(msg.shadow);
  },
  status: (msg) => showStatus(msg.status),
  event: (msg) => { onEvent(msg.event); if (msg.event.type === "run_started") refreshDrive().catch(() => {}); },
  model_trust: (msg) => pushTrust(msg.model_trust),
  tune: (msg) => onTune(msg.tune),
  setup: (msg) => onSetup(msg.setup),
  controller: () => { refreshController().catch(() => {}); refreshDrive().catch(() => {}); },
  // after a reconnect the page may have missed events (a run that started or ended): load it all again
  open: () => { render(); if (connectedOnce) refreshAll(); connectedOnce = true; },
  close: () => render(),
});
refreshAll();
requestAnimationFrame(redraw);
// the loop's timing figures and the run's duration, once a second while a run is active
setInterval(() => { if (state.run) api("GET", "/api/status").then(showStatus).catch(() => {}); }, 1000);
