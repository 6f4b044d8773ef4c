"""Driving (issue 20), without a server: the yaw in the physics, the references and the dead-man rule, and the
service's own loop step (ControlStep on the simulated `nxt` plant, in simulated time) driving a square."""
from __future__ import annotations

import math

import numpy as np
import pytest

from service.hardware import PlantConfig, make_hardware
from service.loop import ControlStep, Scheduler, SimulatedClock, StepConfig
from sim.control.drive import DriveLimits, DriveReference, check_command, drive_setup
from sim.errors import ParameterError
from sim.kinds.balance_law import BalanceLaw
from sim.physics import yaw
from sim.physics.nxt_robot import NxtRobot
from sim.physics.odometry import Odometry
from sim.physics.params import table1
from sim.physics.profile import RobotProfile

P = table1()
T = 0.01


def rolling(p, right: float, left: float, seconds: float) -> NxtRobot:
    """The robot with its body held upright by hand (no balancing needed) and its wheels on the floor: each motor
    at its own duty for ``seconds``."""
    robot = NxtRobot(p.with_changes(M=0.6), seed=1)
    robot.release()
    robot.set_duty(1, right)
    robot.set_duty(2, left)
    for _ in range(int(seconds / robot.tick)):
        robot.state[0] = robot.state[1] = 0.0          # held upright: only the wheels and the yaw move
        robot.step()
    return robot


def test_equal_duties_turn_the_robot_toward_its_weaker_motor_and_equal_motors_drive_straight():
    weak_left = rolling(P, 40.0, 40.0, 2.0)
    assert weak_left.yaw_state[yaw.YAW] > math.radians(5)             # the stronger right wheel gets ahead
    x, y, heading = weak_left.true_pose()
    assert x > 0.3 and y > 0 and heading == weak_left.yaw_state[yaw.YAW]
    straight = rolling(P.with_changes(left_motor_strength=1.0), 40.0, 40.0, 2.0)
    assert straight.yaw_state[yaw.YAW] == 0.0 and straight.true_pose()[1] == 0.0


def test_a_turn_in_place_reaches_the_yaw_equation_s_steady_rate_and_the_tachos_part_by_it():
    """Opposite duties on equal motors: the yaw settles where the motors' torque difference meets the damping and
    the two frictions (sim/physics/yaw.py); the tachos then differ by 2 (W / 2R) psi."""
    p = P.with_changes(left_motor_strength=1.0, battery_resistance=0.0)
    robot = rolling(p, 30.0, -30.0, 1.0)
    c = robot.yaw_constants
    v = 0.30 * (0.001089 * robot.battery_mv - 0.625)
    steady = (c[yaw.HALF_TRACK] * c[yaw.ALPHA] * 2 * v - c[yaw.COULOMB_YAW]) / c[yaw.DAMPING]
    assert robot.yaw_state[yaw.YAW_RATE] == pytest.approx(steady, rel=1e-6)
    assert abs(robot.true_pose()[0]) < 0.01                            # in place
    right, left = robot.motor_angle_deg(1), robot.motor_angle_deg(2)
    assert right - left == pytest.approx(2 * math.degrees(c[yaw.HALF_TRACK] * robot.yaw_state[yaw.YAW]))
    odometry = Odometry(p.R, p.W)
    assert odometry.update(right, left, 0.0)[2] == pytest.approx(robot.yaw_state[yaw.YAW])


def test_static_friction_holds_a_small_turn_and_a_larger_one_breaks_it():
    p = P.with_changes(left_motor_strength=1.0)
    assert rolling(p, 3.0, -3.0, 0.5).yaw_state[yaw.YAW] == 0.0       # 0.24 V each way: below the static 0.38
    assert rolling(p, 12.0, -12.0, 0.5).yaw_state[yaw.YAW] > 0.05


