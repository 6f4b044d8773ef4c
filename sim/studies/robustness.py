"""How robust a balancing design is: Monte Carlo runs of it on the `nxt` physics over a stated spread.

Each run draws a robot and a day: battery 7.0-8.4 V (sagging under the load through 0.9 ohm), body mass
and L +-15 %, gear play 0-6 deg, gearbox Coulomb friction 0-0.025 N m and static friction 1-2x that (the
edges included: a tight new gearbox, a worn one, a stiff one), any of which ``Spread.parse`` changes,
link delay 0-2x the design's, a gyro calibrated up to +-1 count off, gyro noise 0.25-0.75 counts and a
random-walk drift, a start within +-1 deg; PWM and tacho are quantized as always.  The design (its gains,
estimator and gearbox part) is the nominal one: the runs ask how the loop copes with the robot it was not
designed for.  The runs go through the lane kernel ``run_balance_lanes`` (sim/kernels/balance_lanes.py: blocks of robots
on the vector units), which tests hold to the scalar kernel ``run_balance_batch`` (sim/kernels/batch_kernel.py) bit for
bit, and that one to the step-by-step NxtPlant + BalanceController to 1e-9, noise on.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from sim.control.balance import BalanceDesign, hybrid
from sim.errors import ParameterError
from sim.kernels.balance_host import (
    STAT_COULOMB,
    STAT_GAP,
    STAT_MAX_PHI,
    STAT_MAX_THETA,
    STAT_P95_PHI,
    STAT_P99_VOLTS,
)
from sim.kernels.balance_lanes import run_balance_lanes
from sim.physics import drivetrain
from sim.physics.nxt_host import offset_tracking_alpha
from sim.physics.nxt_io import TICK, first_tick_at_or_after
from sim.physics.nxt_robot import GyroConfig
from sim.physics.params import PhysicalParams, table1
from sim.physics.plants import NxtConfig
from sim.studies.simulate import DEFAULT_FALL_LIMIT, check_duration

SETTLE_AFTER = 2.0          # s: a robot's figures count from then on (the start's transient left out)


# what a spread may be told (``Spread.parse``): name -> (what it is, unit, lowest and highest allowed, a range?)
SPREAD_FIELDS: dict[str, tuple[str, str, float, float, bool]] = {
    "battery_mv": ("the battery's open-circuit voltage", "mV", 5000.0, 10000.0, True),
    "mass_and_length": ("M and L each within (1 +- this) x nominal", "fraction", 0.0, 0.5, False),
    "gap_deg": ("gear play, total", "deg", 0.0, 12.0, True),
    "coulomb": ("gearbox Coulomb friction per motor", "N m", 0.0, 0.06, True),
    "static": ("static friction as a multiple of the Coulomb friction", "x", 1.0, 4.0, True),
    "delay_factor": ("link delay as a multiple of the design's", "x", 0.0, 5.0, True),
    "offset_error_counts": ("gyro calibration error, +-", "counts", 0.0, 5.0, False),
    "noise_counts": ("gyro noise", "counts", 0.0, 3.0, True),
    "drift_counts_per_sqrt_s": ("gyro random-walk drift", "counts/sqrt(s)", 0.0, 1.0, False),
    "phi0_deg": ("start within +- this lean", "deg", 0.0, 10.0, False),
}


@dataclass(frozen=True)
class Spread:
    battery_mv: tuple[float, float] = (7000.0, 8400.0)
    mass_and_length: float = 0.15                 # M and L each within (1 +- this) x nominal
    gap_deg: tuple[float, float] = (0.0, 6.0)     # gear play, total
    coulomb: tuple[float, float] = (0.0, 0.025)   # N m per motor
    static: tuple[float, float] = (1.0, 2.0)      # static / Coulomb friction
    delay_factor: tuple[float, float] = (0.0, 2.0)
    offset_error_counts: float = 1.0              # calibration error, +- counts
    noise_counts: tuple[float, float] = (0.25, 0.75)
    drift_counts_per_sqrt_s: float = 0.05
    phi0_deg: float = 1.0

    @classmethod
    def parse(cls, items: Mapping[str, Any] | Iterable[str], base: Spread | None = None) -> Spread:
        """``base`` (the default spread) with the named entries changed: a mapping (the REST body's ``spread``:
        {"gap_deg": [0, 6], "mass_and_length": 0.1}) or ``NAME=LO,HI`` / ``NAME=X`` strings (the CLI's
        ``--spread``).  ParameterError naming ``spread.NAME`` and its limits for anything else."""
        pairs: list[tuple[str, Any]] = []
        if isinstance(items, Mapping):
            pairs = list(items.items())
        else:
            for item in items:
                name, sep, text = str(item).partition("=")
                if not sep:
                    raise ParameterError("spread", f"expected NAME=LO,HI or NAME=X; got {item!r}")
                try:
                    numbers = [float(t) for t in text.split(",")]
                except ValueError:
                    raise ParameterError(f"spread.{name.strip()}", f"must be numbers; got {text!r}") from None
                pairs.append((name.strip(), numbers if len(numbers) > 1 else numbers[0]))
        changes: dict[str, Any] = {}
        for name, value in pairs:
            if name not in SPREAD_FIELDS:
                raise ParameterError(f"spread.{name}", f"is not a spread entry; they are {', '.join(SPREAD_FIELDS)}")
            changes[name] = _spread_value(name, value)
        return replace(base or cls(), **changes)

    def as_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def _spread_value(name: str, value: Any) -> float | tuple[float, float]:
    what, unit, low, high, is_range = SPREAD_FIELDS[name]
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in values):
        raise ParameterError(f"spread.{name}", f"must be finite numbers ({unit}); got {value!r}")
    if is_range:
        if len(values) == 1:
            values = values * 2                   # one value: every robot at it
        if len(values) != 2 or values[0] > values[1]:
            raise ParameterError(f"spread.{name}", f"must be LO,HI with LO <= HI ({what}, {unit}); got {value!r}")
    elif len(values) != 1:
        raise ParameterError(f"spread.{name}", f"is one number ({what}, {unit}); got {value!r}")
    for v in values:
        if not low <= v <= high:
            raise ParameterError(f"spread.{name}", f"must be within [{low:g}, {high:g}] {unit} ({what}); got {v:g}")
    return (float(values[0]), float(values[1])) if is_range else float(values[0])


@dataclass
class Robustness:
    runs: int
    duration: float
    stayed_up: float                              # fraction
    p95_abs_phi_deg: float                        # 95 % of the robots that stayed up hold their p95 |phi| below this
    median_abs_phi_deg: float                     # the median robot's p95 |phi| (after the first 2 s, both)
    p95_max_abs_phi_deg: float                    # ... and their max |phi| below this
    p95_travel_m: float                           # ... their wheel travel
    p99_abs_volts: float                          # ... their p99 |volts| (chatter shows here)
    gearbox_found: dict[str, float] | None        # the search's error: median and p95 |found - true|
    spread: Spread
    seed: int
    median_p99_volts: float = math.nan            # the median robot's p99 |volts|
    regions: list[dict[str, Any]] = field(default_factory=list)   # the same figures per cell of play x friction

    def as_dict(self) -> dict[str, Any]:
        return {**{k: v for k, v in asdict(self).items() if k != "spread"}, "spread": self.spread.as_dict()}


def draw(runs: int, spread: Spread, design: BalanceDesign, rng: np.random.Generator,
         p: PhysicalParams | None = None) -> dict[str, np.ndarray]:
    """The per-run robots and conditions."""
    base = p or table1()
    s = spread
    M = base.M * rng.uniform(1 - s.mass_and_length, 1 + s.mass_and_length, runs)
    L = base.L * rng.uniform(1 - s.mass_and_length, 1 + s.mass_and_length, runs)
    gap = rng.uniform(*s.gap_deg, runs)
    coulomb = rng.uniform(*s.coulomb, runs)
    static = coulomb * rng.uniform(*s.static, runs)
    robot = np.array([drivetrain.robot_constants(base.with_changes(M=m, L=length, Jphi=m * length**2 / 3,
                                                                  gap_deg=gd, coulomb=c, static=st))
                      for m, length, gd, c, st in zip(M, L, gap, coulomb, static, strict=True)])
    g = GyroConfig()
    return {"robot": robot,
            "battery_mv": rng.uniform(*s.battery_mv, runs),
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
        fall_limit: float = DEFAULT_FALL_LIMIT, settle_after: float = SETTLE_AFTER,
        drift_alpha: float | None = None, kernel: Callable[..., Any] = run_balance_lanes,
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kernel on given conditions: (fell_at, stats (runs, balance_host.N_STATS), final state).  ``kernel``:
    the lane kernel, or sim/kernels/batch_kernel.py's scalar ``run_balance_batch`` (the reference; same arguments)."""
    g, est = design.gains, design.estimator
    m = est.model
    if np.max(conditions["delay"]) > 5 * g.sample_time:
        raise ParameterError("delay", f"must be at most 5 sample times ({5 * g.sample_time:g} s)")
    alpha = offset_tracking_alpha(g.sample_time) if drift_alpha is None else drift_alpha
    c = conditions
    gb = design.gearbox
    if gb is None:
        params, Mc, Mg = np.zeros(hybrid.N_G), np.zeros((6, 3)), np.zeros((6, 2))
        base = np.zeros(drivetrain.N_CONSTANTS)
    else:
        params, Mc, Mg, base = (gb.parameters(), np.ascontiguousarray(gb.contact_gain),
                                np.ascontiguousarray(gb.gap_gain), np.ascontiguousarray(gb.constants))
    config = NxtConfig()
    out: tuple[np.ndarray, np.ndarray, np.ndarray] = kernel(
        c["robot"], c["battery_mv"], c["delay"], c["offset_error"], c["gyro"], c["phi0"], c["seeds"],
        g.law_vector(), np.ascontiguousarray(m.Phi), m.Gamma0[:, 0].copy(), m.Gamma1[:, 0].copy(),
        np.ascontiguousarray(est.M), m.lag, g.sample_time, TICK,
        int(round(check_duration(duration) / g.sample_time)), config.calibration_samples, alpha,
        config.battery_period, fall_limit, settle_after, gb is not None, params, Mc, Mg, base,
        first_tick_at_or_after(g.delay, TICK))
    return out


