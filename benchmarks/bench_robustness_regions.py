"""The robustness estimate per region of play and friction, this tree against another (not part of the tests).

Each cell of the table is its own Monte Carlo of the default balancer (``design_lqr`` on the paper's robot)
on the `nxt` physics: ``--runs`` robots x ``--duration`` s whose play and Coulomb friction are drawn within
the cell and everything else (static/Coulomb 1-2 x, battery, mass, delay, gyro) over the default spread.
Then the corners of the extended spread (play 0 without and with friction, play 6 deg, Coulomb 0.025 N m,
battery 7 V) and the whole of it.  Only API both trees have is used (``robustness.Spread``'s gap_deg,
coulomb and battery_mv, ``chunks``, ``run_chunk``), so ``--against DIR`` runs the same cells on another
checkout (its own .venv) one after the other on this machine: the before and after of issue 28.

Per cell: stayed up, the 95th percentile robot's p95 |phi| (deg), and the median and 95th percentile
robot's p99 |volts| (the chatter).

Run (from the project root): .venv/bin/python -m benchmarks.bench_robustness_regions [--against /work/baseline]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

PLAY_EDGES = (0.0, 1.5, 3.0, 4.5, 6.0)              # deg
COULOMB_EDGES = (0.0, 0.008, 0.016, 0.025)          # N m per motor


def cell(spread_changes: dict[str, Any], runs: int, duration: float, seed: int) -> dict[str, float]:
    import numpy as np

    from sim.control.balance import design_lqr
    from sim.physics.params import table1
    from sim.studies import robustness

    p = table1()
    design = design_lqr(p)
    spread = robustness.Spread(**spread_changes)
    fell, stats, _ = zip(*(robustness.run_chunk(design, c, duration, spread, p)
                           for c in robustness.chunks(runs, seed)), strict=True)
    fell_a, stats_a = np.concatenate(fell), np.concatenate(stats)
    up = ~np.isfinite(fell_a)
    s = stats_a[up]
    p95 = np.degrees(s[:, robustness.STAT_P95_PHI])
    volts = s[:, robustness.STAT_P99_VOLTS]
    q = (lambda a, k: float(np.percentile(a, k)) if a.size else float("nan"))
    return {"up": float(up.mean()), "p95_phi": q(p95, 95), "median_p99_v": q(volts, 50), "p95_p99_v": q(volts, 95)}


def table(runs: int, duration: float, seed: int) -> dict[str, Any]:
    """Every cell, every corner and the whole extended spread, timed."""
    t0 = time.perf_counter()
    cells = {}
    for i in range(len(PLAY_EDGES) - 1):
        for j in range(len(COULOMB_EDGES) - 1):
            changes = {"gap_deg": PLAY_EDGES[i:i + 2], "coulomb": COULOMB_EDGES[j:j + 2]}
            cells[f"{i},{j}"] = cell(changes, runs, duration, seed)
    whole = {"gap_deg": (0.0, 6.0), "coulomb": (0.0, 0.025)}
    corners = {"play 0, no friction": {**whole, "gap_deg": (0.0, 0.0), "coulomb": (0.0, 0.0)},
               "play 0": {**whole, "gap_deg": (0.0, 0.0)}, "play 6 deg": {**whole, "gap_deg": (6.0, 6.0)},
               "Coulomb 0.025 N m": {**whole, "coulomb": (0.025, 0.025)},
               "battery 7 V": {**whole, "battery_mv": (7000.0, 7000.0)}}
    return {"cells": cells, "corners": {k: cell(v, runs, duration, seed) for k, v in corners.items()},
            "whole": cell(whole, 5 * runs, duration, seed), "seconds": time.perf_counter() - t0}


def show(name: str, t: dict[str, Any]) -> None:
    print(f"== {name} ({t['seconds']:.0f} s)")
    print("p95 |phi| deg at the p95 robot / median robot's p99 |V| / stayed up, per play (rows) and Coulomb "
          "(columns, N m)")
    heads = [f"{COULOMB_EDGES[j]:.3f}-{COULOMB_EDGES[j + 1]:.3f}" for j in range(len(COULOMB_EDGES) - 1)]
    print(" " * 14 + "".join(f"{h:>22}" for h in heads))
    for i in range(len(PLAY_EDGES) - 1):
        label = f"{PLAY_EDGES[i]:.1f}-{PLAY_EDGES[i + 1]:.1f} deg"
        row = f"{label:>14}"
        for j in range(len(COULOMB_EDGES) - 1):
            c = t["cells"][f"{i},{j}"]
            text = f"{c['p95_phi']:.2f} / {c['median_p99_v']:.2f} V / {c['up']:.0%}"
            row += f"{text:>22}"
        print(row)
    for k, c in {**t["corners"], "whole extended spread": t["whole"]}.items():
        print(f"  {k:<22} up {c['up']:.1%}  p95 |phi| {c['p95_phi']:.3f} deg  p99 |V| median {c['median_p99_v']:.2f}"
              f" p95 {c['p95_p99_v']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=200, help="robots per cell and corner (5 x for the whole)")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--against", type=Path, help="another checkout (with its .venv) measured first")
    ap.add_argument("--json", action="store_true", help="print this tree's table as JSON only")
    a = ap.parse_args()
    if a.json:
        print(json.dumps(table(a.runs, a.duration, a.seed)))
        return
    if a.against:
        root = a.against.resolve()
        out = subprocess.run([str(root / ".venv/bin/python"), str(Path(__file__).resolve()), "--json",
                              "--runs", str(a.runs), "--duration", str(a.duration), "--seed", str(a.seed)],
                             cwd=root, env={**os.environ, "PYTHONPATH": str(root)},
                             capture_output=True, text=True, check=True)
        show(f"before: {root}", json.loads(out.stdout.strip().splitlines()[-1]))
    show(f"after: {Path.cwd()}", table(a.runs, a.duration, a.seed))


if __name__ == "__main__":
    sys.exit(main())
