"""The guided setup (issue 31): a background job of steps that wait for the person, the body identified from two
swings held by the wheels, the fit of the latest experiments, an emergency stop during a step, and balancing
refused on a real NXT until its wiring passed."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.domain.setup_steps import STEPS
from service.hardware import body_test
from service.http_api.app import create_app
from service.settings import Settings
from sim.kernels.replay_kernels import push_rates
from sim.physics.nxt_robot import NxtRobot
from sim.physics.profile import rehearsal_robot
from sim.studies.body.swings import SwingRecording, body_from_swings, fit_swings
from tests.helpers import LOOPBACK

JSON = {"content-type": "application/json"}
LIFT = 45.0


def _swing(robot: NxtRobot, mass: float, height: float, pushes: bool) -> SwingRecording:
    """A body test on the robot itself (no link): hung, lifted 45 deg and let go, the rate every 3 ms (the
    hand as a hand is), then the motors' pushes in brake mode."""
    for port in range(3):
        robot.set_floating(port, True)
    robot.hang(mass, height, seed=3)
    robot.lift(math.radians(LIFT), 0.02)
    t, raw, duty, braked, battery = [], [], [], [], []
    schedule = [(0.0, 6.0, False)] + ([(float(power), seconds, True) for power, seconds in body_test.PUSHES]
                                      if pushes else [])
    reading = robot.battery_level_mv()
    for power, seconds, brake in schedule:
        for port in (1, 2):
            robot.set_floating(port, not brake)
            robot.set_duty(port, power)
        end = robot.t + seconds
        first = True
        while robot.t < end:
            for _ in range(3):
                robot.step()
            if first and power != 0:        # as service/hardware/body_test.py: read under the push's load
                reading = robot.battery_level_mv()
            first = False
            t.append(robot.t)
            raw.append(robot.gyro_counts())
            duty.append(power)
            braked.append(brake)
            battery.append(reading)
    return SwingRecording(t, raw, duty, braked, robot.gyro.offset, battery, mass, height,
                          robot.gyro.counts_per_deg_s, 1)


def test_two_swings_and_a_scale_give_the_body_and_kt_of_a_robot_that_is_not_table_1():
    """random:1 (25 % off Table 1 in M, L, Kt, ...): M L within 5 %, Jphi and Kt within 10 % (issue 31's targets)
    from the robot's own physics (gear play, dry friction, the hand's tremor, the gyro's noise), and the period's
    law checked: the taped mass slows the swing."""
    truth = rehearsal_robot(1)
    p = truth.params()
    plain, taped = fit_swings([_swing(NxtRobot(p, gyro=truth.gyro()), 0.0, 0.0, pushes=True),
                               _swing(NxtRobot(p, gyro=truth.gyro()), 0.2, 0.2, pushes=False)])
    j1 = p.M * p.L ** 2 + p.Jphi + 2 * p.n ** 2 * p.jm
    assert plain.value("w2") == pytest.approx(p.M * p.g * p.L / j1, rel=0.03)
    assert taped.value("w2") < plain.value("w2")
    body = body_from_swings(plain, taped, round(p.M + 2 * p.m, 3), round(p.m, 3), truth)
    found = {k: v[0] for k, v in body.values.items()}
    assert found["M"] * found["L"] == pytest.approx(p.M * p.L, rel=0.05)
    assert found["Jphi"] == pytest.approx(p.Jphi, rel=0.10)
    assert found["Kt"] == pytest.approx(p.Kt, rel=0.10)
    assert body.values["L"][1] < found["L"] < body.values["L"][2]
    profile = body.applied_to(truth)
    assert profile.source("Jphi").source == "identified" and "body test" in profile.source("Jphi").note


def test_a_push_reaches_the_hanging_body_only_once_the_motor_side_has_crossed_the_play():
    """push_rates: from the far flank a push first carries the motor side across the 3 deg play (at its unloaded
    rate, ~5 rad/s here: ~10 ms), so the body is still at rest after 5 ms; from the near flank it is pushed at
    once.  Once across, both are pushed alike.  (The model's sign: a positive volt pushes delta back, so its near
    flank is the motor side behind the body's, s = -gap/2.)"""
    gap = math.radians(3.0)
    t = np.arange(0.0, 0.1, 0.001)
    volts = np.full(t.size, 2.8)
    c, motor = 14.0, 24.0                      # random:8's fitted drag and torque per volt: ~4.8 rad/s unloaded
    rates = {side: push_rates(t, volts, 66.0, c, 0.5, motor, gap, 0.0, 0.0, side * gap / 2, 0.0005)
             for side in (-1, 1)}
    assert abs(rates[1][5]) < 1e-3 < abs(rates[-1][5])
    assert rates[-1][5] < 0
    crossing = np.argmax(np.abs(rates[1]) > 1e-3) * 0.001
    assert 0.006 < crossing < 0.015
    late = np.diff(rates[1][40:60]).mean(), np.diff(rates[-1][40:60]).mean()
    assert late[0] == pytest.approx(late[1], rel=0.3)


