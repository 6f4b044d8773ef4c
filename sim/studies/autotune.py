"""Tuning the balancer against a Monte Carlo of the robot it will meet (issue 21).

A candidate is an LQR design (sim/control/balance/design.py ``design_lqr``: Q's diagonal, r) at a sample time T0 the
link can keep; its robust cost is a weighted sum of its robustness figures (sim/studies/robustness.py) over robots
drawn around the robot's profile with its uncertainty:

    cost = w_fell * (fraction that falls) + w_phi * p95 |phi| (deg) + w_volts * p99 |V| (V) + w_travel * travel (m)

(the three figures as the estimate states them: the 95th percentile over the robots that stayed up of each
one's p95 |phi|, p99 |volts| and travel).  Every candidate meets the same robots (the same seed): common random
numbers, so two candidates differ by their designs, not by their draws.  The search is optuna's TPE sampler
(seeded, multivariate), asked for a batch of candidates at a time so that a batch runs in parallel; candidate 0
is the default design (its weights at 10 ms: GEARBOX_Q under a gearbox part), so the best is never worse than it
on these robots.  The Pareto front is over (fraction fallen, p95 |phi|, p99 |V|, travel) among the candidates evaluated.

Pure computation: where the estimates run (here, on every core; or chunk by chunk on Dask workers,
service/domain/cluster.py) is the ``evaluate`` callable's business.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from sim.control.balance import BalanceDesign, design_lqr
from sim.control.balance.gains import DEFAULT_DELAY, DEFAULT_Q, DEFAULT_SAMPLE_TIME, default_weights
from sim.control.balance.gearbox import needs_gearbox
from sim.errors import ParameterError, SimError
from sim.physics.params import PhysicalParams
from sim.physics.profile import RobotProfile
from sim.studies.robustness import SETTLE_AFTER, Robustness, Spread, check_runs
from sim.studies.simulate import check_duration

# s: the shortest period the link keeps: a sample's five telegrams at the firmware's one per ms, and 1 ms to
# spare (docs/driving.md, "what steering costs": the cycle takes 5.4 ms)
MIN_SAMPLE_TIME = 0.006
MAX_SAMPLE_TIME = 0.03
MAX_CANDIDATES = 2000


@dataclass(frozen=True)
class CostWeights:
    """The weights of the robust cost (defaults: 1 % of robots falling costs as much as 1 deg of p95 |phi|,
    4 V of p99 |V| or 20 cm of travel)."""
    fell: float = 100.0          # per unit fraction of robots that fall
    p95_phi_deg: float = 1.0     # per degree
    p99_volts: float = 0.25      # per volt
    travel_m: float = 5.0        # per metre

    def checked(self) -> CostWeights:
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value)
                                                                                    and 0 <= value <= 1e6):
                raise ParameterError(f"cost.{name}", f"must be a number within [0, 1e6]; got {value!r}")
        if not any(asdict(self).values()):
            raise ParameterError("cost", "needs at least one weight > 0")
        return self


# the figures of a candidate whose robots all fell (the estimate has none then): as bad as it gets
ALL_FELL = {"p95_abs_phi_deg": 45.0, "p99_abs_volts": 9.0, "p95_travel_m": 10.0}


@dataclass(frozen=True)
class SearchSpace:
    """log10 bounds of each Q weight and of r; the sample times to choose from."""
    weights: dict[str, tuple[float, float]] = field(default_factory=lambda: {
        "phi": (4.0, 7.0), "phi_dot": (-2.0, 2.0), "theta": (-2.0, 2.0), "theta_dot": (-2.0, 2.0),
        "theta_integral": (1.0, 4.0)})
    r: tuple[float, float] = (2.0, 4.5)
    sample_times: tuple[float, ...] = (0.008, 0.01, 0.012, 0.015)

    def checked(self) -> SearchSpace:
        unknown = set(self.weights) - set(DEFAULT_Q)
        if unknown:
            raise ParameterError("space.weights", f"unknown state(s) {', '.join(sorted(unknown))}; weights are "
                                                  f"{', '.join(DEFAULT_Q)}")
        for name, (lo, hi) in {**self.weights, "r": self.r}.items():
            if not (math.isfinite(lo) and math.isfinite(hi) and -6 <= lo <= hi <= 9):
                raise ParameterError(f"space.{name}", f"log10 bounds must be finite with -6 <= low <= high <= 9; "
                                                      f"got [{lo}, {hi}]")
        if not self.sample_times:
            raise ParameterError("space.sample_times", "needs at least one sample time")
        for t in self.sample_times:
            if not (math.isfinite(t) and MIN_SAMPLE_TIME - 1e-12 <= t <= MAX_SAMPLE_TIME):
                raise ParameterError("space.sample_times", f"each must be within [{MIN_SAMPLE_TIME}, "
                                                           f"{MAX_SAMPLE_TIME}] s (the link's budget: five "
                                                           f"telegrams at one per ms); got {t!r}")
        return self


@dataclass(frozen=True)
class TuneSettings:
    candidates: int = 60
    runs: int = 200
    duration: float = 10.0
    seed: int = 0
    batch: int = 8                    # candidates asked for at once (they run in parallel)
    delay: float = DEFAULT_DELAY      # s: the link delay every candidate is designed for
    cost: CostWeights = field(default_factory=CostWeights)
    space: SearchSpace = field(default_factory=SearchSpace)
    spread: Spread = field(default_factory=Spread)

    def checked(self) -> TuneSettings:
        if isinstance(self.candidates, bool) or not (isinstance(self.candidates, int)
                                                     and 1 <= self.candidates <= MAX_CANDIDATES):
            raise ParameterError("candidates", f"must be an integer within [1, {MAX_CANDIDATES}]; got "
                                               f"{self.candidates!r}")
        check_runs(self.runs)
        if not check_duration(self.duration) > SETTLE_AFTER:
            raise ParameterError("duration", f"must be more than {SETTLE_AFTER:g} s: a robot's figures count from "
                                             f"{SETTLE_AFTER:g} s on; got {self.duration!r}")
        if isinstance(self.batch, bool) or not (isinstance(self.batch, int) and 1 <= self.batch <= 64):
            raise ParameterError("batch", f"must be an integer within [1, 64]; got {self.batch!r}")
        if not (math.isfinite(self.delay) and 0 <= self.delay <= 0.02):
            raise ParameterError("delay", f"must be within [0, 0.02] s; got {self.delay!r}")
        self.cost.checked()
        self.space.checked()
        return self

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["space"]["sample_times"] = list(self.space.sample_times)
        return d

    def for_profile(self, profile: RobotProfile) -> TuneSettings:
        """These settings with the spread widened to the profile's identified intervals (``spread_for``)."""
        return replace(self, spread=spread_for(profile, self.spread))


