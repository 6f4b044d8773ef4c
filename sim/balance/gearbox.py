"""The balancer's part for the gearbox as it is: play and dry friction (docs/balance.md, section 6).

The linear design (LQR and its Kalman filter) assumes an ideal gearbox.  On a real NXT the gears have
~4 deg of play and dry friction, and that loop chatters (a limit cycle of ~2 deg and 4 V).  Three pieces
make the same linear law work on such a gearbox (sim/balance/hybrid.py runs them, compiled):

1. **A hybrid observer**: sim/drivetrain.py's model of the robot predicts each sample with the duties that
   were on the motors, so it knows which flank the gears are on, where the motor side is in the play, and
   that the tacho (on the motor side) says where the wheel is only in contact.  It corrects with two
   steady-state Kalman gains, one per mode: in contact, on [phi, phi_dot, theta, theta_dot, b] from the
   host's phi (with a bias b: the host's integrated gyro drifts by the initial lean and the calibration
   error times the 4 s offset tracking), the gyro's rate and the tacho (only what leaves the tacho's
   1 deg bin counts, a set-membership correction); in the gap, on [phi, phi_dot, b] of the free body
   (nothing passes the gears), the wheels following by the free motion's momentum.
2. **A compass search for the gearbox's play and Coulomb friction**: five such observers run side by side,
   at (gap, Coulomb), gap +- a step and Coulomb +- a step; their innovations' log-likelihoods add up
   over a period (1 s).  The best one drives the law meanwhile; at the period's end it becomes the centre
   (or, if the centre won, the steps halve) and all five restart from its state; once the centre wins at the
   finest steps only it runs on, and the bank looks around again one period in ten.  The settings' values are
   only where the search starts: a model with more play than the robot has throws the wheel against the
   flanks (it falls), one with less only crosses late, so the search starts at half the settings' gap.
3. **A compensator**: the linear law asks for a voltage u; the torque it wants at the wheel is
   alpha u - beta (theta_dot - phi_dot) (the motor's back-EMF and viscous friction included), and its
   sign says which flank must carry it.  On that flank: V = u + T_c sign(omega) / alpha (the Coulomb
   friction cancelled).  Elsewhere, a catch-up: the voltage that brings the motor side to that flank
   within one sample (against the back-EMF and friction), at most ``catch_up_volts``.  A torque smaller
   than the motor's at ``switch_volts`` does not change the flank (crossing for it costs more than it gives:
   without this the flank flipped with the sign of the viscous term at every sample, a 1.9 V buzz); in the
   gap the motor side then follows the wheel.  The predictions are made for when the command lands (a
   link delay later).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import drivetrain
from ..delayed import DelayedModel
from ..params import PhysicalParams
from .gains import DEFAULT_NOISE, Matrix

# the observer trusts the hybrid model more than the linear design's filter trusts its model (which must
# absorb the play and the friction as process noise: 2 rad/s^2): 0.5 rad/s^2 of unmodelled acceleration;
# the host's phi is its own integral of the rate (0.01 deg of noise a sample), offset by the slowly
# wandering bias b (3e-5 rad a sample)
OBSERVER_NOISE = {"acceleration": 0.5, "phi": 2e-4, "bias_walk": 3e-5}
RATE_SD = math.radians(1.0)             # rad/s: the gyro rate innovation's scale in the likelihood
TACHO_SD = math.radians(0.5)            # rad: the tacho's (what leaves its bin)
CATCH_UP_VOLTS = 1.9                    # V: the most a gap crossing spends (the crossings are the chatter)
SWITCH_VOLTS = 0.1                      # V: a torque smaller than the motor's at this is not worth a crossing
SEARCH_PERIOD = 1.0                     # s of evidence before the search moves
RECHECK_PERIODS = 10                    # settled: the whole bank looks around again every 10 periods
MIN_GAP_STEP = math.radians(0.25)
MIN_COULOMB_STEP = 0.002                # N m (finer is below what a period of evidence resolves)
HYPOTHESES = 5                          # the centre and one step either way on each axis
OBSERVER_EVENT_TOLERANCE = 2e-6         # s: the observers' model times its events this closely (the robot's 1e-8)
OFFSETS = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))


@dataclass(frozen=True)
class GearboxDesign:
    """What the compiled law (sim/balance/hybrid.py) needs beside the linear design's gains."""

    constants: np.ndarray          # sim/drivetrain.py's robot constants of the design's robot
    contact_gain: Matrix           # 5 x 3: [phi+b, phi_dot, tacho] innovations -> [phi, phi_dot, theta, theta_dot, b]
    gap_gain: Matrix               # 5 x 2: [phi+b, phi_dot] innovations -> the same five
    start_gap: float               # rad (total play) where the search starts
    start_coulomb: float           # N m
    gap_step: float                # rad: the search's first steps
    coulomb_step: float            # N m
    static_ratio: float            # static / Coulomb friction, held at the settings' ratio
    period: int                    # samples of evidence per search step
    sample_time: float
    catch_up_volts: float = CATCH_UP_VOLTS
    switch_volts: float = SWITCH_VOLTS

    def parameters(self) -> np.ndarray:
        """The scalars the compiled law takes, in hybrid.py's order (G_*)."""
        return np.array([self.start_gap, self.start_coulomb, self.gap_step, self.coulomb_step, MIN_GAP_STEP,
                         MIN_COULOMB_STEP, self.static_ratio, float(self.period), self.catch_up_volts, RATE_SD,
                         TACHO_SD, float(RECHECK_PERIODS), self.switch_volts], dtype=np.float64)

    def as_dict(self) -> dict[str, Any]:
        return {"search_start": {"gap_deg": math.degrees(self.start_gap), "coulomb": self.start_coulomb},
                "search_steps": {"gap_deg": math.degrees(self.gap_step), "coulomb": self.coulomb_step},
                "static_ratio": self.static_ratio, "search_period_s": self.period * self.sample_time,
                "catch_up_volts": self.catch_up_volts, "switch_volts": self.switch_volts}


