"""Closed-loop simulation: continuous PID on a continuous plant, and the
discrete PID on a sampled (ZOH) nonlinear plant.

The error is e = r - phi with r = 0 (upright), as in eq. (49).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .controllers import ContinuousPID, DiscretePID
from .design import ContinuousGains, DiscreteGains
from .discretize import check_sample_time
from .errors import ParameterError
from .metrics import response_metrics
from .params import LinearReducedModel, PhysicalParams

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
    metrics: dict = field(default_factory=dict)

    def as_dict(self, max_points: int = 2000) -> dict:
        step = max(1, len(self.t) // max_points)
        out = {k: getattr(self, k)[::step].tolist() for k in ("t", "phi", "phi_dot", "theta", "theta_dot", "u")}
        out.update({"fell": self.fell, "fell_at": self.fell_at, "metrics": self.metrics})
        if self.sample_t is not None:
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
def simulate_sampled(plant, gains: DiscreteGains, sample_time: float, duration: float, *,
                     phi0: float = 0.01, phi_dot0: float = 0.0, u_limit: float | None = None,
                     disturbance: Disturbance | None = None,
                     fall_limit: float = DEFAULT_FALL_LIMIT) -> Trajectory:
    """The discrete law (68) on a plant from sim/plants.py, read -> update -> write each T0.

    The plant is integrated between samples with its fixed inner step; the
    command is held in between (ZOH).  Records the true state at every inner
    step and the controller's view at every sample.
    """
    T = check_sample_time(sample_time)
    duration = check_duration(duration)
    check_initial_angle(phi0)
    controller = DiscretePID(gains, check_limit(u_limit))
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
        if not pushed and k * T >= disturbance.at - 1e-12:
            plant.push(disturbance.phi_dot_change)
            pushed = True
        reading = plant.read()
        u = controller.step(-reading.phi)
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
def continuous_closed_loop_rhs(fidelity: str, gains: ContinuousGains, *, model: LinearReducedModel | None = None,
                               params: PhysicalParams | None = None, input_mode: str = "v",
                               u_limit: float | None = None):
    """f(x) -> dx for the continuous PID (55)-(56) around a plant; also u(x).

    State: reduced [phi, phi_dot, theta, theta_dot, xi]; full the same.  Plain
    floats and tuples: this runs 12,000 times per simulated 3 s at 1 ms.
    """
    pid = ContinuousPID(gains, u_limit)
    kp, ki, kd = gains.kp, gains.ki, gains.kd
    lim = u_limit
    sin, cos = math.sin, math.cos

    def control(phi, phi_dot, xi):
        e, e_dot = -phi, -phi_dot
        raw = kp * e + xi + kd * e_dot
        u = raw if lim is None else min(max(raw, -lim), lim)
        xi_rate = ki * e
        if lim is not None and abs(raw) > lim and raw * ki * e > 0:
            xi_rate = 0.0
        return u, xi_rate

    if fidelity == "reduced":
        a21, b2 = model.a21, model.b2

        def rhs(x):
            phi, phi_dot, _th, th_dot, xi = x
            v, xi_rate = control(phi, phi_dot, xi)
            return (phi_dot, a21 * sin(phi) + b2 * cos(phi) * v, th_dot, v, xi_rate)
    elif fidelity == "full":
        p = params
        a, b, c, mgl = p.wheel_inertia_term, p.body_inertia_term, p.coupling, p.M * p.g * p.L

        def rhs(x):
            phi, phi_dot, _th, th_dot, xi = x
            cmd, xi_rate = control(phi, phi_dot, xi)
            s, co = sin(phi), cos(phi)
            if input_mode == "v":   # decoupling law (24)
                u = (a - (c * co) ** 2 / b) * cmd - c * s * phi_dot**2 + c * mgl * s * co / b
            else:
                u = cmd
            delta = a * b - (c * co) ** 2
            forcing = u + c * phi_dot**2 * s
            th_dd = (b * forcing - c * co * mgl * s) / delta
            phi_dd = (-c * co * forcing + mgl * s * a) / delta
            return (phi_dot, phi_dd, th_dot, th_dd, xi_rate)
    else:
        raise ParameterError("fidelity", f"continuous loops run on reduced or full; got {fidelity!r}")

    def output(x):
        return control(x[0], x[1], x[4])[0]

    rhs.pid = pid
    return rhs, output


def integrate_rk4(rhs, x0: tuple, h: float, steps: int, fall_limit: float | None = None):
    """Fixed-step RK4 on tuples; returns (states list, steps done)."""
    out = [x0]
    x = x0
    half = 0.5 * h
    sixth = h / 6.0
    for i in range(steps):
        k1 = rhs(x)
        k2 = rhs(tuple(xi + half * d for xi, d in zip(x, k1)))
        k3 = rhs(tuple(xi + half * d for xi, d in zip(x, k2)))
        k4 = rhs(tuple(xi + h * d for xi, d in zip(x, k3)))
        x = tuple(xi + sixth * (d1 + 2 * d2 + 2 * d3 + d4) for xi, d1, d2, d3, d4 in zip(x, k1, k2, k3, k4))
        out.append(x)
        if fall_limit is not None and not abs(x[0]) <= fall_limit:
            return out, i + 1
    return out, steps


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
    rhs, output = continuous_closed_loop_rhs(fidelity, gains, model=model, params=params,
                                             input_mode=input_mode, u_limit=check_limit(u_limit))
    steps = int(round(duration / step))
    states, done = integrate_rk4(rhs, (phi0, phi_dot0, 0.0, 0.0, 0.0), step, steps, fall_limit)
    arr = np.array(states)
    t = np.arange(len(states)) * step
    u = np.array([output(x) for x in states])
    fell = done < steps or not np.isfinite(arr[-1, 0])
    traj = Trajectory(t, arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], u, fell, float(t[-1]) if fell else None)
    traj.metrics = response_metrics(t, arr[:, 0], u, arr[:, 2], fell)
    return traj
