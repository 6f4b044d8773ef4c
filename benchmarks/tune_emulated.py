"""A tune on the emulated robot, through the service, and the tuned design beside the default one (issue 21).

Starts a real `serve --plant emulated`, asks POST /api/tune (the dashboard's request) and follows its "tune"
messages on the WebSocket, then runs the robot 30 s with the default design, applies the best candidate
(POST /api/tune/{id}/apply), runs 30 s with it, and prints both runs' p95 |phi| and p99 |V| (the emulated robot's
true body angle, the volts commanded) from their MCAP files.  ``--repeat N`` alternates N runs of each.

Run (from the project root): PYTHONPATH=. .venv/bin/python -m benchmarks.tune_emulated [--candidates 40]
"""
from __future__ import annotations

import argparse
import asyncio
import json
import math
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
import websockets

from tests.helpers import Server, finished_run, mcap_topic


async def follow(url: str, job: str) -> dict:
    async with websockets.connect(url.replace("http", "ws") + "/ws/telemetry", max_size=None) as ws:
        last = 0.0
        while True:
            m = json.loads(await ws.recv())
            if m.get("type") != "tune" or m["tune"]["job"] != job:
                continue
            t = m["tune"]
            if time.monotonic() - last > 5 or t["event"] == "finished":
                last = time.monotonic()
                best = f", best cost {t['best']['cost']:.3f}" if t.get("best") else ""
                print(f"  {t['event']}: {t['candidates_done']}/{t['candidates_total']} candidates, "
                      f"{t['chunks_done']}/{t['chunks_total']} chunks{best}", flush=True)
            if t["event"] == "finished":
                return t


def run_30s(url: str) -> tuple[float, float, str]:
    run = httpx.post(url + "/api/runs", json={"duration": 30.0}).json()
    info, data = finished_run(url, run["id"])
    states = [s for s in mcap_topic(data, "/pendulum/state") if s["t"] >= 2.0]
    phi = np.array([s["true_phi"] if s.get("true_phi") is not None else s["phi"] for s in states])
    volts = np.array([s["volts"] if s.get("volts") is not None else s["u"] for s in states])
    return (math.degrees(float(np.percentile(np.abs(phi), 95))), float(np.percentile(np.abs(volts), 99)),
            info["end_reason"] if "end_reason" in info else str(info.get("summary", {}).get("end")))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", type=int, default=40)
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="nxt-balance-tune-"))
    (tmp / "runs").mkdir()
    server = Server(tmp / "runs", plant="emulated")
    try:
        url = server.url
        t0 = time.monotonic()
        job = httpx.post(url + "/api/tune", json={"candidates": args.candidates, "runs": args.runs,
                                                  "duration": args.duration, "batch": 8}).json()
        print(f"tune {job['id']}: {args.candidates} candidates x {args.runs} robots x {args.duration:g} s")
        done = asyncio.run(follow(url, job["id"]))
        result = done["result"]
        best, base = result["best"][0], result["baseline"]
        print(f"tune took {time.monotonic() - t0:.1f} s (the service's local Dask cluster started with it); "
              f"{len(result['pareto'])} candidates on the Pareto front")
        for name, c in (("default (#0)", base), (f"best (#{best['number']})", best)):
            f = c["figures"]
            print(f"  {name}: cost {c['cost']:.3f}; Monte Carlo fell {f['fell']:.1%}, p95 |phi| "
                  f"{f['p95_abs_phi_deg']:.3f} deg, p99 |V| {f['p99_abs_volts']:.2f} V, travel "
                  f"{f['p95_travel_m'] * 100:.1f} cm; T0 {c['sample_time'] * 1e3:g} ms, r {c['r']:.3g}, "
                  + ", ".join(f"{k} {v:.3g}" for k, v in c["weights"].items()))
        rows = []
        for _ in range(args.repeat):
            httpx.post(url + "/api/controller/undo", json={}) if rows else None
            rows.append(("default", *run_30s(url)))
            applied = httpx.post(url + f"/api/tune/{job['id']}/apply", json={"candidate": best["number"]}).json()
            assert applied["applied"]["source"] == "tune", applied
            rows.append(("tuned", *run_30s(url)))
        print("30 s runs on the emulated robot (after the first 2 s):")
        for name, p95, p99, end in rows:
            print(f"  {name:8s} p95 |phi| {p95:.3f} deg, p99 |V| {p99:.2f} V ({end})")
        history = httpx.get(url + "/api/controller/history").json()
        print("journal:", ", ".join(f"#{e['id']} {e['source']}" for e in history))
    finally:
        server.stop()


if __name__ == "__main__":
    main()
