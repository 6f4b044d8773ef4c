"""Grey-box identification of the robot profile from recorded experiments (sim/studies/excitation.py).

Both fits replay the recorded whole-percent PWM on the nonlinear `nxt` physics itself (sim/physics/drivetrain.py:
gear play, dry friction, battery sag) on the brick's 1 ms tick, each sample read and written when the
loop's timing records say it was (sim/kernels/replay_kernels.py):

- **Motor test** (robot lying, wheels free), output error with scipy's ``least_squares`` (trust region,
  bounds, finite-difference Jacobian): the motor side's angle replayed from rest against the tacho;
  fitted: Kb, the Coulomb friction (as the volts it takes), static / Coulomb.  Not Kt: a free wheel's
  mechanical time constant (~2 ms) is under the sample time and cannot be told from the link's delay.
- **Balancing run**, prediction error: a replay corrected by the sensors after each sample (an unstable
  robot's open-loop replay leaves the record within a second); fitted: the gear play, on a grid around the
  balancing controller's own search (``fit_gear_play``).

What the experiments cannot give, and why (measured; docs/identification.md): the gyro's scale (a body with
its centre of mass, inertia and wheel scaled together and a gyro scaled to match reads exactly alike: the
bring-up's full turn measures it instead), and the body (M, L, Jphi), the wheel and Kt, which the same
prediction error put 10-30 % off even on recordings made by the model fitted.

Each fit keeps the last ``HELD_OUT`` of the recording out of the fit and reports how well the fitted model
predicts it.  Intervals are approximate 95 % ones (the motor test's from the Jacobian, widened for
autocorrelated residuals; the play's from the cost's curvature and roughness).  Pure computation: arrays
in, a result out.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from sim.errors import ParameterError
from sim.kernels.replay_kernels import lying_motor_angles
from sim.physics.drivetrain import lying_constants, open_circuit_mv, robot_constants
from sim.physics.nxt_io import TICK, max_motor_voltage, power_for_volts
from sim.physics.profile import Provenance, RobotProfile

HELD_OUT = 0.2                  # the last fifth of a recording is kept out of the fit and predicted
SPEED_WINDOW = 3                # samples over which the motor test's speed is compared
MIN_EXCITED_SECONDS = 0.5       # s of excitation a recording must carry to be an experiment's (a balancing
#                                 run's PRBS may have stopped early after its pauses: the play's fit takes
#                                 the controller's whole command as the input, so what remains is still a fit)


def wheel_powers(volts: float, battery_mv: float, command: float | None = None,
                 steer: float | None = None) -> tuple[float, float]:
    """Each wheel's PWM (whole percent of the battery-limited maximum, > 0 rolling it forward) at one sample, as
    service/hardware/nxt.py wrote it: the command plus (right) or minus (left) the yaw loop's steer; without
    the command and steer, both the mean PWM of the volts the brick was sent."""
    v_max = max_motor_voltage(battery_mv)
    if command is None or steer is None:
        both = float(round(volts / v_max * 100.0))
        return both, both
    return float(power_for_volts(command + steer, v_max)), float(power_for_volts(command - steer, v_max))


def sample_power(volts: float, battery_mv: float, command: float | None = None, steer: float | None = None,
                 strengths: tuple[float, float] = (1.0, 1.0), right_only: bool = False) -> float:
    """The PWM the forward motion got at one sample (``wheel_powers``): the wheels' strength-weighted mean
    (sim/physics/nxt_robot.py), or the right wheel's alone (``right_only``: the motor test's)."""
    right, left = wheel_powers(volts, battery_mv, command, steer)
    if right_only:
        return right
    k_right, k_left = strengths
    return (k_right * right + k_left * left) / (k_right + k_left)


@dataclass(frozen=True)
class Recording:
    """What a fit needs of a run: per sample, the sensors and the command (the state records' fields), and when
    the sample's read started (s since the run started: its slot plus how late the loop began it, from the
    timing records) and how long it took to the motor command."""

    sample_time: float
    gyro_raw: np.ndarray
    gyro_offset: np.ndarray
    tacho: np.ndarray               # whole degrees
    volts: np.ndarray               # the PWM's volts (the brick's command)
    battery_mv: np.ndarray
    excitation: np.ndarray
    read_at: np.ndarray             # s: when each sample's read started
    read_to_write: np.ndarray       # s: from that to the motor command
    kind: str                       # motor_test | balance_prbs
    run_id: str = ""
    # the command and the yaw loop's steer (V), from which each wheel's whole-percent PWM follows exactly (None:
    # a recording without them: the mean PWM from the volts)
    command: np.ndarray | None = None
    steer: np.ndarray | None = None
    tachos: np.ndarray | None = None    # n x 2: each wheel's tacho, whole degrees (None: a recording without them)

    @classmethod
    def from_states(cls, states: list[dict[str, Any]], sample_time: float, kind: str, run_id: str = "",
                    timing: list[dict[str, Any]] | None = None) -> Recording:
        """From a run's /pendulum/state records and, if given, its /pendulum/timing ones (without them, each
        read at its slot and the median read-to-write: a replay a tick off here and there)."""
        if len(states) < 50:
            raise ParameterError("run", f"has {len(states)} samples; a fit needs a recorded experiment of >= 50")
        for name in ("gyro_raw", "tacho_deg", "volts", "battery_mv"):
            if any(s.get(name) is None for s in states):
                raise ParameterError("run", f"has samples without {name}: a fit needs an NXT plant's run "
                                            f"(emulated or real)")

        def col(name: str, default: float = 0.0) -> np.ndarray:
            return np.array([default if s.get(name) is None else float(s[name]) for s in states])
        rtw = col("read_to_write", math.nan)
        rtw = np.where(np.isfinite(rtw), rtw, float(np.nanmedian(rtw)) if np.isfinite(rtw).any() else 0.002)
        late = np.zeros(len(states))
        if timing:
            by_k = {int(r["k"]): float(r["lateness"]) for r in timing}
            late = np.array([by_k.get(int(s["k"]), 0.0) for s in states])
        k = np.array([float(s.get("k", i)) for i, s in enumerate(states)])     # (slots a missed deadline skipped)
        # the motor test fits one wheel's motor (the right one: sim/physics/drivetrain.py's lying_constants), the
        # balancing
        # experiment the forward motion (the wheels' mean)
        tacho = "tacho_right" if kind == "motor_test" and all(s.get("tacho_right") is not None for s in states) \
            else "tacho_deg"
        steered = all(s.get("steer") is not None and s.get("u") is not None for s in states)
        both = all(s.get("tacho_right") is not None and s.get("tacho_left") is not None for s in states)
        return cls(sample_time, col("gyro_raw"), col("gyro_offset", math.nan), col(tacho), col("volts"),
                   col("battery_mv"), col("excitation"), k * sample_time + late, rtw, kind, run_id,
                   col("u") if steered else None, col("steer") if steered else None,
                   np.column_stack([col("tacho_right"), col("tacho_left")]) if both else None)

    def power(self, strengths: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
        """The PWM (whole percent of the battery-limited maximum) the replayed drivetrain sees at each sample
        (``sample_power``; the motor test's the right wheel's alone)."""
        right_only = self.kind == "motor_test"
        if self.command is None or self.steer is None:
            return np.array([sample_power(v, b) for v, b in zip(self.volts, self.battery_mv, strict=True)])
        return np.array([sample_power(v, b, u, s, strengths, right_only)
                         for v, b, u, s in zip(self.volts, self.battery_mv, self.command, self.steer, strict=True)])

    def check_excited(self) -> None:
        excited = float(np.count_nonzero(self.excitation)) * self.sample_time
        if excited < MIN_EXCITED_SECONDS:
            raise ParameterError("run", f"carries no excitation ({excited:.2f} s of it < {MIN_EXCITED_SECONDS} s): fit "
                                        f"a recorded experiment (POST /api/robot/experiments)")

    def ticks(self, phase: float) -> tuple[np.ndarray, np.ndarray]:
        """(gyro_tick, write_tick) per sample (sim/kernels/replay_kernels.py): the brick's tick when the gyro telegram
        was handled, and the first tick the sample's motor command acts in.  ``phase``: where the host's clock
        falls in the brick's 1 ms tick (s, with the telegram's transit), which no record holds: a fit tries a
        few.  The motor telegram is the cycle's third: handled two ticks after the gyro's at the earliest."""
        at = self.read_at + phase
        gyro_tick = np.floor(at / TICK + 1e-9).astype(np.int64)
        write_tick = np.ceil((at + np.maximum(self.read_to_write, 2 * TICK)) / TICK - 1e-9).astype(np.int64)
        return gyro_tick - gyro_tick[0], np.maximum(write_tick, gyro_tick + 2) - gyro_tick[0]


PHASES = np.arange(0.05, 1.0, 0.1) * TICK     # the phases a fit tries (the best at the start values is kept)


def best_phase(cost: Any) -> float:
    """The phase (s) at which ``cost(phase)`` is least, over ``PHASES``."""
    return float(min(PHASES, key=cost))


@dataclass
class FitResult:
    kind: str
    run_id: str
    parameters: dict[str, tuple[float, float, float]]    # name -> (value, low, high) of the 95 % interval
    start: dict[str, float]                               # the profile's values the fit started from
    nrmse: dict[str, float]                               # fit window: output -> rms(residual) / rms(signal)
    held_out_nrmse: dict[str, float]                      # the held-out stretch, predicted
    seconds: float
    evaluations: int
    residuals: dict[str, list[float]] = field(default_factory=dict)   # output -> residual per sample (plots)
    fixed: dict[str, Any] = field(default_factory=dict)                # what the fit took as given

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "run": self.run_id,
                "parameters": {k: {"value": v, "interval": _finite_interval(lo, hi), "start": self.start[k]}
                               for k, (v, lo, hi) in self.parameters.items()},
                "nrmse": self.nrmse, "held_out_nrmse": self.held_out_nrmse, "seconds": self.seconds,
                "evaluations": self.evaluations, "fixed": self.fixed, "residuals": self.residuals}

    def applied_to(self, profile: RobotProfile) -> RobotProfile:
        """The profile with the fitted values, each marked identified from this run with its interval."""
        return profile.with_entries({name: (value, Provenance(
            "identified", f"{self.kind} fit" + ("" if _finite_interval(lo, hi) else ": not pinned by the run"),
            self.run_id or None, _finite_interval(lo, hi)))
            for name, (value, lo, hi) in self.parameters.items()})


def _finite_interval(lo: float, hi: float) -> tuple[float, float] | None:
    """An interval to show and keep, or None when the fit could not bound the value (no curvature seen)."""
    return (lo, hi) if math.isfinite(lo) and math.isfinite(hi) else None


def _intervals(result: Any, names: list[str], scale: np.ndarray) -> dict[str, tuple[float, float, float]]:
    """95 % intervals from the Jacobian, widened for residuals that are not independent: the variance times
    (1 + rho) / (1 - rho), rho the residuals' lag-1 autocorrelation (an AR(1) effective sample size)."""
    J = result.jac
    dof = max(1, J.shape[0] - J.shape[1])
    rho = _lag1(result.fun)
    s2 = 2 * result.cost / dof * (1 + rho) / (1 - rho)
    try:
        cov = np.linalg.pinv(J.T @ J) * s2
    except np.linalg.LinAlgError:
        cov = np.full((J.shape[1], J.shape[1]), np.nan)
    out = {}
    for i, name in enumerate(names):
        v = float(result.x[i] * scale[i])
        half = 1.96 * math.sqrt(max(cov[i, i], 0.0)) * scale[i]
        out[name] = (v, v - half, v + half)
    return out