CHUNK = 250          # robots per chunk: the unit a worker runs; its draws come from its own seed


@dataclass(frozen=True)
class Chunk:
    """One chunk of an estimate: robots ``first`` .. ``first + runs - 1``, drawn from the estimate's seed and the
    chunk's index alone (numpy's SeedSequence spawn key), so that a result is the same bit for bit however many
    workers ran which chunks."""
    index: int
    first: int
    runs: int
    seed: int

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(self.index,)))


def chunks(runs: int, seed: int, size: int = CHUNK) -> list[Chunk]:
    """The chunks of an estimate of ``runs`` robots (the last one may be smaller)."""
    return [Chunk(i, first, min(size, runs - first), seed) for i, first in enumerate(range(0, runs, size))]


def draw_chunk(chunk: Chunk, spread: Spread, design: BalanceDesign, p: PhysicalParams | None = None,
               ) -> dict[str, np.ndarray]:
    return draw(chunk.runs, spread, design, chunk.rng(), p)


def run_chunk(design: BalanceDesign, chunk: Chunk, duration: float, spread: Spread,
              p: PhysicalParams | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One chunk drawn and run: (fell_at, stats, the robots' drivetrain constants).  What a worker runs."""
    conditions = draw_chunk(chunk, spread, design, p)
    fell, stats, _final = run(design, conditions, duration)
    return fell, stats, conditions["robot"]


def check_runs(runs: object) -> int:
    if isinstance(runs, bool) or not (isinstance(runs, int) and 1 <= runs <= 100_000):
        raise ParameterError("runs", f"must be an integer within [1, 100000]; got {runs!r}")
    return runs


ChunkRunner = Callable[[list[Chunk]], list[tuple[np.ndarray, np.ndarray, np.ndarray]]]


def estimate(design: BalanceDesign, runs: int = 1000, duration: float = 30.0, spread: Spread | None = None,
             seed: int = 0, p: PhysicalParams | None = None, runner: ChunkRunner | None = None) -> Robustness:
    """The fraction of runs that stay up for ``duration`` s, and how the ones that did fare (the 95th
    percentile over them of each run's p95 |phi|, max |phi|, travel and p99 |volts|).

    The robots come in chunks of CHUNK with their own seeds (``chunks``).  ``runner`` runs a list of chunks
    (``run_chunk`` on each, anywhere: service/domain/cluster.py sends them to Dask workers); without one, every chunk's
    robots are drawn here and go through the lane kernel in one call, on every core.  The same seed gives the
    same result either way, bit for bit."""
    check_runs(runs)
    duration = check_duration(duration)
    spread = spread or Spread()
    parts = chunks(runs, seed)
    if runner is None:
        drawn = [draw_chunk(c, spread, design, p) for c in parts]
        conditions = {k: np.concatenate([d[k] for d in drawn]) for k in drawn[0]}
        fell, stats, _ = run(design, conditions, duration)
        robot = conditions["robot"]
    else:
        results = runner(parts)
        fell = np.concatenate([r[0] for r in results])
        stats = np.concatenate([r[1] for r in results])
        robot = np.concatenate([r[2] for r in results])
    return summarize(design, fell, stats, robot, runs, duration, spread, seed, p)


def summarize(design: BalanceDesign, fell: np.ndarray, stats: np.ndarray, robot: np.ndarray, runs: int,
              duration: float, spread: Spread, seed: int, p: PhysicalParams | None = None) -> Robustness:
    """The figures of an estimate from its runs' results."""
    up = ~np.isfinite(fell)
    R = (p or table1()).R

    def pct(a: np.ndarray, q: float) -> float:
        a = a[np.isfinite(a)]
        return float(np.percentile(a, q)) if a.size else math.nan
    s = stats[up]
    found = None
    if design.gearbox is not None:
        kept = robot[up]
        gap_err = np.degrees(np.abs(s[:, STAT_GAP] - kept[:, drivetrain.GAP]))
        c_err = np.abs(s[:, STAT_COULOMB] - kept[:, drivetrain.COULOMB])
        found = {"gap_error_deg_median": pct(gap_err, 50), "gap_error_deg_p95": pct(gap_err, 95),
                 "coulomb_error_median": pct(c_err, 50), "coulomb_error_p95": pct(c_err, 95)}
    return Robustness(runs, duration, float(up.mean()), pct(np.degrees(s[:, STAT_P95_PHI]), 95),
                      pct(np.degrees(s[:, STAT_P95_PHI]), 50), pct(np.degrees(s[:, STAT_MAX_PHI]), 95),
                      pct(s[:, STAT_MAX_THETA] * R, 95), pct(s[:, STAT_P99_VOLTS], 95), found,
                      spread, seed, pct(s[:, STAT_P99_VOLTS], 50), regions(fell, stats, robot, spread))


REGION_GAP_DEG = 1.0           # deg: the width of a region's play
REGION_COULOMB_BINS = 5


def _edges(low: float, high: float, bins: int) -> np.ndarray:
    return np.array([low, high]) if high <= low else np.linspace(low, high, bins + 1)


def regions(fell: np.ndarray, stats: np.ndarray, robot: np.ndarray, spread: Spread) -> list[dict[str, Any]]:
    """The estimate per cell of play x Coulomb friction (1 deg by a fifth of the friction's range): where in the
    spread the design is weak, before it is applied.  Each cell: its robots, the fraction up, and over those up
    the 95th percentile and the median of their p95 |phi|, and the median of their p99 |volts|."""
    gap = np.degrees(robot[:, drivetrain.GAP])
    coulomb = robot[:, drivetrain.COULOMB]
    g0, g1 = spread.gap_deg
    gaps = _edges(g0, g1, max(1, int(math.ceil((g1 - g0) / REGION_GAP_DEG - 1e-9))))
    frictions = _edges(*spread.coulomb, REGION_COULOMB_BINS)
    up = ~np.isfinite(fell)
    p95 = np.degrees(stats[:, STAT_P95_PHI])
    volts = stats[:, STAT_P99_VOLTS]
    out = []
    for i in range(len(gaps) - 1):
        in_gap = (gap >= gaps[i] - 1e-9) & ((gap < gaps[i + 1]) if i < len(gaps) - 2 else (gap <= gaps[i + 1] + 1e-9))
        for j in range(len(frictions) - 1):
            last = j == len(frictions) - 2
            cell = in_gap & (coulomb >= frictions[j] - 1e-12) & (
                (coulomb <= frictions[j + 1] + 1e-12) if last else (coulomb < frictions[j + 1]))
            n = int(cell.sum())
            kept = cell & up
            out.append({"gap_deg": [float(gaps[i]), float(gaps[i + 1])],            # (None: no robot there)
                        "coulomb": [float(frictions[j]), float(frictions[j + 1])], "runs": n,
                        "stayed_up": float(kept.sum() / n) if n else None,
                        "p95_abs_phi_deg": float(np.percentile(p95[kept], 95)) if kept.any() else None,
                        "median_abs_phi_deg": float(np.median(p95[kept])) if kept.any() else None,
                        "median_p99_volts": float(np.median(volts[kept])) if kept.any() else None})
    return out


def corners(spread: Spread) -> dict[str, Spread]:
    """The spread's edges, each a spread of its own (the rest as it is): no play, the most play, the most
    friction, the lowest battery."""
    return {f"play {spread.gap_deg[0]:g} deg": replace(spread, gap_deg=(spread.gap_deg[0],) * 2),
            f"play {spread.gap_deg[1]:g} deg": replace(spread, gap_deg=(spread.gap_deg[1],) * 2),
            f"Coulomb {spread.coulomb[1]:g} N m": replace(spread, coulomb=(spread.coulomb[1],) * 2),
            f"battery {spread.battery_mv[0]:g} mV": replace(spread, battery_mv=(spread.battery_mv[0],) * 2)}
