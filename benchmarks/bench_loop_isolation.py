"""The control loop under the service's heaviest load (issue 18; not part of the test suite).

Starts a real `nxt-balance serve` on loopback and runs a balancing or PID run while the service is as busy
as its users make it: 100 WebSocket clients reading the telemetry, a Foxglove protocol client subscribed to
every channel, the shadow model on, two clients posting `/api/simulate` back to back and one downloading a
finished run's CSV in a loop.  Prints, from the run's own MCAP file: missed deadlines, period jitter and
lateness percentiles; and the sample-to-WebSocket latency (one client stamps each sample's arrival against
the sample's deadline in the file: log time + lateness + read-to-write, less the constant offset between the
file's start and the loop's first deadline, taken as the smallest difference).

Cases (both by default): `sim` (the simulated full plant at T0 = 2 ms, the paper's PID) and `emulated` (the
emulated brick at T0 = 10 ms, the default balancer).  Run it on the commit before the loop moved into its
own process and after, in one session, for the before/after figures.

Targets (issue 18): sim at 2 ms: 0 missed, p99 lateness <= 0.2 ms; emulated at 10 ms: p99 jitter <= 0.3 ms,
0 missed; the process boundary's cost p99 <= 5 ms (the run summary's boundary_ms: from the loop's write to
the service handing the sample to its sinks; the WebSocket hub then batches every 20 ms on top).

Run (from the project root): .venv/bin/python -m benchmarks.bench_loop_isolation [--seconds 60] [--only sim]
"""
from __future__ import annotations

import argparse
import asyncio
import io
import json
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import numpy as np
from mcap.reader import make_reader

from tests.helpers import Server, free_port

from .bench_loop import clients_reading, foxglove_reader

CASES = {"sim": ("sim", 0.002), "emulated": ("emulated", 0.01)}


def _stamp(arrivals: dict[int, float]) -> Callable[[str], None]:
    def seen(msg: str) -> None:
        now = time.time()
        for sample in json.loads(msg)["samples"]:
            arrivals.setdefault(int(sample["k"]), now)
    return seen


def _hammer(url: str, path: str, stop: threading.Event, body: dict | None, counter: list[int]) -> None:
    with httpx.Client(timeout=60) as c:
        while not stop.is_set():
            r = c.post(url + path, json=body) if body is not None else c.get(url + path)
            counter[0] += r.status_code < 300


