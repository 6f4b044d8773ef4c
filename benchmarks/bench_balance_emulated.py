"""The robot on the emulated brick, as a user runs it (not part of the test suite).

Starts `nxt-balance serve --plant emulated` on loopback with nothing else set (the balancing
controller is its default), runs 60 s with a 0.3 rad/s push through /api/plant/disturb at 30 s, and
prints what issue 8 asks of it: the end, missed deadlines, |phi| after 2 s and after the push, the
wheel travel, loop lateness, and the summary's measured vs predicted figures.

Run (from the project root): .venv/bin/python -m benchmarks.bench_balance_emulated [--seconds 60]
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import httpx

from tests.helpers import Server, finished_run, mcap_topic

R = 0.04


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated")
    try:
        kind = httpx.get(server.url + "/api/controller").json()["kind"]
        run = httpx.post(server.url + "/api/runs", json={"duration": args.seconds}).json()
        time.sleep(args.seconds / 2)
        httpx.post(server.url + "/api/plant/disturb", json={"phi_dot_change": 0.3}).raise_for_status()
        info, data = finished_run(server.url, run["id"])
    finally:
        server.stop()
    states, events = mcap_topic(data, "/pendulum/state"), mcap_topic(data, "/pendulum/events")
    push = next(e["t"] for e in events if e["type"] == "push")
    deg = math.degrees
    settled = max(abs(s["true_phi"]) for s in states if 2 < s["t"] < push)
    caught = max((abs(s["true_phi"]) for s in states if s["t"] > push + 3), default=math.nan)
    peak = max(abs(s["true_phi"]) for s in states if push <= s["t"] <= push + 3)
    travel = max(abs(s["true_theta"]) for s in states) * R
    m, p = info["summary"]["measured"], info["summary"]["predicted"]
    print(f"== emulated NXT, {kind} controller (the default), {args.seconds:g} s, 0.3 rad/s push at {push:.2f} s")
    print(f"end: {info['end_reason']}, {info['samples']} samples, {m['timing']['missed']} missed deadlines, "
          f"lateness p99 {m['timing']['lateness_ms_p99']:.3f} ms, read-to-write p50 "
          f"{m['timing']['read_to_write_ms_p50']:.2f} ms")
    print(f"max |phi| from 2 s to the push {deg(settled):.3f} deg (< 2); peak after the push {deg(peak):.3f} deg; "
          f"max |phi| from 3 s after it {deg(caught):.3f} deg; wheel travel {travel:.3f} m (< 0.3)")
    print(f"measured vs predicted: IAE {m['iae']:.4f} / {p['iae']:.4f}, peak |u| {m['peak_abs_u']:.3f} / "
          f"{p['peak_abs_u']:.3f} V")


if __name__ == "__main__":
    main()
