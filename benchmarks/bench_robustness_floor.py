"""Where the Monte Carlo's time goes, in one run (issue 30; not part of the test suite, ~1 min).

1,000 robots x 30 s through the lane kernel (sim/kernels/balance_lanes.py), for the default balancer and for the
linear law alone (the balancer without its gearbox part's bank of hypotheses), on the default spread and on the
same draws with the gear play, the dry friction or both switched off.  Without both, no lane-tick of the robot
ever holds an event (a flank met, the rotor or the relative motion stopping, the mesh starting to pull,
static friction giving way), so that cell is the floor of the lanes and the hosts; the default balancer's
extra over the linear law there is its bank.  The issue's target for the default balancer on the default
spread is 1.5 s; this prints each cell against it.  At 19:43 on 2026-12-24 (a middling hour):

    spread                                         linear law   default    bank
    default (play 0-6 deg, Coulomb 0-0.025 N m)        2.28 s    4.46 s  2.18 s
    no play                                            1.36 s    3.60 s  2.24 s
    no dry friction                                    1.78 s    4.23 s  2.44 s
    neither: no event leaves the lanes                 1.24 s    2.73 s  1.49 s

so the lanes and hosts alone take 1.24 of the 1.5 s, and the bank and the robot's events the other 3.2 s.

Run (from the project root): .venv/bin/python -m benchmarks.bench_robustness_floor
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from sim.control.balance import BalanceDesign, design_lqr
from sim.physics.params import table1
from sim.studies import robustness

TARGET_S = 1.5
NONE = (0.0, 0.0)
SPREADS = {
    "default (play 0-6 deg, Coulomb 0-0.025 N m)": robustness.Spread(),
    "no play": dataclasses.replace(robustness.Spread(), gap_deg=NONE),
    "no dry friction": dataclasses.replace(robustness.Spread(), coulomb=NONE),
    "neither: no event leaves the lanes": dataclasses.replace(robustness.Spread(), gap_deg=NONE, coulomb=NONE),
}


def best_of(design: BalanceDesign, conditions: dict[str, np.ndarray], repeats: int = 2) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        robustness.run(design, conditions, 30.0)
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    p = table1()
    laws = {"linear law alone": design_lqr(p, gearbox=False), "default balancer": design_lqr(p)}
    for design in laws.values():                         # the compiled code loaded before any timing
        robustness.estimate(design, runs=4, duration=1.0)
    print(f"1,000 x 30 s, the same draws in every cell, best of 2 (target for the default balancer: {TARGET_S} s)")
    print(f"{'spread':45s} {'linear law':>11s} {'default':>9s} {'bank':>7s}")
    for name, spread in SPREADS.items():
        cells = {}
        for law, design in laws.items():
            conditions = robustness.draw(1000, spread, design, np.random.default_rng(0))
            cells[law] = best_of(design, conditions)
        linear, default = cells["linear law alone"], cells["default balancer"]
        print(f"{name:45s} {linear:9.2f} s {default:7.2f} s {default - linear:5.2f} s")


if __name__ == "__main__":
    main()
