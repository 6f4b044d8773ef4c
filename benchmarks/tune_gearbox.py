"""Search the default balancer's constants over the Monte Carlo of the extended spread and its corners (not a test).

How sim/control/balance/gearbox.py's OBSERVER_NOISE, CATCH_UP_VOLTS, SWITCH_VOLTS, START_GAP, MAX_GAP, SEARCH_PERIOD,
GUARD_DEG and sim/control/balance/gains.py's GEARBOX_Q / GEARBOX_R were chosen (issue 28): optuna's TPE over them all
at once, each candidate the default design with its values, scored on 300 robots x 15 s of the extended spread
(play 0-6 deg, Coulomb 0-0.025 N m) and 60 in each corner (play 0, play 6 deg, Coulomb 0.025 N m, battery 7 V):

    cost = 100 x the fraction that fell + p95 |phi| at the 95th percentile robot / 0.6 deg
           + the median robot's p95 |phi| / 0.3 deg + the median robot's p99 |V| / 1.2 V

(the issue's targets as units; a fall outweighs everything).  The first trial is the constants in force, so
the best printed is never worse than today's on this cost.  Re-validate a winner with
benchmarks.bench_robustness_regions (1,000 robots x 30 s, other seeds) before adopting it: 300 x 15 s ranks
candidates, it does not measure them.

Run (from the project root): .venv/bin/python -m benchmarks.tune_gearbox [--trials 300] [--study FILE.db]
"""
from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
import optuna

from sim.control.balance import design_lqr, gains
from sim.control.balance import gearbox as gb
from sim.physics.params import table1
from sim.studies import robustness

EXTENDED = robustness.Spread(gap_deg=(0.0, 6.0), coulomb=(0.0, 0.025))
CORNERS = {"play 0": {"gap_deg": (0.0, 0.0), "coulomb": (0.0, 0.0)}, "play 6": {"gap_deg": (6.0, 6.0)},
           "Coulomb 0.025": {"coulomb": (0.025, 0.025)}, "battery 7 V": {"battery_mv": (7000.0, 7000.0)}}
NOISE_KEYS = ("acceleration", "body_acceleration", "bias_walk", "rate_bias_walk")


def in_force() -> dict[str, float]:
    """The constants the product uses now, as a trial's parameters."""
    q, r = gains.default_weights(True)
    return {"catch_up_volts": gb.CATCH_UP_VOLTS, "switch_volts": gb.SWITCH_VOLTS,
            **{k: gb.OBSERVER_NOISE[k] for k in NOISE_KEYS}, "guard_deg": gb.GUARD_DEG,
            **{f"w_{k}": v for k, v in q.items()}, "r": r, "max_gap": gb.MAX_GAP, "start_fraction": gb.START_GAP,
            "period_s": gb.SEARCH_PERIOD}


def candidate(params: dict[str, float]) -> Any:
    """The default design on the paper's robot with ``params`` in place of the constants in force."""
    p = table1()
    saved = dict(gb.OBSERVER_NOISE)
    try:
        gb.OBSERVER_NOISE.update({k: params[k] for k in NOISE_KEYS})     # the observers' gains read it at design
        d = design_lqr(p, weights={k[2:]: v for k, v in params.items() if k.startswith("w_")}, r=params["r"])
    finally:
        gb.OBSERVER_NOISE.clear()
        gb.OBSERVER_NOISE.update(saved)
    total = math.radians(p.gap_deg)
    return replace(d, gearbox=replace(
        d.gearbox, catch_up_volts=params["catch_up_volts"], switch_volts=params["switch_volts"],
        guard=math.radians(params["guard_deg"]), start_gap=params["start_fraction"] * total,
        max_gap=max(params["max_gap"] * total, math.radians(2.0)),
        period=max(1, int(round(params["period_s"] / d.gains.sample_time)))))


def score(design: Any, runs: int = 300, corner_runs: int = 60, duration: float = 15.0, seed: int = 1
          ) -> dict[str, float]:
    def one(spread: robustness.Spread, n: int, s: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        fell, stats, _ = robustness.run(design, robustness.draw(n, spread, design, np.random.default_rng(s)), duration)
        up = ~np.isfinite(fell)
        return up, np.degrees(stats[up, robustness.STAT_P95_PHI]), stats[up, robustness.STAT_P99_VOLTS]
    up, p95, volts = one(EXTENDED, runs, seed)
    q = (lambda a, k: float(np.percentile(a, k)) if a.size else 99.0)
    out = {"up": float(up.mean()), "p95_phi": q(p95, 95), "median_phi": q(p95, 50), "median_p99_v": q(volts, 50)}
    fell, total = int((~up).sum()), up.size
    for i, (name, changes) in enumerate(CORNERS.items()):
        u, p, _ = one(replace(EXTENDED, **changes), corner_runs, seed + 1 + i)
        out[f"{name} up"], out[f"{name} p95_phi"] = float(u.mean()), q(p, 95)
        fell, total = fell + int((~u).sum()), total + u.size
    out["cost"] = (100 * fell / total + out["p95_phi"] / 0.6 + out["median_phi"] / 0.3
                   + out["median_p99_v"] / 1.2)
    return out


def suggest(trial: optuna.Trial) -> dict[str, float]:
    f = trial.suggest_float
    return {"catch_up_volts": f("catch_up_volts", 0.5, 3.0), "switch_volts": f("switch_volts", 0.02, 0.6, log=True),
            "acceleration": f("acceleration", 0.05, 3.0, log=True),
            "body_acceleration": f("body_acceleration", 0.05, 3.0, log=True),
            "bias_walk": f("bias_walk", 1e-6, 1e-3, log=True),
            "rate_bias_walk": f("rate_bias_walk", 3e-6, 3e-4, log=True),
            "guard_deg": f("guard_deg", 1.0, 4.0), "w_phi": f("w_phi", 1e4, 1e7, log=True),
            "w_phi_dot": f("w_phi_dot", 0.01, 100, log=True), "w_theta": f("w_theta", 0.01, 100, log=True),
            "w_theta_dot": f("w_theta_dot", 0.01, 100, log=True),
            "w_theta_integral": f("w_theta_integral", 1, 1e4, log=True), "r": f("r", 100, 1e5, log=True),
            "max_gap": f("max_gap", 1.2, 3.0), "start_fraction": f("start_fraction", 0.0, 1.0),
            "period_s": f("period_s", 0.4, 2.0)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--study", default=None, help="an sqlite file to keep (and resume) the study in")
    a = ap.parse_args()
    storage = f"sqlite:///{a.study}" if a.study else None
    study = optuna.create_study(study_name="gearbox", storage=storage, load_if_exists=True,
                                sampler=optuna.samplers.TPESampler(seed=1, multivariate=True))
    if not study.trials:
        study.enqueue_trial(in_force())
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    t0 = time.perf_counter()

    def objective(trial: optuna.Trial) -> float:
        figures = score(candidate(suggest(trial)))
        trial.set_user_attr("figures", figures)
        return figures["cost"]

    def report(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        if trial.value is not None and trial.value <= study.best_value:
            print(f"{time.perf_counter() - t0:6.0f} s  #{trial.number} cost {trial.value:.3f} "
                  f"{json.dumps(trial.user_attrs['figures'])}\n    {json.dumps(trial.params)}", flush=True)
    study.optimize(objective, n_trials=a.trials, callbacks=[report])


if __name__ == "__main__":
    main()
