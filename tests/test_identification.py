"""Knowing the robot (issue 19): the bring-up check against wrong wiring on purpose, the identification
experiments recorded with their excitation, the motor fit against a known truth, apply and undo."""
from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.http_api.app import create_app
from service.settings import Settings
from sim.errors import ParameterError
from sim.kernels.replay_kernels import lying_motor_angles
from sim.physics.drivetrain import lying_constants, open_circuit_mv, robot_constants
from sim.physics.nxt_io import max_motor_voltage, mean_tacho, power_for_volts, volts_for_power
from sim.physics.nxt_robot import NxtRobot
from sim.physics.params import table1
from sim.physics.profile import Provenance, RobotProfile, rehearsal_robot
from sim.studies.excitation import Excitation
from sim.studies.identify import Recording, fit_gear_play, fit_motor_test
from tests.helpers import LOOPBACK, mcap_topic, wait_ended

JSON = {"content-type": "application/json"}


def test_an_excitation_is_the_same_signal_for_the_same_seed_and_stays_within_its_amplitude():
    e = Excitation("balance_prbs", 0.3, 0.05, 30, seed=4)
    t = np.arange(0, 30, 0.01)
    v = e.signal(t)
    assert np.array_equal(v, Excitation("balance_prbs", 0.3, 0.05, 30, seed=4).signal(t))
    assert not np.array_equal(v, Excitation("balance_prbs", 0.3, 0.05, 30, seed=5).signal(t))
    assert np.all(v[t < 5.0] == 0)                    # the balancer's own first 5 s (its release, its search)
    assert set(np.round(np.abs(v[t >= 5.0]), 9)) == {0.3} and abs(v.mean()) < 0.05
    mid_bits = 0.025 + 0.05 * np.arange(100)
    at_once = Excitation("balance_prbs", 0.3, 0.05, 30, seed=4, settle=0.0).signal(mid_bits)
    assert np.array_equal(at_once, e.signal(5.0 + mid_bits))    # the same PRBS, from its start
    with pytest.raises(ParameterError, match="settle"):
        Excitation("balance_prbs", 0.3, 0.05, 30, settle=30.0)
    assert Excitation("balance_prbs", duration=6.0).start == 3.0      # a short experiment settles half of it
    m = Excitation("motor_test", 6.0, 0.15, 40).signal(t)
    assert np.abs(m).max() == pytest.approx(6.0) and (m > 0).any() and (m < 0).any()


@pytest.mark.parametrize("kwargs,field", [({"kind": "balance_prbs", "amplitude": 2.0}, "amplitude"),
                                          ({"kind": "motor_test", "amplitude": 9.0}, "amplitude"),
                                          ({"kind": "sweep"}, "experiment"),
                                          ({"kind": "balance_prbs", "bit_time": 0.001}, "bit_time"),
                                          ({"kind": "balance_prbs", "duration": 500}, "duration")])
def test_an_excitation_out_of_its_limits_is_refused_naming_the_field(kwargs, field):
    with pytest.raises(ParameterError) as err:
        Excitation(**kwargs)
    assert err.value.field == field


def test_a_lying_robot_turns_each_wheel_by_its_own_motor_and_the_gyro_sees_no_rate():
    robot = NxtRobot(table1())
    robot.lie_down()
    robot.set_duty(1, 50.0)
    robot.advance(0.5)
    assert robot.motor_angle_deg(1) > 100 and robot.motor_angle_deg(2) == 0.0
    counts = [robot.gyro_counts() for _ in range(50)]
    assert abs(np.mean(counts) - 600) < 1.0


