"""The balancing controller: state feedback on body and wheels, designed on the `nxt` plant that runs.

The paper's PID acts on phi alone; on the `nxt` physics the wheels then run away
until the motors saturate (architecture notes, "On the floor").  Every NXT
balancer that works (NXTway-GS, HTWay) feeds back the wheels too.  This module
designs that controller on the model of the plant the loop drives (docs/balance.md):

1. ``nxt_linear_model``: the full model with both DC motors (sim/dynamics.py,
   ``nxt_accelerations``) linearized at upright; state x = [phi, phi_dot, theta,
   theta_dot], input the motor voltage V (both wheels).
2. ``discretize_with_delay``: exact ZOH at T0 with the link's input delay d
   (the command reaches the motors d seconds after the sensors are read): the
   past commands become states.
3. ``augment``: plus xi, the integral of theta (keeps the robot in place).
4. ``design_lqr`` (python-control ``dlqr``) or ``design_poles`` (python-control
   ``place``, every closed-loop pole): K with u(k) = -K z(k).

The law runs on what the host measures: phi and phi_dot from the gyro and theta
from the tacho, but no usable theta_dot: the tacho counts whole degrees, and 1 deg
per 10 ms is 1.7 rad/s of quantization.  Differencing it (low-passed or not, as
NXTway-GS does at 4 ms on the brick) leaves a loop that is linearly unstable at
10 ms: its Nyquist-rate mode grows by 1.25 a sample, and on the `nxt` physics it
shows as a +-8 V chatter that only saturation bounds (measured: 59 % of samples at
the limit).  So the state comes from a steady-state Kalman filter on the same
delayed model (python-control ``dlqe``), in current-estimator form: the reading of
sample k corrects the prediction before u(k) is computed.  ``closed_loop_matrix``
builds the loop that runs (plant, delay, integral, estimator); by the separation
principle its poles are the controller's and the estimator's, which tests check.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .dynamics import nxt_constants
from .errors import DesignError, ParameterError
from .params import PhysicalParams
from .poles import PoleInput, as_complex_list, check_conjugate_pairs

Matrix = NDArray[np.float64]

STATE = ("phi", "phi_dot", "theta", "theta_dot")
DEFAULT_SAMPLE_TIME = 0.01          # s: a USB host cycle (five telegrams at one per ms fit inside)
DEFAULT_DELAY = 0.003               # s: sensors read -> motor command applied (2-3 telegrams at 1 per ms)
# estimator noise (standard deviations): process = unmodelled accelerations; sensors = gyro-integrated
# phi, the gyro's +-0.5 count (deg/s), a whole-degree tacho (1 deg / sqrt 12)
DEFAULT_NOISE = {"acceleration": 2.0, "phi": 0.002, "phi_dot": math.radians(0.5),
                 "theta": math.radians(1) / math.sqrt(12)}
# LQR weights after NXTway-GS (Q = diag(1, 6e5, 1, 1, 4e2) on [theta, psi, theta_dot, psi_dot, int theta],
# R = 1e3 per wheel), in this module's state order, one input driving both wheels: R = 2e3.
DEFAULT_Q = {"phi": 6e5, "phi_dot": 1.0, "theta": 1.0, "theta_dot": 1.0, "theta_integral": 4e2}
DEFAULT_R = 2e3
OFFSET_TRACKING_TIME_CONSTANT = 4.0   # s: YY's gyro drift filter, a = 0.999 per 4 ms


def offset_tracking_alpha(sample_time: float) -> float:
    """The slow low-pass of the gyro offset that working balancers run (offset <- a offset + (1 - a) raw),
    at this sample time with NXTway-GS's time constant."""
    return float(0.999 ** (sample_time / 0.004))


@dataclass(frozen=True)
class DelayedModel:
    """x(k+1) = Phi x(k) + Gamma0 u(k - l + 1) + Gamma1 u(k - l): ZOH with an input delay (l - 1) T + tau."""

    Phi: Matrix
    Gamma0: Matrix
    Gamma1: Matrix
    lag: int                # l: how many past commands the state needs (0: no delay)
    sample_time: float
    delay: float


