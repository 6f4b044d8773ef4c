// The plant card's word on the brick: on an NXT plant the service's diagnosis of the link (service/hardware/
// doctor.py: each link ok or its problem, cause and fix), on a simulated one whether a real NXT is on USB.
import { $ } from "./util.js";

const MARKS = { ok: "✓", warning: "!", problem: "✗", skipped: "–", unchecked: "·" };

function line(parent, cls, text) {
  const el = document.createElement("div");
  el.className = cls;
  el.textContent = text;
  parent.appendChild(el);
  return el;
}

export function renderLink(plant, available) {
  const box = $("link");
  box.replaceChildren();
  const link = plant && plant.link;
  if (!link) {
    const nxt = available && available.nxt;
    if (!nxt) return;
    if (available.nxt_found) line(box, "link-summary ok", "A real NXT is on USB: choose “real NXT” to drive it.");
    else {
      const p = nxt.problem;
      line(box, "link-summary", p ? `No real NXT to drive: ${p.found}.` : "No real NXT on USB.");
      if (p) line(box, "link-fix", `Fix: ${p.fix}`);
    }
    return;
  }
  const b = link.brick || {};
  const battery = link.battery_mv != null ? ` · battery ${(link.battery_mv / 1000).toFixed(2)} V` : "";
  if (link.ready) {
    const warn = link.checks.find((c) => c.state === "warning");
    line(box, `link-summary ${warn ? "warning" : "ok"}`,
      `NXT ready: '${b.name}' (${b.address}), firmware ${b.firmware}${battery}`);
    if (warn) line(box, "link-fix", `${warn.title}: ${warn.found}. ${warn.fix}`);
  } else {
    const p = link.problem;
    line(box, "link-summary problem", p ? `NXT not ready: ${p.found}` : "NXT: looking for the brick…");
    if (p) {
      line(box, "link-cause", p.cause);
      line(box, "link-fix", `Fix: ${p.fix}`);
    }
  }
  const list = document.createElement("ul");
  list.className = "link-checks";
  for (const c of link.checks) {
    const li = document.createElement("li");
    li.className = `check ${c.state}`;
    li.dataset.check = c.name;
    li.textContent = `${MARKS[c.state] || "?"} ${c.title}: ${c.found}`;
    list.appendChild(li);
  }
  box.appendChild(list);
}