def test_the_service_push_schedule_gives_random_8s_kt():
    """random:8's large back-EMF makes its motor side cross the play slowly: with the service's own pushes (150 ms
    ones among them) a model without the crossing read its Kt 10 % low; with it, within 5 %."""
    truth = rehearsal_robot(8)
    p = truth.params()
    plain, taped = fit_swings([_swing(NxtRobot(p, gyro=truth.gyro()), 0.0, 0.0, pushes=True),
                               _swing(NxtRobot(p, gyro=truth.gyro()), 0.2, 0.2, pushes=False)])
    body = body_from_swings(plain, taped, round(p.M + 2 * p.m, 3), round(p.m, 3), truth)
    assert body.values["Kt"][0] == pytest.approx(p.Kt, rel=0.05)


def test_a_floating_output_neither_brakes_nor_draws_current():
    """Coast is not brake (reference section 4): the hanging body swings on much longer with the outputs open
    than shorted by their back-EMF."""
    truth = rehearsal_robot(1)
    amplitudes = {}
    for floating in (True, False):
        r = NxtRobot(truth.params(), gyro=truth.gyro())
        r.hang()
        r.hand.amplitude[:] = 0.0
        for port in range(3):
            r.set_floating(port, floating)
        r.lift(math.radians(30))
        peak = 0.0
        for k in range(3000):
            r.step()
            if k > 1000:
                peak = max(peak, abs(float(r.state[0]) - math.pi))
        amplitudes[floating] = peak
    assert amplitudes[True] > 3 * amplitudes[False]


@pytest.fixture
def rehearsal(tmp_path: Path):
    app = create_app(Settings(plant="emulated", runs_dir=tmp_path / "runs", emulated_robot="random:1"))
    with TestClient(app, base_url=LOOPBACK) as c:
        yield c


