"""The balancer's part for the gearbox as it is: play and dry friction (docs/balance.md, section 6).

The linear design (LQR and its Kalman filter) assumes an ideal gearbox.  On a real NXT the gears have
~4 deg of play and dry friction, and that loop chatters (a limit cycle of ~2 deg and 4 V).  Three pieces
make the same linear law work on such a gearbox (sim/control/balance/hybrid.py runs them, compiled):

1. **A hybrid observer**: sim/physics/drivetrain.py's model of the robot predicts each sample with the duties that
   were on the motors, so it knows which flank the gears are on, where the motor side is in the play, and
   that the tacho (on the motor side) says where the wheel is only in contact.  It corrects with two
   steady-state Kalman gains, one per mode: in contact, on [phi, phi_dot, theta, theta_dot, b, r] from the
   host's phi (with a bias b: the host's integrated gyro drifts by the initial lean and the calibration
   error times the 4 s offset tracking), the gyro's rate (with a bias r: the offset tracking follows the
   body's own rate and lets it decay, so the rate it reports is off by r; sim/physics/nxt_host.py) and the tacho
   (only what leaves the tacho's 1 deg bin counts, a set-membership correction); in the gap, on
   [phi, phi_dot, b, r] of the free body (nothing passes the gears), the wheels following by the free
   motion's momentum.  Before r, the low start (2.) and the guard (below), a robot without play fell one
   time in four: the calibration's error looked like a lean, the search read it as play and walked to gaps
   the robot did not have.
2. **A compass search for the gearbox's play and Coulomb friction**: five such observers run side by side,
   at (gap, Coulomb), gap +- a step and Coulomb +- a step; their innovations' log-likelihoods add up
   over a period (0.63 s).  The best one drives the law meanwhile; at the period's end it becomes the centre
   (or, if the centre won, the steps halve) and all five restart from its state; once the centre wins at the
   finest steps only it runs on, and the bank looks around again one period in ten.  The settings' values are
   only where the search starts: a model with more play than the robot has throws the wheel against the
   flanks (it falls), one with less only crosses late, so the search starts near none (9 % of the settings'
   play) and climbs, never past 1.9 x the settings' play (at least 2 deg).
3. **A compensator**: the linear law asks for a voltage u; the torque it wants at the wheel is
   alpha u - beta (theta_dot - phi_dot) (the motor's back-EMF and viscous friction included), and its
   sign says which flank must carry it.  On that flank: V = u + T_c sign(omega) / alpha (the Coulomb
   friction cancelled).  Elsewhere, a catch-up: the voltage that brings the motor side to that flank
   within one sample (against the back-EMF and friction), at most ``catch_up_volts`` beyond what the static
   friction takes (before, 3 V in all: each crossing a step that set every robot's p99 |V| at 1.9 V).  A
   torque smaller than the motor's at ``switch_volts`` does not change the flank (crossing for it costs more
   than it gives: without this the flank flipped with the sign of the viscous term at every sample); in the
   gap the motor side then follows the wheel.  The predictions are made for when the command lands (a
   link delay later).  Beyond ``guard`` (2 deg) from the lean the law asks for, the compensator steps aside
   and the linear law's own voltage goes out: whatever the gearbox part believes, it cannot make a robot fall
   that the linear law holds (tests/test_gearbox_balancer.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.control.balance.gains import DEFAULT_NOISE, Matrix
from sim.models.delayed import DelayedModel
from sim.physics import drivetrain
from sim.physics.params import PhysicalParams

# the observer trusts the hybrid model more than the linear design's filter trusts its model (which must absorb
# the play and the friction as process noise: 2 rad/s^2): ~0.1 rad/s^2 of unmodelled acceleration, the body's a
# little more; the host's phi is its own integral of the rate (0.01 deg of noise a sample), offset by the slowly
# wandering bias b; its rate by the bias r its gyro offset tracking leaves (3e-5 rad/s a sample of walk).  These
# and the law's weights (gains.py GEARBOX_Q) were searched together with optuna over the Monte Carlo of
# the spread and its corners (benchmarks/tune_gearbox.py, docs/balance.md section 6)
OBSERVER_NOISE = {"acceleration": 0.097, "body_acceleration": 0.135, "phi": 2e-4, "bias_walk": 1e-5,
                  "rate_bias_walk": 3e-5}
RATE_SD = math.radians(1.0)             # rad/s: the gyro rate innovation's scale in the likelihood
TACHO_SD = math.radians(0.5)            # rad: the tacho's (what leaves its bin)
CATCH_UP_VOLTS = 0.75                   # V a gap crossing spends beyond the static friction's (the crossings are
#                                         the chatter: 1.9 V flat before, every robot's p99 |V|)
SWITCH_VOLTS = 0.125                    # V: a torque smaller than the motor's at this is not worth a crossing
SEARCH_PERIOD = 0.63                    # s of evidence before the search moves
RECHECK_PERIODS = 10                    # settled: the whole bank looks around again every 10 periods
MIN_GAP_STEP = math.radians(0.25)
MIN_COULOMB_STEP = 0.002                # N m (finer is below what a period of evidence resolves)
START_GAP = 0.09                        # of the settings' play: where the search starts (near none: a model with
#                                         more play than the robot throws it against the flanks, one with less only
#                                         crosses late; the search climbs from there)
MAX_GAP = 1.9                           # x the settings' play (at least 2 deg): the most the search may believe
GUARD_DEG = 2.0                         # deg from upright beyond which the compensator steps aside for the linear law
HYPOTHESES = 5                          # the centre and one step either way on each axis
OBSERVER_EVENT_TOLERANCE = 2e-6         # s: the observers' model times its events this closely (the robot's 1e-8)
OFFSETS = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))


@dataclass(frozen=True)
class GearboxDesign:
    """What the compiled law (sim/control/balance/hybrid.py) needs beside the linear design's gains."""

    constants: np.ndarray          # sim/physics/drivetrain.py's robot constants of the design's robot
    contact_gain: Matrix           # 6 x 3: [phi+b, phi_dot+r, tacho] innovations -> [phi, phi_dot, theta,
    #                                theta_dot, b, r]
    gap_gain: Matrix               # 6 x 2: [phi+b, phi_dot+r] innovations -> the same six
    start_gap: float               # rad (total play) where the search starts
    start_coulomb: float           # N m
    gap_step: float                # rad: the search's first steps
    coulomb_step: float            # N m
    static_ratio: float            # static / Coulomb friction, held at the settings' ratio
    period: int                    # samples of evidence per search step
    sample_time: float
    catch_up_volts: float = CATCH_UP_VOLTS
    switch_volts: float = SWITCH_VOLTS
    max_gap: float = math.inf      # rad: the most play the search may believe
    bias_decay: float = 1.0        # the host's gyro offset tracking's a per sample; 1: not modelled
    guard: float = math.radians(GUARD_DEG)

    def parameters(self) -> np.ndarray:
        """The scalars the compiled law takes, in hybrid.py's order (G_*)."""
        return np.array([self.start_gap, self.start_coulomb, self.gap_step, self.coulomb_step, MIN_GAP_STEP,
                         MIN_COULOMB_STEP, self.static_ratio, float(self.period), self.catch_up_volts, RATE_SD,
                         TACHO_SD, float(RECHECK_PERIODS), self.switch_volts, self.max_gap, self.bias_decay,
                         self.guard],
                        dtype=np.float64)

    def as_dict(self) -> dict[str, Any]:
        return {"search_start": {"gap_deg": math.degrees(self.start_gap), "coulomb": self.start_coulomb},
                "search_steps": {"gap_deg": math.degrees(self.gap_step), "coulomb": self.coulomb_step},
                "static_ratio": self.static_ratio, "search_period_s": self.period * self.sample_time,
                "catch_up_volts": self.catch_up_volts, "switch_volts": self.switch_volts,
                "max_gap_deg": math.degrees(self.max_gap), "guard_deg": math.degrees(self.guard)}


