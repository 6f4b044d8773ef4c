"""The paper's PID (68) on the `nxt` plant, as one linear map: the check a PID change passes on NXT plants."""
from __future__ import annotations

import numpy as np

from sim.control.balance.gains import DEFAULT_DELAY
from sim.models.delayed import augment, discretize_with_delay
from sim.models.nxt_linear import nxt_linear_model
from sim.physics.params import PhysicalParams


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
