"""The robot profile (issue 19): a file people keep, GET/PUT /api/robot, the model following it, a hidden robot
to rehearse on, wiring the emulated brick gets wrong on purpose, and a run refused after a failed bring-up."""
from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import pytest
from fastapi.testclient import TestClient

from service.domain import ServiceCore
from service.http_api.app import create_app
from service.settings import Settings
from sim.errors import ParameterError
from sim.physics.params import linear_model_from_params
from sim.physics.profile import PARAMETERS, BringUp, Provenance, RobotProfile, parse_rehearsal, rehearsal_robot
from tests.helpers import LOOPBACK

JSON = {"content-type": "application/json"}


def test_a_profile_file_keeps_every_value_and_where_it_came_from():
    p = RobotProfile(name="mine").with_values({"R": 0.028}, Provenance("user", "56 mm tyres"))
    p = p.with_values({"M": 0.64}, Provenance("identified", run="20261215-101500-a1b2c3", interval=(0.62, 0.66)))
    text = p.to_toml()
    doc = tomllib.loads(text)
    assert set(doc["parameters"]) == set(PARAMETERS)                       # every parameter, one line each
    assert doc["parameters"]["M"] == {"value": 0.64, "source": "identified", "run": "20261215-101500-a1b2c3",
                                      "interval": [0.62, 0.66]}
    assert "# kg: body mass" in text and text.count("\n") < len(PARAMETERS) + 30
    back = RobotProfile.from_toml(text)
    assert back == p
    assert back.params().R == 0.028 and back.values["Jw"] == pytest.approx(0.03 * 0.028**2 / 2)   # derived follows


def test_a_derived_parameter_follows_its_formula_until_given():
    p = RobotProfile().with_values({"H": 0.2}, Provenance("user"))
    assert p.values["L"] == pytest.approx(0.1) and p.params().L == pytest.approx(0.1)
    p = p.with_values({"L": 0.08}, Provenance("user"))
    assert p.params().L == 0.08 and p.with_values({"H": 0.3}, Provenance("user")).params().L == 0.08


@pytest.mark.parametrize("text,field", [
    ('[parameters]\nM = { value = -0.1 }', "parameters.M"),
    ('[parameters]\nmass = 0.6', "parameters.mass"),
    ('colour = "red"', "colour"),
    ('[parameters]\nM = { value = 0.6, source = "guessed" }', "parameters.M.source"),
    ('[parameters]\nstatic = 0.001', "parameters.static"),                 # below the Coulomb friction
    ('[wiring]\ngyro = "S9"', "wiring.gyro"),
    ('[parameters\n', "profile"),
])
def test_a_bad_profile_file_is_refused_naming_the_field(text, field):
    with pytest.raises(ParameterError) as err:
        RobotProfile.from_toml(text)
    assert err.value.field == field


