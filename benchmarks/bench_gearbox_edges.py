"""The default balancer on the emulated brick at the edges of the gearboxes people own (issue 28; not part of the
suite): gear play 0, 2, 4 and 6 deg at Coulomb 0.012 and 0.02 N m (static 1.5x), each a robot hidden in the brick
(`--emulated-robot FILE`: the service's profile is the default one, so the balancer finds the play and friction
itself), 60 s with a 0.3 rad/s push at 30 s; then the dead-man stop from full speed: 0.3 m/s for 4 s (a command
every 0.1 s), then none, on the default robot.

Prints per robot the end, the true |phi| p95 after 2 s and its max (the push included), p99 |V|, what the balancer
found; for the stop, the time from the dead-man time until the wheels rest (their speed, averaged over the
last 0.5 s, within 0.02 m/s from then on: within the play a standing robot's wheels swing at up to
0.06-0.09 m/s), the max lean while stopping and while starting (the stick step).

Run (from the project root): .venv/bin/python -m benchmarks.bench_gearbox_edges [--seconds 60] [--only GAP]
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from sim.physics.profile import Provenance, RobotProfile
from tests.helpers import Server, finished_run, mcap_topic

R = 0.04
EDGES = [(g, c) for g in (0.0, 2.0, 4.0, 6.0) for c in (0.012, 0.02)]


def hidden_robot(folder: Path, gap: float, coulomb: float) -> Path:
    profile = RobotProfile().with_values({"gap_deg": gap, "coulomb": coulomb, "static": 1.5 * coulomb},
                                         Provenance("user", "a gearbox at the edge of the spread"))
    path = folder / f"robot-{gap:g}-{coulomb:g}.toml"
    path.write_text(profile.to_toml())
    return path


def balance_run(gap: float, coulomb: float, seconds: float) -> dict:
    folder = Path(tempfile.mkdtemp())
    runs = folder / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated", args=["--emulated-robot", str(hidden_robot(folder, gap, coulomb))])
    try:
        run = httpx.post(server.url + "/api/runs", json={"duration": seconds}, timeout=30).json()
        time.sleep(seconds / 2)
        pushed = httpx.post(server.url + "/api/plant/disturb", json={"phi_dot_change": 0.3})
        info, data = finished_run(server.url, run["id"])
    finally:
        server.stop()
    states = mcap_topic(data, "/pendulum/state")
    t = np.array([s["t"] for s in states])
    phi = np.degrees(np.abs([s["true_phi"] for s in states]))
    volts = np.abs([s["volts"] for s in states])
    after = t > 2.0
    return {"end": info["end_reason"], "pushed": pushed.status_code == 200,
            "p95": float(np.percentile(phi[after], 95)) if after.any() else math.nan,
            "max": float(phi[after].max()) if after.any() else math.nan,
            "p99_volts": float(np.percentile(volts, 99)), "found": info["summary"].get("controller_found")}


def stop_run(speed: float = 0.3, drive_s: float = 4.0) -> dict:
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated")
    try:
        with httpx.Client(base_url=server.url, timeout=10) as c:
            run = c.post("/api/runs", json={"duration": 12.0}, timeout=30).json()
            time.sleep(2.0)
            end = time.monotonic() + drive_s
            while time.monotonic() < end:
                c.put("/api/drive", json={"speed": speed, "turn": 0.0})
                time.sleep(0.1)
            info, data = finished_run(server.url, run["id"])
    finally:
        server.stop()
    states = mcap_topic(data, "/pendulum/state")
    t = np.array([s["t"] for s in states])
    fresh = np.array([bool(s.get("drive_fresh")) for s in states])
    v = np.array([s["true_theta_dot"] for s in states]) * R
    phi = np.degrees(np.abs([s["true_phi"] for s in states]))
    first = t[np.argmax(fresh)]
    deadman = t[len(fresh) - 1 - np.argmax(fresh[::-1])] + (t[1] - t[0])      # the first sample not fresh
    window = max(1, int(round(0.5 / (t[1] - t[0]))))
    mean_v = np.convolve(v, np.ones(window) / window)[:v.size]               # over the last 0.5 s
    moving = np.where((t >= deadman) & (np.abs(mean_v) > 0.02))[0]
    rest = (t[moving[-1]] + (t[1] - t[0]) - deadman) if len(moving) else 0.0
    return {"end": info["end_reason"], "rest_s": float(rest),
            "lean_stop": float(phi[(t >= deadman) & (t <= deadman + 3.0)].max()),
            "lean_start": float(phi[(t >= first) & (t <= first + 2.0)].max()),
            "v_peak": float(np.abs(v).max())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--only", type=float, default=None, help="one play (deg)")
    a = ap.parse_args()
    print(f"== the default balancer on the emulated brick, {a.seconds:g} s, a 0.3 rad/s push at half time; targets: "
          f"every one up, p95 |phi| <= 0.6 deg, max <= 2 deg")
    for gap, coulomb in EDGES:
        if a.only is not None and gap != a.only:
            continue
        r = balance_run(gap, coulomb, a.seconds)
        found = (r["found"] or {}).get("gearbox") or {}
        print(f"play {gap:g} deg, Coulomb {coulomb:g} N m: {r['end']}; true |phi| p95 {r['p95']:.3f} deg, max "
              f"{r['max']:.3f} deg; p99 |V| {r['p99_volts']:.2f} V; found play {found.get('gap_deg', math.nan):.2f} "
              f"deg, Coulomb {found.get('coulomb', math.nan):.4f} N m", flush=True)
    if a.only is None:
        s = stop_run()
        print(f"\n== the dead-man stop from 0.3 m/s (default robot): {s['end']}; at rest {s['rest_s']:.2f} s after the "
              f"dead-man time (target <= 1.5 s); max lean while stopping {s['lean_stop']:.2f} deg, while starting "
              f"(the stick step) {s['lean_start']:.2f} deg; peak wheel speed {s['v_peak']:.3f} m/s")


if __name__ == "__main__":
    main()
