"""Drive a square on a real server through PUT /api/drive (issue 20's "must show"; not part of the suite).

Starts `nxt-balance serve --plant emulated` (the emulated brick over the USB code path; the left motor 4 %
weaker), then per run: a balancing run, 3 s to settle, and four times "1 m forward at 0.2 m/s, then 90 deg
in place to the left at 1 rad/s", each command re-sent at 10 Hz as a stick would (the dead-man time is 0.5 s),
then 3 s standing.  The commanded path ends where it began, turned by 360 deg.  From the run's MCAP file:
the end pose by the tachos' odometry against that, the true pose the emulated brick kept, and the largest
true |phi| from the first command on.  ``--step``: a stick step from 0 to full speed (0.3 m/s) held 4 s, then
released: the largest lean.

Run (from the project root): .venv/bin/python -m benchmarks.drive_square [--runs 10] [--step]
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from tests.helpers import Server, finished_run, mcap_topic

LEG_M, SPEED = 1.0, 0.2            # m, m/s
TURN_RATE = 1.0                    # rad/s
RESEND = 0.1                       # s between the stick's commands


STICK = httpx.Client(timeout=5.0)   # one kept-alive connection, as a page's fetches have: less latency, less jitter


def hold(url: str, speed: float, turn: float, seconds: float) -> None:
    """Send the command every RESEND s for ``seconds``, the next command due when they are over: a command is
    in force from its arrival to the next one's, so the last resend must not push the next one later."""
    end = time.monotonic() + seconds
    while True:
        r = STICK.put(url + "/api/drive", json={"speed": speed, "turn": turn})
        r.raise_for_status()
        left = end - time.monotonic()
        if left <= RESEND:
            time.sleep(max(left, 0.0))
            return
        time.sleep(RESEND)


def square(url: str) -> dict:
    run = httpx.post(url + "/api/runs", json={"phi0_deg": 0.6, "duration": 60}).json()
    time.sleep(3.0)
    started = time.monotonic()
    for _ in range(4):
        hold(url, SPEED, 0.0, LEG_M / SPEED)
        hold(url, 0.0, 0.0, 1.0)
        hold(url, 0.0, TURN_RATE, math.pi / 2 / TURN_RATE)
        hold(url, 0.0, 0.0, 1.0)
    time.sleep(3.0)
    httpx.post(url + f"/api/runs/{run['id']}/stop")
    info, data = finished_run(url, run["id"])
    return judge(info, data, time.monotonic() - started, 2 * math.pi)


def step(url: str) -> dict:
    limits = httpx.get(url + "/api/drive").json()["limits"]
    run = httpx.post(url + "/api/runs", json={"phi0_deg": 0.6, "duration": 20}).json()
    time.sleep(3.0)
    hold(url, limits["max_speed"], 0.0, 4.0)
    time.sleep(3.0)                                         # released: the dead-man brings it to a stop
    httpx.post(url + f"/api/runs/{run['id']}/stop")
    info, data = finished_run(url, run["id"])
    return judge(info, data, 7.0, None)


