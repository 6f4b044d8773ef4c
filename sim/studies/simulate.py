"""Closed-loop simulation: continuous PID on a continuous plant, and the
discrete PID on a sampled (ZOH) nonlinear plant.

The error is e = r - phi with r = 0 (upright), as in eq. (49).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from sim.control.balance import BalanceDesign
from sim.control.controllers import BalanceController, DiscretePID
from sim.control.drive import DriveLimits, Driver, DriveSetup
from sim.control.gains import ContinuousGains, DiscreteGains
from sim.errors import ParameterError
from sim.kernels.batch_kernel import closed_loop_rhs, run_continuous
from sim.models.discretize import check_sample_time
from sim.physics.dynamics import FULL_U, FULL_V, REDUCED, full_constants, reduced_constants
from sim.physics.nxt_io import volts_available
from sim.physics.params import LinearReducedModel, PhysicalParams
from sim.physics.plants import NxtPlant, Reading, SimPlant
from sim.studies.metrics import response_metrics

DEFAULT_FALL_LIMIT = math.radians(45.0)   # rad: past this the NXT body is on the floor
MAX_DURATION = 600.0


@dataclass
class Disturbance:
    """A push: the body rate jumps by ``phi_dot_change`` rad/s at time ``at``."""

    at: float
    phi_dot_change: float


@dataclass
class Trajectory:
    t: np.ndarray            # s
    phi: np.ndarray          # rad, true
    phi_dot: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    u: np.ndarray            # controller output (after the limit)
    fell: bool
    fell_at: float | None
    sample_t: np.ndarray | None = None     # discrete loops: sample instants
    sample_u: np.ndarray | None = None
    sample_phi_measured: np.ndarray | None = None
    metrics: dict[str, Any] = field(default_factory=dict)

    def as_dict(self, max_points: int = 2000) -> dict[str, Any]:
        step = max(1, len(self.t) // max_points)
        out: dict[str, Any] = {k: getattr(self, k)[::step].tolist()
                               for k in ("t", "phi", "phi_dot", "theta", "theta_dot", "u")}
        out.update({"fell": self.fell, "fell_at": self.fell_at, "metrics": self.metrics})
        if self.sample_t is not None and self.sample_u is not None and self.sample_phi_measured is not None:
            out["samples"] = {"t": self.sample_t.tolist(), "u": self.sample_u.tolist(),
                              "phi_measured": self.sample_phi_measured.tolist()}
        return out


def check_duration(duration: float) -> float:
    if not isinstance(duration, (int, float)) or not math.isfinite(duration) or not 0 < duration <= MAX_DURATION:
        raise ParameterError("duration", f"must be within (0, {MAX_DURATION}] s; got {duration!r}")
    return float(duration)


def check_initial_angle(phi0: float, field_name: str = "phi0") -> float:
    if not isinstance(phi0, (int, float)) or not math.isfinite(phi0) or abs(phi0) >= math.pi / 2:
        raise ParameterError(field_name, f"must be a finite angle with |{field_name}| < pi/2 rad; got {phi0!r}")
    return float(phi0)


def check_limit(u_limit: float | None) -> float | None:
    if u_limit is None:
        return None
    if not isinstance(u_limit, (int, float)) or not math.isfinite(u_limit) or u_limit <= 0:
        raise ParameterError("u_limit", f"must be a positive number or omitted; got {u_limit!r}")
    return float(u_limit)


# --------------------------------------------------------------------------- sampled loop
def simulate_sampled(plant: SimPlant, gains: DiscreteGains, sample_time: float, duration: float, *,
                     phi0: float = 0.01, phi_dot0: float = 0.0, u_limit: float | None = None,
                     disturbance: Disturbance | None = None,
                     fall_limit: float = DEFAULT_FALL_LIMIT) -> Trajectory:
    """The discrete law (68) on a plant from sim/physics/plants.py, read -> update -> write each T0.

    The plant is integrated between samples with its fixed inner step; the
    command is held in between (ZOH).  Records the true state at every inner
    step and the controller's view at every sample.
    """
    controller = DiscretePID(gains, check_limit(u_limit))
    return _sampled_loop(plant, lambda r: controller.step(-r.phi), sample_time, duration, phi0, phi_dot0,
                         disturbance, fall_limit)


def simulate_balance(plant: SimPlant, design: BalanceDesign, duration: float, *, phi0: float = 0.01,
                     phi_dot0: float = 0.0, u_limit: float | None = None, disturbance: Disturbance | None = None,
                     fall_limit: float = DEFAULT_FALL_LIMIT, drive: DriveSetup | None = None) -> Trajectory:
    """The balancing controller (sim/control/balance.py) on a plant at the design's sample time; its output is
    volts, so the plant must take volts (the `nxt` fidelity with input_mode volts).  With ``drive`` the yaw
    loop holds the heading as a run's does (sim/control/drive.py; no drive command: the references stay at zero)."""
    if getattr(plant, "input_mode", None) != "volts":
        raise ParameterError("input_mode", "the balancing controller outputs volts: use the nxt plant with "
                                           "input_mode volts")
    controller = BalanceController(design, check_limit(u_limit))
    controller.reset(phi0)
    T = design.gains.sample_time
    steer = None
    if drive is not None:
        driver = Driver(drive, DriveLimits(), T)

        def steer(r: Reading, u: float) -> float:
            return driver.steer(r.heading, u, volts_available(r.battery_mv))
    return _sampled_loop(plant, lambda r: controller.step(r.phi, r.phi_dot, r.theta, r.battery_mv), T,
                         duration, phi0, phi_dot0, disturbance, fall_limit, steer)