@dataclass(frozen=True)
class BalanceGains:
    """u(k) = -(k_phi phi + k_phi_dot phi_dot + k_theta theta + k_theta_dot theta_dot + k_i xi
    + sum_j k_u[j] u(k-1-j)), volts; xi(k+1) = xi(k) + T0 theta(k)."""

    k_phi: float
    k_phi_dot: float
    k_theta: float
    k_theta_dot: float
    k_i: float
    k_u: tuple[float, ...] = ()
    sample_time: float = DEFAULT_SAMPLE_TIME
    delay: float = DEFAULT_DELAY

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"k_phi": self.k_phi, "k_phi_dot": self.k_phi_dot, "k_theta": self.k_theta,
                               "k_theta_dot": self.k_theta_dot, "k_i": self.k_i}
        out.update({f"k_u{j + 1}": v for j, v in enumerate(self.k_u)})
        return out

    def law_vector(self) -> Matrix:
        """K as sim/laws.py's ``balance_law`` takes it: [k_phi, k_phi_dot, k_theta, k_theta_dot, k_i, k_u1, ...]."""
        return np.array([self.k_phi, self.k_phi_dot, self.k_theta, self.k_theta_dot, self.k_i, *self.k_u],
                        dtype=np.float64)

    def vector(self) -> Matrix:
        """K in the order of ``augment``'s state: [phi, phi_dot, theta, theta_dot, xi, u(k-l) .. u(k-1)]."""
        return np.array([self.k_phi, self.k_phi_dot, self.k_theta, self.k_theta_dot, self.k_i,
                         *reversed(self.k_u)], dtype=np.float64)


@dataclass(frozen=True)
class Estimator:
    """x_hat(k|k) = x_pred + M (y(k) - C x_pred), x_pred(k+1) = Phi x_hat(k|k) + Gamma0 u(k-l+1) + Gamma1 u(k-l);
    y = [phi, phi_dot, theta] (what the gyro and tacho give)."""

    model: DelayedModel
    M: Matrix                                    # 4 x 3 current-estimator gain
    poles: list[complex]


@dataclass
class BalanceDesign:
    gains: BalanceGains
    estimator: Estimator
    method: str                                  # lqr | poles
    desired_poles: list[complex] | None
    design_poles: list[complex]                  # controller poles on the model (full state known)
    closed_loop_poles: list[complex]             # the loop that runs: controller and estimator
    stable: bool
    weights: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        def pairs(ps: list[complex] | None) -> list[list[float]] | None:
            return None if ps is None else [[p.real, p.imag] for p in ps]
        return {"kind": "balance", "method": self.method, **self.gains.as_dict(),
                "sample_time": self.gains.sample_time, "delay": self.gains.delay,
                "estimator_poles": pairs(self.estimator.poles), "desired_poles": pairs(self.desired_poles),
                "design_poles": pairs(self.design_poles), "closed_loop_poles": pairs(self.closed_loop_poles),
                "max_pole_magnitude": max(abs(p) for p in self.closed_loop_poles), "stable": self.stable,
                "weights": self.weights}


# --------------------------------------------------------------------------- model
def nxt_linear_model(p: PhysicalParams) -> tuple[Matrix, Matrix]:
    """(A, B) of the motor-driven model at upright, x = [phi, phi_dot, theta, theta_dot], u = V.

    At phi = 0 the mass matrix E = [[a + 2n^2Jm, c - 2n^2Jm], [c - 2n^2Jm, b + 2n^2Jm]] acts on
    [theta_ddot, phi_ddot]; the right-hand side is linear: [2 alpha V - 2(beta + fw) theta_dot
    + 2 beta phi_dot, -2 alpha V + 2 beta theta_dot - 2 beta phi_dot + M g L phi]
    (the centripetal term c phi_dot^2 sin(phi) is second order).  docs/balance.md, eq. (B1)-(B3).
    """
    a, b, c, mgl, jm2, alpha, beta, fw = (float(v) for v in nxt_constants(p))
    inverse = np.linalg.inv(np.array([[a + jm2, c - jm2], [c - jm2, b + jm2]]))
    by_phi = inverse @ [0.0, mgl]
    by_phi_dot = inverse @ [2 * beta, -2 * beta]
    by_theta_dot = inverse @ [-2 * (beta + fw), 2 * beta]
    by_volts = inverse @ [2 * alpha, -2 * alpha]
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1] = [by_phi[1], by_phi_dot[1], 0.0, by_theta_dot[1]]       # phi_ddot row
    A[3] = [by_phi[0], by_phi_dot[0], 0.0, by_theta_dot[0]]       # theta_ddot row
    B = np.array([[0.0], [by_volts[1]], [0.0], [by_volts[0]]])
    return A, B


