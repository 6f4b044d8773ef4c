// The page's constants, its one number format, and the element lookup.
export const DEG = 180 / Math.PI;
export const WINDOW_S = 10;
export const $ = (id) => document.getElementById(id);
export const BAD_ENDS = new Set(["fell", "saturated", "link_lost", "deadline_misses", "error", "emergency_stop",
  "calibration_failed", "crashed"]);

// 4 significant digits; exponent outside [1e-3, 1e5); the minus sign always kept
export function fmt(v, digits = 4) {
  if (v == null || (typeof v === "number" && Number.isNaN(v))) return "–";
  if (typeof v !== "number") return String(v);
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "-∞";
  const a = Math.abs(v);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(Math.max(1, digits - 2));
  return String(Number(v.toPrecision(digits)));
}
export const fmtPct = (v) => (v == null ? "–" : `${fmt(100 * v, 3)} %`);

export function last(arr) { return arr.length ? arr[arr.length - 1] : null; }