def _lag1(r: np.ndarray) -> float:
    """Residuals' lag-1 autocorrelation, in [0, 0.99] (0 for too few or constant ones): an AR(1) view of how
    far from independent they are."""
    return float(np.clip(np.corrcoef(r[1:], r[:-1])[0, 1], 0.0, 0.99)) if r.size > 2 and np.std(r) > 0 else 0.0


def _nrmse(residual: np.ndarray, signal: np.ndarray) -> float:
    ok = np.isfinite(residual)
    denom = float(np.sqrt(np.mean((signal[ok] - signal[ok].mean()) ** 2))) if ok.any() else 0.0
    return float(np.sqrt(np.mean(residual[ok] ** 2)) / denom) if denom > 0 else math.nan


# --------------------------------------------------------------------------- the motor test
MOTOR_FIT = ("Kb", "coulomb", "static")


def fit_motor_test(rec: Recording, profile: RobotProfile, held_out: float = HELD_OUT) -> FitResult:
    """Kb and the gearbox's Coulomb and static friction from a wheels-free motor test.

    What a free wheel shows at 10 ms samples: its steady speeds (the back-EMF, and the friction as the volts
    it takes: coulomb Rm / Kt) and when it breaks away (static).  Not Kt: with the wheel alone on the motor
    the mechanical time constant is J Rm / (Kt Kb) ~ 2 ms, under the sample time; it shows only as a lag,
    which a replay cannot tell from the link's (with the motor telegram one tick later the best Kt moved
    from the truth to +30 %), so the friction in N m is reported at the profile's Kt (its error follows
    Kt's).  Not the gear play: the motor side crossing it only loses a wheel's inertia for a moment, which
    the same 2 ms hide (replays with the play 0, the true 3.6 deg and 8 deg differed by 0.01 deg rms); a
    balancing run gives it (``fit_gear_play``).  The phase of the host's clock in the brick's tick is the
    one of ``PHASES`` the replay at the start values fits best."""
    if rec.kind != "motor_test":
        raise ParameterError("run", f"is a {rec.kind} experiment; the motor fit needs a motor_test")
    rec.check_excited()
    started = time.perf_counter()
    power = rec.power()
    n = power.size
    fit_n = int(n * (1 - held_out))
    measured = rec.tacho - rec.tacho[0]
    speed = (measured[SPEED_WINDOW:] - measured[:-SPEED_WINDOW]) / (SPEED_WINDOW * rec.sample_time)
    base = profile.params()
    voc = float(open_circuit_mv(robot_constants(base), float(rec.battery_mv[0]), 0.0, 0.0))
    start = {k: float(profile.values[k]) for k in MOTOR_FIT}
    volts_per_nm = base.Rm / base.Kt                 # friction torque -> the volts that balance it
    x0 = np.array([start["Kb"], max(start["coulomb"], 1e-3) * volts_per_nm,
                   max(start["static"] / max(start["coulomb"], 1e-9), 1.0)])
    scale = np.abs(x0)
    lower = np.array([0.02, 0.0, 1.0]) / scale
    upper = np.array([3.0, 3.0, 4.0]) / scale
    evaluations = [0]
    schedule = rec.ticks(0.0)

    def residual(z: np.ndarray, stop: int) -> np.ndarray:
        kb, coulomb_volts, ratio = z * scale
        coulomb = coulomb_volts / volts_per_nm
        p = base.with_changes(Kb=kb, coulomb=coulomb, static=coulomb * ratio)
        evaluations[0] += 1
        # continuous angles: a floor would leave the fit no slope to follow
        a = lying_motor_angles(lying_constants(p), power, schedule[0], schedule[1], voc, TICK)
        s = (a[SPEED_WINDOW:] - a[:-SPEED_WINDOW]) / (SPEED_WINDOW * rec.sample_time)
        out: np.ndarray = np.radians(s[:stop] - speed[:stop])
        return out

    cut = fit_n - SPEED_WINDOW

    def at_phase(phase: float) -> float:
        nonlocal schedule
        schedule = rec.ticks(phase)
        return float(np.sum(residual(np.ones(3), cut) ** 2))
    phase = best_phase(at_phase)
    schedule = rec.ticks(phase)
    # finite differences over 2 % of each parameter: the friction's stick-slip events make the cost rough at
    # smaller steps (at 0.1 % the fit stalled 16 % off the Coulomb friction of a synthetic test; at 1-3 %
    # within 1-4 % of it, Kb within 0.3 %)
    result = least_squares(residual, x0 / scale, bounds=(lower, upper), args=(cut,), diff_step=2e-2,
                           x_scale="jac", max_nfev=200)
    fitted = _intervals(result, ["Kb", "coulomb_volts", "static_ratio"], scale)
    kb = fitted["Kb"]
    cv, ratio = fitted["coulomb_volts"], fitted["static_ratio"]
    coulomb = tuple(v / volts_per_nm for v in cv)
    static = (coulomb[0] * ratio[0], coulomb[1] * ratio[1], coulomb[2] * ratio[2])
    raw = {"Kb": kb, "coulomb": coulomb, "static": (max(static[0], coulomb[0]), static[1], static[2])}
    params: dict[str, tuple[float, float, float]] = {k: (v[0], max(v[1], 0.0), v[2]) for k, v in raw.items()}
    whole = residual(result.x, speed.size)
    sig = np.radians(speed)
    return FitResult("motor_test", rec.run_id, params, start,
                     {"wheel_rate": _nrmse(whole[:cut], sig[:cut])},
                     {"wheel_rate": _nrmse(whole[cut:], sig[cut:])},
                     time.perf_counter() - started, evaluations[0],
                     residuals={"wheel_rate": [float(v) for v in whole]},
                     fixed={"Kt": base.Kt, "Jw": base.Jw, "jm": base.jm, "Rm": base.Rm, "fm": base.fm,
                            "gap_deg": base.gap_deg, "tick_phase_ms": phase * 1e3})