@pytest.fixture
def served(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(RobotProfile(name="my NXT").to_toml())
    app = create_app(Settings(runs_dir=tmp_path / "runs", robot=[str(path), "gap_deg=3"]))
    with TestClient(app, base_url=LOOPBACK) as c:
        yield c, path


def test_the_live_profile_is_the_files_and_changes_are_saved_back_and_undone(served):
    c, path = served
    r = c.get("/api/robot").json()
    assert r["name"] == "my NXT" and r["file"] == str(path)
    assert r["parameters"]["gap_deg"] == {**r["parameters"]["gap_deg"], "value": 3.0, "source": "user"}
    assert r["parameters"]["M"]["source"] == "default" and r["parameters"]["M"]["unit"] == "kg"
    b2_before = c.get("/api/model").json()["b2"]

    r = c.put("/api/robot", json={"parameters": {"R": 0.028, "M": 0.7}, "note": "56 mm tyres, 8 AA"})
    assert r.status_code == 200, r.text
    assert set(r.json()["change"]["changed"]) >= {"R", "M", "Jphi", "Jw"}
    saved = RobotProfile.from_toml(path.read_text())
    assert saved.values["R"] == 0.028 and saved.source("M") == Provenance("user", "56 mm tyres, 8 AA")
    expected = linear_model_from_params(saved.params())
    assert c.get("/api/model").json()["b2"] == pytest.approx(expected.b2) != pytest.approx(b2_before)
    assert c.get("/api/plant").json()["robot"]["R"] == 0.028                 # the physics is the profile's

    r = c.post("/api/robot/undo", headers=JSON)
    assert r.status_code == 200 and r.json()["profile"]["parameters"]["R"]["value"] == 0.04
    assert RobotProfile.from_toml(path.read_text()).values["R"] == 0.04
    assert c.get("/api/model").json()["b2"] == pytest.approx(b2_before)
    assert c.post("/api/robot/undo", headers=JSON).status_code == 409     # nothing left to undo
    assert c.get("/api/robot/profile.toml").text == path.read_text()


@pytest.mark.parametrize("body,field", [
    ({"parameters": {"M": -0.5}}, "parameters.M"),
    ({"parameters": {"mass": 0.5}}, "parameters.mass"),
    ({"parameters": {"gap_deg": 45}}, "parameters.gap_deg"),
    ({"parameters": {"R": 0.03}, "colour": "red"}, "colour"),
    ({"toml": "[parameters]\nM = -1"}, "parameters.M"),
    ({}, "parameters"),
])
def test_bad_input_to_the_profile_names_the_field_and_changes_nothing(served, body, field):
    c, path = served
    before, file_before = c.get("/api/robot").json(), path.read_text()
    r = c.put("/api/robot", json=body)
    assert r.status_code == 422, r.text
    assert field in str(r.json()["detail"])
    after = c.get("/api/robot").json()
    assert after["parameters"] == before["parameters"] and path.read_text() == file_before


def test_a_profile_cannot_change_during_a_run(client):
    run = client.post("/api/runs", json={"duration": 30}).json()
    try:
        assert client.put("/api/robot", json={"parameters": {"M": 0.7}}).status_code == 409
    finally:
        client.post(f"/api/runs/{run['id']}/stop", headers=JSON)
    assert client.get("/api/robot").json()["parameters"]["M"]["value"] == 0.6


def test_a_plant_switch_without_robot_settings_keeps_the_profile_and_its_file(served):
    c, path = served
    text = path.read_text()
    for body in ({"kind": "sim", "fidelity": "nxt"}, {"kind": "sim", "fidelity": "reduced", "model": "published"},
                 {"kind": "sim", "fidelity": "full"}):
        assert c.put("/api/plant", json=body).status_code == 200, body
        assert c.get("/api/robot").json()["parameters"]["gap_deg"]["value"] == 3.0
    assert path.read_text() == text and c.get("/api/plant").json()["robot"] == {"gap_deg": 3.0}


def test_put_plant_robot_settings_are_the_profiles_physics(client):
    r = client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt", "robot": {"gap_deg": 1.5}})
    assert r.status_code == 200
    prof = client.get("/api/robot").json()["parameters"]
    assert prof["gap_deg"]["value"] == 1.5 and prof["gap_deg"]["source"] == "user"
    assert client.get("/api/robot").json()["history"][-1]["source"] == "plant"


def test_the_rehearsal_robot_is_drawn_within_its_spread_and_stays_hidden(tmp_path):
    truth = rehearsal_robot(7)
    assert truth == rehearsal_robot(7) != rehearsal_robot(8)                 # the seed decides
    nominal = RobotProfile()
    for name in ("M", "R", "Kt", "Kb", "coulomb"):
        assert 0.75 <= truth.values[name] / nominal.values[name] <= 1.25
    assert 2 <= truth.values["gap_deg"] <= 4 and truth.values["L"] != nominal.values["L"]
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path, emulated_robot="random:7"))
    try:
        assert core.robot_setup.info()["parameters"]["M"]["value"] == 0.6           # the profile, not the truth
        shown = str(core.status()) + str(core.robot_setup.info()) + str(core.designs.model_info())
        assert "random:7" not in shown and repr(truth.values["M"]) not in shown
        hw = core.plant.hardware_for(0.01)
        assert hw.robot.params.M == truth.params().M and hw.robot.params.L == truth.params().L   # inside the brick
    finally:
        core.shutdown()


