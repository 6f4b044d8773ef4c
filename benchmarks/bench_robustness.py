"""Robustness estimate benchmark (not part of the test suite).

1,000 Monte Carlo runs x 30 s of the default balancing design on the `nxt` physics (T0 = 10 ms, the
drivetrain at 1 ms ticks) over the extended spread (gear play 0-6 deg, Coulomb 0-0.025 N m, static 1-2 x,
plus battery, mass, delay and sensor spreads) through the lane kernel (sim/kernels/balance_lanes.py), against
baselines measured in the same run: the scalar kernel it replaced (sim/kernels/batch_kernel.py run_balance_batch)
on the same robots (the results must be identical), the step-by-step NxtPlant + BalanceController
(sim/studies/simulate.py, simulate_balance) for a few runs, and the kernels with the linear law alone (the balancer
without its gearbox part, whose cost is the robot's physics only).  Targets: issue 17 >= 95 % stay up,
p95 |phi| <= 1 deg; issue 21 1,000 x 30 s in <= 0.5 s.

Run (from the project root): .venv/bin/python -m benchmarks.bench_robustness
"""
from __future__ import annotations

import math
import statistics
import time

import numpy as np

from sim.control.balance import design_lqr
from sim.kernels.batch_kernel import run_balance_batch
from sim.physics.nxt_host import offset_tracking_alpha
from sim.physics.params import table1
from sim.physics.plants import NxtConfig, make_plant
from sim.studies import robustness
from sim.studies.simulate import simulate_balance


def timed(design, seeds=(0, 1, 2)) -> tuple[float, robustness.Robustness]:
    times, r = [], None
    for seed in seeds:
        t0 = time.perf_counter()
        r = robustness.estimate(design, runs=1000, duration=30.0, seed=seed)
        times.append(time.perf_counter() - t0)
    assert r is not None
    return statistics.median(times), r


def show(name: str, seconds: float, r: robustness.Robustness) -> None:
    print(f"{name}: {seconds:.2f} s; stayed up {r.stayed_up:.1%}; 95 % of those keep p95 |phi| <= "
          f"{r.p95_abs_phi_deg:.3f} deg (median {r.median_abs_phi_deg:.3f}), max |phi| <= "
          f"{r.p95_max_abs_phi_deg:.2f} deg, travel <= {r.p95_travel_m * 100:.1f} cm, p99 |volts| <= "
          f"{r.p99_abs_volts:.2f} V")
    if r.gearbox_found:
        f = r.gearbox_found
        print(f"  the search's error: play {f['gap_error_deg_median']:.2f} deg median, {f['gap_error_deg_p95']:.2f} "
              f"p95; Coulomb {f['coulomb_error_median'] * 1e3:.1f} mN m median, {f['coulomb_error_p95'] * 1e3:.1f} p95")


def kernels_side_by_side(name: str, design) -> float:
    """The lane and the scalar kernel on the same 1,000 robots: seconds each, and whether they agree."""
    conditions = robustness.draw(1000, robustness.Spread(), design, np.random.default_rng(0))
    t0 = time.perf_counter()
    scalar = robustness.run(design, conditions, 30.0, kernel=run_balance_batch)
    scalar_s = time.perf_counter() - t0
    lanes_s = []
    for _ in range(3):
        t0 = time.perf_counter()
        lanes = robustness.run(design, conditions, 30.0)
        lanes_s.append(time.perf_counter() - t0)
    same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(lanes, scalar, strict=True))
    best = statistics.median(lanes_s)
    print(f"{name}: lane kernel {best:.2f} s (median of 3), scalar kernel {scalar_s:.2f} s on the same robots: "
          f"{scalar_s / best:.2f} x; results {'identical' if same else 'DIFFER'}")
    return best


def main() -> None:
    p = table1()
    design, linear = design_lqr(p), design_lqr(p, gearbox=False)
    t0 = time.perf_counter()
    robustness.estimate(design, runs=4, duration=1.0)
    robustness.estimate(linear, runs=4, duration=1.0)
    compile_s = time.perf_counter() - t0
    baseline = []
    for seed in range(3):
        plant = make_plant("nxt", params=p, input_mode="volts",
                           nxt_config=NxtConfig(seed=seed, gyro_drift_alpha=offset_tracking_alpha(0.01)))
        t0 = time.perf_counter()
        simulate_balance(plant, design, 30.0, phi0=math.radians(1))
        baseline.append(time.perf_counter() - t0)
    per_run = statistics.median(baseline)
    quiet_s, quiet = timed(design)
    linear_s, lin = timed(linear)
    print("== robustness estimate: 1,000 runs x 30 s, nxt physics with gear play and friction, extended spread")
    print(f"step-by-step NxtPlant + BalanceController (baseline): {per_run:.3f} s per 30 s run "
          f"(=> {per_run * 1000:.0f} s for 1,000)")
    show("default balancer (gearbox part), kernel", quiet_s, quiet)
    show("linear law alone (the physics' own cost), kernel", linear_s, lin)
    print(f"default balancer: {per_run * 1000 / quiet_s:.0f} x the step-by-step baseline, {quiet_s / linear_s:.1f} x "
          f"the linear law's kernel; compile/cache load {compile_s:.2f} s")
    lanes_s = kernels_side_by_side("default balancer", design)
    kernels_side_by_side("linear law alone", linear)
    print(f"issue 21 target 1,000 x 30 s <= 0.5 s -> {'met' if lanes_s <= 0.5 else 'NOT met'} ({lanes_s:.2f} s)")


if __name__ == "__main__":
    main()
