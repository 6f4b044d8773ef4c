// The robot drawn as the paper's figure 7 does (body and wheel, from the last sample), and from above: its path in
// the plane by the tachos' odometry, the robot a triangle at its heading.
import { $, DEG, fmt } from "./util.js";

// ------------------------------------------------------------------ mimic (paper's figure 7)
export const mimic = { phi: 0, theta: 0, R: 0.04, L: 0.072, pose: null, path: [] };
const PATH_STEP = 0.005;          // m between two points of the path kept
const PATH_KEPT = 20000;

export function addPose(x, y, heading) {
  if (x == null || y == null || heading == null) return;
  mimic.pose = { x, y, heading };
  const p = mimic.path, lastPoint = p.length ? p[p.length - 1] : null;
  if (!lastPoint || Math.hypot(x - lastPoint[0], y - lastPoint[1]) >= PATH_STEP) {
    p.push([x, y]);
    if (p.length > PATH_KEPT) p.splice(0, p.length - PATH_KEPT);
  }
}

export function clearPath() { mimic.path = []; mimic.pose = null; }

function drawTop() {
  const c = $("mimic-top"), g = c.getContext("2d");
  const W = c.width, H = c.height;
  g.clearRect(0, 0, W, H);
  const pts = mimic.path, pose = mimic.pose;
  // the view fits the path (at least 1.5 m across), x to the right, y up: the run starts facing right
  let [x0, x1, y0, y1] = [-0.75, 0.75, -0.75, 0.75];
  for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const span = Math.max(x1 - x0, y1 - y0) * 1.25, scale = Math.min(W, H) / span;
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  const px = (x) => W / 2 + (x - cx) * scale, py = (y) => H / 2 - (y - cy) * scale;
  g.strokeStyle = "#e3e5ea";
  for (let m = Math.floor(cx - span); m <= cx + span; m++) { g.beginPath(); g.moveTo(px(m), 0); g.lineTo(px(m), H); g.stroke(); }
  for (let m = Math.floor(cy - span); m <= cy + span; m++) { g.beginPath(); g.moveTo(0, py(m)); g.lineTo(W, py(m)); g.stroke(); }
  if (pts.length > 1) {
    g.strokeStyle = "#2563eb"; g.lineWidth = 2; g.beginPath(); g.moveTo(px(pts[0][0]), py(pts[0][1]));
    for (const [x, y] of pts) g.lineTo(px(x), py(y));
    g.stroke(); g.lineWidth = 1;
  }
  if (pose) {
    g.save(); g.translate(px(pose.x), py(pose.y)); g.rotate(-pose.heading);
    g.fillStyle = "#f5b70a"; g.strokeStyle = "#6b4e00";
    g.beginPath(); g.moveTo(12, 0); g.lineTo(-8, 7); g.lineTo(-8, -7); g.closePath(); g.fill(); g.stroke();
    g.restore();
    $("mimic-x").textContent = fmt(pose.x, 3); $("mimic-y").textContent = fmt(pose.y, 3);
    $("mimic-heading").textContent = fmt(pose.heading * DEG, 3);
    c.dataset.x = String(pose.x); c.dataset.y = String(pose.y); c.dataset.heading = String(pose.heading);
  }
  c.dataset.points = String(pts.length);
}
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
  drawTop();
}