def _zoh(A: Matrix, B: Matrix, t: float) -> tuple[Matrix, Matrix]:
    """(e^(A t), integral_0^t e^(A s) ds B) from one matrix exponential."""
    import scipy.linalg
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * t)
    return E[:n, :n], E[:n, n:]


def discretize_with_delay(A: Matrix, B: Matrix, sample_time: float, delay: float) -> DelayedModel:
    """Exact ZOH with an input delay (Astrom & Wittenmark, sec. 2.3): d = (l - 1) T + tau, 0 < tau <= T,
    Phi = e^(AT), Gamma0 = int_0^(T - tau) e^(As) ds B, Gamma1 = e^(A(T - tau)) int_0^tau e^(As) ds B."""
    if not (math.isfinite(sample_time) and sample_time > 0):
        raise ParameterError("sample_time", f"must be a positive number of seconds; got {sample_time!r}")
    if not (math.isfinite(delay) and 0 <= delay <= 5 * sample_time):
        raise ParameterError("delay", f"must be within [0, 5 sample times] = [0, {5 * sample_time:g}] s; "
                                      f"got {delay!r}")
    Phi, Gamma = _zoh(A, B, sample_time)
    if delay == 0:
        return DelayedModel(Phi, Gamma, np.zeros_like(Gamma), 0, sample_time, 0.0)
    lag = math.ceil(delay / sample_time - 1e-12)
    tau = delay - (lag - 1) * sample_time
    early, gamma0 = _zoh(A, B, sample_time - tau)
    _, gamma_tau = _zoh(A, B, tau)
    return DelayedModel(Phi, gamma0, early @ gamma_tau, lag, sample_time, delay)


def augment(model: DelayedModel, history: int | None = None) -> tuple[Matrix, Matrix]:
    """z(k+1) = Pa z(k) + Ga u(k), z = [x (4), xi, u(k-H), ..., u(k-1)], xi(k+1) = xi(k) + T theta(k).

    H = ``history`` past commands (at least the model's lag l; more when a law uses older ones).
    """
    lag, T = model.lag, model.sample_time
    H = lag if history is None else history
    if H < lag:
        raise ParameterError("history", f"must be at least the delay's {lag} sample(s); got {H}")
    n = 5 + H
    Pa = np.zeros((n, n))
    Ga = np.zeros((n, 1))
    Pa[:4, :4] = model.Phi
    Pa[4, 2], Pa[4, 4] = T, 1.0

    def command(age: int) -> tuple[Matrix, int] | tuple[Matrix, None]:
        """Where u(k - age) sits: a column of Pa (age >= 1) or Ga (age 0)."""
        return (Pa, 5 + H - age) if age >= 1 else (Ga, None)

    for gamma, age in ((model.Gamma0, lag - 1 if lag else 0), (model.Gamma1, lag)):
        if lag == 0 and gamma is model.Gamma1:
            continue
        target, column = command(age)
        if column is None:
            target[:4] += gamma
        else:
            target[:4, column:column + 1] += gamma
    for j in range(5, n - 1):                      # the command history shifts by one
        Pa[j, j + 1] = 1.0
    if H:
        Ga[n - 1, 0] = 1.0                         # u(k) becomes u(k-1)
    return Pa, Ga


# --------------------------------------------------------------------------- design
MEASURED = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])   # y = C x