# --------------------------------------------------------------------------- the gear play, from a balancing run
GYRO_SIGMA = 2.0                  # counts: the innovations' scale for the gyro (its noise and the sample's events)
TACHO_SIGMA = 0.33                # deg: the tacho's whole-degree steps
CAUCHY = 3.0                      # residuals past 3 sigma count less and less (an impact mistimed by a tick)
BURN_IN = 1.0                     # s before the predictor has settled on the record
# the predictors' process noise, rad^2/s^2 per sample: one predictor's cost is rough (each value of the
# parameters times the gear play's impacts a little differently, and a mistimed impact is a large innovation);
# the mean over four predictors is smoother
PROCESS_NOISE = (5e-3, 1e-2, 2e-2, 4e-2)
# deg: the grid the play is sought on, the whole plausible range whatever the start.  Above the truth the
# replay's cost is flat and bumpy (on a record of the quiet balancer, per sample: 3.47 at 0.4 x the truth, 2.09
# at 0.9 x, 1.30 at the truth, 2.07 at 1.5 x, 2.04 at 2.2 x, a dip at 1.8 x), so a grid about the start found a
# false minimum: on 0.6-1.7 x the start, a start 2.5 x off settled on 1.78 x with a tight interval
GAP_GRID = np.geomspace(0.25, 15.0, 25)
GAP_REFINE = np.geomspace(0.9, 1.11, 9)      # then around the best (the grid's steps are 18.6 %)