def _wait_step(c: TestClient, name: str, states: tuple[str, ...], timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = c.get("/api/robot/setup").json()
        step = next(s for s in job["steps"] if s["name"] == name)
        if step["state"] in states or job["state"] != "running":
            return job
        time.sleep(0.05)
    raise AssertionError(f"{name} not {states} within {timeout} s: {job}")


def test_the_setup_walks_a_new_robot_from_wiring_to_its_body_with_every_instruction_in_words(rehearsal):
    """The whole flow over REST on random:1 with the long runs skipped: each step waits for continue, says what
    to do in words, runs in the background (GET answers meanwhile), records what passed in the profile; a step a
    later one needs cannot be skipped; the fit takes the latest experiments itself (no run id) and the body
    found goes into the profile beside its provenance."""
    c = rehearsal
    before = c.get("/api/robot/setup").json()
    assert before["state"] == "none" and [s["name"] for s in before["steps"]] == [s.name for s in STEPS]
    assert all(len(s["instructions"]) > 40 for s in before["steps"])
    assert c.post("/api/robot/setup/continue", json={}).status_code == 409           # nothing started
    job = c.post("/api/robot/setup", json={}).json()
    assert job["current"]["name"] == "connection" and job["current"]["state"] == "waiting"
    assert c.post("/api/robot/setup", json={}).status_code == 409                     # one at a time
    skip_order = {"gyro_scale", "motor_test", "balancing_test", "first_balance"}
    for spec in STEPS:
        job = _wait_step(c, spec.name, ("waiting",))
        assert job["current"]["name"] == spec.name
        if spec.name == "motors":
            r = c.post("/api/robot/setup/skip", json={})
            assert r.status_code == 409 and "gyro_sign" in r.text                      # a later step needs it
        if spec.name in skip_order:
            assert c.post("/api/robot/setup/skip", json={}).status_code == 200
            continue
        if spec.name == "body_swing_mass":
            r = c.post("/api/robot/setup/continue", json={"inputs": {"added_mass_kg": 7}})
            assert r.status_code == 422 and "added_mass_kg" in r.text                  # named, with its limits
        r = c.post("/api/robot/setup/continue", json={})
        assert r.status_code == 200, r.text
        job = _wait_step(c, spec.name, ("passed", "failed"), timeout=90)
        step = next(s for s in job["steps"] if s["name"] == spec.name)
        assert step["state"] == "passed", (step["name"], step.get("message"), step.get("found"))
    # the last skip is taken by the job's thread, as every continue and skip is: the job ends just after it
    job = _wait_step(c, STEPS[-1].name, (), timeout=10)
    assert job["state"] == "done" and job["robot_seconds"] < 300
    fit = next(s for s in job["steps"] if s["name"] == "fit")["found"]
    rows = {r["name"]: r for r in fit["values"]}
    truth = rehearsal_robot(1).values
    assert rows["L"]["value"] * rows["M"]["value"] == pytest.approx(truth["L"] * truth["M"], rel=0.08)
    assert rows["Jphi"]["truth"] == pytest.approx(truth["Jphi"]) and "body test" in rows["Jphi"]["from"]
    robot = c.get("/api/robot").json()
    assert robot["parameters"]["L"]["source"] == "identified"
    done = set(robot["bring_up"]["done"])
    assert {"motors", "gyro_sign", "directions", "body_swing", "body_swing_mass", "fit", "apply"} <= done
    assert "motor_test" not in done                                                   # skipped, not passed
    listed = c.get("/api/robot/experiments").json()
    assert len(listed["body_tests"]) == 2


def test_an_emergency_stop_during_a_step_turns_the_motors_off_ends_the_step_and_changes_no_profile(rehearsal):
    c = rehearsal
    core = c.app.state.core
    c.post("/api/robot/setup", json={})
    for name in ("connection", "motors", "gyro_sign", "directions"):
        _wait_step(c, name, ("waiting",))
        c.post("/api/robot/setup/continue", json={})
        _wait_step(c, name, ("passed",))
    for name in ("gyro_scale", "motor_test"):
        _wait_step(c, name, ("waiting",))
        c.post("/api/robot/setup/skip", json={})
    _wait_step(c, "body_swing", ("waiting",))
    profile = c.get("/api/robot").json()
    c.post("/api/robot/setup/continue", json={})
    # the step opens the link on its own thread: until it has, there is no brick to push with yet
    deadline = time.monotonic() + 20
    hardware = None
    while time.monotonic() < deadline:                                                        # the pushes
        hardware = core.plant.hardware
        if hardware is not None and any(hardware.emulated.motor_duty(p) for p in range(3)):
            break
        time.sleep(0.002)
    assert hardware is not None, "the body swing step never opened the link"
    device = hardware.emulated
    assert any(device.motor_duty(p) for p in range(3))
    t0 = time.monotonic()
    r = c.post("/api/estop")                                   # no body, no content type
    assert r.status_code == 200
    while any(device.motor_duty(p) for p in range(3)) and time.monotonic() - t0 < 1.0:
        time.sleep(0.002)
    assert time.monotonic() - t0 < 0.2 and not any(device.motor_duty(p) for p in range(3))
    job = _wait_step(c, "body_swing", ("failed",), timeout=10)
    assert job["state"] == "cancelled" and "emergency stop" in job["message"]
    assert c.get("/api/robot").json() == profile
    assert c.get("/api/robot/experiments").json()["body_tests"] == []
    # the cancel is a stop too: no content type, no body, and it says there is nothing left to cancel
    c.post("/api/robot/setup", json={})
    r = c.request("DELETE", "/api/robot/setup", headers={"origin": "http://elsewhere.example"})
    assert r.status_code == 200 and r.json()["state"] == "cancelled"
    assert c.request("DELETE", "/api/robot/setup").status_code == 409


def test_balancing_a_real_nxt_is_refused_until_its_wiring_passed():
    from service.domain import commissioning
    from service.errors import Conflict
    from service.hardware import PlantConfig
    from service.records import RunRequest
    from sim.studies.excitation import Excitation
    config = PlantConfig(kind="nxt", fidelity="nxt")
    with pytest.raises(Conflict, match="wiring"):
        commissioning.refuse_unwired(config, RunRequest(duration=10))
    motor_test = RunRequest(duration=10, excitation=Excitation("motor_test", 6.0, 0.15, 10.0, 1))
    commissioning.refuse_unwired(config, motor_test)                    # the wheels-free motor test may run
    commissioning.refuse_unwired(PlantConfig(kind="emulated", fidelity="nxt"), RunRequest(duration=10))