def _gains_from_vector(K: Matrix, model: DelayedModel) -> BalanceGains:
    k = [float(v) for v in np.ravel(K)]
    if not all(math.isfinite(v) for v in k):
        raise DesignError("gains", "came out non-finite: the request is numerically singular")
    history = tuple(reversed(k[5:]))               # k_u[0] multiplies u(k-1)
    return BalanceGains(k[0], k[1], k[2], k[3], k[4], history, model.sample_time, model.delay)


def design_estimator(model: DelayedModel, noise: dict[str, float] | None = None) -> Estimator:
    """Steady-state Kalman filter (python-control ``dlqe``) for x from y = [phi, phi_dot, theta];
    the delayed commands are known, so only the 4 plant states are estimated."""
    import control
    sd = {**DEFAULT_NOISE, **(noise or {})}
    for name, value in sd.items():
        if name not in DEFAULT_NOISE:
            raise ParameterError("noise", f"unknown entry {name!r}; entries are {', '.join(DEFAULT_NOISE)}")
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f"noise.{name}", f"must be a finite number > 0; got {value!r}")
    T = model.sample_time
    G = np.array([[0.5 * T * T, 0.0], [T, 0.0], [0.0, 0.5 * T * T], [0.0, T]])   # accelerations held a sample
    QN = np.eye(2) * sd["acceleration"] ** 2
    RN = np.diag([sd["phi"] ** 2, sd["phi_dot"] ** 2, sd["theta"] ** 2])
    _L, P, _E = control.dlqe(model.Phi, G, MEASURED, QN, RN)
    M = P @ MEASURED.T @ np.linalg.inv(MEASURED @ P @ MEASURED.T + RN)            # current form
    poles = [complex(z) for z in np.linalg.eigvals(model.Phi @ (np.eye(4) - M @ MEASURED))]
    return Estimator(model, M, poles)


def design_lqr(p: PhysicalParams, sample_time: float = DEFAULT_SAMPLE_TIME, delay: float = DEFAULT_DELAY,
               weights: dict[str, float] | None = None, r: float = DEFAULT_R,
               noise: dict[str, float] | None = None) -> BalanceDesign:
    """Discrete LQR (python-control ``dlqr``) on the delayed, integral-augmented nxt model.

    ``weights``: Q's diagonal by state name (phi, phi_dot, theta, theta_dot, theta_integral;
    the command-history states get 0); ``r``: the weight of u^2 (V^-2).
    """
    import control
    q = {**DEFAULT_Q, **(weights or {})}
    unknown = set(q) - set(DEFAULT_Q)
    if unknown:
        raise ParameterError("weights", f"unknown state(s) {', '.join(sorted(unknown))}; "
                                        f"weights are {', '.join(DEFAULT_Q)}")
    for name, value in q.items():
        if not (math.isfinite(value) and value >= 0):
            raise ParameterError(f"weights.{name}", f"must be a finite number >= 0; got {value!r}")
    if not (math.isfinite(r) and r > 0):
        raise ParameterError("r", f"must be a finite number > 0; got {r!r}")
    model = discretize_with_delay(*nxt_linear_model(p), sample_time, delay)
    Pa, Ga = augment(model)
    Q = np.diag([q[n] for n in DEFAULT_Q] + [0.0] * model.lag)
    try:
        K, _S, poles = control.dlqr(Pa, Ga, Q, np.array([[r]]))
    except (np.linalg.LinAlgError, ValueError, control.ControlArgument) as exc:
        raise DesignError("weights", f"the LQR problem has no stabilizing solution ({exc}); every state the "
                                     "loop must hold (theta, theta_integral) needs a weight > 0") from exc
    return _finish(_gains_from_vector(K, model), design_estimator(model, noise), "lqr", None,
                   [complex(z) for z in poles], p, {**q, "r": r})