def judge(info: dict, data: bytes, _seconds: float, heading_end: float | None) -> dict:
    states = mcap_topic(data, "/pendulum/state")
    first = next(s["t"] for s in states if s.get("drive_fresh"))
    worst = max((s for s in states if s["t"] >= first), key=lambda s: abs(s["true_phi"]))
    lean = abs(worst["true_phi"])
    last = states[-1]
    # the commanded path as the loop received it (the references integrated: what the commands asked for)
    x_ref = y_ref = 0.0
    for a, b in zip(states, states[1:], strict=False):
        if a.get("ref_speed") is not None:
            x_ref += a["ref_speed"] * (b["t"] - a["t"]) * math.cos(a["ref_heading"])
            y_ref += a["ref_speed"] * (b["t"] - a["t"]) * math.sin(a["ref_heading"])
    timing = mcap_topic(data, "/pendulum/timing")
    near = [r["lateness"] for r in timing if abs(r["t"] - worst["t"]) <= 0.5]
    out = {"id": info["id"], "late_ms_near_worst": 1e3 * max(near, default=0.0),
           "missed": timing[-1]["missed"] if timing else 0, "end": info["end_reason"],
           "max_lean_deg": math.degrees(lean),
           "odometry": (last["x"], last["y"], math.degrees(last["heading"])),
           "truth": (last["true_x"], last["true_y"], math.degrees(last["true_yaw"])),
           "max_speed_ref": max(abs(s["ref_speed"]) for s in states),
           "reference": (x_ref, y_ref, math.degrees(last["ref_heading"])),
           "worst_at": (worst["t"], worst["ref_speed"], worst["ref_turn"])}
    if heading_end is not None:
        out["position_error_m"] = math.hypot(last["x"], last["y"])
        out["heading_error_deg"] = math.degrees(last["heading"] - heading_end)
        out["truth_position_error_m"] = math.hypot(last["true_x"], last["true_y"])
        out["truth_heading_error_deg"] = math.degrees(last["true_yaw"] - heading_end)
        out["tracking_error_m"] = math.hypot(last["x"] - x_ref, last["y"] - y_ref)
        out["tracking_heading_deg"] = math.degrees(last["heading"] - last["ref_heading"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--step", action="store_true", help="also the stick step to full speed")
    ap.add_argument("--args", nargs="*", default=[], help="more serve arguments, e.g. --emulated-robot random:7")
    a = ap.parse_args()
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated", args=a.args)
    try:
        results = []
        for i in range(a.runs):
            r = square(server.url)
            results.append(r)
            x, y, heading = r["odometry"]
            print(f"square {i + 1}: {r['end']}; odometry end x {x:+.3f} m y {y:+.3f} m heading {heading:.1f} deg -> "
                  f"{100 * r['position_error_m']:.1f} cm, {r['heading_error_deg']:+.1f} deg off the commanded end; "
                  f"truth {100 * r['truth_position_error_m']:.1f} cm, {r['truth_heading_error_deg']:+.1f} deg; "
                  f"the references' end x {r['reference'][0]:+.3f} y {r['reference'][1]:+.3f} heading "
                  f"{r['reference'][2]:.1f} deg (the odometry {100 * r['tracking_error_m']:.1f} cm, "
                  f"{r['tracking_heading_deg']:+.1f} deg from it); max true |phi| {r['max_lean_deg']:.2f} deg at "
                  f"{r['worst_at'][0]:.1f} s (references {r['worst_at'][1]:.2f} m/s, {r['worst_at'][2]:.2f} rad/s; "
                  f"the loop up to {r['late_ms_near_worst']:.1f} ms late within 0.5 s of it; {r['missed']} deadlines "
                  f"missed in the run)")
        fell = sum(r["end"] == "fell" for r in results)
        print(f"== {len(results)} squares: {fell} fell; position error median "
              f"{100 * np.median([r['position_error_m'] for r in results]):.1f} cm, worst "
              f"{100 * max(r['position_error_m'] for r in results):.1f} cm; heading error worst "
              f"{max(abs(r['heading_error_deg']) for r in results):.1f} deg; from the references' path (the commands "
              f"as the loop received them): worst {100 * max(r['tracking_error_m'] for r in results):.1f} cm, "
              f"{max(abs(r['tracking_heading_deg']) for r in results):.1f} deg; max lean worst "
              f"{max(r['max_lean_deg'] for r in results):.2f} deg")
        if a.step:
            s = step(server.url)
            print(f"stick step 0 -> {s['max_speed_ref']:.2f} m/s and release: {s['end']}; max true |phi| "
                  f"{s['max_lean_deg']:.2f} deg")
    finally:
        server.stop()


if __name__ == "__main__":
    main()
