"""Robustness estimate benchmark (not part of the test suite).

1,000 Monte Carlo runs x 30 s of the default balancing design on the `nxt` physics (T0 = 10 ms,
1 ms RK4 inner step) through the compiled kernel, against a baseline measured in the same run:
the step-by-step NxtPlant + BalanceController (sim/simulate.py, simulate_balance) for a few runs.
Target: 1,000 x 30 s in <= 3 s on this 2-core machine.

Run (from the project root): .venv/bin/python -m benchmarks.bench_robustness
"""
from __future__ import annotations

import math
import statistics
import time

from sim import robustness
from sim.balance import design_lqr, offset_tracking_alpha
from sim.params import table1
from sim.plants import NxtConfig, make_plant
from sim.simulate import simulate_balance


def main() -> None:
    p = table1()
    design = design_lqr(p)
    t0 = time.perf_counter()
    robustness.estimate(design, runs=4, duration=1.0)
    compile_s = time.perf_counter() - t0
    baseline = []
    for seed in range(3):
        plant = make_plant("nxt", params=p, input_mode="volts",
                           nxt_config=NxtConfig(seed=seed, gyro_drift_alpha=offset_tracking_alpha(0.01)))
        t0 = time.perf_counter()
        simulate_balance(plant, design, 30.0, phi0=math.radians(1))
        baseline.append(time.perf_counter() - t0)
    per_run = statistics.median(baseline)
    times = []
    for seed in range(3):
        t0 = time.perf_counter()
        r = robustness.estimate(design, runs=1000, duration=30.0, seed=seed)
        times.append(time.perf_counter() - t0)
    kernel = statistics.median(times)
    print("== robustness estimate: default balancing design, 1,000 runs x 30 s, nxt physics, T0 = 10 ms")
    print(f"step-by-step NxtPlant + BalanceController (baseline): {per_run:.3f} s per 30 s run "
          f"(=> {per_run * 1000:.0f} s for 1,000)")
    print(f"compiled kernel, 1,000 runs: median {kernel:.2f} s (min {min(times):.2f}); target <= 3 s -> "
          f"{'met' if kernel <= 3 else 'NOT met'}; {per_run * 1000 / kernel:.0f} x the baseline")
    print(f"last estimate: stayed up {r.stayed_up:.1%}, p95 |phi| {r.p95_abs_phi_deg:.3f} deg, "
          f"p95 travel {r.p95_travel_m:.3f} m; compile/cache load {compile_s:.2f} s")


if __name__ == "__main__":
    main()