def test_the_references_are_jerk_limited_end_on_time_and_roll_exactly_the_commanded_distance():
    limits = DriveLimits()
    ref = DriveReference(limits, P.R)
    speeds, accels = [], []
    for k in range(1500):
        t = k * T
        ref.set_command(*((0.2, 0.5) if t < 5.0 else (0.0, 0.0)), t)   # a stick held 5 s, then let go
        r = ref.step(t, T)
        speeds.append(r.speed)
        accels.append(r.accel)
    speeds_, accels_ = np.array(speeds), np.array(accels)
    released = int(round(5.0 / T))                                           # the first sample of the stop
    going, stopping = slice(0, released), slice(released - 1, None)          # toward 0.2 m/s; toward a stop
    assert np.abs(np.diff(speeds_[going])).max() <= limits.accel * T + 1e-12   # the acceleration's limit
    assert np.abs(np.diff(accels_[going])).max() <= limits.jerk * T + 1e-12    # and its rate's
    assert np.abs(np.diff(speeds_[stopping])).max() <= limits.brake * T + 1e-12   # the brake's, toward zero
    assert np.abs(np.diff(accels_[stopping])).max() <= limits.brake_jerk * T + 1e-12
    assert np.abs(np.diff(accels_[stopping])).max() > limits.jerk * T          # (a stop is quicker than a start)
    assert max(speeds) == pytest.approx(0.2, abs=1e-9) and speeds[-1] == 0.0
    # no tail: 0.2 m/s to 0 takes 0.2 / brake + brake / brake_jerk, to the sample (the low-pass of before: ~2.5 s)
    done = next(k for k in range(released, len(speeds)) if speeds[k] == 0.0)
    assert (done - released) * T <= 0.2 / limits.brake + limits.brake / limits.brake_jerk + 2 * T
    # what the command asked for: 5 s x 0.2 m/s and 5 s x 0.5 rad/s; a symmetric ramp moves it in time, not in
    # length: the turn's; the speed's stop is the quicker one, so the robot stops short by half the difference
    up = 0.2 / limits.accel + limits.accel / limits.jerk
    down = 0.2 / limits.brake + limits.brake / limits.brake_jerk
    assert r.theta * P.R == pytest.approx(0.2 * (5.0 - (up - down) / 2), abs=2e-3)
    assert r.heading == pytest.approx(2.5, abs=5e-3)


def test_a_drive_reference_carries_the_lean_its_acceleration_takes():
    from sim.control.drive import Driver, drive_setup
    setup = drive_setup(P)
    lean, volts = setup.lean_per_wheel_accel, setup.volts_per_wheel_accel
    # (B1) at a steady acceleration: the body leans forward ((a + c) / M g L per rad/s^2: 1.6 a / g here)
    a_lin = 0.3
    assert lean * a_lin / P.R == pytest.approx(a_lin / 9.81 * (P.wheel_inertia_term + P.coupling)
                                               / (P.M * P.L * P.R), rel=1e-9)
    assert 1.4 < lean * a_lin / P.R / (a_lin / 9.81) < 1.8 and volts > 0
    d = Driver(setup, DriveLimits(), T)
    d.command(0.3, 0.0, 0.0)
    for k in range(30):
        d.step_refs(k * T)
    theta, rate, u_ff, phi_ref, phi_dot_ref = d.wheel_reference()
    assert d.refs.accel > 0 and phi_ref == pytest.approx(lean * d.refs.accel / P.R) and phi_ref > 0
    assert u_ff == pytest.approx(setup.volts_per_wheel_rate * rate + volts * d.refs.accel / P.R)


def test_the_dead_man_rule_zeroes_the_target_after_the_stated_time_and_not_before():
    ref = DriveReference(DriveLimits(deadman=0.5), P.R)
    ref.set_command(0.1, -1.0, 1.0)
    assert ref.target(1.5) == (0.1, -1.0) and ref.fresh(1.5)
    assert ref.target(1.51) == (0.0, 0.0) and not ref.fresh(1.51)
    ref.set_limits(DriveLimits(deadman=2.0))
    assert ref.target(2.9) == (0.1, -1.0)


@pytest.mark.parametrize("speed,turn,field,text", [
    (math.nan, 0.0, "speed", "finite"), (0.0, math.inf, "turn", "finite"), (0.5, 0.0, "speed", "[-0.3, 0.3] m/s"),
    (0.0, -2.5, "turn", "[-2, 2] rad/s"), ("fast", 0.0, "speed", "finite"), (True, 0.0, "speed", "finite")])
def test_a_bad_command_names_the_field_and_the_limit(speed, turn, field, text):
    with pytest.raises(ParameterError) as err:
        check_command(speed, turn, DriveLimits())
    assert err.value.field == field and text in err.value.message