@dataclass
class Candidate:
    number: int
    weights: dict[str, float]          # Q's diagonal
    r: float
    sample_time: float
    cost: float                        # inf: no design (its error says why) or an unstable loop
    figures: dict[str, float] | None   # fell, p95_abs_phi_deg, p99_abs_volts, p95_travel_m (+ median ...)
    error: str | None = None
    pareto: bool = False

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["cost"] = self.cost if math.isfinite(self.cost) else None
        return d


def spread_for(profile: RobotProfile, base: Spread | None = None) -> Spread:
    """The Monte Carlo's spread around the profile: where the profile gives an identified value's approximate 95 %
    interval (body mass and length, gear play, Coulomb friction), the robots are drawn across it instead of
    the default spread."""
    s = base or Spread()
    values = profile.values
    changes: dict[str, Any] = {}
    widths = []
    for name in ("M", "L"):
        iv = profile.source(name).interval
        if iv and values[name] > 0:
            widths.append(max(abs(iv[1] - values[name]), abs(values[name] - iv[0])) / values[name])
    if widths:
        changes["mass_and_length"] = float(min(max(widths), 0.5))
    for name, key in (("gap_deg", "gap_deg"), ("coulomb", "coulomb")):
        iv = profile.source(name).interval
        if iv:
            changes[key] = (max(float(iv[0]), 0.0), max(float(iv[1]), 0.0))
    return Spread(**{**asdict(s), **changes})


def candidate_design(p: PhysicalParams, weights: dict[str, float], r: float, sample_time: float,
                     delay: float) -> BalanceDesign:
    """The balancer a candidate stands for: LQR with these weights at this period, with the gearbox part on a
    robot with play or friction (as the default design)."""
    return design_lqr(p, sample_time=sample_time, delay=delay, weights=weights, r=r)


def figures_of(r: Robustness) -> dict[str, float]:
    """A candidate's figures from its estimate; where no robot stayed up to give one, ALL_FELL's."""
    out = {"fell": 1.0 - r.stayed_up, "p95_abs_phi_deg": r.p95_abs_phi_deg, "median_abs_phi_deg":
           r.median_abs_phi_deg, "p99_abs_volts": r.p99_abs_volts, "p95_travel_m": r.p95_travel_m,
           "p95_max_abs_phi_deg": r.p95_max_abs_phi_deg}
    return {k: v if math.isfinite(v) else ALL_FELL.get(k, ALL_FELL["p95_abs_phi_deg"]) for k, v in out.items()}


def cost_of(figures: dict[str, float], w: CostWeights) -> float:
    return (w.fell * figures["fell"] + w.p95_phi_deg * figures["p95_abs_phi_deg"]
            + w.p99_volts * figures["p99_abs_volts"] + w.travel_m * figures["p95_travel_m"])


PARETO_AXES = ("fell", "p95_abs_phi_deg", "p99_abs_volts", "p95_travel_m")


