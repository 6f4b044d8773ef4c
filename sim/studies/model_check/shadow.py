"""The shadow model: what a controller's design predicts, in closed loop with a copy of the controller.

Stepped one sample at a time beside a run, from the run's initial state, with the run's gain changes
and pushes, it shows what the design predicts the robot does; the gap between the two is how far
the design's model is from the robot (small for the simulated full model, larger for the `nxt`
physics with its motors, quantization and noise).

- PID: the reduced model (42) discretized by exact ZOH at T0 (sim.models.discretize), in closed loop with the
  discrete PID (68) on -phi: x = [phi, phi_dot], x(k+1) = Phi x(k) + Gamma u(k).
- Balancing controller: the robot as the `nxt` physics has it (sim/physics/plants.py's NxtPlant with the plant's
  parameters: the gear play, dry friction and sagging battery, PWM and tacho quantized, the link delay),
  its gyro without noise or drift, in closed loop with a copy of the controller (its gearbox search
  included).  The design's linear model would predict a still robot where the real one keeps a limit
  cycle: the shadow shows the one the physics has.
"""
from __future__ import annotations

import numpy as np

from sim.control.balance import BalanceDesign
from sim.control.controllers import BalanceController, DiscretePID
from sim.control.gains import DiscreteGains
from sim.models.discretize import discretize
from sim.physics.nxt_host import offset_tracking_alpha
from sim.physics.nxt_robot import GyroConfig
from sim.physics.params import LinearReducedModel, PhysicalParams, table1
from sim.physics.plants import NxtConfig, NxtPlant


class PidShadow:
    """The PID's design model (the reduced model) in closed loop with a copy of the PID."""

    kind = "pid"

    def __init__(self, model: LinearReducedModel, gains: DiscreteGains, sample_time: float,
                 u_limit: float | None, phi0: float, phi_dot0: float = 0.0) -> None:
        dm = discretize(model, sample_time, "zoh")
        self.Phi, self.Gamma = dm.Phi, dm.Gamma[:, 0]
        self.pid = DiscretePID(gains, u_limit)
        self.x = np.array([phi0, phi_dot0], dtype=float)

    def step(self) -> tuple[float, float]:
        """(phi, u) at this sample (rad, the PID's u), then the model advances one period."""
        phi = float(self.x[0])
        u = self.pid.step(-phi)
        self.x = self.Phi @ self.x + self.Gamma * u
        return phi, u

    def push(self, phi_dot_change: float) -> None:
        self.x[1] += phi_dot_change

    def set_law(self, gains: DiscreteGains) -> None:
        self.pid.set_gains(gains)


class BalanceShadow:
    """The `nxt` physics of the plant (noise-free gyro) in closed loop with a copy of the balancer (volts)."""

    kind = "balance"

    def __init__(self, design: BalanceDesign, u_limit: float | None, phi0: float, phi_dot0: float = 0.0,
                 theta0: float = 0.0, theta_dot0: float = 0.0, params: PhysicalParams | None = None,
                 delay: float | None = None) -> None:
        g = design.gains
        config = NxtConfig(link_delay=g.delay if delay is None else delay,
                           gyro=GyroConfig(noise_counts=0.0, drift_counts_per_sqrt_s=0.0),
                           gyro_drift_alpha=offset_tracking_alpha(g.sample_time))
        self.plant = NxtPlant(params or table1(), "volts", config=config)
        self.plant.reset(phi0, phi_dot0)
        if theta0 or theta_dot0:
            self.plant.x = np.array([phi0, phi_dot0, theta0, theta_dot0])
        self.sample_time = g.sample_time
        self.controller = BalanceController(design, u_limit)
        self.controller.reset(phi0)

    @property
    def x(self) -> np.ndarray:
        return self.plant.x

    def step(self) -> tuple[float, float]:
        """(phi, u) at this sample (rad, volts), then the robot advances one period."""
        phi = float(self.plant.x[0])
        r = self.plant.read()
        u = self.controller.step(r.phi, r.phi_dot, r.theta, r.battery_mv)
        self.plant.write(u, in_volts=True)
        self.plant.advance(self.sample_time)
        return phi, u

    def push(self, phi_dot_change: float) -> None:
        self.plant.push(phi_dot_change)

    def set_law(self, design: BalanceDesign) -> None:
        self.controller.set_design(design)