def _synthetic_motor_test(truth: RobotProfile, seconds: float = 30.0) -> Recording:
    """A motor test as the brick would record it: the excitation's whole-percent PWM replayed on the truth's
    lying drivetrain, the tacho floored, the battery read as the brick reads it."""
    T = 0.01
    t = np.arange(0, seconds, T)
    exc = Excitation("motor_test", 6.0, 0.15, seconds).signal(t)
    battery = 7948.0
    vmax = max_motor_voltage(battery)
    power = np.array([power_for_volts(v, vmax) for v in exc], dtype=float)
    p = truth.params()
    voc = open_circuit_mv(robot_constants(p), battery, 0.0, 0.0)
    gyro_tick = np.arange(t.size, dtype=np.int64) * 10
    angles = lying_motor_angles(lying_constants(p), power, gyro_tick, gyro_tick + 3, voc, 0.001)
    volts = np.array([volts_for_power(int(pw), vmax) for pw in power])
    return Recording(T, np.full(t.size, 600.0), np.full(t.size, 600.0), np.floor(angles), volts,
                     np.full(t.size, battery), exc, t, np.full(t.size, 0.0025), "motor_test", "synthetic")


def test_the_motor_fit_finds_the_back_emf_and_the_friction_of_a_known_robot():
    truth = rehearsal_robot(7)
    start = RobotProfile().with_values({"R": truth.values["R"], "Kt": truth.values["Kt"]},
                                       truth.source("R"))     # the wheel size and Kt known, as the fit takes them
    fit = fit_motor_test(_synthetic_motor_test(truth), start)
    kb, lo, hi = fit.parameters["Kb"]
    assert kb == pytest.approx(truth.values["Kb"], rel=0.02) and lo < kb < hi
    assert fit.parameters["coulomb"][0] == pytest.approx(truth.values["coulomb"], rel=0.15)
    assert abs(start.values["Kb"] / truth.values["Kb"] - 1) > 0.05              # it moved from a wrong start
    assert fit.nrmse["wheel_rate"] < 0.1 and fit.held_out_nrmse["wheel_rate"] < 0.15
    applied = fit.applied_to(start)
    assert applied.source("Kb").source == "identified" and applied.source("Kb").run == "synthetic"


def test_a_fit_of_a_run_without_excitation_is_refused():
    rec = _synthetic_motor_test(rehearsal_robot(3), 10.0)
    quiet = Recording(rec.sample_time, rec.gyro_raw, rec.gyro_offset, rec.tacho, rec.volts, rec.battery_mv,
                      np.zeros_like(rec.excitation), rec.read_at, rec.read_to_write, "motor_test")
    with pytest.raises(ParameterError, match="carries no excitation"):
        fit_motor_test(quiet, RobotProfile())


@pytest.fixture
def rehearsal(tmp_path, request):
    spec = getattr(request, "param", "random:7")
    app = create_app(Settings(plant="emulated", runs_dir=tmp_path / "runs", emulated_robot=spec))
    with TestClient(app, base_url=LOOPBACK) as c:
        yield c


def test_experiments_are_refused_where_they_cannot_run(client, rehearsal):
    r = client.post("/api/robot/experiments", json={"kind": "motor_test"})
    assert r.status_code == 422 and "experiment" in str(r.json()["detail"])         # a simulated plant
    r = rehearsal.post("/api/robot/experiments", json={"kind": "balance_prbs", "amplitude": 1.0})
    assert r.status_code == 422 and "amplitude" in str(r.json()["detail"])
    rehearsal.post("/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": 0.01, "apply": True, "force": True})
    r = rehearsal.post("/api/robot/experiments", json={"kind": "balance_prbs"})
    assert r.status_code == 422 and "balancing controller" in r.text                # the PID's output is not volts
    assert rehearsal.get("/api/runs").json() == []


