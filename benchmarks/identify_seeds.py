"""What the identification finds over many hidden robots (issue 19's targets; not part of the suite).

For each seed, a real `serve --plant emulated --emulated-robot random:SEED`: the motor test and the
balancing experiment over REST, the fit, each fitted value's error against the hidden truth. Prints one line
per robot and the worst and median error per parameter. ~100 s of robot time per seed.

Run (from the project root): .venv/bin/python -m benchmarks.identify_seeds [--seeds 10]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import httpx
import numpy as np

from sim.profile import rehearsal_robot
from tests.helpers import Server

from .rehearse_identification import experiment


def one(seed: int) -> dict[str, float]:
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated", args=["--emulated-robot", f"random:{seed}"])
    try:
        motor, _ = experiment(server.url, "motor_test")
        balance, _ = experiment(server.url, "balance_prbs")
        r = httpx.post(server.url + "/api/robot/fit", json={"runs": [motor, balance]}, timeout=120)
        if r.status_code != 200:
            raise SystemExit(f"the fit was refused: {r.status_code} {r.text}")
        truth = rehearsal_robot(seed).values
        errors = {}
        for f in r.json()["fits"]:
            for name, p in f["parameters"].items():
                errors[name] = 100 * (p["value"] / truth[name] - 1)
        # the friction as the fit sees it (volts: coulomb Rm / Kt), apart from the profile's Kt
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
        print(f"random:{seed}: " + ", ".join(f"{k} {v:+.1f} %" for k, v in e.items()), flush=True)
    if rows:
        for k in rows[0]:
            v = np.abs([r[k] for r in rows if k in r])
            print(f"{k:14} |error| median {np.median(v):.1f} %, worst {v.max():.1f} % over {len(v)} robots")


if __name__ == "__main__":
    main()