def test_the_emulated_brick_is_wired_as_the_rehearsal_says():
    from service.hardware.emulated import LocalBrick
    from tests.helpers import nonzero_power_sets  # noqa: F401 - (the helpers' import keeps the module loaded)
    wrong = parse_rehearsal("random:3,gyro=S2,left_sign=-1,right_motor=A")
    brick = LocalBrick(wrong)
    assert brick.device.config.gyro_port == 1
    robot = brick.robot
    robot.release()
    robot.set_duty(0, 50.0)                  # A is the right wheel's motor now
    robot.set_duty(2, 50.0)                  # C, the left one, turns backwards: no net torque
    robot.advance(0.05)
    assert robot.duty_fraction() == 0.0
    robot.set_duty(2, -50.0)
    robot.advance(0.10)
    assert robot.duty_fraction() == 0.5
    assert robot.motor_angle_deg(1) == 0.0                                    # nothing on B
    # C counts the other way round; the two wheels differ by the yaw's share (the first 50 ms turned the robot
    # in place: A forward, C backward)
    right, left = robot.motor_angle_deg(0), -robot.motor_angle_deg(2)
    assert right - left == pytest.approx(2 * math.degrees(robot.yaw_constants[2] * robot.yaw_state[0]))
    assert robot.yaw_state[0] > 0.1 and right + left > 0.0          # turned left, then rolled forward


def test_a_run_on_a_robot_that_failed_its_bring_up_is_refused_with_the_reason(tmp_path):
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path, loop="thread"))
    try:
        failed = replace(core.robot.profile, bring_up=BringUp(True, False, ("motor C turns backwards",)))
        core.robot_setup.change(failed, "bring_up", "test")
        from service.errors import Conflict
        from service.records import RunRequest
        with pytest.raises(Conflict, match="motor C turns backwards"):
            core.start_run(RunRequest(phi0=math.radians(0.5), duration=1.0))
        assert core.runs.active is None
    finally:
        core.shutdown()


@pytest.mark.parametrize("kwargs,message", [
    ({"plant": "sim", "emulated_robot": "random:7"}, "needs --plant emulated"),
    ({"plant": "emulated", "emulated_robot": "random:seven"}, "whole number"),
    ({"plant": "emulated", "emulated_robot": "random:7,gyro=S7"}, "wiring.gyro"),
    ({"plant": "emulated", "emulated_robot": "/nonexistent/robot.toml"}, "cannot read"),
    ({"robot": ["/nonexistent/robot.toml"]}, "cannot read the profile"),
    ({"robot": ["a.toml", "b.toml"]}, "one profile file at most"),
])
def test_wrong_robot_settings_stop_the_service_from_starting(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        Settings(runs_dir=tmp_path, **kwargs).validate()


def test_any_profile_document_is_read_or_refused_with_a_named_field():
    from hypothesis import given, settings
    from hypothesis import strategies as st
    scalars = st.none() | st.booleans() | st.integers(-5, 2000) | st.floats(allow_nan=True) | st.text(max_size=5)
    values = st.recursive(scalars, lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=8), c,
                                                                                         max_size=3), max_leaves=8)
    keys = st.sampled_from(["name", "parameters", "wiring", "bring_up", "colour"])
    entry = st.dictionaries(st.sampled_from(["value", "source", "note", "run", "interval", "x"]), values, max_size=4)
    params = st.dictionaries(st.sampled_from(["M", "R", "gap_deg", "static", "bogus"]), entry | values, max_size=3)

    @settings(max_examples=300, deadline=None)
    @given(st.dictionaries(keys, values | params, max_size=4))
    def read(doc):
        try:
            RobotProfile.from_dict(doc)
        except ParameterError as exc:
            assert exc.field and exc.message
    read()