@pytest.mark.realtime            # 10 s of the emulated robot in wall-clock time
def test_a_motor_test_is_recorded_with_its_excitation_then_fitted_applied_and_undone(rehearsal):
    run = rehearsal.post("/api/robot/experiments", json={"kind": "motor_test", "duration": 10}).json()
    info = wait_ended(rehearsal.get, run["id"], timeout=40)
    assert info["end_reason"] == "duration" and info["request"]["excitation"]["kind"] == "motor_test"
    states = mcap_topic(rehearsal.get(f"/api/runs/{run['id']}/mcap").content, "/pendulum/state")
    exc = Excitation("motor_test", 6.0, 0.15, 10.0)
    # the signal at each sample's time (the record's t is rounded to the µs: at a step's edge either side)
    assert all(s["excitation"] in (pytest.approx(exc.value(s["t"] - 1e-6)), pytest.approx(exc.value(s["t"] + 1e-6)))
               for s in states)
    assert max(abs(s["tacho_deg"]) for s in states) > 300 and max(abs(s["phi"]) for s in states) < 0.05   # lying

    quiet = rehearsal.post("/api/runs", json={"duration": 1}).json()
    wait_ended(rehearsal.get, quiet["id"])
    r = rehearsal.post("/api/robot/fit", json={"runs": [quiet["id"]]})
    assert r.status_code == 422 and "not an identification experiment" in r.text
    assert rehearsal.post("/api/robot/fit", json={"runs": ["20200101-000000-000000"]}).status_code == 404

    r = rehearsal.post("/api/robot/fit", json={"runs": [run["id"]]})
    assert r.status_code == 200, r.text
    fit = r.json()
    kb = fit["fits"][0]["parameters"]["Kb"]
    truth = rehearsal_robot(7).values["Kb"]
    assert kb["value"] == pytest.approx(truth, rel=0.05) and kb["start"] == 0.468
    assert rehearsal.get("/api/robot").json()["parameters"]["Kb"]["value"] == 0.468     # not applied yet
    r = rehearsal.post(f"/api/robot/fit/{fit['id']}/apply", json={"redesign": True})
    assert r.status_code == 200, r.text
    prof = rehearsal.get("/api/robot").json()["parameters"]["Kb"]
    assert prof["source"] == "identified" and prof["run"] == run["id"] and prof["value"] == kb["value"]
    assert prof["interval"] == kb["interval"] and r.json()["redesign"]["balance"]["applied"]
    assert rehearsal.post("/api/robot/undo", headers=JSON).status_code == 200
    assert rehearsal.get("/api/robot").json()["parameters"]["Kb"]["value"] == 0.468
    assert rehearsal.post("/api/robot/fit/999/apply", json={}).status_code == 404


@pytest.mark.realtime            # the checks drive the emulated motors in wall-clock time
@pytest.mark.parametrize("rehearsal", ["random:3,gyro=S2,gyro_sign=-1,right_motor=A"], indirect=True)
def test_the_bring_up_check_finds_a_gyro_and_a_motor_on_other_ports_and_the_gyro_mounted_reversed(rehearsal):
    found = rehearsal.post("/api/robot/bring-up", json={"step": "motors"}).json()["found"]
    assert found["gyro_port"] == 1 and found["motors"] == {"A": 1, "C": 1} and found["reasons"] == []
    assert rehearsal.post("/api/robot/bring-up", json={"step": "gyro_sign", "seconds": 1.5}).json()["found"][
        "gyro_sign"] == -1
    out = rehearsal.post("/api/robot/bring-up", json={"step": "directions"}).json()
    assert out["found"]["directions"] == {"A": 1, "C": 1}
    robot = rehearsal.get("/api/robot").json()
    assert robot["wiring"] == {"gyro": "S2", "gyro_sign": -1, "right_motor": "A", "left_motor": "C",
                               "right_sign": 1, "left_sign": 1}
    assert robot["bring_up"]["passed"] and robot["bring_up"]["done"] == ["directions", "gyro_sign", "motors"]
    # the gyro's scale from one full turn by hand (the service turns the emulated robot in 3 s)
    out = rehearsal.post("/api/robot/bring-up", json={"step": "gyro_scale", "seconds": 4.5}).json()
    truth = rehearsal_robot(3).values["gyro_scale"]
    lo, hi = out["found"]["interval"]
    assert out["found"]["gyro_scale"] == pytest.approx(truth, rel=0.01) and lo <= truth <= hi
    robot = rehearsal.get("/api/robot").json()
    assert robot["parameters"]["gyro_scale"]["source"] == "identified" and robot["bring_up"]["passed"]
    run = rehearsal.post("/api/runs", json={"phi0_deg": 0.6, "duration": 1.5}).json()     # balances as wired
    info = wait_ended(rehearsal.get, run["id"])
    assert info["end_reason"] in ("duration", "deadline_misses") and not info["summary"]["measured"]["fell"]


