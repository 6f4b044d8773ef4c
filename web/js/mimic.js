// The robot drawn as the paper's figure 7 does: body and wheel, from the last sample.
import { $, DEG, fmt } from "./util.js";

// ------------------------------------------------------------------ mimic (paper's figure 7)
export const mimic = { phi: 0, theta: 0, R: 0.04, L: 0.072 };
export function drawMimic() {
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
