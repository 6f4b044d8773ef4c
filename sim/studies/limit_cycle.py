"""The limit cycle a balancing design keeps on a gearbox with play: measured on a simulation, and estimated by
the describing function of the play in the linear loop (docs/balance.md, section 7).

**From a simulation** (``measured_oscillation``): after the transients, the amplitude of phi and of the
command as that of the sinusoid with the same RMS, and the frequency of the strongest line of phi's spectrum.

**By the describing function** (``backlash_describing_function``): the play as a dead zone in a stiff mesh
spring between the motor side psi and the wheel (Nordin & Gutman, "Controlling mechanical systems with
backlash - a survey", Automatica 38, 2002: the dead-zone model of backlash).  A sinusoidal deflection
delta = psi - (theta - phi) of amplitude A > h (h: half the play) passes the mesh torque k dz(delta), whose
first harmonic is k N(A) delta with
    N(A) = 1 - (2 / pi) (asin(h / A) + (h / A) sqrt(1 - (h / A)^2)),
growing from 0 (A -> h) to 1 (A >> h).  So the play acts as a mesh of stiffness k N(A).  The sampled loop
(the plant with that mesh, the rotor free to move against it, the link delay, the estimator and law of the
design, the tacho on the motor side) is linear for each stiffness: with a soft mesh the body falls (the
motor cannot hold it), with a stiff one the design's loop is stable; at the stiffness k_c in between the
loop has a pole on the unit circle.  The limit cycle is there: N(A) = k_c / k gives A (a hair above h for
gears as stiff as these), the critical pole's angle the frequency, its eigenvector the ratios of phi and of
the command to the deflection.  A larger A raises N and steadies the loop, a smaller one lowers it and the
oscillation grows: the cycle is stable.

The simulated prediction (a law's own run on its plant's model, measured by ``measured_oscillation``) is
sim/kinds/control_law.py's ``simulated_limit_cycle``: it runs a law, which is that floor's business.

It applies to a linear law: the balancer without its gearbox part (and the paper's PID on the nxt plant is
not this model).  The gearbox part crosses the play itself, within a sample, with a catch-up voltage bounded
at the static friction's plus CATCH_UP_VOLTS, and holds the flank for torques below SWITCH_VOLTS' worth: the
play is then no dead zone in the loop, and what is left (0.37 deg at 4.7 Hz, p99 |V| 1.32 V on the default
robot, against 1.06 deg, 3.2 V at 21 Hz predicted for its linear law alone) comes from the friction and the
search; its prediction is the simulation.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from sim.control.balance import BalanceDesign
from sim.control.balance.estimator import MEASURED
from sim.models.delayed import discretize_with_delay
from sim.physics.params import PhysicalParams

MESH_STIFFNESS = 1e4        # N m/rad: stiff gears (sim/physics/drivetrain.py's contact is rigid; the result hardly
                            # moves)
MESH_DAMPING_RATIO = 0.5
SETTLE_S = 4.0              # s of a simulation left out of the measurement (the search for the play settles)


def dead_zone_gain(amplitude_ratio: float) -> float:
    """N(A) of the dead zone for A / h (1 below the dead zone's edge... 0 inside it)."""
    if amplitude_ratio <= 1.0:
        return 0.0
    r = 1.0 / amplitude_ratio
    return 1.0 - (2.0 / math.pi) * (math.asin(r) + r * math.sqrt(1.0 - r * r))


def amplitude_for_gain(gain: float) -> float:
    """A / h such that N(A) = gain (0 < gain < 1), by bisection on the monotonic N."""
    lo, hi = 1.0, 1e6
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if dead_zone_gain(mid) < gain:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


def mesh_plant(p: PhysicalParams, stiffness: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the robot at upright with a mesh spring of ``stiffness`` N m/rad per motor between the motor
    side and the wheel: x = [phi, phi_dot, theta, theta_dot, psi, psi_dot] (psi relative to the body, what the
    tacho counts), u = V.  As tests/reference_models.py's drivetrain, linearized."""
    a, b, c = p.wheel_inertia_term, p.body_inertia_term, p.coupling
    J = p.n ** 2 * p.jm
    alpha = p.n * p.Kt / p.Rm
    beta = p.n * p.Kt * p.Kb / p.Rm + p.fm
    k = stiffness
    d = 2 * MESH_DAMPING_RATIO * math.sqrt(k * J)
    inv = np.linalg.inv(np.array([[a, c], [c, b]]))       # on [theta_ddot, phi_ddot]
    # mesh torque tau = k (psi - theta + phi) + d (psi_dot - theta_dot + phi_dot): as a row over x
    tau = np.array([k, d, -k, -d, k, d])
    A = np.zeros((6, 6))
    A[0, 1] = A[2, 3] = A[4, 5] = 1.0
    forces = np.zeros((2, 6))                              # [theta, phi] generalized forces over x
    forces[0] = 2 * tau
    forces[0, 3] -= 2 * p.fw
    forces[1] = -2 * tau
    forces[1, 0] += p.M * p.g * p.L
    acc = inv @ forces
    A[3], A[1] = acc[0], acc[1]
    A[5] = -tau / J
    A[5, 5] -= beta / J
    B = np.zeros((6, 1))
    B[5, 0] = alpha / J
    return A, B


def loop_with_mesh(p: PhysicalParams, design: BalanceDesign, stiffness: float,
                   delay: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The sampled loop of the design's linear law on the robot with a mesh spring: (W, u_row) with
    w(k+1) = W w(k), w = [x (6), xi, u(k-H) .. u(k-1), x_pred (4)], and u(k) = u_row . w.  The estimator is the
    design's (built on the rigid model); y = [phi, phi_dot, psi + phi] (the tacho on the motor side)."""
    g, est = design.gains, design.estimator
    d = g.delay if delay is None else delay
    A6, B6 = mesh_plant(p, stiffness)
    plant = discretize_with_delay(A6, B6, g.sample_time, d)
    m = est.model
    H = max(plant.lag, m.lag, len(g.k_u), 1)
    n6, nx = 6, 6 + 1 + H
    N = nx + 4
    C6 = np.zeros((3, 6))
    C6[0, 0] = C6[1, 1] = 1.0
    C6[2, 4] = C6[2, 0] = 1.0
    MC6, MC4 = est.M @ C6, est.M @ MEASURED
    x_hat = np.zeros((4, N))                               # x_hat = x_pred + M (C6 x - C4 x_pred)
    x_hat[:, :n6] = MC6
    x_hat[:, nx:] = np.eye(4) - MC4
    k = g.vector()                                         # [phi, phi_dot, theta, theta_dot, xi, u(k-l)..u(k-1)]
    law = -(k[:4] @ x_hat)
    law[n6] -= g.k_i
    history = list(g.k_u) + [0.0] * (H - len(g.k_u))
    for j in range(H):                                     # k_u[j] multiplies u(k-1-j), at column nx-1-j
        law[nx - 1 - j] -= history[j]
    W = np.zeros((N, N))
    W[:n6, :n6] = plant.Phi

    def add_command(rows: slice, gamma: np.ndarray, age: int) -> None:
        if age == 0:
            W[rows, :] += gamma @ law[None, :]
        else:
            W[rows, nx - age] += gamma[:, 0]
    if plant.lag == 0:
        add_command(slice(0, n6), plant.Gamma0, 0)
    else:
        add_command(slice(0, n6), plant.Gamma0, plant.lag - 1)
        add_command(slice(0, n6), plant.Gamma1, plant.lag)
    W[n6, n6] = 1.0                                        # xi(k+1) = xi(k) + T theta_measured(k)
    W[n6, :n6] += g.sample_time * C6[2]
    for j in range(n6 + 1, nx - 1):                        # the command history shifts
        W[j, j + 1] = 1.0
    W[nx - 1, :] = law                                     # u(k) becomes u(k-1)
    W[nx:, :] = m.Phi @ x_hat
    if m.lag == 0:
        W[nx:, :] += m.Gamma0 @ law[None, :]
    else:
        for gamma, age in ((m.Gamma0, m.lag - 1), (m.Gamma1, m.lag)):
            if age == 0:
                W[nx:, :] += gamma @ law[None, :]
            else:
                W[nx:, nx - age] += gamma[:, 0]
    return W, law


def backlash_describing_function(p: PhysicalParams, design: BalanceDesign,
                                 delay: float | None = None) -> dict[str, Any]:
    """The describing-function estimate of the limit cycle the play keeps in the design's linear loop."""
    if design.gearbox is not None:
        alone = backlash_describing_function(p, dataclasses.replace(design, gearbox=None), delay)
        reason = ("the design's gearbox part crosses the play itself (a catch-up aimed at one sample, at most "
                  f"the static friction's voltage + {design.gearbox.catch_up_volts:.2f} V): the play is no dead "
                  f"zone in its loop; the cycle left is the friction's and the search's, and the simulation is "
                  f"its prediction")
        return {"applies": False, "reason": reason,
                "linear_law_alone": alone}
    h = math.radians(p.gap_deg) / 2
    if h <= 0:
        return {"applies": False, "reason": "no gear play in the robot's parameters"}

    def radius(stiffness: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(loop_with_mesh(p, design, stiffness, delay)[0]))))
    if radius(MESH_STIFFNESS) >= 1.0:
        return {"applies": False, "reason": "the design's loop is unstable even without play"}
    lo, hi = 1e-6 * MESH_STIFFNESS, MESH_STIFFNESS
    if radius(lo) < 1.0:
        return {"applies": True, "limit_cycle": False,
                "reason": "the loop is stable at every mesh stiffness: the play alone keeps no oscillation"}
    for _ in range(80):                                    # the stiffness where a pole crosses the unit circle
        mid = math.sqrt(lo * hi)
        if radius(mid) >= 1.0:
            lo = mid
        else:
            hi = mid
    critical = hi
    W, law = loop_with_mesh(p, design, critical, delay)
    values, vectors = np.linalg.eig(W)
    i = int(np.argmax(np.abs(values)))
    v, z = vectors[:, i], values[i]
    deflection = v[4] - v[2] + v[0]
    ratio = amplitude_for_gain(critical / MESH_STIFFNESS)
    A = ratio * h
    T = design.gains.sample_time
    return {"applies": True, "limit_cycle": True,
            "frequency_hz": abs(math.atan2(z.imag, z.real)) / (2 * math.pi * T),
            "phi_amplitude_deg": math.degrees(A * abs(v[0]) / abs(deflection)),
            "u_amplitude_v": A * abs(law @ v) / abs(deflection),
            "deflection_amplitude_deg": math.degrees(A), "critical_mesh_stiffness": critical,
            "mesh_stiffness": MESH_STIFFNESS}


def measured_oscillation(t: np.ndarray, phi: np.ndarray, u: np.ndarray, u_t: np.ndarray | None = None,
                         settle: float = SETTLE_S) -> dict[str, Any]:
    """The steady oscillation of a run or a simulation after ``settle`` s: phi's and u's sinusoid-equivalent
    amplitudes (sqrt 2 x RMS about the mean), phi's dominant frequency, and phi's p95 / u's p99 magnitudes.
    ``u_t``: u's own sample times (default t)."""
    t, phi, u = np.asarray(t, float), np.asarray(phi, float), np.asarray(u, float)
    ut = t if u_t is None else np.asarray(u_t, float)
    keep, ukeep = t >= settle, ut >= settle
    if keep.sum() < 32 or ukeep.sum() < 8:
        return {"measured": False, "reason": f"fewer than 32 points after {settle:g} s"}
    x = phi[keep] - phi[keep].mean()
    tt = t[keep]
    dt = float(np.median(np.diff(tt)))
    spectrum = np.abs(np.fft.rfft(x * np.hanning(x.size)))
    freqs = np.fft.rfftfreq(x.size, dt)
    band = freqs >= 0.2
    frequency = float(freqs[band][np.argmax(spectrum[band])]) if band.any() else math.nan
    uu = u[ukeep]
    return {"measured": True, "from_s": settle, "frequency_hz": frequency,
            "phi_amplitude_deg": math.degrees(math.sqrt(2) * float(np.sqrt(np.mean(x * x)))),
            "u_amplitude_v": math.sqrt(2) * float(np.std(uu)),
            "p95_abs_phi_deg": math.degrees(float(np.percentile(np.abs(phi[keep]), 95))),
            "p99_abs_u": float(np.percentile(np.abs(uu), 99))}