@pytest.mark.realtime
@pytest.mark.parametrize("rehearsal", ["random:3,left_sign=-1"], indirect=True)
def test_a_wheel_that_turns_backwards_fails_the_bring_up_and_its_runs_are_refused(rehearsal):
    assert rehearsal.post("/api/robot/bring-up", json={"step": "motors"}).status_code == 200
    assert rehearsal.post("/api/robot/bring-up", json={"step": "gyro_sign", "seconds": 1.5}).status_code == 200
    out = rehearsal.post("/api/robot/bring-up", json={"step": "directions"}).json()
    assert out["found"]["directions"] == {"B": 1, "C": -1}
    robot = rehearsal.get("/api/robot").json()
    assert not robot["bring_up"]["passed"] and "motor C turns its wheel backwards" in robot["bring_up"]["reasons"][0]
    r = rehearsal.post("/api/runs", json={"duration": 1})
    assert r.status_code == 409 and "motor C turns its wheel backwards" in r.text
    assert rehearsal.get("/api/runs").json() == []


class ScriptedGyro:
    """A brick whose gyro port reads a given sequence (then its last value): the gyro-scale step's input."""

    def __init__(self, readings):
        self.readings = list(readings)

    def setup_raw_input(self, port):
        pass

    def raw_input(self, port):
        return self.readings.pop(0) if len(self.readings) > 1 else self.readings[0]


def test_the_gyro_scale_step_wants_a_full_turn_and_a_gyro_in_range_and_is_no_condition_for_runs():
    from service.domain.commissioning import _with_gyro_scale
    from service.hardware.bring_up import check_gyro_scale
    still = check_gyro_scale(ScriptedGyro([600] * 5000), 3, 0.2, sleep=lambda s: None)
    assert still.scale is None and "no full turn" in still.reasons[0]
    railed = check_gyro_scale(ScriptedGyro([600] * 60 + [1023] * 5000), 3, 0.2, sleep=lambda s: None)
    assert railed.scale is None and "more slowly" in railed.reasons[0]
    fresh = RobotProfile()
    assert _with_gyro_scale(fresh, still) == fresh                     # a turn not read changes nothing
    turned = check_gyro_scale(ScriptedGyro([600] * 60 + [1000] * 2000), 3, 0.25, sleep=lambda s: None)
    after = _with_gyro_scale(fresh, turned)
    assert after.values["gyro_scale"] == pytest.approx(turned.scale) and after.source("gyro_scale").interval
    assert not after.bring_up.checked and after.bring_up.done == ("gyro_scale",)   # runs are not refused for it


@pytest.mark.parametrize("body,field", [({"step": "spin"}, "step"), ({}, "step"),
                                        ({"step": "gyro_sign", "seconds": 0.5}, "seconds"),
                                        ({"step": "gyro_sign", "seconds": 30}, "seconds"),
                                        ({"step": "motors", "robot_lying": "yes"}, "robot_lying"),
                                        ({"step": "motors", "colour": 1}, "colour")])
def test_a_bad_bring_up_request_is_refused_naming_the_field_and_drives_nothing(rehearsal, body, field):
    before = rehearsal.get("/api/robot").json()
    r = rehearsal.post("/api/robot/bring-up", json=body)
    assert r.status_code == 422 and field in str(r.json()["detail"])
    assert rehearsal.get("/api/robot").json() == before


def test_the_bring_up_check_needs_an_nxt_and_a_lying_robot_is_said_on_a_real_one(client):
    r = client.post("/api/robot/bring-up", json={"step": "motors"})
    assert r.status_code == 422 and "plant" in str(r.json()["detail"])
    r = client.post("/api/robot/bring-up", json={"step": "spin"})
    assert r.status_code == 422 and "step" in str(r.json()["detail"])


