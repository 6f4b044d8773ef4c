"""Deadlines on an idle machine: the CPUs' wake-up latency with and without the loop's PM QoS request.

On this project's machines (Firecracker VMs; the cpuidle driver haltpoll halts an idle CPU at once) a CPU
that halted is the host's to run again, and that can take milliseconds: the loop's and the emulated brick's
threads wake late although nothing else runs.  The loop asks the kernel that CPUs wake at once while a run
is active (service/hardware/realtime.py, CpuWakeLatency; NXT_BALANCE_CPU_WAKE_US, default 0, `off`).

Two parts, each with the request off and on, alternating, in the same run of this script:
1. a probe: a SCHED_FIFO thread sleeping 1 ms, N s; wake-ups more than 5 ms late;
2. the service on the emulated brick (T0 = 10 ms, the default balancer, no client), R runs of S s each:
   missed deadlines, lateness p99/max, the link's round trip p99/max (from each run's MCAP file).

Run (from the project root, on a machine left alone): .venv/bin/python -m benchmarks.bench_idle_wakeup
[--probe 20] [--runs 3] [--seconds 20]
"""
from __future__ import annotations

import argparse
import io
import json
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
from mcap.reader import make_reader

from service.hardware.realtime import CPU_WAKE_SETTING, CpuWakeLatency
from tests.helpers import MachineStalls, Server


def probe(seconds: float, request: bool) -> tuple[int, int, float]:
    """(wake-ups, wake-ups more than 5 ms late, the worst of those in ms late) of the tests' probe: a process at
    SCHED_FIFO sleeping 1 ms (tests/helpers.py MachineStalls); the PM QoS request is system-wide, held here."""
    wake = CpuWakeLatency(0 if request else None)
    try:
        with MachineStalls() as stalls:
            time.sleep(seconds)
    finally:
        wake.release()
    lates = [late for _t, late in stalls.stalls]
    return stalls.wakeups, len(lates), max(lates, default=0.0) * 1e3


def emulated_run(seconds: float, request: bool) -> dict:
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated", env={CPU_WAKE_SETTING: "0" if request else "off"})
    try:
        run = httpx.post(server.url + "/api/runs", json={"phi0_deg": 0.6, "duration": seconds}).json()
        while (info := httpx.get(f"{server.url}/api/runs/{run['id']}").json())["status"] != "ended":
            time.sleep(0.2)
        data = httpx.get(f"{server.url}/api/runs/{run['id']}/mcap").content
    finally:
        server.stop()
    timing = [json.loads(m.data) for _s, _c, m in make_reader(io.BytesIO(data)).iter_messages(
        topics=["/pendulum/timing"])]
    late = np.array([d["lateness"] for d in timing]) * 1e3
    rtt = np.array([d["round_trip"] for d in timing if d.get("round_trip") is not None]) * 1e3
    return {"end": info["end_reason"], "missed": timing[-1]["missed"] if timing else None,
            "late": (float(np.percentile(late, 99)), float(late.max())),
            "rtt": (float(np.percentile(rtt, 99)), float(rtt.max())) if rtt.size else (0.0, 0.0),
            "priority": info["summary"]["measured"]["timing"]["priority"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--probe", type=float, default=20, help="s of each probe")
    ap.add_argument("--runs", type=int, default=3, help="emulated runs with the request off and on, each")
    ap.add_argument("--seconds", type=float, default=20, help="s of each emulated run")
    a = ap.parse_args()
    print(f"== CPU wake-up on an idle machine: probe {a.probe:g} s x 2 each way, {a.runs} emulated runs x "
          f"{a.seconds:g} s each way (alternating)")
    for label, request in (("off", False), ("on", True), ("off", False), ("on", True)):
        n, late, worst = probe(a.probe, request)
        print(f"probe, request {label:3}: {n} wake-ups, {late} more than 5 ms late, the worst {worst:.1f} ms late")
    totals = {False: [0, 0.0, 0.0], True: [0, 0.0, 0.0]}
    for i in range(a.runs):
        for label, request in (("off", False), ("on", True)):
            r = emulated_run(a.seconds, request)
            t = totals[request]
            t[0] += r["missed"] or 0
            t[1], t[2] = max(t[1], r["late"][1]), max(t[2], r["rtt"][1])
            print(f"emulated run {i + 1}, request {label:3}: ended {r['end']}, missed {r['missed']}, lateness p99 "
                  f"{r['late'][0]:.2f} max {r['late'][1]:.2f} ms, round trip p99 {r['rtt'][0]:.2f} max "
                  f"{r['rtt'][1]:.2f} ms ({r['priority']})")
    for request, (missed, late, rtt) in totals.items():
        print(f"all runs, request {'on' if request else 'off'}: missed {missed}, worst lateness {late:.2f} ms, "
              f"worst round trip {rtt:.2f} ms")


if __name__ == "__main__":
    main()