def predictor_gains(p: Any, gyro_scale: float, sample_time: float) -> np.ndarray:
    """The steady-state Kalman gains (filter form, rows phi, phi_dot, theta, theta_dot, gyro bias; columns the
    gyro's and the tacho's innovation) of the linear model at upright (sim/models/nxt_linear.py), one per
    ``PROCESS_NOISE``: what corrects the nonlinear predictor after each sample."""
    import scipy.linalg

    from sim.models.nxt_linear import nxt_linear_model
    A, B = nxt_linear_model(p)
    block = np.zeros((5, 5))
    block[:4, :4] = A * sample_time
    block[:4, 4:] = B * sample_time
    F = np.eye(5)
    F[:4, :4] = scipy.linalg.expm(block)[:4, :4]
    C = np.zeros((2, 5))
    C[0, 1], C[0, 4] = gyro_scale * 180.0 / math.pi, 1.0
    C[1, 0], C[1, 2] = -180.0 / math.pi, 180.0 / math.pi
    noise = np.diag([0.5 ** 2 + 1 / 12, 1 / 12])           # the gyro's noise and rounding; the tacho's rounding
    gains = []
    for q in PROCESS_NOISE:
        P = scipy.linalg.solve_discrete_are(F.T, C.T, np.diag([1e-10, q, 1e-10, q, 1e-4]), noise)
        gains.append(P @ C.T @ np.linalg.inv(C @ P @ C.T + noise))
    return np.array(gains)


