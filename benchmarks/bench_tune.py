"""Auto-tune and Dask benchmarks (issue 21; not part of the test suite).

1. Dask scaling: a 20,000-robot estimate (x 3 s each, the default balancer on the truer robot) on a LocalCluster
   of 1 worker, then of 2 (one per core here), same seed: seconds, ratio (target >= 1.8 x), identical results.
2. The tuner: ``--candidates`` x ``--runs`` robots x ``--duration`` s through the 2-worker LocalCluster with the
   CLI's progress bar, against the estimate of the default design alone measured in the same run (the cost of
   one candidate); the issue's 200 x 1,000 x 30 s is then extrapolated from the measured rate unless ``--full``
   runs it (about half an hour here).

Run (from the project root): .venv/bin/python -m benchmarks.bench_tune [--full] [--job C,R,S] [--no-scaling]
"""
from __future__ import annotations

import argparse
import time

from service.cli.tune_progress import TuneProgressBar
from service.domain.cluster import Cluster
from sim.control.balance import design_lqr
from sim.physics.params import table1
from sim.studies import autotune, robustness


def scaling(runs: int = 20_000, duration: float = 3.0) -> None:
    p = table1()
    d = design_lqr(p)
    spread = robustness.Spread()
    seconds, results = {}, {}
    for workers in (1, 2):
        with Cluster.local(workers) as cluster:
            cluster.warm()
            robustness.estimate(d, 500, duration, spread, 1, p, runner=cluster.runner(d, duration, spread, p))
            t0 = time.perf_counter()
            results[workers] = robustness.estimate(d, runs, duration, spread, 7, p,
                                                   runner=cluster.runner(d, duration, spread, p))
            seconds[workers] = time.perf_counter() - t0
    here_t0 = time.perf_counter()
    here = robustness.estimate(d, runs, duration, spread, 7, p)
    here_s = time.perf_counter() - here_t0
    same = results[1].as_dict() == results[2].as_dict() == here.as_dict()
    ratio = seconds[1] / seconds[2]
    print(f"== Dask: {runs:,} robots x {duration:g} s, default balancer, extended spread")
    print(f"1 worker: {seconds[1]:.2f} s; 2 workers: {seconds[2]:.2f} s -> {ratio:.2f} x (target >= 1.8 x: "
          f"{'met' if ratio >= 1.8 else 'NOT met'}); in-process lane kernel on both cores: {here_s:.2f} s")
    print(f"results identical (1 worker, 2 workers, in-process): {same}; stayed up {here.stayed_up:.2%}, "
          f"p95 |phi| {here.p95_abs_phi_deg:.3f} deg")


def tuner(candidates: int, runs: int, duration: float) -> None:
    p = table1()
    s = autotune.TuneSettings(candidates=candidates, runs=runs, duration=duration, batch=8)
    n_chunks = len(robustness.chunks(runs, s.seed))
    with Cluster.local(2) as cluster:
        cluster.warm()
        d = design_lqr(p)
        t0 = time.perf_counter()
        robustness.estimate(d, runs, duration, s.spread, s.seed, p, runner=cluster.runner(d, duration, s.spread, p))
        one = time.perf_counter() - t0
        bar = TuneProgressBar(candidates, n_chunks)
        t0 = time.perf_counter()
        result = autotune.tune(p, s, cluster.estimator(runs, duration, s.spread, s.seed, p, bar.chunk), bar.batch)
        total = time.perf_counter() - t0
        bar.close()
    robot_seconds = candidates * runs * duration
    rate = robot_seconds / total
    full = 200 * 1000 * 30.0
    base_c, best = result.baseline, result.best(1)[0]
    print(f"== tune: {candidates} candidates x {runs} robots x {duration:g} s on 2 Dask workers")
    print(f"{total:.1f} s ({total / candidates:.2f} s a candidate; one estimate of the default design alone, its "
          f"chunks on the same workers: {one:.2f} s); {rate:,.0f} robot-seconds per second")
    print(f"default cost {base_c.cost:.3f} -> best {best.cost:.3f} (#{best.number}: p95 |phi| "
          f"{best.figures['p95_abs_phi_deg']:.3f} vs {base_c.figures['p95_abs_phi_deg']:.3f} deg, p99 |V| "
          f"{best.figures['p99_abs_volts']:.2f} vs {base_c.figures['p99_abs_volts']:.2f}); "
          f"{sum(c.pareto for c in result.candidates)} on the Pareto front")
    print(f"200 x 1,000 x 30 s at this rate: {full / rate:.0f} s (target <= 60 s: "
          f"{'met' if full / rate <= 60 else 'NOT met'})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--full", action="store_true", help="tune 200 x 1,000 x 30 s (about half an hour here)")
    ap.add_argument("--job", default="40,250,10", metavar="CANDIDATES,RUNS,SECONDS",
                    help="the tuner's job (the dashboard's default: 24,100,10; issue 21's 40,250,10)")
    ap.add_argument("--no-scaling", action="store_true", help="the tuner only")
    args = ap.parse_args()
    if not args.no_scaling:
        scaling()
    if args.full:
        tuner(200, 1000, 30.0)
    else:
        candidates, runs, seconds = args.job.split(",")
        tuner(int(candidates), int(runs), float(seconds))


if __name__ == "__main__":
    main()
