"""How robust a balancing design is: Monte Carlo runs of it on the `nxt` physics over a stated spread.

Each run draws a robot and a day: battery 7.0-8.4 V, body mass and L +-15 %, link delay 0-2x the
design's, a gyro calibrated up to +-1 count off, gyro noise 0.25-0.75 counts and a random-walk
drift, a start within +-1 deg; PWM and tacho are quantized as always.  The design (its gains and
estimator) is the nominal one: the runs ask how the loop copes with the robot it was not designed
for.  The runs go through the compiled kernel ``run_balance_batch`` (sim/batch_kernel.py), which a
test checks against the step-by-step NxtPlant + BalanceController to 1e-9 with the noise off.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .balance import BalanceDesign
from .batch_kernel import run_balance_batch
from .dynamics import nxt_constants
from .errors import ParameterError
from .nxt_host import offset_tracking_alpha
from .nxt_io import TICK, max_motor_voltage
from .nxt_robot import GyroConfig
from .params import PhysicalParams, table1
from .plants import NxtConfig
from .simulate import DEFAULT_FALL_LIMIT, check_duration


@dataclass(frozen=True)
class Spread:
    battery_mv: tuple[float, float] = (7000.0, 8400.0)
    mass_and_length: float = 0.15                 # M and L each within (1 +- this) x nominal
    delay_factor: tuple[float, float] = (0.0, 2.0)
    offset_error_counts: float = 1.0              # calibration error, +- counts
    noise_counts: tuple[float, float] = (0.25, 0.75)
    drift_counts_per_sqrt_s: float = 0.05
    phi0_deg: float = 1.0


@dataclass
class Robustness:
    runs: int
    duration: float
    stayed_up: float                              # fraction
    p95_abs_phi_deg: float                        # over the runs that stayed up, after the first 2 s
    p95_travel_m: float
    spread: Spread
    seed: int

    def as_dict(self) -> dict[str, Any]:
        return {**{k: v for k, v in asdict(self).items() if k != "spread"}, "spread": asdict(self.spread)}


def draw(runs: int, spread: Spread, design: BalanceDesign, rng: np.random.Generator,
         p: PhysicalParams | None = None) -> dict[str, np.ndarray]:
    """The per-run robots and conditions."""
    base = p or table1()
    s = spread
    M = base.M * rng.uniform(1 - s.mass_and_length, 1 + s.mass_and_length, runs)
    L = base.L * rng.uniform(1 - s.mass_and_length, 1 + s.mass_and_length, runs)
    plant = np.array([nxt_constants(base.with_changes(M=m, L=length, Jphi=m * length**2 / 3))
                      for m, length in zip(M, L, strict=True)])
    g = GyroConfig()
    return {"plant": plant,
            "v_max": np.array([max_motor_voltage(mv) for mv in rng.uniform(*s.battery_mv, runs)]),
            "delay": design.gains.delay * rng.uniform(*s.delay_factor, runs),
            "offset_error": rng.uniform(-s.offset_error_counts, s.offset_error_counts, runs),
            "gyro": gyro_matrix(runs, g, noise=rng.uniform(*s.noise_counts, runs),
                                drift=np.full(runs, s.drift_counts_per_sqrt_s)),
            "phi0": np.radians(rng.uniform(-s.phi0_deg, s.phi0_deg, runs)),
            "seeds": rng.integers(0, 2**31 - 1, runs).astype(np.float64)}


def gyro_matrix(runs: int, gyro: GyroConfig, noise: np.ndarray | None = None,
                drift: np.ndarray | None = None) -> np.ndarray:
    """(runs, 5): offset, counts per deg/s, sign, noise, drift per robot, as the kernel takes them."""
    out = np.tile([gyro.offset, gyro.counts_per_deg_s, gyro.sign, gyro.noise_counts,
                   gyro.drift_counts_per_sqrt_s], (runs, 1)).astype(np.float64)
    if noise is not None:
        out[:, 3] = noise
    if drift is not None:
        out[:, 4] = drift
    return out


def run(design: BalanceDesign, conditions: dict[str, np.ndarray], duration: float,
        fall_limit: float = DEFAULT_FALL_LIMIT, settle_after: float = 2.0,
        drift_alpha: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kernel on given conditions: (fell_at, max |phi| after settle_after, max |theta|, final state)."""
    g, est = design.gains, design.estimator
    m = est.model
    if np.max(conditions["delay"]) > 5 * g.sample_time:
        raise ParameterError("delay", f"must be at most 5 sample times ({5 * g.sample_time:g} s)")
    alpha = offset_tracking_alpha(g.sample_time) if drift_alpha is None else drift_alpha
    c = conditions
    fell, max_phi, max_theta, final = run_balance_batch(
        c["plant"], c["v_max"], c["delay"], c["offset_error"], c["gyro"], c["phi0"],
        c["seeds"], g.law_vector(), np.ascontiguousarray(m.Phi), m.Gamma0[:, 0].copy(), m.Gamma1[:, 0].copy(),
        np.ascontiguousarray(est.M), m.lag, g.sample_time, TICK, int(round(check_duration(duration) / g.sample_time)),
        NxtConfig().calibration_samples, alpha, fall_limit, settle_after)
    return fell, max_phi, max_theta, final


def estimate(design: BalanceDesign, runs: int = 1000, duration: float = 30.0, spread: Spread | None = None,
             seed: int = 0) -> Robustness:
    """The fraction of runs that stay up for ``duration`` s, with p95 |phi| and p95 wheel travel."""
    if not (isinstance(runs, int) and 1 <= runs <= 100_000):
        raise ParameterError("runs", f"must be an integer within [1, 100000]; got {runs!r}")
    spread = spread or Spread()
    conditions = draw(runs, spread, design, np.random.default_rng(seed))
    fell, max_phi, max_theta, _ = run(design, conditions, duration)
    up = ~np.isfinite(fell)
    R = table1().R

    def p95(a: np.ndarray) -> float:
        return float(np.percentile(a, 95)) if a.size else math.nan
    return Robustness(runs, duration, float(up.mean()), p95(np.degrees(max_phi[up])), p95(max_theta[up] * R),
                      spread, seed)
