"""Everything numba compiles, compiled now: once per machine, so that no first start, preview, robustness estimate
or reproduction waits for the compiler.

numba compiles a function at its first call with each set of argument types and keeps the machine code in its
on-disk cache (``__pycache__`` beside the source; a changed source is compiled again).  On an empty cache the
service's warm-up alone takes ~20 s and the Monte Carlo kernels ~45 s more.  ``GROUPS`` calls every compiled
entry point the product uses, with the types it uses them with, on inputs small enough that the calls
themselves cost nothing; the groups are independent, so two processes can share them (service/cli's
``nxt-balance compile`` does).  A group whose code is already in the cache loads it in a second or two.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


def the_control_loop() -> None:
    """The robot, its sensors and link, the laws: what a run calls on every tick (sim/studies/warmup.py)."""
    from sim.studies.warmup import warm_up
    warm_up()


def the_balancing_monte_carlo() -> None:
    """The robustness estimate and the auto-tuner: the lane kernel with the gearbox part and with the linear law
    alone (sim/kernels/balance_lanes.py)."""
    from dataclasses import replace

    from sim.control.balance import design_lqr
    from sim.physics.params import table1
    from sim.studies import robustness
    design = design_lqr(table1())
    for d in (design, replace(design, gearbox=None)):
        robustness.estimate(d, runs=4, duration=0.5, seed=0)


def the_pid_batches() -> None:
    """The reproduction's PID batches (both fidelities' lanes), the continuous loop and the sampled loop."""
    from sim.control.design import PoleSpec, design_continuous, design_discrete
    from sim.physics.params import model_preset, table1
    from sim.physics.plants import make_plant
    from sim.studies.batch import simulate_batch
    from sim.studies.simulate import simulate_continuous, simulate_sampled
    m = model_preset("table1")
    gains = design_discrete(m, PoleSpec(zeta=0.707, wn=5.0)).gains
    for fidelity in ("reduced", "full"):
        simulate_batch(fidelity, gains, phi0=np.array([0.01, 0.02]), duration=0.3, model=m, params=table1())
        simulate_sampled(make_plant(fidelity, model=m, params=table1()), gains, 0.1, 0.3)
    continuous = design_continuous(m, PoleSpec(zeta=0.707, wn=5.0)).gains
    for fidelity in ("reduced", "full"):
        simulate_continuous(fidelity, continuous, 0.05, model=m, params=table1())


def the_identification_replays() -> None:
    """The fits' replays of recorded PWM on the physics and the body test's pendulum (sim/kernels/replay_kernels.py)."""
    from sim.kernels.replay_kernels import balance_innovations_many, lying_motor_angles, push_rates, swing_rates
    from sim.physics.drivetrain import lying_constants, robot_constants
    from sim.physics.nxt_io import TICK
    from sim.physics.params import table1
    p = table1()
    n = 8
    power = np.zeros(n)
    gyro_tick: np.ndarray = np.arange(n, dtype=np.int64) * 10      # (the kernels take int64 ticks as they come)
    write_tick: np.ndarray = gyro_tick + 2
    lying_motor_angles(lying_constants(p), power, gyro_tick, write_tick, 8000.0, TICK)
    balance_innovations_many(robot_constants(p), power, gyro_tick, write_tick, 8000.0, TICK, np.zeros(n),
                             np.zeros(n), np.zeros((1, 5, 2)), 1.0)
    swing_rates(np.arange(n, dtype=np.float64) * 0.003, 100.0, 0.1, 0.5, 0.03, 0.5, 0.0, 0.002)
    push_rates(np.arange(n, dtype=np.float64) * 0.003, np.full(n, 2.0), 100.0, 5.0, 0.5, 20.0, 0.03, 0.0, 0.0, 0.0,
               0.002)
    the_model_trust_fit()


def the_model_trust_fit() -> None:
    """The model-trust figure's window fit, which runs beside every run on an NXT (sim/kernels/trust_kernel.py):
    one window of a robot at rest, on one phase."""
    from sim.physics.params import table1
    from sim.studies.model_check.trust import WINDOW, ModelTrust, TrustSample
    trust = ModelTrust(table1(), 1.0, phases=(0.0,))
    for k in range(WINDOW + 1):
        trust.add(TrustSample(k, 600.0, 0.0, 0.0, 0.0, 0.0, 8000.0, k * 0.01, 0.004))


def the_reference_kernels() -> None:
    """The scalar kernels the lane kernels are checked against (tests, benchmarks)."""
    from sim.control.balance import design_lqr
    from sim.kernels.batch_kernel import run_balance_batch, run_batch
    from sim.physics.dynamics import FULL_V, REDUCED
    from sim.physics.params import table1
    from sim.studies import robustness
    design = design_lqr(table1())
    conditions = robustness.draw(2, robustness.Spread(), design, np.random.default_rng(0))
    robustness.run(design, conditions, 0.2, kernel=run_balance_batch)
    row = np.ones((2, 4))
    for kind in (REDUCED, FULL_V):
        run_batch(kind, row, row, np.zeros((2, 2)), 0.1, 10, 15.0, math.radians(45), 2)


GROUPS: tuple[tuple[str, str, Callable[[], None]], ...] = (
    ("loop", "the control loop (the robot, its sensors and link, the laws)", the_control_loop),
    ("monte-carlo", "the balancing Monte Carlo (robustness estimate, auto-tune)", the_balancing_monte_carlo),
    ("pid", "the PID batches and loops (reproduction, previews)", the_pid_batches),
    ("identification", "the identification replays (fits) and the model-trust fit", the_identification_replays),
    ("reference", "the reference kernels (tests, benchmarks)", the_reference_kernels),
)
