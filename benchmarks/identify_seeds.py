"""What the identification finds over many hidden robots (issue 19's targets; not part of the suite).

For each seed, a real `serve --plant emulated --emulated-robot random:SEED`: the gyro-scale step of the
bring-up check (one full turn), the motor test and the balancing experiment over REST, the fit, and each
fitted value's error against the hidden truth.  Prints one line per robot and the worst and median error per
parameter.  ~110 s of robot time per seed.

Run (from the project root): .venv/bin/python -m benchmarks.identify_seeds [--seeds 10]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from sim.physics.profile import rehearsal_robot
from tests.helpers import Server

from .rehearse_identification import experiment


def one(seed: int) -> dict[str, float]:
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated", args=["--emulated-robot", f"random:{seed}"])
    try:
        truth = rehearsal_robot(seed).values
        errors = {}
        r = httpx.post(server.url + "/api/robot/bring-up", json={"step": "gyro_scale", "seconds": 5}, timeout=30)
        r.raise_for_status()
        errors["gyro_scale"] = 100 * (r.json()["found"]["gyro_scale"] / truth["gyro_scale"] - 1)
        motor, _ = experiment(server.url, "motor_test")
        balance, _ = experiment(server.url, "balance_prbs")
        started = time.perf_counter()
        r = httpx.post(server.url + "/api/robot/fit", json={"runs": [motor, balance]}, timeout=120)
        if r.status_code != 200:
            raise SystemExit(f"the fit was refused: {r.status_code} {r.text}")
        errors["fit_s"] = time.perf_counter() - started
        for f in r.json()["fits"]:
            for name, p in f["parameters"].items():
                errors[name] = 100 * (p["value"] / truth[name] - 1)
            if "balancer_search_gap_deg" in f["fixed"]:
                errors["gap_search"] = 100 * (f["fixed"]["balancer_search_gap_deg"] / truth["gap_deg"] - 1)
        # the friction as the motor test sees it (volts: coulomb Rm / Kt), apart from the profile's Kt
        errors["coulomb_volts"] = 100 * ((1 + errors["coulomb"] / 100) * truth["Kt"] / 0.317 - 1)
        return errors
    finally:
        server.stop()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    a = ap.parse_args()
    rows = []
    for seed in range(a.seeds):
        try:
            e = one(seed)
        except SystemExit as exc:          # an experiment that did not end by its duration
            print(f"random:{seed}: {exc}")
            continue
        rows.append(e)
        print(f"random:{seed}: " + ", ".join(f"{k} {v:+.1f} %" if k != "fit_s" else f"fit {v:.1f} s"
                                           for k, v in e.items()), flush=True)
    if rows:
        for k in rows[0]:
            v = np.abs([r[k] for r in rows if k in r])
            unit = "s" if k == "fit_s" else "%"
            print(f"{k:14} |error| median {np.median(v):.1f} {unit}, worst {v.max():.1f} {unit} over {len(v)} robots")


if __name__ == "__main__":
    main()