@pytest.mark.realtime            # a real server whose emulated motors the check drives in wall-clock time
def test_the_cli_enters_parameters_runs_the_bring_up_and_prints_the_profile_file(tmp_path):
    import subprocess
    import sys
    import tomllib

    from tests.helpers import ROOT, Server
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, plant="emulated", args=["--emulated-robot", "random:7,left_sign=-1"])
    try:
        def cli(*args: str) -> subprocess.CompletedProcess:
            return subprocess.run([sys.executable, "-m", "service.cli", "robot", "--url", s.url, *args], cwd=ROOT,
                                  capture_output=True, text=True, timeout=60)
        bad = cli("set", "R=abc")
        assert bad.returncode == 2 and "not NAME=NUMBER" in bad.stderr
        refused = cli("set", "M=-1")
        assert refused.returncode == 2 and "parameters.M" in refused.stderr
        assert cli("set", "R=0.045", "--note", "measured tyres").returncode == 0
        check = cli("bring-up")
        assert check.returncode == 1 and "motor C turns its wheel backwards" in check.stdout
        profile = tomllib.loads(cli("show", "--toml").stdout)
        assert profile["parameters"]["R"] == {"value": 0.045, "source": "user", "note": "measured tyres"}
        assert profile["wiring"]["left_sign"] == -1 and profile["bring_up"]["passed"] is False
    finally:
        s.stop()


@pytest.mark.realtime            # the check spins the emulated motors in wall-clock time
def test_an_emergency_stop_during_the_bring_up_check_stops_the_motors_at_once_and_ends_the_check(tmp_path):
    import threading
    import time
    from pathlib import Path

    from service.domain import ServiceCore
    from service.errors import Conflict
    from service.hardware.brick_process import RemoteBrick
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path, loop="process"))
    try:
        core.plant.brick_address()                       # the brick's process started (it starts on first need)
        b = core.plant.brick_info()["emulated_brick"]
        brick = RemoteBrick(b["socket"], bytes.fromhex(Path(b["key_file"]).read_text()))
        before = core.robot_setup.info()["bring_up"]
        outcome: dict = {}

        def check() -> None:
            try:
                core.robot_setup.bring_up("motors")
            except Conflict as exc:
                outcome["refused"] = str(exc)
        t = threading.Thread(target=check)
        t.start()
        deadline = time.monotonic() + 5
        while not any(brick.motor_duties()) and time.monotonic() < deadline:     # a motor spinning
            time.sleep(0.005)
        assert any(brick.motor_duties())
        started = time.monotonic()
        core.emergency_stop()
        assert time.monotonic() - started < 0.2                                   # did not wait for the check
        assert brick.motor_duties() == [0.0, 0.0, 0.0]
        t.join(5)
        assert "emergency stop ended the bring-up check" in outcome["refused"]
        assert brick.motor_duties() == [0.0, 0.0, 0.0] and core.robot_setup.info()["bring_up"] == before
    finally:
        core.shutdown()


def test_a_fit_whose_coulomb_friction_passes_the_profiles_static_one_is_applied_whole():
    from sim.studies.identify import FitResult
    fit = FitResult("motor_test", "r1", {"coulomb": (0.019, 0.018, 0.020), "static": (0.028, 0.027, 0.029)},
                    {"coulomb": 0.012, "static": 0.018}, {}, {}, 0.0, 0)
    applied = fit.applied_to(RobotProfile())           # 0.019 alone would be above the profile's 0.018 static
    assert applied.values["coulomb"] == 0.019 and applied.values["static"] == 0.028
    assert applied.source("static").interval == (0.027, 0.029)


