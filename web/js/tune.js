// Auto-tune (POST /api/tune): start a job, its progress from the WebSocket's "tune" messages, the Pareto front
// of the candidates (p99 |V| against p95 |phi|, the fraction that fell as the dot's colour), the best ones with
// their robustness figures, and applying one (journaled like every change: Undo in the Designer reverts it).
import { api } from "./api.js";
import { refreshController } from "./designer.js";
import { $, fmt } from "./util.js";

let job = null;              // the job shown: {id, state, ...}
let candidates = [];         // every candidate evaluated so far, as the messages or GET /api/tune/{id} gave them

function settings() {
  const num = (id) => Number($(id).value);
  return { candidates: num("tune-candidates"), runs: num("tune-runs"), duration: num("tune-duration"),
    batch: num("tune-batch"), cost: { fell: num("tune-w-fell"), p95_phi_deg: num("tune-w-phi"),
      p99_volts: num("tune-w-volts"), travel_m: num("tune-w-travel") } };
}

export async function startTune() {
  $("tune-out").textContent = "";
  try {
    const j = await api("POST", "/api/tune", settings());
    job = j; candidates = [];
    showProgress(j);
  } catch (e) {
    $("tune-out").textContent = e.message;
    throw e;
  }
}

export async function cancelTune() {
  if (job) await api("DELETE", `/api/tune/${job.id}`);
}

function showProgress(m) {
  const bar = $("tune-progress");
  bar.max = Math.max(m.chunks_total || 1, 1);
  bar.value = m.chunks_done || 0;
  const running = m.state === "running";
  $("tune-start").disabled = running;
  $("tune-cancel").disabled = !running;
  const best = m.best ? `; best cost ${fmt(m.best.cost)} (#${m.best.number})` : "";
  $("tune-status").textContent = `${m.job || m.id}: ${m.state}, ${m.candidates_done} / ${m.candidates_total} candidates`
    + `, ${m.chunks_done} / ${m.chunks_total} chunks${best}${m.error ? ` (${m.error})` : ""}`;
  $("tune-card").dataset.state = m.state;
  $("tune-card").dataset.done = String(m.candidates_done);
}

export function onTune(m) {
  if (!job || job.id !== m.job) job = { id: m.job };
  job.state = m.state;
  showProgress(m);
  if (m.latest) {
    for (const c of m.latest) if (!candidates.some((o) => o.number === c.number)) candidates.push(c);
    drawFront(candidates);
  }
  if (m.event === "finished" && m.result) showResult(m.result);
}

export async function refreshTune() {
  const jobs = await api("GET", "/api/tune");
  if (!jobs.length) return;
  const j = await api("GET", `/api/tune/${jobs[0].id}`);
  job = j;
  showProgress(j);
  if (j.result) { candidates = j.result.candidates; showResult(j.result); }
}

function figureCells(c) {
  const f = c.figures || {};
  return [`#${c.number}`, fmt(c.cost), `${((f.fell || 0) * 100).toFixed(1)} %`, fmt(f.p95_abs_phi_deg),
    fmt(f.p99_abs_volts), `${fmt((f.p95_travel_m || 0) * 100)} cm`, `${fmt(c.sample_time * 1000)} ms`,
    c.pareto ? "yes" : ""];
}

function showResult(r) {
  candidates = r.candidates;
  drawFront(candidates);
  const body = $("tune-best").querySelector("tbody");
  body.replaceChildren();
  const rows = r.baseline ? [r.baseline, ...r.best.filter((c) => c.number !== r.baseline.number)] : r.best;
  for (const c of rows) {
    const tr = document.createElement("tr");
    tr.dataset.candidate = String(c.number);
    for (const text of figureCells(c)) {
      const td = document.createElement("td");
      td.textContent = text;
      tr.append(td);
    }
    const td = document.createElement("td");
    const b = document.createElement("button");
    b.textContent = c.number === 0 ? "Apply (default)" : "Apply";
    b.className = "tune-apply";
    b.onclick = () => applyCandidate(c.number).catch(() => {});
    td.append(b);
    tr.append(td);
    if (r.baseline && c.number === r.baseline.number) tr.className = "baseline";
    body.append(tr);
  }
  $("tune-card").dataset.front = String(r.pareto.length);
}

async function applyCandidate(number) {
  try {
    const out = await api("POST", `/api/tune/${job.id}/apply`, { candidate: number });
    $("tune-out").textContent = `candidate #${number} applied (journal entry ${out.applied.id}, T0 `
      + `${out.sample_time * 1000} ms); Undo in the Designer goes back`;
    $("tune-card").dataset.applied = String(number);
    refreshController().catch(() => {});
  } catch (e) {
    $("tune-out").textContent = e.message;
    throw e;
  }
}

// the front: x p99 |V|, y p95 |phi|; every candidate a grey dot, the front's red, candidate 0 (the default design) a blue ring
function drawFront(list) {
  const canvas = $("tune-front");
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height, pad = 34;
  ctx.clearRect(0, 0, W, H);
  const shown = list.filter((c) => c.figures && c.cost !== null);
  canvas.dataset.points = String(shown.length);
  canvas.dataset.front = String(shown.filter((c) => c.pareto).length);
  if (!shown.length) return;
  const xs = shown.map((c) => c.figures.p99_abs_volts), ys = shown.map((c) => c.figures.p95_abs_phi_deg);
  const [x0, x1] = [Math.min(...xs) * 0.95, Math.max(...xs) * 1.05 + 1e-9];
  const [y0, y1] = [Math.min(...ys) * 0.95, Math.max(...ys) * 1.05 + 1e-9];
  const px = (x) => pad + (x - x0) / (x1 - x0) * (W - pad - 8), py = (y) => H - pad - (y - y0) / (y1 - y0) * (H - pad - 8);
  ctx.strokeStyle = "#999"; ctx.beginPath(); ctx.moveTo(pad, 4); ctx.lineTo(pad, H - pad); ctx.lineTo(W - 4, H - pad);
  ctx.stroke();
  ctx.fillStyle = "#555"; ctx.font = "11px sans-serif";
  ctx.fillText("p99 |V|, V", W - 70, H - 8); ctx.fillText("p95 |phi|, deg", 4, 12);
  ctx.fillText(fmt(x0), pad, H - pad + 12); ctx.fillText(fmt(x1), W - 40, H - pad + 12);
  ctx.fillText(fmt(y1), 2, 24); ctx.fillText(fmt(y0), 2, H - pad);
  for (const c of shown) {
    const f = c.figures;
    ctx.beginPath();
    ctx.arc(px(f.p99_abs_volts), py(f.p95_abs_phi_deg), c.pareto ? 4.5 : 3, 0, 2 * Math.PI);
    ctx.fillStyle = c.pareto ? (f.fell > 0 ? "#f59e0b" : "#dc2626") : "#9ca3af";
    ctx.fill();
    if (c.number === 0) { ctx.strokeStyle = "#2563eb"; ctx.lineWidth = 2; ctx.stroke(); ctx.lineWidth = 1; }
  }
}
