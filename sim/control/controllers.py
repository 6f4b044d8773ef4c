"""Controllers as step objects around the compiled laws of sim/control/laws.py.

The discrete law (68) is already in velocity (incremental) form:
    u(k) = u(k-1) - gamma (u(k-1) - u(k-2)) + q0 e(k) + q1 e(k-1) + q2 e(k-2),
so the gains only shape the *increment*.  Changing them at a sample boundary
while keeping the histories is therefore bumpless: the output does not jump
by anything proportional to the accumulated integral action, only by
(new - old gains) times the current errors, which is zero at equilibrium.
With an output limit the stored u is the applied (saturated) value, which
gives anti-windup for free in this form.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from sim.control.balance import BalanceDesign, hybrid
from sim.control.gains import DiscreteGains
from sim.control.laws import balance_law, pid_with_delay, saturate
from sim.errors import DesignError
from sim.physics.drivetrain import COULOMB, GAP, N_CONSTANTS, N_STATE
from sim.physics.nxt_io import TICK, first_tick_at_or_after, max_motor_voltage, power_for_volts, volts_available


@dataclass
class DiscretePIDState:
    u1: float = 0.0   # u(k-1), as applied
    u2: float = 0.0   # u(k-2)
    e1: float = 0.0   # e(k-1)
    e2: float = 0.0   # e(k-2)


class DiscretePID:
    """Eq. (68).  ``step(e)`` once per sample; ``set_gains`` takes effect at the next step."""

    def __init__(self, gains: DiscreteGains, output_limit: float | None = None) -> None:
        check_gains(gains.as_dict())
        self._gains = gains
        self._pending: DiscreteGains | None = None
        self._lock = threading.Lock()
        self.output_limit = output_limit
        self.state = DiscretePIDState()
        self.saturated = False

    @property
    def gains(self) -> DiscreteGains:
        with self._lock:
            return self._pending or self._gains

    def set_gains(self, gains: DiscreteGains) -> None:
        """Queue new gains; the next ``step`` uses all four of them together."""
        check_gains(gains.as_dict())
        with self._lock:
            self._pending = gains

    def reset(self) -> None:
        self.state = DiscretePIDState()
        self.saturated = False

    def take_over(self, e: float, u: float) -> None:
        """Start from a running loop without a bump: as if u had been applied at error e for a while
        (in velocity form the next output is then u plus only this sample's change of error)."""
        self.state = DiscretePIDState(u1=u, u2=u, e1=e, e2=e)

    def step(self, e: float) -> float:
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None
            g = self._gains
        s = self.state
        u = pid_with_delay(g.q0, g.q1, g.q2, g.gamma, s.u1, s.u2, e, s.e1, s.e2)
        applied = saturate(u, self.output_limit or 0.0)
        self.saturated = applied != u
        s.u2, s.u1, s.e2, s.e1 = s.u1, applied, s.e1, e
        return applied


def check_gains(gains: dict[str, float]) -> None:
    """Every gain a finite number, or a DesignError naming it."""
    for name, value in gains.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise DesignError(name, f"must be a finite number; got {value!r}")


class BalanceController:
    """The balancing law (design: sim/control/balance/), in volts: state feedback on the estimated state, the
    wheel-angle integral and the delayed commands.  On an ideal gearbox the linear estimator and law of
    sim/control/laws.py ``balance_law``; on a robot with play and dry friction (the design has a ``gearbox``) the
    hybrid observers, the search for the play and friction, and the compensator of sim/control/balance/hybrid.py
    around the same linear law.  ``step`` once per sample with what the host measured (phi, phi_dot from
    the gyro, theta from the tacho, the battery's last reading); ``set_design`` takes effect at the next
    step."""

    def __init__(self, design: BalanceDesign, output_limit: float | None = None) -> None:
        self._design = design
        self._pending: BalanceDesign | None = None
        self._lock = threading.Lock()
        self.output_limit = output_limit
        self.saturated = False
        self._reference = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.reset()

    @property
    def design(self) -> BalanceDesign:
        with self._lock:
            return self._pending or self._design

    def set_design(self, design: BalanceDesign) -> None:
        with self._lock:
            self._pending = design

    # -- state --------------------------------------------------------------------------------------
    def reset(self, phi: float = 0.0) -> None:
        d = self._design
        lag = d.estimator.model.lag
        self.history = np.zeros(max(lag, len(d.gains.k_u), 1))   # u(k-1), u(k-2), ...
        self.estimate = np.array([phi, 0.0, 0.0, 0.0, 0.0])      # linear law: [x_pred (4), xi]
        self._arrays(d)
        if d.gearbox is not None:
            self._bank = hybrid_bank()
            hybrid.reset_law(*self._bank, self._gb[5], self._gb[0], self.history, phi)

    def take_over(self, phi: float, phi_dot: float, theta: float, theta_dot: float, volts: float,
                  battery_mv: float = math.nan) -> None:
        """Start from a running robot without a bump: the estimate at the measured state, the command
        history at the voltage now applied, and xi such that the first output is that voltage."""
        self.reset(phi)
        g = self._design.gains
        if self._design.gearbox is not None:
            v_max = volts_available(battery_mv)
            hybrid.take_over_law(*self._bank, self._gb[5], self._gb[0], self.history, g.law_vector(), phi,
                                 phi_dot, theta, theta_dot, volts, v_max)
            return
        self.estimate[:4] = [phi, phi_dot, theta, theta_dot]
        self.history[:] = volts
        feedback = (g.k_phi * phi + g.k_phi_dot * phi_dot + g.k_theta * theta + g.k_theta_dot * theta_dot
                    + sum(k * volts for k in g.k_u))
        self.estimate[4] = (-volts - feedback) / g.k_i if g.k_i else 0.0

    def state_estimate(self) -> np.ndarray:
        """[phi, phi_dot, theta, theta_dot] as the controller believes it now."""
        if self._design.gearbox is not None:
            return self._bank[1][int(self._bank[4][hybrid.M_WINNER]), :4].copy()
        return self.estimate[:4].copy()

    def gearbox_found(self) -> dict[str, float] | None:
        """The play (deg) and Coulomb friction (N m) the search settled on so far; None on an ideal gearbox."""
        if self._design.gearbox is None:
            return None
        C, mem = self._bank[0], self._bank[4]
        w = int(mem[hybrid.M_WINNER])
        return {"gap_deg": math.degrees(float(C[w, GAP])), "coulomb": float(C[w, COULOMB])}

    def _arrays(self, design: BalanceDesign) -> None:
        m = design.estimator.model
        need = max(m.lag, len(design.gains.k_u), 1)
        if self.history.size < need:          # a new design that remembers more commands
            self.history = np.concatenate([self.history, np.zeros(need - self.history.size)])
        self._law = (design.gains.law_vector(), np.ascontiguousarray(design.estimator.M),
                     np.ascontiguousarray(m.Phi), m.Gamma0[:, 0].copy(), m.Gamma1[:, 0].copy(), m.lag,
                     m.sample_time)
        gb = design.gearbox
        if gb is not None:
            land = first_tick_at_or_after(design.gains.delay, TICK)
            self._gb = (gb.parameters(), np.ascontiguousarray(gb.contact_gain), np.ascontiguousarray(gb.gap_gain),
                        land, m.sample_time, np.ascontiguousarray(gb.constants))

    def _swap(self, design: BalanceDesign) -> None:
        """Another design at a sample boundary: the same kind of estimator keeps its state (bumpless); between
        the linear and the gearbox estimators the new one takes over from the old one's estimate."""
        old = self._design
        if (old.gearbox is None) == (design.gearbox is None):
            self._design = design
            self._arrays(design)
            if design.gearbox is not None:
                hybrid.place_hypotheses(self._bank[0], self._gb[5], self._bank[4], self._gb[0][hybrid.G_STATIC_RATIO])
            return
        x = self.state_estimate()
        volts = float(self.history[0])
        self._design = design
        self.take_over(float(x[0]), float(x[1]), float(x[2]), float(x[3]), volts)

    def track(self, theta_ref: float, theta_dot_ref: float, u_ff: float, phi_ref: float = 0.0,
              phi_dot_ref: float = 0.0) -> None:
        """Driving (drive.py): the wheels' angle and rate references, the voltage they take and the lean (and its
        rate) their acceleration takes, from the next step on (zero: balance in place)."""
        self._reference = (float(theta_ref), float(theta_dot_ref), float(u_ff), float(phi_ref), float(phi_dot_ref))

    def step(self, phi: float, phi_dot: float, theta: float, battery_mv: float = math.nan) -> float:
        theta_ref, theta_dot_ref, u_ff, phi_ref, phi_dot_ref = self._reference
        with self._lock:
            if self._pending is not None:
                pending, self._pending = self._pending, None
                self._swap(pending)
        limit = self.output_limit or 0.0
        if self._design.gearbox is not None:
            g, Mc, Mg, land, T, base = self._gb
            C, Z, B, L, mem = self._bank
            applied, u = hybrid.quiet_balance_law(self._law[0], T, limit, g, Mc, Mg, base, C, Z, B, L, mem,
                                                  self.history, phi, phi_dot, theta, battery_mv, TICK, land,
                                                  theta_ref, theta_dot_ref, u_ff, phi_ref, phi_dot_ref)
        else:
            K, M, Phi, g0, g1, lag, T = self._law
            applied, u = balance_law(K, M, Phi, g0, g1, lag, T, limit, self.estimate, self.history,
                                     phi, phi_dot, theta, theta_ref, theta_dot_ref, u_ff, phi_ref, phi_dot_ref)
        self.saturated = applied != u
        self._last = (float(applied), battery_mv)
        return float(applied)

    def excited(self, extra: float) -> None:
        """An identification experiment added ``extra`` volts to the last output: what the motors got is
        what the estimator must predict with (its command memory, and the gearbox law's duties).  Without
        this the estimator's model drifted from the robot it excited: 0.15-0.3 V of PRBS tipped 3 of 6
        balancing runs of a robot 25 % off Table 1 (the gearbox search settled on 5 deg for 3.6)."""
        applied, battery_mv = getattr(self, "_last", (0.0, math.nan))
        self.history[0] += extra
        if self._design.gearbox is not None:
            mem = self._bank[4]
            v_max = max_motor_voltage(battery_mv if math.isfinite(battery_mv) else mem[hybrid.M_VOC])
            mem[hybrid.M_DUTIES] = power_for_volts(applied + extra, v_max) / 100.0


def hybrid_bank() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The gearbox law's arrays: (C, Z, B, L, mem) for sim/control/balance/hybrid.py."""
    n = hybrid.HYPOTHESES
    return (np.zeros((n, N_CONSTANTS)), np.zeros((n + 1, N_STATE)), np.zeros(n), np.zeros(n),
            np.zeros(hybrid.N_MEM))