def mark_pareto(candidates: list[Candidate]) -> None:
    """pareto = no other evaluated candidate is at least as good on every axis and better on one."""
    scored = [c for c in candidates if c.figures is not None and math.isfinite(c.cost)]
    for c in candidates:
        c.pareto = False
    for c in scored:
        assert c.figures is not None
        mine = [c.figures[a] for a in PARETO_AXES]
        c.pareto = not any(
            all(o.figures[a] <= m for a, m in zip(PARETO_AXES, mine, strict=True))        # type: ignore[index]
            and any(o.figures[a] < m for a, m in zip(PARETO_AXES, mine, strict=True))     # type: ignore[index]
            for o in scored if o is not c)


@dataclass
class TuneResult:
    settings: TuneSettings
    candidates: list[Candidate]
    cancelled: bool = False

    @property
    def evaluated(self) -> list[Candidate]:
        return [c for c in self.candidates if c.figures is not None]

    def best(self, n: int = 5) -> list[Candidate]:
        return sorted((c for c in self.candidates if math.isfinite(c.cost)), key=lambda c: c.cost)[:n]

    @property
    def baseline(self) -> Candidate | None:
        return self.candidates[0] if self.candidates else None

    def as_dict(self, best: int = 10) -> dict[str, Any]:
        return {"settings": self.settings.as_dict(), "cancelled": self.cancelled,
                "evaluated": len(self.evaluated), "baseline": self.baseline.as_dict() if self.baseline else None,
                "best": [c.as_dict() for c in self.best(best)],
                "pareto": [c.as_dict() for c in self.candidates if c.pareto],
                "candidates": [c.as_dict() for c in self.candidates]}


Evaluate = Callable[[list[BalanceDesign]], list[Robustness]]
"""Robustness estimates of a batch of designs, each on the settings' robots (runs, duration, spread, seed); it
may raise Cancelled part way through a batch (the batch is then dropped, the ones before it kept)."""


class Cancelled(Exception):
    """Raised by an ``evaluate`` that was cancelled while it ran."""


@dataclass
class Progress:
    done: int
    total: int
    best: Candidate | None
    latest: list[Candidate]


def tune(p: PhysicalParams, settings: TuneSettings, evaluate: Evaluate,
         progress: Callable[[Progress], None] | None = None,
         cancelled: Callable[[], bool] = lambda: False) -> TuneResult:
    """Search the design space for the lowest robust cost (module docstring).  ``cancelled`` is asked between
    batches: the result then holds what was evaluated so far, marked cancelled."""
    import optuna
    from optuna.distributions import CategoricalDistribution, FloatDistribution
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    s = settings.checked()
    space = s.space
    dists: dict[str, Any] = {f"log_{k}": FloatDistribution(lo, hi) for k, (lo, hi) in space.weights.items()}
    dists["log_r"] = FloatDistribution(*space.r)
    dists["sample_time"] = CategoricalDistribution(list(space.sample_times))
    sampler = optuna.samplers.TPESampler(seed=s.seed, multivariate=True, constant_liar=True,
                                         n_startup_trials=min(16, max(s.candidates // 4, 1)))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    default_t = DEFAULT_SAMPLE_TIME if DEFAULT_SAMPLE_TIME in space.sample_times else space.sample_times[0]
    q0, r0 = default_weights(needs_gearbox(p))                # candidate 0: the product's default design
    study.enqueue_trial({**{f"log_{k}": min(max(math.log10(q0[k]), lo), hi)
                            for k, (lo, hi) in space.weights.items()},
                         "log_r": min(max(math.log10(r0), space.r[0]), space.r[1]), "sample_time": default_t})
    result = TuneResult(s, [])
    while len(result.candidates) < s.candidates:
        if cancelled():
            result.cancelled = True
            break
        trials = [study.ask(dists) for _ in range(min(s.batch, s.candidates - len(result.candidates)))]
        batch: list[Candidate] = []
        designs: list[BalanceDesign] = []
        for trial in trials:
            params = trial.params
            weights = {k: 10.0 ** params[f"log_{k}"] for k in space.weights}
            c = Candidate(trial.number, weights, 10.0 ** params["log_r"], float(params["sample_time"]), math.inf, None)
            try:
                d = candidate_design(p, weights, c.r, c.sample_time, s.delay)
                if not d.stable:
                    c.error = "its loop on the model is unstable"
                else:
                    designs.append(d)
            except SimError as exc:
                c.error = str(exc)
            batch.append(c)
        try:
            estimates = iter(evaluate(designs)) if designs else iter(())
        except Cancelled:
            result.cancelled = True
            break
        for trial, c in zip(trials, batch, strict=True):
            if c.error is None:
                c.figures = figures_of(next(estimates))
                c.cost = cost_of(c.figures, s.cost)
            study.tell(trial, c.cost if math.isfinite(c.cost) else 1e9)
        result.candidates.extend(batch)
        mark_pareto(result.candidates)
        if progress is not None:
            best = result.best(1)
            progress(Progress(len(result.candidates), s.candidates, best[0] if best else None, batch))
    mark_pareto(result.candidates)
    return result


def design_of(p: PhysicalParams, c: Candidate, delay: float = DEFAULT_DELAY) -> BalanceDesign:
    """A candidate's design again (to apply it)."""
    return candidate_design(p, c.weights, c.r, c.sample_time, delay)