def _sampled_loop(plant: SimPlant, law: Callable[[Reading], float], sample_time: float, duration: float,
                  phi0: float, phi_dot0: float, disturbance: Disturbance | None, fall_limit: float,
                  steer: Callable[[Reading, float], float] | None = None) -> Trajectory:
    T = check_sample_time(sample_time)
    duration = check_duration(duration)
    check_initial_angle(phi0)
    plant.reset(phi0, phi_dot0)
    n = int(round(duration / T))
    sub = max(1, int(round(T / plant.inner_step)))
    size = n * sub + 1
    xs = np.empty((size, 4))
    us = np.zeros(size)
    ts = np.empty(size)
    s_t, s_u, s_phi = np.empty(n), np.empty(n), np.empty(n)
    xs[0], ts[0] = plant.x, 0.0
    fell_at = None
    row = 0
    pushed = disturbance is None
    for k in range(n):
        if disturbance is not None and not pushed and k * T >= disturbance.at - 1e-12:
            plant.push(disturbance.phi_dot_change)
            pushed = True
        reading = plant.read()
        u = law(reading)
        if steer is not None and isinstance(plant, NxtPlant):
            plant.write(u, steer=steer(reading, u))
        else:
            plant.write(u)
        s_t[k], s_u[k], s_phi[k] = k * T, u, reading.phi
        for _ in range(sub):
            plant.advance(plant.inner_step)
            row += 1
            xs[row], ts[row], us[row] = plant.x, plant.t, u
        us[row - sub] = u
        phi_now = plant.x[0]
        if not math.isfinite(phi_now) or abs(phi_now) > fall_limit:
            fell_at = float(plant.t)
            n = k + 1
            break
    xs, ts, us = xs[:row + 1], ts[:row + 1], us[:row + 1]
    traj = Trajectory(ts, xs[:, 0], xs[:, 1], xs[:, 2], xs[:, 3], us, fell_at is not None, fell_at,
                      s_t[:n], s_u[:n], s_phi[:n])
    traj.metrics = response_metrics(ts, xs[:, 0], s_u[:n], xs[:, 2], traj.fell)
    return traj


# --------------------------------------------------------------------------- continuous loop
class ContinuousLoop(NamedTuple):
    """What the compiled continuous loop needs: plant kind and constants (sim/physics/dynamics.py), gains, limit."""

    kind: int
    constants: np.ndarray
    kp: float
    ki: float
    kd: float
    limit: float          # <= 0: none

    def rhs(self, x: np.ndarray) -> np.ndarray:
        """dx/dt of x = [phi, phi_dot, theta, theta_dot, xi]."""
        return closed_loop_rhs(self.kind, self.constants, self.kp, self.ki, self.kd, self.limit,
                               np.asarray(x, dtype=np.float64))


