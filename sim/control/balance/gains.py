"""The balancing controller's gains and its default design choices (docs/balance.md)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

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
# ... and the linear law under the gearbox part (a robot with play or dry friction: gearbox.py), searched
# with it over the Monte Carlo of the spread (docs/balance.md section 6): the wheels' speed weighed 75x more (each
# reversal of the torque is a crossing of the play; a law that lets the wheels swing less reverses less), the
# wheel angle and its integral less, r a little lower
GEARBOX_Q = {"phi": 4.74e5, "phi_dot": 0.263, "theta": 0.624, "theta_dot": 75.2, "theta_integral": 15.9}
GEARBOX_R = 890.0


def default_weights(with_gearbox: bool) -> tuple[dict[str, float], float]:
    """(Q's diagonal by state name, r) of the default design: under a gearbox part GEARBOX_Q's, else NXTway-GS's."""
    return (dict(GEARBOX_Q), GEARBOX_R) if with_gearbox else (dict(DEFAULT_Q), DEFAULT_R)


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
        """K as ``balance_law`` (sim/control/laws.py) takes it: [k_phi, k_phi_dot, k_theta, k_theta_dot, k_i, k_u1,
        ...]."""
        return np.array([self.k_phi, self.k_phi_dot, self.k_theta, self.k_theta_dot, self.k_i, *self.k_u],
                        dtype=np.float64)

    def vector(self) -> Matrix:
        """K in the order of ``augment``'s state: [phi, phi_dot, theta, theta_dot, xi, u(k-l) .. u(k-1)]."""
        return np.array([self.k_phi, self.k_phi_dot, self.k_theta, self.k_theta_dot, self.k_i,
                         *reversed(self.k_u)], dtype=np.float64)