def needs_gearbox(p: PhysicalParams) -> bool:
    """A robot with play or dry friction gets the gearbox part; an ideal gearbox today's linear law exactly."""
    return p.gap_deg > 0 or p.coulomb > 0 or p.static > 0


def _kalman_current_gain(Phi: Matrix, G: Matrix, C: Matrix, QN: Matrix, RN: Matrix) -> Matrix:
    import control
    _L, P, _E = control.dlqe(Phi, G, C, QN, RN)
    return np.asarray(P @ C.T @ np.linalg.inv(C @ P @ C.T + RN), dtype=np.float64)


def observer_gains(p: PhysicalParams, model: DelayedModel) -> tuple[Matrix, Matrix]:
    """(contact gain 5 x 3, gap gain 5 x 2): steady-state Kalman filters in current form, each mode's model."""
    T = model.sample_time
    q = OBSERVER_NOISE
    accel = q["acceleration"] ** 2
    sensors = np.diag([q["phi"] ** 2, DEFAULT_NOISE["phi_dot"] ** 2, DEFAULT_NOISE["theta"] ** 2])
    # contact: the design's plant (gears engaged), y = [phi + b, phi_dot, theta]
    Phi = np.eye(5)
    Phi[:4, :4] = model.Phi
    G = np.zeros((5, 3))
    G[:4, :2] = [[0.5 * T * T, 0.0], [T, 0.0], [0.0, 0.5 * T * T], [0.0, T]]
    G[4, 2] = 1.0
    C = np.zeros((3, 5))
    C[0, 0] = C[0, 4] = C[1, 1] = C[2, 2] = 1.0
    contact = _kalman_current_gain(Phi, G, C, np.diag([accel, accel, q["bias_walk"] ** 2]), sensors)
    # in the gap: the body alone, phi_ddot = (a M g L / (a b - c^2)) phi, y = [phi + b, phi_dot]
    a, b, c = p.wheel_inertia_term, p.body_inertia_term, p.coupling
    A = np.array([[0.0, 1.0], [a * p.M * p.g * p.L / (a * b - c * c), 0.0]])
    import scipy.linalg
    Phi3 = np.eye(3)
    Phi3[:2, :2] = scipy.linalg.expm(A * T)
    G3 = np.array([[0.5 * T * T, 0.0], [T, 0.0], [0.0, 1.0]])
    C3 = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    free = _kalman_current_gain(Phi3, G3, C3, np.diag([accel, q["bias_walk"] ** 2]), sensors[:2, :2])
    gap = np.zeros((5, 2))
    gap[:2], gap[4] = free[:2], free[2]
    gap[2], gap[3] = -(c / a) * free[0], -(c / a) * free[1]      # a theta' + c phi' is conserved in free motion
    return contact, gap


def design_gearbox(p: PhysicalParams, model: DelayedModel) -> GearboxDesign | None:
    """The gearbox part for robot ``p`` (None for an ideal gearbox: the linear law is then today's exactly)."""
    if not needs_gearbox(p):
        return None
    contact, gap = observer_gains(p, model)
    gap_total = math.radians(p.gap_deg)
    ratio = p.static / p.coulomb if p.coulomb > 0 else 1.0
    period = max(1, int(round(SEARCH_PERIOD / model.sample_time)))
    return GearboxDesign(drivetrain.robot_constants(p, OBSERVER_EVENT_TOLERANCE), contact, gap, 0.5 * gap_total,
                         p.coulomb, max(0.5 * gap_total, math.radians(0.5)), max(p.coulomb * 2 / 3, 0.002), ratio,
                         period, model.sample_time)