def design_poles(p: PhysicalParams, poles: list[PoleInput], sample_time: float = DEFAULT_SAMPLE_TIME,
                 delay: float = DEFAULT_DELAY, noise: dict[str, float] | None = None,
                 allow_unstable: bool = False) -> BalanceDesign:
    """Every closed-loop pole of the state feedback placed (python-control ``place``): 5 + l z-plane
    poles for the 4 states, the wheel-angle integral and the l delayed commands."""
    import control
    model = discretize_with_delay(*nxt_linear_model(p), sample_time, delay)
    Pa, Ga = augment(model)
    desired = check_conjugate_pairs("poles", as_complex_list("poles", poles))
    if len(desired) != Pa.shape[0]:
        raise DesignError("poles", f"needs exactly {Pa.shape[0]} z-plane poles (4 states, the wheel-angle "
                                   f"integral and {model.lag} delayed command(s)); got {len(desired)}")
    if not allow_unstable and any(abs(z) >= 1 for z in desired):
        raise DesignError("poles", "every pole must be inside the unit circle (|z| < 1); pass allow_unstable "
                                   "to place it anyway")
    try:
        K = control.place(Pa, Ga, desired)
    except ValueError as exc:                        # e.g. a pole repeated more often than there are inputs
        raise DesignError("poles", f"cannot be placed: {exc}") from exc
    achieved = [complex(z) for z in np.linalg.eigvals(Pa - Ga @ np.atleast_2d(K))]
    return _finish(_gains_from_vector(K, model), design_estimator(model, noise), "poles", desired, achieved,
                   p, {})


def _finish(gains: BalanceGains, estimator: Estimator, method: str, desired: list[complex] | None,
            design_poles: list[complex], p: PhysicalParams, weights: dict[str, float]) -> BalanceDesign:
    running = closed_loop_poles(p, gains, estimator)
    return BalanceDesign(gains, estimator, method, desired, design_poles, running,
                         max(abs(z) for z in running) < 1, weights)


# --------------------------------------------------------------------------- the loop that runs
def closed_loop_matrix(p: PhysicalParams, gains: BalanceGains, estimator: Estimator,
                       delay: float | None = None) -> Matrix:
    """The linear closed loop as it runs: the plant with the actual ``delay`` (default: the one
    designed for; give the measured one to check a design against it), xi, the command history,
    and the estimator's prediction x_pred(k), which is built on the *design's* delay.

    State w = [x (4), xi, u(k-H) .. u(k-1), x_pred (4)]; u(k) = -K [x_hat, xi, history],
    x_hat = x_pred + M (C x - C x_pred).
    """
    d = gains.delay if delay is None else delay
    plant = discretize_with_delay(*nxt_linear_model(p), gains.sample_time, d)
    est = estimator.model
    H = max(plant.lag, est.lag, len(gains.k_u))
    Pa, Ga = augment(plant, H)
    n = Pa.shape[0]                                 # 5 + H
    N = n + 4
    MC = estimator.M @ MEASURED                     # 4 x 4
    # x_hat = (I - MC) x_pred + MC x  (as rows over w)
    x_hat = np.zeros((4, N))
    x_hat[:, :4] = MC
    x_hat[:, n:] = np.eye(4) - MC
    k = gains.vector()                              # over [x, xi, u(k-l) .. u(k-1)] of the design's lag
    history = list(gains.k_u) + [0.0] * (H - len(gains.k_u))
    law = k[:4] @ x_hat                             # u(k) = -law . w
    law[4] += gains.k_i
    for j in range(H):                              # k_u[j] multiplies u(k-1-j), stored at n-1-j
        law[n - 1 - j] += history[j]
    W = np.zeros((N, N))
    W[:n, :n] = Pa
    W[:n, :] -= Ga @ law[None, :]
    # the estimator's prediction: Phi x_hat + Gamma0 u(k - l_e + 1) + Gamma1 u(k - l_e)
    W[n:, :] = est.Phi @ x_hat
    for gamma, age in ((est.Gamma0, est.lag - 1 if est.lag else 0), (est.Gamma1, est.lag)):
        if est.lag == 0 and gamma is est.Gamma1:
            continue
        if age == 0:                                # u(k) itself
            W[n:, :] -= gamma @ law[None, :]
        else:
            W[n:, n - age] += gamma[:, 0]
    return W


