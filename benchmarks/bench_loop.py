"""Control-loop timing benchmark (not part of the test suite).

Starts a real `nxt-balance serve` on loopback, runs the simulated plant at
T0 = 10 ms for N seconds (default 60) three times: idle, then with 50 WebSocket
clients connected while MCAP records (it always records), then on a second
server with its Foxglove live server on and one Foxglove protocol client
subscribed to every channel, plus the 50 WebSocket clients.  Prints period
jitter (|period - T0|) and deadline lateness percentiles, missed deadlines,
and the server's CPU use; the idle run is the baseline for the ratios, the
50-client run the baseline for Foxglove's; a fourth run on a server with the
shadow model off (NXT_BALANCE_SHADOW=0) is the baseline for the shadow's.
Targets: p99 jitter <= 1 ms and no missed deadline in every case; with Foxglove,
p99 jitter no worse than 2x without it (issue 10); with the shadow, within 1.5x (issue 11).

Run (from the project root): .venv/bin/python -m benchmarks.bench_loop [--seconds 60] [--clients 50]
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
import websockets
from mcap.reader import make_reader

from tests.foxglove_client import FoxgloveClient
from tests.helpers import Server, cpu_seconds, free_port

T0 = 0.01


async def clients_reading(url: str, n: int, stop: asyncio.Event, counts: list[int],
                          first_sees: Callable[[str], None] | None = None) -> None:
    """n WebSocket clients counting sample batches until ``stop``; ``first_sees`` gets client 0's batches."""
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
                    if i == 0 and first_sees is not None:
                        first_sees(msg)
    await asyncio.gather(*(one(i) for i in range(n)))


def foxglove_reader(port: int, stop: threading.Event, got: dict) -> None:
    """One Foxglove client subscribed to every channel, reading until ``stop``."""
    client = FoxgloveClient(f"ws://127.0.0.1:{port}")
    for topic in client.channels:
        client.subscribe(topic)
    while not stop.is_set():
        client.pump(0.1)
    got["state"] = len(client.received("/pendulum/state"))
    got["all"] = len(client.messages)
    client.close()


def run_case(server: Server, seconds: float, n_clients: int, foxglove_port: int = 0) -> dict:
    fox_stop, fox_got = threading.Event(), {}
    fox = None
    if foxglove_port:
        fox = threading.Thread(target=foxglove_reader, args=(foxglove_port, fox_stop, fox_got))
        fox.start()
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
    if fox is not None:
        fox_stop.set()
        fox.join()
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
            "cpu": cpu, "messages_per_client": (sum(counts) / n_clients) if n_clients else 0,
            "foxglove": fox_got if foxglove_port else None}


def _prepare(server: Server) -> None:
    r = httpx.post(server.url + "/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": T0, "apply": True})
    r.raise_for_status()
    httpx.put(server.url + "/api/controller/limit", json={"u_limit": None}).raise_for_status()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60)
    ap.add_argument("--clients", type=int, default=50)
    args = ap.parse_args()
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs)                                   # Foxglove off
    try:
        _prepare(server)
        results = [run_case(server, args.seconds, 0), run_case(server, args.seconds, args.clients)]
    finally:
        server.stop()
    fox_port = free_port()
    server = Server(runs, foxglove_port=fox_port)           # Foxglove on, one client subscribed to everything
    try:
        _prepare(server)
        results.append(run_case(server, args.seconds, args.clients, fox_port))
    finally:
        server.stop()
    server = Server(runs, env={"NXT_BALANCE_SHADOW": "0"})  # the shadow model off (it is on in the cases above)
    try:
        _prepare(server)
        no_shadow = run_case(server, args.seconds, args.clients)
        no_shadow["label"] = f"{args.clients} WebSocket clients, no shadow"
        results.append(no_shadow)
    finally:
        server.stop()
    base = results[0]
    print(f"== control loop at T0 = 10 ms for {args.seconds:g} s, simulated full plant, MCAP recording")
    for r in results:
        label = r.get("label") or ("idle" if r["clients"] == 0 else f"{r['clients']} WebSocket clients")
        if r["foxglove"] is not None:
            label += " + Foxglove"
        j, late = r["jitter_ms"], r["lateness_ms"]
        print(f"{label:>33}: {r['samples']} samples, missed {r['missed']}, period jitter p50 {j[0]:.3f} "
              f"p99 {j[1]:.3f} max {j[2]:.3f} ms; lateness p50 {late[0]:.3f} p99 {late[1]:.3f} max {late[2]:.3f} ms;"
              f" server CPU {r['cpu'] * 100:.0f} %"
              + (f"; {r['messages_per_client']:.0f} batches per client" if r["clients"] else "")
              + (f"; Foxglove client got {r['foxglove']['state']} of {r['samples']} state samples "
                 f"({100 * r['foxglove']['state'] / max(r['samples'], 1):.1f} %), {r['foxglove']['all']} messages"
                 if r["foxglove"] else ""))
    loaded, fox = results[1], results[2]
    print(f"ratio loaded/idle: p99 jitter {loaded['jitter_ms'][1] / max(base['jitter_ms'][1], 1e-9):.2f} x, "
          f"CPU {loaded['cpu'] / max(base['cpu'], 1e-9):.2f} x")
    fox_ratio = fox["jitter_ms"][1] / max(loaded["jitter_ms"][1], 1e-9)
    print(f"ratio with/without Foxglove (both with {args.clients} WebSocket clients): p99 jitter {fox_ratio:.2f} x, "
          f"CPU {fox['cpu'] / max(loaded['cpu'], 1e-9):.2f} x")
    ok = all(r["jitter_ms"][1] <= 1.0 and r["missed"] == 0 for r in results)
    shadow_ratio = loaded["jitter_ms"][1] / max(no_shadow["jitter_ms"][1], 1e-9)
    print(f"ratio shadow on/off (both with {args.clients} WebSocket clients): p99 jitter {shadow_ratio:.2f} x, "
          f"CPU {loaded['cpu'] / max(no_shadow['cpu'], 1e-9):.2f} x")
    print("target p99 jitter <= 1 ms and no missed deadline:", "met" if ok else "NOT met")
    print("target shadow p99 jitter <= 1.5x without:", "met" if shadow_ratio <= 1.5 else "NOT met")
    print("target Foxglove p99 jitter <= 2x without:", "met" if fox_ratio <= 2.0 and fox["missed"] == 0 else "NOT met")


if __name__ == "__main__":
    main()
