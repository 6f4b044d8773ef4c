"""The robot as it is, on the emulated brick, as a user runs it (issue 17; not part of the test suite).

Starts `nxt-balance serve --plant emulated` on loopback with nothing else set (the brick's physics: 4 deg of
gear play, Coulomb and static friction, a sagging battery; the default balancer with its gearbox part), asks
the designer's preview for the limit cycle it expects, runs 60 s with a 0.3 rad/s push through
/api/plant/disturb at 30 s, and prints from the run's MCAP file the issue's figures: true |phi| p95 after
2 s and max (push included), p99 |volts|, wheel travel, missed deadlines; and the limit cycle measured
(2-29 s: between the search's settling and the push) beside the predicted one.  Then the same with the play
and dry friction set to zero, with today's model exactly (the ideal gearbox: also NXTway-GS's viscous
friction and no sag), and the default robot under the linear law alone (the balancer before issue 17).

Run (from the project root): .venv/bin/python -m benchmarks.bench_truer_robot [--seconds 60] [--only NAME]
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from sim.studies.limit_cycle import measured_oscillation
from tests.helpers import Server, finished_run, mcap_topic

R = 0.04
IDEAL = ["gap_deg=0", "coulomb=0", "static=0"]
CONFIGS = {
    "default": ([], True),
    "no play, no dry friction": ([f"--robot={r}" for r in IDEAL], True),
    "today's model (ideal gearbox)": ([f"--robot={r}" for r in IDEAL + ["fm=0.0022", "battery_resistance=0"]], True),
    "default robot, linear law alone": ([], False),
}


def one_run(args: list[str], gearbox: bool, seconds: float) -> dict:
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated", args=args)
    try:
        url = server.url
        if not gearbox:
            httpx.post(url + "/api/design", json={"kind": "balance", "gearbox": False, "apply": True},
                       timeout=30).raise_for_status()
        predicted = httpx.post(url + "/api/simulate", json={"phi0_deg": 0.6, "duration": 5}, timeout=60).json()
        run = httpx.post(url + "/api/runs", json={"duration": seconds}).json()
        run_url = f"{url}/api/runs/{run['id']}"
        time.sleep(seconds / 2)
        pushed = httpx.post(url + "/api/plant/disturb", json={"phi_dot_change": 0.3})
        if pushed.status_code != 200:
            raise SystemExit(f"the push was refused: {pushed.status_code} {pushed.text}; the run: "
                             f"{httpx.get(run_url).json()}")
        info, data = finished_run(url, run["id"])
    finally:
        server.stop()
    states, events = mcap_topic(data, "/pendulum/state"), mcap_topic(data, "/pendulum/events")
    push = next(e["t"] for e in events if e["type"] == "push")
    t = np.array([s["t"] for s in states])
    phi = np.array([s["true_phi"] for s in states])
    volts = np.array([s["volts"] for s in states])
    after2 = t > 2
    quiet = (t < push - 0.05)
    measured = measured_oscillation(t[quiet], phi[quiet], volts[quiet], settle=4.0)
    missed = info["summary"]["measured"]["timing"]["missed"]
    return {"end": info["end_reason"], "samples": info["samples"], "missed": missed,
            "p95_phi": math.degrees(float(np.percentile(np.abs(phi[after2]), 95))),
            "max_phi": math.degrees(float(np.max(np.abs(phi[after2])))),
            "p99_volts": float(np.percentile(np.abs(volts), 99)),
            "travel_cm": 100 * R * max(abs(s["true_theta"]) for s in states),
            "found": info["summary"].get("controller_found"), "measured": measured,
            "predicted": predicted["limit_cycle"], "push": push}


def cycle(c: dict) -> str:
    if not c.get("measured", c.get("limit_cycle", False)):
        return c.get("reason", "none")
    return (f"phi +-{c['phi_amplitude_deg']:.3f} deg, u +-{c['u_amplitude_v']:.2f} V at "
            f"{c['frequency_hz']:.2f} Hz")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--only", choices=list(CONFIGS))
    a = ap.parse_args()
    print(f"== the emulated NXT, {a.seconds:g} s from a 0.6 deg lean, 0.3 rad/s push at half time (issue 17)")
    print("targets (default robot): p95 |phi| <= 0.5 deg after 2 s, max <= 2 deg, p99 |volts| <= 2 V, "
          "travel <= 5 cm, no missed deadline")
    for name, (args, gearbox) in CONFIGS.items():
        if a.only and name != a.only:
            continue
        r = one_run(args, gearbox, a.seconds)
        print(f"\n-- {name} ({' '.join(args) or 'nothing set'}{'' if gearbox else '; design gearbox=false'})")
        print(f"end {r['end']}, {r['samples']} samples, {r['missed']} missed; true |phi| p95 {r['p95_phi']:.3f} deg, "
              f"max {r['max_phi']:.3f} deg; p99 |volts| {r['p99_volts']:.2f} V; travel {r['travel_cm']:.2f} cm")
        if r["found"]:
            print(f"the balancer found: {r['found']}")
        lc = r["predicted"]
        df = lc["describing_function"]
        print(f"limit cycle measured (4 s to the push): {cycle(r['measured'])}")
        print(f"  predicted by simulation:            {cycle(lc['simulated'])}")
        if df.get("applies"):
            print(f"  predicted by describing function:   {cycle(df)}")
        else:
            alone = df.get("linear_law_alone") or {}
            print(f"  describing function: does not apply ({df['reason']})"
                  + (f"; the linear law alone: {cycle(alone)}" if alone.get("limit_cycle") else ""))


if __name__ == "__main__":
    main()