def closed_loop_poles(p: PhysicalParams, gains: BalanceGains, estimator: Estimator,
                      delay: float | None = None) -> list[complex]:
    return [complex(z) for z in np.linalg.eigvals(closed_loop_matrix(p, gains, estimator, delay))]


def with_gains(design: BalanceDesign, gains: BalanceGains, p: PhysicalParams) -> BalanceDesign:
    """The same design with other gains (a tuned one: the estimator stays), its running loop rechecked."""
    if (gains.sample_time, gains.delay) != (design.gains.sample_time, design.gains.delay):
        raise ParameterError("gains", "a tuned design keeps the sample time and delay it was designed for")
    for name, value in gains.as_dict().items():
        if not math.isfinite(value):
            raise ParameterError(name, f"must be a finite number; got {value!r}")
    model = design.estimator.model
    Pa, Ga = augment(model, max(model.lag, len(gains.k_u)))
    controller = [complex(z) for z in np.linalg.eigvals(Pa - Ga @ gains.vector()[None, :])]
    return _finish(gains, design.estimator, "tuned", design.desired_poles, controller, p, design.weights)


def scaled(design: BalanceDesign, gain: str, factor: float, p: PhysicalParams) -> BalanceDesign:
    """One gain (k_phi .. k_i, k_u1 ..) times ``factor``: the balancing controller's 'q0 + 3 %'."""
    g = design.gains
    names = list(g.as_dict())
    if gain not in names:
        raise ParameterError("gain", f"the balancing controller has no gain {gain!r}; its gains are "
                                     f"{', '.join(names)}")
    if gain.startswith("k_u"):
        j = int(gain[3:]) - 1
        history = tuple(v * factor if i == j else v for i, v in enumerate(g.k_u))
        new = dataclasses.replace(g, k_u=history)
    else:
        new = dataclasses.replace(g, **{gain: getattr(g, gain) * factor})
    return with_gains(design, new, p)


def pid_closed_loop_poles(p: PhysicalParams, q0: float, q1: float, q2: float, gamma: float, sample_time: float,
                          delay: float = DEFAULT_DELAY, output_in_volts: bool = False) -> list[complex]:
    """The paper's PID (68) on the `nxt` plant as the service runs it there: its output v turned into
    volts by the motor model at the measured state (V = (v - c x) / b, theta_ddot = c x + b V), the
    volts landing ``delay`` s later.  State [x, V history, v(k-1), v(k-2), e(k-1), e(k-2)], e = -phi.
    Nothing feeds back theta, so a pole at z = 1 (and the wheels' runaway) is expected: the PID does
    not balance the robot, and this check says so before a change is applied."""
    A, B = nxt_linear_model(p)
    model = discretize_with_delay(A, B, sample_time, delay)
    H = max(model.lag, 1)
    Pa, Ga = augment(model, H)                   # z = [x, xi, V(k-H) .. V(k-1)]; xi unused here
    n = Pa.shape[0]
    N = n + 4                                    # + v(k-1), v(k-2), e(k-1), e(k-2)
    c_row, b = A[3], float(B[3, 0])
    v_row = np.zeros(N)                          # v(k) over w
    v_row[0] = -q0
    v_row[n], v_row[n + 1], v_row[n + 2], v_row[n + 3] = 1 - gamma, gamma, q1, q2
    if output_in_volts:                          # the paper's robot: the PID's output sent as volts
        volts_row = v_row.copy()
    else:
        volts_row = v_row / b
        volts_row[:4] -= c_row / b               # V(k) = (v(k) - c x(k)) / b
    W = np.zeros((N, N))
    W[:n, :n] = Pa
    W[:n, :] += Ga @ volts_row[None, :]
    W[n] = v_row                                 # v(k-1) <- v(k)
    W[n + 1, n] = 1.0                            # v(k-2) <- v(k-1)
    W[n + 2, 0] = -1.0                           # e(k-1) <- e(k) = -phi(k)
    W[n + 3, n + 2] = 1.0                        # e(k-2) <- e(k-1)
    keep = [i for i in range(N) if i != 4]       # xi is not part of the PID's loop
    return [complex(z) for z in np.linalg.eigvals(W[np.ix_(keep, keep)])]
