"""Grey-box identification of the robot profile from recorded experiments (sim/excitation.py).

Output error on the nonlinear `nxt` physics itself (sim/drivetrain.py: gear play, dry friction, battery
sag), driven by the PWM the recording says the brick applied, with scipy's ``least_squares`` (trust
region, bounds, finite-difference Jacobian):

- **Motor test** (robot lying, wheels free): the motor side's angle replayed from rest
  (sim/replay_kernels.py ``lying_motor_angles``) against the tacho; fitted: Kt, Kb, the Coulomb friction,
  static / Coulomb, the gear play.  The wheels' inertia (m R^2 / 2) and the rotor's come from the profile:
  a free wheel's motion only fixes torques relative to inertia, so the wheel size must be right (the
  balancing fit finds R).  fm is kept (beside Kt Kb / Rm, 20x larger, it only moves Kb by ~1 %).
- **Balancing with a PRBS** (multiple shooting): the run cut into stretches of ``SEGMENT`` s, each replayed
  open loop from the state the sensors gave at its start (the body angle of each stretch a free parameter:
  the host's integrated angle drifts), against the gyro's counts and the tacho; fitted: M, L, Jphi, R and
  the gyro's scale.  The motor constants are the motor test's.

Each fit keeps the last ``HELD_OUT`` of the recording out of the fit and reports how well the fitted model
predicts it.  Intervals are from the Jacobian at the optimum (s^2 (J^T J)^-1, 95 %); the residuals are not
white (quantization, the play), so they are approximate.  Pure computation: arrays in, a result out.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from .drivetrain import lying_constants, open_circuit_mv, robot_constants
from .errors import ParameterError
from .nxt_io import TICK, max_motor_voltage
from .profile import Provenance, RobotProfile
from .replay_kernels import lying_motor_angles

HELD_OUT = 0.2                  # the last fifth of a recording is kept out of the fit and predicted
SPEED_WINDOW = 3                # samples over which the motor test's speed is compared
SEGMENT = 0.3                   # s: a balancing stretch replayed open loop (~3 time constants of the fall)
MIN_EXCITATION_RMS = 0.05       # V: below this a recording carries too little to fit


@dataclass(frozen=True)
class Recording:
    """What a fit needs of a run: per sample, the sensors and the command (the state records' fields)."""

    sample_time: float
    gyro_raw: np.ndarray
    gyro_offset: np.ndarray
    tacho: np.ndarray               # whole degrees
    volts: np.ndarray               # the PWM's volts (the brick's command)
    battery_mv: np.ndarray
    excitation: np.ndarray
    read_to_write: float            # s: median, when the motor telegram lands after the read
    kind: str                       # motor_test | balance_prbs
    run_id: str = ""

    @classmethod
    def from_states(cls, states: list[dict[str, Any]], sample_time: float, kind: str, run_id: str = "") -> Recording:
        if len(states) < 50:
            raise ParameterError("run", f"has {len(states)} samples; a fit needs a recorded experiment of >= 50")
        for name in ("gyro_raw", "tacho_deg", "volts", "battery_mv"):
            if any(s.get(name) is None for s in states):
                raise ParameterError("run", f"has samples without {name}: a fit needs an NXT plant's run "
                                            f"(emulated or real)")

        def col(name: str, default: float = 0.0) -> np.ndarray:
            return np.array([default if s.get(name) is None else float(s[name]) for s in states])
        rtw = [s["read_to_write"] for s in states if s.get("read_to_write") is not None]
        return cls(sample_time, col("gyro_raw"), col("gyro_offset", math.nan), col("tacho_deg"), col("volts"),
                   col("battery_mv"), col("excitation"), float(np.median(rtw)) if rtw else 0.002, kind, run_id)

    def power(self) -> np.ndarray:
        """The whole-percent PWM the brick applied (the volts were power/100 x V_max of the battery read)."""
        vmax = np.array([max_motor_voltage(b) for b in self.battery_mv])
        power: np.ndarray = np.round(self.volts / vmax * 100.0)
        return power

    def check_excited(self) -> None:
        rms = float(np.sqrt(np.mean(self.excitation ** 2)))
        if rms < MIN_EXCITATION_RMS:
            raise ParameterError("run", f"carries no excitation (rms {rms:.3f} V < {MIN_EXCITATION_RMS} V): fit a "
                                        f"recorded experiment (POST /api/robot/experiments)")

    @property
    def delay_ticks(self) -> int:
        return int(math.ceil(self.read_to_write / TICK - 1e-9))

    @property
    def sub(self) -> int:
        return max(1, int(round(self.sample_time / TICK)))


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
                "parameters": {k: {"value": v, "interval": [lo, hi], "start": self.start[k]}
                               for k, (v, lo, hi) in self.parameters.items()},
                "nrmse": self.nrmse, "held_out_nrmse": self.held_out_nrmse, "seconds": self.seconds,
                "evaluations": self.evaluations, "fixed": self.fixed, "residuals": self.residuals}

    def applied_to(self, profile: RobotProfile) -> RobotProfile:
        """The profile with the fitted values, each marked identified from this run with its interval."""
        return profile.with_entries({name: (value, Provenance("identified", f"{self.kind} fit", self.run_id or None,
                                                              (lo, hi)))
                                     for name, (value, lo, hi) in self.parameters.items()})


def _intervals(result: Any, names: list[str], scale: np.ndarray) -> dict[str, tuple[float, float, float]]:
    """95 % intervals from the Jacobian, widened for residuals that are not independent: the variance times
    (1 + rho) / (1 - rho), rho the residuals' lag-1 autocorrelation (an AR(1) effective sample size)."""
    J = result.jac
    dof = max(1, J.shape[0] - J.shape[1])
    r = result.fun
    rho = float(np.clip(np.corrcoef(r[1:], r[:-1])[0, 1], 0.0, 0.99)) if r.size > 2 and np.std(r) > 0 else 0.0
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
    the mechanical time constant is J Rm / (Kt Kb) ~ 2 ms, under the sample time, so the torque scale does
    not show; the friction in N m is reported at the profile's Kt (its error follows Kt's).  Not the gear
    play: the motor side crossing it only loses a wheel's inertia for a moment, which the same 2 ms hide
    (replays of a test with the play 0, the true 3.6 deg and 8 deg differed by 0.01 deg rms); the balancing
    controller's own search finds it on every balancing run (``controller_found``)."""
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

    def residual(z: np.ndarray, stop: int) -> np.ndarray:
        kb, coulomb_volts, ratio = z * scale
        coulomb = coulomb_volts / volts_per_nm
        p = base.with_changes(Kb=kb, coulomb=coulomb, static=coulomb * ratio)
        evaluations[0] += 1
        # continuous angles: a floor would leave the fit no slope to follow
        a = lying_motor_angles(lying_constants(p), power, rec.delay_ticks, rec.sub, voc, TICK)
        s = (a[SPEED_WINDOW:] - a[:-SPEED_WINDOW]) / (SPEED_WINDOW * rec.sample_time)
        out: np.ndarray = np.radians(s[:stop] - speed[:stop])
        return out

    cut = fit_n - SPEED_WINDOW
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
                            "gap_deg": base.gap_deg})