def fit_gear_play(rec: Recording, profile: RobotProfile, held_out: float = HELD_OUT) -> FitResult:
    """The gear play from a balancing run: the play with which the `nxt` physics best predicts the run.

    Prediction error: the physics (the profile's body, motor and friction) driven by the recorded PWM and
    corrected after each sample by the sensors (sim/kernels/replay_kernels.py ``balance_innovations``), so the
    unstable robot's replay stays on the record; the play is the value on a grid over its plausible range
    (0.25-15 deg, refined about the best) whose replay leaves the least unpredicted one sample ahead (a
    Cauchy loss: impacts a replay times a tick off are large and few).  A balancer crosses the play many
    times a second, so a play 20 % off predicts clearly worse (random:0: 2.4 x the cost).

    Not the body (M, L, Jphi), the wheel or Kt: fitted the same way they came out 10-30 % off on recordings
    made by the very model fitted, their fitted values predicting better than the true ones (13,100 against
    15,800: the predictor's bursts where its play state and the robot's part, not the model's accuracy, set
    the cost), and the gyro's scale cannot be told from a scaled body at all (docs/identification.md)."""
    if rec.kind != "balance_prbs":
        raise ParameterError("run", f"is a {rec.kind} experiment; the play's fit needs a balance_prbs run")
    rec.check_excited()
    from sim.kernels.replay_kernels import balance_innovations_many
    started = time.perf_counter()
    base = profile.params()
    power = rec.power((base.right_motor_strength, base.left_motor_strength))
    n = power.size
    burn = int(BURN_IN / rec.sample_time)
    fit_n = int(n * (1 - held_out))
    sign = float(profile.wiring.gyro_sign)
    gyro = sign * (rec.gyro_raw - np.nan_to_num(rec.gyro_offset, nan=float(np.nanmedian(rec.gyro_offset))))
    tacho = rec.tacho.astype(float)
    scale = float(profile.values["gyro_scale"])
    voc = float(open_circuit_mv(robot_constants(base), float(rec.battery_mv[0]), 0.0, 0.0))
    gains = predictor_gains(base, scale, rec.sample_time)
    start = max(float(profile.values["gap_deg"]), 0.5)     # (an ideal gearbox's 0 has no grid around it)
    schedule = rec.ticks(0.0)
    evaluations = [0]

    def innovations(gap: float) -> np.ndarray:
        evaluations[0] += 1
        out: np.ndarray = balance_innovations_many(robot_constants(base.with_changes(gap_deg=gap)), power,
                                                   schedule[0], schedule[1], voc, TICK, gyro, tacho, gains, scale)
        return out

    def loss_of(e: np.ndarray, window: slice) -> float:
        """The predictors' mean Cauchy loss over ``window`` of their innovations ``e``."""
        r = np.concatenate([e[:, window, 0].ravel() / GYRO_SIGMA, e[:, window, 1].ravel() / TACHO_SIGMA])
        return float(np.sum(CAUCHY ** 2 * np.log1p((r / CAUCHY) ** 2)) / gains.shape[0])

    def cost(gap: float) -> float:
        return loss_of(innovations(gap), slice(burn, fit_n))

    def at_phase(phase: float) -> float:
        nonlocal schedule
        schedule = rec.ticks(phase)
        return cost(start)
    phase = best_phase(at_phase)
    schedule = rec.ticks(phase)
    coarse = GAP_GRID
    coarse_costs = [cost(g) for g in coarse]
    at = int(np.argmin(coarse_costs))
    if at in (0, coarse.size - 1):
        # the replay's best at the edge of the range: a replay on a wrong body or motor leaning on the play
        # (random:8: 2.8 x the truth's play at the top of a wider range); the play is not pinned: keep the start
        return _not_pinned(rec, start, float(coarse[at]), time.perf_counter() - started, evaluations[0])
    best = float(coarse[at])
    fine = best * GAP_REFINE
    values = np.array([cost(g) for g in fine])
    best_at = int(np.argmin(values))
    gap = float(fine[best_at])
    at_gap, at_start = innovations(gap), innovations(start)       # each replayed once for all that follows
    r = at_gap[0, burn:fit_n]
    lo, hi = _interval(np.log(fine), values, values[best_at] / (fit_n - burn) / 2,
                       _lag1(np.concatenate([r[:, 0] / GYRO_SIGMA, r[:, 1] / TACHO_SIGMA])))
    gap_interval = (gap * math.exp(lo), gap * math.exp(hi))
    e_fit, e_start = at_gap[0], at_start[0]
    signals = {"gyro_rate": gyro, "tacho": tacho}
    windows = {"fit": slice(burn, fit_n), "held_out": slice(fit_n, n)}

    def nrmse(e: np.ndarray, where: str) -> dict[str, float]:
        w = windows[where]
        return {name: _nrmse(e[w, i], signals[name][w]) for i, name in enumerate(signals)}

    def loss(e: np.ndarray, where: str) -> float:
        w = windows[where]
        return loss_of(e, w) / (w.stop - w.start) / 2
    return FitResult("balance_prbs", rec.run_id, {"gap_deg": (gap, *gap_interval)}, {"gap_deg": start},
                     nrmse(e_fit, "fit"), nrmse(e_fit, "held_out"), time.perf_counter() - started, evaluations[0],
                     residuals={"gyro_rate": [float(v) for v in e_fit[:, 0]], "tacho": [float(v) for v in e_fit[:, 1]]},
                     fixed={"gyro_scale": scale, "Kb": base.Kb, "Kt": base.Kt, "M": base.M, "L": base.L,
                            "tick_phase_ms": phase * 1e3, "prediction": "one sample ahead",
                            "loss_per_sample": {"fit": loss(at_gap, "fit"), "held_out": loss(at_gap, "held_out"),
                                                "start_fit": loss(at_start, "fit"),
                                                "start_held_out": loss(at_start, "held_out")},
                            "start_nrmse": nrmse(e_start, "fit"), "start_held_out_nrmse": nrmse(e_start, "held_out")})