def needs_gearbox(p: PhysicalParams) -> bool:
    """A robot with play or dry friction gets the gearbox part; an ideal gearbox today's linear law exactly."""
    return p.gap_deg > 0 or p.coulomb > 0 or p.static > 0


def _kalman_current_gain(Phi: Matrix, G: Matrix, C: Matrix, QN: Matrix, RN: Matrix) -> Matrix:
    import control
    _L, P, _E = control.dlqe(Phi, G, C, QN, RN)
    return np.asarray(P @ C.T @ np.linalg.inv(C @ P @ C.T + RN), dtype=np.float64)


def observer_gains(p: PhysicalParams, model: DelayedModel, decay: float | None = None) -> tuple[Matrix, Matrix]:
    """(contact gain 6 x 3, gap gain 6 x 2): steady-state Kalman filters in current form, each mode's model, on
    [phi, phi_dot, theta, theta_dot, b, r]: the body and wheels, the host's phi bias b and its rate bias r (its
    gyro offset tracking's: r decays by ``decay`` a sample, fed by the body's rate; b integrates it).  ``decay``
    None: no rate bias modelled (r stays 0: its rows are zero)."""
    T = model.sample_time
    q = OBSERVER_NOISE
    accel = q["acceleration"] ** 2
    accel_body = q.get("body_acceleration", q["acceleration"]) ** 2
    sensors = np.diag([q["phi"] ** 2, DEFAULT_NOISE["phi_dot"] ** 2, DEFAULT_NOISE["theta"] ** 2])
    a_r = 1.0 if decay is None else decay
    bias = np.array([[1.0, T], [0.0, a_r]])
    walks = [q["bias_walk"] ** 2, q["rate_bias_walk"] ** 2 if decay is not None else 0.0]
    # contact: the design's plant (gears engaged), y = [phi + b, phi_dot + r, theta]
    Phi = np.eye(6)
    Phi[:4, :4] = model.Phi
    Phi[4:, 4:] = bias
    Phi[5, 1] = -(1.0 - a_r)
    G = np.zeros((6, 4))
    G[:4, :2] = [[0.5 * T * T, 0.0], [T, 0.0], [0.0, 0.5 * T * T], [0.0, T]]
    G[4, 2] = G[5, 3] = 1.0
    C = np.zeros((3, 6))
    C[0, 0] = C[0, 4] = C[1, 1] = C[2, 2] = 1.0
    C[1, 5] = 1.0 if decay is not None else 0.0
    keep = slice(0, 6) if decay is not None else slice(0, 5)
    contact = np.zeros((6, 3))
    contact[keep] = _kalman_current_gain(Phi[keep, keep], G[keep][:, :4 if decay is not None else 3], C[:, keep],
                                         np.diag([accel_body, accel, *walks][:4 if decay is not None else 3]),
                                         sensors)
    # in the gap: the body alone, phi_ddot = (a M g L / (a b - c^2)) phi, y = [phi + b, phi_dot + r]
    a, b, c = p.wheel_inertia_term, p.body_inertia_term, p.coupling
    A = np.array([[0.0, 1.0], [a * p.M * p.g * p.L / (a * b - c * c), 0.0]])
    import scipy.linalg
    Phi4 = np.eye(4)
    Phi4[:2, :2] = scipy.linalg.expm(A * T)
    Phi4[2:, 2:] = bias
    Phi4[3, 1] = -(1.0 - a_r)
    G4 = np.array([[0.5 * T * T, 0.0, 0.0], [T, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    C4 = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0 if decay is not None else 0.0]])
    k4 = slice(0, 4) if decay is not None else slice(0, 3)
    free = np.zeros((4, 2))
    free[k4] = _kalman_current_gain(Phi4[k4, k4], G4[k4][:, :3 if decay is not None else 2], C4[:, k4],
                                    np.diag([accel_body, *walks][:3 if decay is not None else 2]), sensors[:2, :2])
    gap = np.zeros((6, 2))
    gap[:2], gap[4:] = free[:2], free[2:]
    gap[2], gap[3] = -(c / a) * free[0], -(c / a) * free[1]      # a theta' + c phi' is conserved in free motion
    return contact, gap


def design_gearbox(p: PhysicalParams, model: DelayedModel) -> GearboxDesign | None:
    """The gearbox part for robot ``p`` (None for an ideal gearbox: the linear law is then today's exactly)."""
    if not needs_gearbox(p):
        return None
    from sim.physics.nxt_host import offset_tracking_alpha
    decay = offset_tracking_alpha(model.sample_time)
    contact, gap = observer_gains(p, model, decay)
    gap_total = math.radians(p.gap_deg)
    ratio = p.static / p.coulomb if p.coulomb > 0 else 1.0
    period = max(1, int(round(SEARCH_PERIOD / model.sample_time)))
    return GearboxDesign(drivetrain.robot_constants(p, OBSERVER_EVENT_TOLERANCE), contact, gap, START_GAP * gap_total,
                         p.coulomb, max(0.5 * gap_total, math.radians(0.5)), max(p.coulomb * 2 / 3, 0.002), ratio,
                         period, model.sample_time, max_gap=max(MAX_GAP * gap_total, math.radians(2.0)),
                         bias_decay=decay)
