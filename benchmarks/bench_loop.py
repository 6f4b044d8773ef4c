"""Control-loop timing benchmark (not part of the test suite).

Starts a real `nxt-balance serve` on loopback, runs the simulated plant at
T0 = 10 ms for N seconds (default 60) twice: idle, then with 50 WebSocket
clients connected while MCAP records (it always records).  Prints period
jitter (|period - T0|) and deadline lateness percentiles, missed deadlines,
and the server's CPU use; the idle run is the baseline for the ratios.
Target: p99 jitter <= 1 ms and no missed deadline in both cases.

Run: .venv/bin/python benchmarks/bench_loop.py [--seconds 60] [--clients 50]
"""
from __future__ import annotations

import argparse
import asyncio
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import websockets
from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from conftest import Server  # noqa: E402

T0 = 0.01


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def clients_reading(url: str, n: int, stop: asyncio.Event, counts: list[int]) -> None:
    async def one(i: int) -> None:
        async with websockets.connect(url, max_size=None) as ws:
            while not stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                # the load generator shares the 2 cores with the server: keep it cheap (no parse)
                if msg.startswith('{"type": "samples"'):
                    counts[i] += 1
    await asyncio.gather(*(one(i) for i in range(n)))


def run_case(server: Server, seconds: float, n_clients: int) -> dict:
    stop = asyncio.Event()
    counts = [0] * n_clients
    loop = asyncio.new_event_loop()
    task = None
    if n_clients:
        task = loop.create_task(clients_reading(server.url.replace("http", "ws") + "/ws/telemetry", n_clients,
                                                stop, counts))
        loop.run_until_complete(asyncio.sleep(1.0))
    cpu0, wall0 = cpu_seconds(server.proc.pid), time.monotonic()
    run_id = httpx.post(server.url + "/api/runs", json={"phi0_deg": 0.6, "duration": seconds}).json()["id"]
    loop.run_until_complete(asyncio.sleep(seconds + 0.5))
    while httpx.get(f"{server.url}/api/runs/{run_id}").json()["status"] != "ended":
        loop.run_until_complete(asyncio.sleep(0.2))
    cpu = (cpu_seconds(server.proc.pid) - cpu0) / (time.monotonic() - wall0)
    if task:
        stop.set()
        loop.run_until_complete(task)
    loop.close()
    data = httpx.get(f"{server.url}/api/runs/{run_id}/mcap").content
    periods, lateness, missed = [], [], 0
    for _s, _ch, msg in make_reader(io.BytesIO(data)).iter_messages(topics=["/pendulum/timing"]):
        d = json.loads(msg.data)
        periods.append(d["period"])
        lateness.append(d["lateness"])
        missed = d["missed"]
    jitter = np.abs(np.array(periods[1:]) - T0) * 1e3
    late = np.array(lateness) * 1e3
    return {"clients": n_clients, "samples": len(periods), "missed": missed,
            "jitter_ms": [float(np.percentile(jitter, q)) for q in (50, 99)] + [float(jitter.max())],
            "lateness_ms": [float(np.percentile(late, q)) for q in (50, 99)] + [float(late.max())],
            "cpu": cpu, "messages_per_client": (sum(counts) / n_clients) if n_clients else 0}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60)
    ap.add_argument("--clients", type=int, default=50)
    args = ap.parse_args()
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs)
    try:
        r = httpx.post(server.url + "/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": T0, "apply": True})
        r.raise_for_status()
        httpx.put(server.url + "/api/controller/limit", json={"u_limit": None}).raise_for_status()
        results = [run_case(server, args.seconds, 0), run_case(server, args.seconds, args.clients)]
    finally:
        server.stop()
    base = results[0]
    print(f"== control loop at T0 = 10 ms for {args.seconds:g} s, simulated full plant, MCAP recording")
    for r in results:
        label = "idle" if r["clients"] == 0 else f"{r['clients']} WebSocket clients"
        j, late = r["jitter_ms"], r["lateness_ms"]
        print(f"{label:>22}: {r['samples']} samples, missed {r['missed']}, period jitter p50 {j[0]:.3f} "
              f"p99 {j[1]:.3f} max {j[2]:.3f} ms; lateness p50 {late[0]:.3f} p99 {late[1]:.3f} max {late[2]:.3f} ms;"
              f" server CPU {r['cpu'] * 100:.0f} %"
              + (f"; {r['messages_per_client']:.0f} batches per client" if r["clients"] else ""))
    loaded = results[1]
    print(f"ratio loaded/idle: p99 jitter {loaded['jitter_ms'][1] / max(base['jitter_ms'][1], 1e-9):.2f} x, "
          f"CPU {loaded['cpu'] / max(base['cpu'], 1e-9):.2f} x")
    ok = all(r["jitter_ms"][1] <= 1.0 and r["missed"] == 0 for r in results)
    print("target p99 jitter <= 1 ms and no missed deadline:", "met" if ok else "NOT met")


if __name__ == "__main__":
    main()