def test_the_balancing_excitation_pauses_on_a_lean_and_stops_after_three_pauses():
    from service.hardware import Measurement
    from service.loop.control_step import ControlStep, StepConfig

    class Hw:
        config = None
        last_volts = 0.0
        phi = 0.0

        def read(self):
            return Measurement(self.phi, 0.0, 0.0, 0.0)

        def write(self, u, volts=False, steer=0.0):
            self.last_volts = u

    class Controller:
        saturated = False
        told = []

        def step(self, r):
            return 0.0

        def excited(self, e):
            self.told.append(e)

    class Law:
        kind, outputs_volts, drive = "test", True, None

        def controller(self, u_limit, phi0):
            return Controller()

    hw = Hw()
    exc = Excitation("balance_prbs", 0.3, 0.05, 30, seed=2, settle=0.0)
    step = ControlStep(hw, Law(), StepConfig(0.01, 30, None, math.radians(45), excitation=exc), on_event=lambda e: None)
    leans = {100, 400, 700}                               # a 5 deg lean at 1 s, 4 s and 7 s
    sent = []
    for k in range(1200):
        hw.phi = math.radians(5.0) if k in leans else 0.0
        sent.append(step.tick(k, k * 0.01, lambda: 0.0).excitation)
    sent = np.array(sent)
    assert np.all(np.abs(sent[:100]) == 0.3)             # before the first lean: the PRBS itself
    assert np.all(sent[100:200] == 0) and np.all(np.abs(sent[201:400]) == 0.3)    # 1 s pause, then again
    assert np.all(sent[700:] == 0)                       # the third lean: none for the rest of the run
    assert len(step.controller.told) == np.count_nonzero(sent)   # the estimator told of every volt added

    # by default the PRBS begins after 5 s of balancing, and the leans of the balancer's start do not count
    step = ControlStep(hw, Law(), StepConfig(0.01, 30, None, math.radians(45),
                                             excitation=Excitation("balance_prbs", 0.3, 0.05, 30, seed=2)),
                       on_event=lambda e: None)
    sent = []
    for k in range(1200):
        hw.phi = math.radians(5.0) if k in {50, 150, 250, 350} else 0.0
        sent.append(step.tick(k, k * 0.01, lambda: 0.0).excitation)
    sent = np.array(sent)
    assert np.all(sent[:500] == 0) and np.all(np.abs(sent[500:]) == 0.3)


class BrickCycle:
    """The emulated brick's balancing cycle without the wall clock, as a loop's hardware: the gyro read at a
    tick, the tacho one tick later, the motors set from the third tick on (one telegram per tick), the host's
    estimate; each write runs the robot on to the next sample."""

    def __init__(self, truth: RobotProfile, scale: float, seed: int) -> None:
        from sim.physics.nxt_host import NxtHostEstimator
        self.robot = NxtRobot(truth.params(), gyro=truth.gyro(), battery_mv=truth.values["battery_mv"], seed=seed)
        self.robot.reset(math.radians(0.6), 0.0)
        rest = []
        for _ in range(100):
            rest.append(self.robot.gyro_counts())
            self.robot.step()
        self.robot.release()
        self.host = NxtHostEstimator(scale, 1.0)
        self.host.calibrate(rest)
        self.host.phi = math.radians(0.6)
        from sim.physics.odometry import Odometry
        self.odometry = Odometry(truth.params().R, truth.params().W)
        self.k, self.last_volts, self.last = 0, 0.0, None

    def read(self):
        from service.hardware import Measurement
        raw = self.robot.gyro_counts()
        self.robot.step()
        right, left = math.floor(self.robot.motor_angle_deg(1)), math.floor(self.robot.motor_angle_deg(2))
        tacho = mean_tacho(right, left)
        battery = self.robot.battery_level_mv()
        phi, rate, theta, theta_dot = self.host.update(self.k * 0.01, raw, tacho)
        heading = self.odometry.update(right, left, phi)[2]
        self.last = {"k": self.k, "gyro_raw": raw, "gyro_offset": self.host.offset, "tacho_deg": tacho,
                     "tacho_right": right, "battery_mv": battery, "read_to_write": 0.0021}
        return Measurement(phi, rate, theta, theta_dot, gyro_raw=raw, tacho_deg=tacho, battery_mv=battery,
                           tachos=(right, left), heading=heading)

    def write(self, u, volts=False, steer=0.0):
        vmax = max_motor_voltage(self.last["battery_mv"])
        powers = power_for_volts(u + steer, vmax), power_for_volts(u - steer, vmax)
        self.last_volts = 0.5 * sum(volts_for_power(p, vmax) for p in powers)
        for port, power in zip((1, 2), powers, strict=True):
            self.robot.schedule_duty(port, power, self.robot.t + 2 * self.robot.tick)   # lands at the third tick
        for _ in range(9):
            self.robot.step()
        self.k += 1