def _loop(p, seconds: float, stick, deadman: float = 0.5, every: int = 10):
    """The service's ControlStep on the simulated `nxt` plant in simulated time; ``stick(t)`` gives the command a
    stick would send at t (None: nothing sent), sent every ``every`` samples."""
    robot = RobotProfile().with_robot_settings({k: getattr(p, k) for k in ("left_motor_strength",)})
    config = PlantConfig(kind="sim", fidelity="nxt", profile=robot)
    hw = make_hardware(config, T)
    law = BalanceLaw.default(config.loop_context())
    hw.start(math.radians(0.6), 0.0)
    step = ControlStep(hw, law, StepConfig(T, seconds, None, math.radians(45),
                                           drive_limits=DriveLimits(deadman=deadman)), on_event=lambda e: None,
                       phi0=math.radians(0.6))
    ticks = []

    def on_sample(tick, _timing):
        ticks.append(tick)
        if tick.k % every == every - 1:
            command = stick(tick.t + T)
            if command is not None:
                step.drive(*command)
    ends = []
    Scheduler(step, SimulatedClock(), T, on_sample=on_sample, on_end=ends.append).run()
    return ticks, ends[0]


def square_stick(t: float):
    """1 m forward at 0.2 m/s, 1 s still, 90 deg left at 1 rad/s, 1 s still; four times, from t = 2 s."""
    leg = 5.0 + 1.0 + math.pi / 2 + 1.0
    s = t - 2.0
    if s < 0 or s >= 4 * leg:
        return None if s < 0 else (0.0, 0.0)
    s %= leg
    if s < 5.0:
        return 0.2, 0.0
    if 6.0 <= s < 6.0 + math.pi / 2:
        return 0.0, 1.0
    return 0.0, 0.0


def test_the_loop_drives_a_square_and_ends_where_it_began_without_leaning_past_5_deg():
    ticks, end = _loop(P, 2.0 + 4 * (7.0 + math.pi / 2) + 3.0, square_stick, every=1)
    assert end.reason == "duration"
    last = ticks[-1].measurement
    assert ticks[-1].drive.heading == pytest.approx(2 * math.pi, abs=math.radians(0.6))   # as commanded
    lean = max(abs(t.measurement.true_state[0]) for t in ticks)
    assert math.hypot(last.x, last.y) < 0.10 and abs(last.heading - 2 * math.pi) < math.radians(10)
    assert math.degrees(lean) < 5.0
    true_x, true_y, true_yaw = last.true_state[4:7]
    assert math.hypot(true_x - last.x, true_y - last.y) < 0.05     # the odometry kept up with the truth
    # the commands and the references are in every tick (the records carry them)
    assert all(t.drive is not None for t in ticks) and max(t.drive.speed for t in ticks) == pytest.approx(0.2, 1e-3)
    # the yaw loop worked for its heading: without it the 4 % weaker left motor turns the robot on each leg
    assert max(abs(t.steer) for t in ticks) > 0.0


def test_a_stick_step_to_full_speed_and_its_release_lean_the_robot_less_than_8_deg():
    full = DriveLimits().max_speed
    ticks, end = _loop(P, 12.0, lambda t: (full, 0.0) if 2.0 <= t < 7.0 else None)
    lean = max(abs(t.measurement.true_state[0]) for t in ticks)
    assert end.reason == "duration" and math.degrees(lean) < 8.0
    assert max(t.drive.speed for t in ticks) == pytest.approx(full, rel=1e-3)
    # released at 7 s (nothing more sent): the command lapses 0.5 s after the last one, the robot comes to a stop
    lapsed = next(t for t in ticks if t.t > 6.0 and not t.drive.fresh)
    assert lapsed.drive.age == pytest.approx(0.5 + T, abs=T / 2)
    assert abs(ticks[-1].drive.speed) < 1e-3
    assert abs(ticks[-1].measurement.x - ticks[-100].measurement.x) < 0.02        # still, within the play's hunting
    # a stop is a stop: the wheels at rest within 1.5 s of the dead-man time (the wheel speed averaged over the
    # last 0.5 s: within the play the standing robot's wheels swing at up to 0.06-0.09 m/s), leaning no more
    # than on the way up
    v = np.array([t.measurement.true_state[3] * P.R for t in ticks])
    rolling = np.convolve(v, np.ones(50) / 50)[:v.size]
    after = [t.t >= lapsed.t for t in ticks]
    moving = [t.t for t, a, r in zip(ticks, after, rolling, strict=True) if a and abs(r) > 0.02]
    assert not moving or moving[-1] - lapsed.t <= 1.5
    stop = max(abs(t.measurement.true_state[0]) for t in ticks if t.t >= 7.0)
    assert math.degrees(stop) < 8.0


def test_the_papers_pid_has_no_driver_and_the_balancer_has_one():
    from sim.kinds.pid_law import PidLaw
    config = PlantConfig(kind="sim", fidelity="full")
    law = PidLaw.default(config.loop_context())
    assert law.drive is None
    hw = make_hardware(config, law.sample_time)
    step = ControlStep(hw, law, StepConfig(law.sample_time, 1.0, 9.0, math.radians(45)), on_event=lambda e: None)
    assert step.driver is None and step.drive(0.1, 0.0) is False
    assert BalanceLaw.default(PlantConfig(kind="sim", fidelity="nxt").loop_context()).drive == drive_setup(P)