def continuous_closed_loop(fidelity: str, gains: ContinuousGains, *, model: LinearReducedModel | None = None,
                           params: PhysicalParams | None = None, input_mode: str = "v",
                           u_limit: float | None = None) -> ContinuousLoop:
    """The continuous PID (55)-(56) around a plant, as the compiled kernel runs it.

    ``.rhs(x)`` evaluates the very equations the kernel integrates, so any other integrator
    (scipy, python-control) can be compared with ours on the same model.
    """
    if input_mode not in ("v", "u") or (fidelity == "reduced" and input_mode != "v"):
        raise ParameterError("input_mode", f"must be v (or u on the full plant); got {input_mode!r}")
    if fidelity == "reduced":
        if model is None:
            raise ParameterError("model", "the reduced plant needs a model")
        kind, p = REDUCED, reduced_constants(model)
    elif fidelity == "full":
        if params is None:
            raise ParameterError("model", "the full plant needs physical parameters (preset table1)")
        kind, p = (FULL_V if input_mode == "v" else FULL_U), full_constants(params)
    else:
        raise ParameterError("fidelity", f"continuous loops run on reduced or full; got {fidelity!r}")
    lim = -1.0 if u_limit is None else float(u_limit)
    return ContinuousLoop(kind, p, float(gains.kp), float(gains.ki), float(gains.kd), lim)


RK4_STEP_BOUND = 1.0      # |lambda| h kept at or below this: well inside RK4's stability region (~2.8)


def stable_substeps(loop: ContinuousLoop, step: float) -> int:
    """Inner RK4 steps per recorded step so that the fastest mode of the linearized loop is resolved.

    A PID output fed in as the force u (input_mode u) makes the loop stiff: with the paper's
    gains its fastest pole is near -6e4 1/s, and RK4 at 1 ms diverges in one step, which
    would report a numerical blow-up as a fall.  The Jacobian at upright tells how fine to go.
    """
    eps = 1e-7
    jac = np.empty((5, 5))
    for j in range(5):
        d = np.zeros(5)
        d[j] = eps
        jac[:, j] = (loop.rhs(d) - loop.rhs(-d)) / (2 * eps)
    fastest = float(np.max(np.abs(np.linalg.eigvals(jac))))
    if not math.isfinite(fastest):
        raise ParameterError("gains", "the linearized closed loop is not finite")
    return max(1, math.ceil(fastest * step / RK4_STEP_BOUND))


def simulate_continuous(fidelity: str, gains: ContinuousGains, duration: float, *,
                        model: LinearReducedModel | None = None, params: PhysicalParams | None = None,
                        input_mode: str = "v", phi0: float = 0.01, phi_dot0: float = 0.0,
                        u_limit: float | None = None, step: float = 1e-3,
                        fall_limit: float = DEFAULT_FALL_LIMIT) -> Trajectory:
    """Continuous PID on the continuous plant (reduced (27) or full (17)), RK4 at ``step``."""
    duration = check_duration(duration)
    check_initial_angle(phi0)
    if fidelity == "reduced" and model is None:
        raise ParameterError("model", "the reduced plant needs a model")
    if fidelity == "full" and params is None:
        raise ParameterError("model", "the full plant needs physical parameters (preset table1)")
    loop = continuous_closed_loop(fidelity, gains, model=model, params=params, input_mode=input_mode,
                                  u_limit=check_limit(u_limit))
    steps = int(round(duration / step))
    arr, done = run_continuous(loop.kind, loop.constants, loop.kp, loop.ki, loop.kd, loop.limit,
                               np.array([phi0, phi_dot0, 0.0, 0.0, 0.0]), float(step),
                               stable_substeps(loop, step), steps, float(fall_limit))
    t = np.arange(len(arr)) * step
    u = -gains.kp * arr[:, 0] - gains.kd * arr[:, 1] + arr[:, 4]     # (56) with e = -phi
    if u_limit is not None:
        u = np.clip(u, -u_limit, u_limit)
    fell = bool(done < steps or not np.isfinite(arr[-1, 0]))
    traj = Trajectory(t, arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], u, fell, float(t[-1]) if fell else None)
    traj.metrics = response_metrics(t, arr[:, 0], u, arr[:, 2], fell)
    return traj