def run_case(plant: str, sample_time: float, seconds: float, clients: int, keep: Path | None = None) -> dict:
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    fox_port = free_port()
    server = Server(runs, plant=plant, foxglove_port=fox_port)
    try:
        url = server.url
        if plant == "sim":
            httpx.post(url + "/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": sample_time,
                                                   "apply": True}).raise_for_status()
            httpx.put(url + "/api/controller/limit", json={"u_limit": None}).raise_for_status()
        short = httpx.post(url + "/api/runs", json={"duration": 1.0}).json()["id"]   # a run for the CSV loop
        while httpx.get(f"{url}/api/runs/{short}").json()["status"] != "ended":
            time.sleep(0.1)
        stop, fox_stop = threading.Event(), threading.Event()
        fox_got: dict = {}
        counts = {"simulate": [0], "csv": [0]}
        workers = [threading.Thread(target=foxglove_reader, args=(fox_port, fox_stop, fox_got))]
        workers += [threading.Thread(target=_hammer, args=(url, "/api/simulate", stop, {"duration": 5},
                                                           counts["simulate"])) for _ in range(2)]
        workers.append(threading.Thread(target=_hammer, args=(url, f"/api/runs/{short}/csv", stop, None,
                                                              counts["csv"])))
        arrivals: dict[int, float] = {}
        ws_stop = asyncio.Event()
        loop = asyncio.new_event_loop()
        reading = loop.create_task(clients_reading(url.replace("http", "ws") + "/ws/telemetry", clients, ws_stop,
                                                   [0] * clients, _stamp(arrivals)))
        loop.run_until_complete(asyncio.sleep(1.0))
        for w in workers:
            w.start()
        run = httpx.post(url + "/api/runs", json={"phi0_deg": 0.6, "duration": seconds}).json()
        loop.run_until_complete(asyncio.sleep(seconds + 0.5))
        while httpx.get(f"{url}/api/runs/{run['id']}").json()["status"] != "ended":
            loop.run_until_complete(asyncio.sleep(0.2))
        stop.set()
        fox_stop.set()
        ws_stop.set()
        loop.run_until_complete(reading)
        loop.close()
        for w in workers:
            w.join()
        info = httpx.get(f"{url}/api/runs/{run['id']}").json()
        data = httpx.get(f"{url}/api/runs/{run['id']}/mcap").content
    finally:
        server.stop()
    if keep is not None:                          # the run's file, to look at a miss afterwards
        keep.mkdir(parents=True, exist_ok=True)
        (keep / f"{plant}-{run['id']}.mcap").write_bytes(data)
    timing: dict[int, dict] = {}
    logged: dict[int, int] = {}
    for _s, channel, msg in make_reader(io.BytesIO(data)).iter_messages(topics=["/pendulum/timing",
                                                                                "/pendulum/state"]):
        d = json.loads(msg.data)
        if channel.topic == "/pendulum/timing":
            timing[d["k"]] = d
        else:
            logged[d["k"]] = msg.log_time
    summary = info.get("summary") or {}
    ks = sorted(timing)
    missed_at = [round(timing[b]["t"], 3) for a, b in zip(ks, ks[1:], strict=False)
                 if timing[b]["missed"] > timing[a]["missed"]]
    periods = np.array([timing[k]["period"] for k in ks[1:]])
    late = np.array([timing[k]["lateness"] for k in ks]) * 1e3
    jitter = np.abs(periods - sample_time) * 1e3
    # the file's log time is the run's start plus t, its start taken a little before the loop's first deadline:
    # a constant offset, removed as the smallest arrival - (t + lateness + compute) (the sample that went
    # straight through; at most the fastest delivery's own latency too low)
    raw = np.array([arrivals[k] - (logged[k] / 1e9 + timing[k]["lateness"] + timing[k]["compute"])
                    for k in ks if k in arrivals and k in logged])
    latency = (raw - raw.min()) * 1e3 if raw.size else raw
    return {"plant": plant, "T0": sample_time, "end": info["end_reason"], "samples": len(ks),
            "missed": timing[ks[-1]]["missed"] if ks else None,
            "jitter": [float(np.percentile(jitter, q)) for q in (50, 99)] + [float(jitter.max())],
            "late": [float(np.percentile(late, q)) for q in (50, 99)] + [float(late.max())],
            "latency": [float(np.percentile(latency, q)) for q in (50, 99)] + [float(latency.max())]
            if latency.size else None, "stamped": int(latency.size),
            "simulate": counts["simulate"][0], "csv": counts["csv"][0], "foxglove": fox_got.get("state", 0),
            "missed_at": missed_at, "loop": summary.get("loop"), "boundary": summary.get("boundary_ms")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60)
    ap.add_argument("--clients", type=int, default=100)
    ap.add_argument("--only", choices=list(CASES))
    ap.add_argument("--keep", type=Path, help="a directory to keep each run's MCAP file in")
    a = ap.parse_args()
    print(f"== the loop under load: {a.clients} WebSocket clients + a Foxglove client + shadow + 2 x POST "
          f"/api/simulate + a CSV download loop, {a.seconds:g} s")
    for name, (plant, T0) in CASES.items():
        if a.only and name != a.only:
            continue
        r = run_case(plant, T0, a.seconds, a.clients, a.keep)
        j, late, lat = r["jitter"], r["late"], r["latency"]
        print(f"{name} (T0 = {T0 * 1e3:g} ms): ended {r['end']}, {r['samples']} samples, missed {r['missed']}; "
              f"period jitter p50 {j[0]:.3f} p99 {j[1]:.3f} max {j[2]:.3f} ms; lateness p50 {late[0]:.3f} "
              f"p99 {late[1]:.3f} max {late[2]:.3f} ms")
        if r["missed_at"]:
            print(f"  deadlines missed at t = {', '.join(map(str, r['missed_at'][:12]))}"
                  + (" ..." if len(r["missed_at"]) > 12 else "") + " s")
        if lat is not None:
            print(f"  sample -> WebSocket latency p50 {lat[0]:.2f} p99 {lat[1]:.2f} max {lat[2]:.2f} ms "
                  f"({r['stamped']} samples stamped); load served: {r['simulate']} simulations, {r['csv']} CSV "
                  f"downloads, {r['foxglove']} state samples to Foxglove; loop: {r['loop'] or 'thread'}")
        if r["boundary"]:
            b = r["boundary"]
            print(f"  the process boundary alone (loop's write -> the service's hand-off to the sinks): p50 "
                  f"{b['p50']:.2f} p99 {b['p99']:.2f} max {b['max']:.2f} ms")


if __name__ == "__main__":
    main()