# -------------------------------------------------------------------------- the REST contract
def test_drive_without_a_run_is_refused_with_the_reason_and_bad_fields_name_their_limit(client):
    status = client.get("/api/drive").json()
    assert status["available"] is False and status["kind"] == "pid" and status["deadman"] == 0.5
    r = client.put("/api/drive", json={"speed": 0.1, "turn": 0.0})
    assert r.status_code == 409 and "needs an active run" in r.json()["detail"]
    for body, field in (({"speed": 0.9}, "speed"), ({"turn": -7.0}, "turn"), ({"speed": "fast"}, "speed"),
                        ({"speed": 0.1, "forward": 1}, "forward")):
        r = client.put("/api/drive", json=body)
        assert r.status_code == 422 and field in r.text, body
    r = client.put("/api/drive", content=b'{"speed": NaN}', headers={"content-type": "application/json"})
    assert r.status_code == 422 and "speed" in r.text
    r = client.put("/api/drive/settings", json={"deadman": 20})
    assert r.status_code == 422 and "deadman" in r.text and "[0.05, 10]" in r.text
    assert client.get("/api/drive").json()["deadman"] == 0.5                     # a refused change changes nothing
    assert client.put("/api/drive/settings", json={"deadman": 1.5}).json()["deadman"] == 1.5


@pytest.mark.realtime          # wall-clock runs: the robot must go on balancing while commands are refused
def test_refused_commands_leave_the_run_balancing_and_a_good_one_drives_it(client):
    import time

    from tests.helpers import wait_ended
    pid = client.post("/api/runs", json={"duration": 1.5}).json()           # the paper's PID on the sim plant
    r = client.put("/api/drive", json={"speed": 0.1, "turn": 0.0})
    assert r.status_code == 409 and "paper's PID" in r.json()["detail"]
    assert client.get(f"/api/runs/{pid['id']}").json()["status"] == "running"
    assert wait_ended(client.get, pid["id"])["end_reason"] == "duration"
    client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt"})        # the balancer drives
    run = client.post("/api/runs", json={"duration": 6}).json()
    time.sleep(1.0)
    for body in ({"speed": math.nan}, {"speed": 2.0}, {"turn": 9.0}):
        r = client.put("/api/drive", content=_json(body), headers={"content-type": "application/json"})
        assert r.status_code == 422
    assert client.get(f"/api/runs/{run['id']}").json()["status"] == "running"
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:                                        # a stick at 10 Hz for 2 s
        r = client.put("/api/drive", json={"speed": 0.2, "turn": 0.0, "source": "gamepad"})
        assert r.status_code == 200 and r.json()["run"] == run["id"]
        time.sleep(0.1)
    assert client.get("/api/drive").json()["last_command"]["source"] == "gamepad"
    info = wait_ended(client.get, run["id"])
    assert info["end_reason"] == "duration"
    from tests.helpers import mcap_topic
    states = mcap_topic(client.get(f"/api/runs/{run['id']}/mcap").content, "/pendulum/state")
    assert max(s["ref_speed"] for s in states) > 0.15 and states[-1]["x"] > 0.2
    assert max(abs(s["true_phi"]) for s in states) < math.radians(8)
    assert {"drive_speed", "drive_turn", "drive_fresh", "drive_age", "ref_theta", "ref_heading", "heading", "x", "y",
            "tacho_right", "tacho_left", "steer", "true_x", "true_yaw"} <= states[-1].keys()
    # a replay gives the recorded drive commands again (as a timeline: from the sample each came in force at)
    replay = client.post(f"/api/runs/{run['id']}/replay", json={}).json()
    assert wait_ended(client.get, replay["id"])["end_reason"] == "duration"
    assert replay["request"]["drives"][0][1:] == [0.2, 0.0]
    again = mcap_topic(client.get(f"/api/runs/{replay['id']}/mcap").content, "/pendulum/state")
    assert [s["ref_speed"] for s in again] == pytest.approx([s["ref_speed"] for s in states], abs=1e-9)
    assert again[-1]["x"] == pytest.approx(states[-1]["x"], abs=0.01)


def _json(body: dict) -> bytes:
    import json
    return json.dumps(body).encode()           # (NaN as the token Python's parser reads)