def _not_pinned(rec: Recording, start: float, edge: float, seconds: float, evaluations: int) -> FitResult:
    return FitResult("balance_prbs", rec.run_id, {"gap_deg": (start, math.nan, math.nan)}, {"gap_deg": start}, {},
                     {}, seconds, evaluations,
                     fixed={"not_pinned": f"the replay's best play ({edge:.2f} deg) lay at the edge of the range "
                                          f"searched ({GAP_GRID[0]:.2f}-{GAP_GRID[-1]:.0f} deg); "
                                          f"the start kept"})


def _interval(steps: np.ndarray, values: np.ndarray, per_sample: float, rho: float) -> tuple[float, float]:
    """An approximate 95 % interval (of the log of a value) from the cost on a grid about its best: a parabola
    through the points.  The wider of two: the statistical one (var ~ 2 / curvature x the mean loss per
    sample, widened for innovations that are not white, AR(1)) and the values whose parabola stays within
    twice the cost's own roughness (the points' scatter about it) of the minimum: those the run cannot tell
    apart.  (-inf, inf) when the points show no curvature."""
    coef = np.polyfit(steps, values, 2)
    curvature = 2 * coef[0]
    if curvature <= 0:
        return (-math.inf, math.inf)
    centre = -coef[1] / (2 * coef[0])
    roughness = float(np.std(values - np.polyval(coef, steps), ddof=3))
    half = max(1.96 * math.sqrt(2 * per_sample * (1 + rho) / (1 - rho) / curvature),
               math.sqrt(2 * 2 * roughness / curvature))
    best = steps[int(np.argmin(values))]
    return (min(centre, best) - half - best, max(centre, best) + half - best)
