"""One NXT I/O chain (sim/physics/nxt_io.py): the simulated `nxt` plant and the emulated brick are the same robot,
the noise is a pure function of (seed, stream, index), and the copies the arrows force stay pinned."""
import math

import numpy as np
import pytest

from nxt_link import brick as nxt_brick
from nxt_link import emulator
from nxt_link import protocol as P
from nxt_link.emulator import BrickConfig, EmulatedBrick
from sim.control.balance import design_lqr
from sim.control.controllers import BalanceController
from sim.physics import drivetrain, nxt_io
from sim.physics.nxt_host import NxtHostEstimator, offset_tracking_alpha
from sim.physics.nxt_robot import NxtRobot
from sim.physics.params import table1
from sim.physics.plants import NxtConfig, NxtPlant

P1 = table1()


class ManualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _reply(brick: EmulatedBrick, telegram: bytes):
    return P.decode(brick.handle(telegram), telegram[1])


def test_the_simulated_plant_and_the_emulated_brick_are_the_same_robot():
    """The same seed, the same commands at the same ticks: the brick's telegrams give exactly the gyro counts,
    tachos and battery readings the simulated plant reads, and the robots' states agree to the last bit (the
    drivetrain with its play, friction and sagging battery; the balancer with its gearbox search)."""
    seed, T, delay = 11, 0.01, 0.003
    plant = NxtPlant(P1, "volts", config=NxtConfig(seed=seed, link_delay=delay,
                                                   gyro_drift_alpha=offset_tracking_alpha(T)))
    plant.reset(math.radians(1.5))
    design = design_lqr(P1)
    assert design.gearbox is not None
    law = BalanceController(design)
    law.reset(math.radians(1.5))

    clock = ManualClock()
    robot = NxtRobot(P1, seed=seed)
    brick = EmulatedBrick(robot, BrickConfig(), clock=clock)
    _reply(brick, P.set_input_mode(3, P.SENSOR_LIGHT_INACTIVE, P.MODE_RAW))
    robot.reset(math.radians(1.5))
    calibration = []
    for tick in range(NxtConfig().calibration_samples):       # held still, one reading per tick, as the plant does
        clock.t = tick * nxt_io.TICK
        calibration.append(_reply(brick, P.get_input_values(3)).raw)
    clock.t = len(calibration) * nxt_io.TICK
    robot.advance(clock.t)
    robot.release()
    battery, battery_tick = _reply(brick, P.get_battery_level()), robot.ticks      # read before the run
    host = NxtHostEstimator(drift_alpha=offset_tracking_alpha(T))
    host.calibrate(calibration)
    host.phi = math.radians(1.5)
    assert (host.offset, host.noise) == plant.calibration
    emulated = BalanceController(design)
    emulated.reset(math.radians(1.5))
    start = clock.t
    readings = 0
    for k in range(300):
        sim_reading = plant.read()
        u = law.step(sim_reading.phi, sim_reading.phi_dot, sim_reading.theta, sim_reading.battery_mv)
        plant.write(u, in_volts=True)
        clock.t = start + k * T
        raw = _reply(brick, P.get_input_values(3)).raw
        right = _reply(brick, P.get_output_state(P.PORT_B)).rotation_count
        left = _reply(brick, P.get_output_state(P.PORT_C)).rotation_count
        assert (raw, (right, left), battery) == (sim_reading.gyro_raw, sim_reading.tachos, sim_reading.battery_mv), k
        phi, rate, theta, _ = host.update(k * T, raw, nxt_io.mean_tacho(right, left))
        assert emulated.step(phi, rate, theta, battery) == u
        due = (robot.ticks - battery_tick) * nxt_io.TICK >= 1.0 - 1e-9
        clock.t = start + k * T + delay                        # the motor telegram arrives a link delay later
        power = nxt_io.power_for_volts(u, nxt_io.max_motor_voltage(battery))
        brick.handle(P.set_output_state(P.PORT_ALL, power, P.MOTORON | P.BRAKE))
        if due:                                                # the battery now and then, after a motor command
            battery, battery_tick = _reply(brick, P.get_battery_level()), robot.ticks
            readings += 1
        for _ in range(round(T / nxt_io.TICK)):
            plant.advance(nxt_io.TICK)
    clock.t = start + 300 * T
    robot.advance(clock.t)
    assert readings == 2 and np.array_equal(robot.state, plant.robot.state) and abs(plant.x[0]) < math.radians(2)
    assert np.array_equal(robot.yaw_state, plant.robot.yaw_state) and robot.yaw_state[1] != 0.0   # the weak motor


