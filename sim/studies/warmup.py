"""Load (or compile) every compiled function once, so that no control loop pays for it mid-run.

numba resolves a compiled function at its first call: tens of milliseconds from
the on-disk cache, seconds without one.  A loop at T0 = 10 ms must not meet
that on its first tick; the service calls ``warm_up`` before it accepts runs.
"""
from __future__ import annotations

import numpy as np

from sim.control.balance import hybrid
from sim.control.controllers import DiscretePID, hybrid_bank
from sim.control.gains import DiscreteGains
from sim.control.laws import balance_law, continuous_pid
from sim.physics import drivetrain, dynamics
from sim.physics.nxt_host import NxtHostEstimator
from sim.physics.nxt_io import max_motor_voltage, power_for_volts, tacho_count, volts_available, volts_for_power
from sim.physics.params import linear_model_from_params, table1
from sim.physics.plants import NxtPlant


def warm_up() -> None:
    p = table1()
    x = np.zeros(4)
    for kind, constants in ((dynamics.REDUCED, dynamics.reduced_constants(linear_model_from_params(p))),
                            (dynamics.FULL_V, dynamics.full_constants(p)),
                            (dynamics.FULL_U, dynamics.full_constants(p)),
                            (dynamics.NXT, dynamics.nxt_constants(p))):
        dynamics.advance(kind, constants, x, 0.0, 1e-3, 1e-3)
    dynamics.nxt_volts_for_wheel_acceleration(dynamics.nxt_constants(p), 0.0, 0.0, 0.0, 0.0)
    DiscretePID(DiscreteGains(0.0, 0.0, 0.0, 0.0), 1.0).step(0.0)
    continuous_pid(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # the NXT chain: the robot, the link, the host's estimate, the balancing law
    plant = NxtPlant(p, "volts")
    plant.reset(0.0)
    plant.write(0.5)
    plant.advance(1e-3)
    plant.read()
    host = NxtHostEstimator(drift_alpha=0.99)
    host.start(600.0, 0.5, 0.0)
    host.update(0.0, 600, tacho_count(0.0))
    volts_for_power(power_for_volts(1.0, max_motor_voltage(8000.0)), 8.0)
    volts_available(float("nan"))
    # the balancing law on arrays of its shapes (a design would import python-control, 2.4 s: the service
    # imports it itself, the loop and brick processes need no design)
    balance_law(np.zeros(6), np.zeros((4, 3)), np.eye(4), np.zeros(4), np.zeros(4), 1, 0.01, 0.0, np.zeros(5),
                np.zeros(1), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # ... and its gearbox part (sim/control/balance/hybrid.py), on a robot with play
    C, Z, B, L, mem = hybrid_bank()
    base = drivetrain.robot_constants(p)
    g = np.zeros(hybrid.N_G)
    g[hybrid.G_START_GAP], g[hybrid.G_GAP_STEP], g[hybrid.G_PERIOD] = 0.03, 0.03, 2.0
    g[hybrid.G_STATIC_RATIO], g[hybrid.G_RATE_SD], g[hybrid.G_TACHO_SD], g[hybrid.G_CATCH_UP] = 1.5, 0.02, 0.01, 1.0
    history = np.zeros(1)
    K = np.array([-30.0, -2.5, -0.7, -1.2, -0.4, 0.05])
    hybrid.reset_law(C, Z, B, L, mem, base, g, history, 0.0)
    for battery in (float("nan"), 8000.0):
        for _ in range(3):
            hybrid.quiet_balance_law(K, 0.01, 0.0, g, np.zeros((6, 3)), np.zeros((6, 2)), base, C, Z, B, L, mem,
                                     history, 0.001, 0.0, 0.0, battery, 1e-3, 3, 0.0, 0.0, 0.0, 0.0, 0.0)
    hybrid.take_over_law(C, Z, B, L, mem, base, g, history, K, 0.0, 0.0, 0.0, 0.0, 0.1, 8.0)
    hybrid.place_hypotheses(C, base, mem, 1.5)