def balancing_recording(truth: RobotProfile, design_on: RobotProfile, seconds: float, seed: int = 3) -> Recording:
    """A balancing experiment on ``truth`` as the service's loop (its ControlStep: the pauses, the estimator
    told of the PRBS) makes one on the emulated brick, without the wall clock: the default balancer designed
    on ``design_on``."""
    from service.loop.control_step import ControlStep, StepConfig
    from sim.kinds.balance_law import BalanceLaw
    from sim.kinds.control_law import LoopContext
    from sim.physics.params import linear_model_from_params

    p = design_on.params()
    law = BalanceLaw.default(LoopContext(linear_model_from_params(p), p, "nxt", "volts", False))
    brick = BrickCycle(truth, design_on.values["gyro_scale"], seed)
    exc = Excitation("balance_prbs", 0.3, 0.05, seconds, seed=seed)
    step = ControlStep(brick, law, StepConfig(0.01, seconds, None, math.radians(45), excitation=exc),
                       on_event=lambda e: None)
    states = []
    for k in range(int(seconds / 0.01)):
        tick = step.tick(k, k * 0.01, lambda: 0.0)
        states.append({**brick.last, "volts": brick.last_volts, "excitation": tick.excitation, "u": tick.u,
                       "steer": tick.steer})
        assert abs(brick.robot.x[0]) < math.radians(30), "the synthetic experiment fell"
    return Recording.from_states(states, 0.01, "balance_prbs")


def test_a_balancing_run_gives_the_gear_play_the_replay_predicts_it_with():
    truth = rehearsal_robot(5)                       # a 2.1 deg play
    known = {k: truth.values[k] for k in ("M", "L", "Jphi", "R", "Kt", "Kb", "fm", "coulomb", "static",
                                          "gyro_scale")}
    # the fit starts from the balancer's search, which settled up to 29 % off on the rehearsal robots
    start = RobotProfile().with_values({**known, "gap_deg": 1.35 * truth.values["gap_deg"]},
                                       Provenance("user", "the rest of the robot known"))
    recording = balancing_recording(truth, start, 60.0)                    # (the experiment's 60 s)
    fit = fit_gear_play(recording, start)
    gap, lo, hi = fit.parameters["gap_deg"]
    assert gap == pytest.approx(truth.values["gap_deg"], rel=0.1) and lo <= truth.values["gap_deg"] <= hi
    loss = fit.fixed["loss_per_sample"]
    assert loss["fit"] < 0.8 * loss["start_fit"]                       # it predicts the stretch fitted better
    # ... and the held-out one about as well as the true play does: that cost is rough (a play 4 % off the
    # truth predicts the last 12 s 1.68 per sample, the truth 1.20, 35 % more play 1.13), so within 1.5 x
    true_play = start.with_values({"gap_deg": truth.values["gap_deg"]}, Provenance("user"))
    at_truth = fit_gear_play(recording, true_play).fixed["loss_per_sample"]["start_held_out"]
    assert loss["held_out"] < 1.5 * at_truth
    assert fit.applied_to(start).source("gap_deg").source == "identified"
    # the play is sought over its whole range whatever the start: above the truth the cost is flat, and a
    # search about a start 2.5 x off once settled on 1.8 x the truth with a tight interval
    high = fit_gear_play(recording, start.with_values({"gap_deg": 2.5 * truth.values["gap_deg"]},
                                                      Provenance("user")))
    assert high.parameters["gap_deg"][0] == pytest.approx(truth.values["gap_deg"], rel=0.1)
    # a robot without play: the best at the edge of the range searched is not pinned, the start kept
    tight = start.with_values({"gap_deg": 0.0}, Provenance("user"))
    edge = fit_gear_play(balancing_recording(truth.with_values({"gap_deg": 0.0}, Provenance("user")), tight, 60.0),
                         tight)
    assert math.isnan(edge.parameters["gap_deg"][1]) and "edge" in edge.fixed["not_pinned"]
    assert edge.as_dict()["parameters"]["gap_deg"]["interval"] is None
    assert "not pinned" in edge.applied_to(tight).source("gap_deg").note