def test_the_noise_is_a_pure_function_of_seed_stream_and_index():
    draws = np.array([nxt_io.normal(3, nxt_io.GYRO_NOISE_STREAM, i) for i in range(20000)])
    assert abs(draws.mean()) < 0.03 and abs(draws.std() - 1) < 0.02          # standard normal
    assert abs(np.corrcoef(draws[:-1], draws[1:])[0, 1]) < 0.03              # successive draws independent
    again = [nxt_io.normal(3, nxt_io.GYRO_NOISE_STREAM, i) for i in reversed(range(100))]
    assert list(reversed(again)) == list(draws[:100])                         # order does not matter
    assert nxt_io.normal(4, nxt_io.GYRO_NOISE_STREAM, 0) != draws[0]
    assert nxt_io.normal(3, nxt_io.GYRO_DRIFT_STREAM, 0) != draws[0]


def test_a_reading_within_one_tick_is_the_same_sample_and_duties_wait_for_the_next_tick():
    robot = NxtRobot(P1, seed=2)
    robot.reset(0.0)
    robot.release()
    robot.advance(0.0104)
    assert robot.ticks == 10 and robot.gyro_counts() == robot.gyro_counts()    # sample-and-hold
    robot.set_duty(1, 50)
    robot.set_duty(2, 50)
    assert robot.volts() == 0.0
    robot.advance(0.0109)                                   # still the same tick
    assert robot.volts() == 0.0
    robot.advance(0.0111)                                   # the next tick takes the new duty...
    robot.advance(0.0121)
    assert 0.4 * robot.v_max < robot.volts() < 0.5 * robot.v_max      # (the battery sags under the load)
    assert robot.state[drivetrain.PSI_M] > 0                # ...and the motors turn (through the play first)


def test_the_host_chain_turns_counts_into_rates_and_tracks_the_offset():
    host = NxtHostEstimator(drift_alpha=0.9)
    host.start(600.0, 0.5, 0.0)
    assert host.rate(610) == pytest.approx(math.radians(10 * 0.9 + 0.0), rel=0.2)
    for _ in range(200):
        host.rate(605)
    assert host.offset == pytest.approx(605, abs=0.01)
    fixed = NxtHostEstimator()
    fixed.start(600.0, 0.5, 0.0)
    assert fixed.rate(610) == pytest.approx(math.radians(10)) and fixed.offset == 600.0


def test_the_copies_the_arrows_force_are_pinned():
    """nxt_link imports nothing of sim/ (and the reverse): its volts -> PWM rule must stay sim's."""
    for mv in (6500.0, 7200.0, 8000.0, 8400.0, 9300.0):
        assert nxt_brick.max_motor_voltage(mv) == nxt_io.max_motor_voltage(mv)
        for volts in (-20.0, -3.3, -0.04, 0.0, 0.04, 1.26, 5.0, 20.0, float("nan")):
            assert nxt_brick.volts_to_power(volts, mv) == nxt_io.power_for_volts(volts, nxt_io.max_motor_voltage(mv))
    for mv in (0.0, 13.8, 13.848, 7391.2, 7999.99, 8000.0, 9300.5):
        assert emulator.battery_reading_mv(mv) == nxt_io.battery_reading_mv(mv)
