"""The service through the in-process client: runs, live tuning, validation, safety."""
import io
import json
import time

import pytest
from mcap.records import Message
from mcap.stream_reader import StreamReader

from sim.control.balance.gearbox import START_GAP
from sim.control.gains import DiscreteGains
from sim.kinds.pid_law import PidLaw
from tests.helpers import LOOPBACK
from tests.helpers import wait_ended as _wait_ended


def wait_ended(client, run_id, timeout=15):
    return _wait_ended(client.get, run_id, timeout)


def mcap_messages(data: bytes, topic: str):
    out = []
    channels = {}
    for r in StreamReader(io.BytesIO(data)).records:
        if type(r).__name__ == "Channel":
            channels[r.id] = r.topic
        if isinstance(r, Message) and channels.get(r.channel_id) == topic:
            out.append(json.loads(r.data))
    return out


def test_whole_run_on_the_simulated_plant(client):
    r = client.post("/api/runs", json={"phi0_deg": 0.6, "duration": 1.5})
    assert r.status_code == 201
    run_id = r.json()["id"]
    info = wait_ended(client, run_id)
    assert info["end_reason"] == "duration" and info["samples"] == 15
    measured, predicted = info["summary"]["measured"], info["summary"]["predicted"]
    # a deterministic simulated plant: measured equals predicted
    assert measured["peak_abs_u"] == pytest.approx(predicted["peak_abs_u"], rel=1e-9)
    assert measured["iae"] == pytest.approx(predicted["iae"], rel=1e-6)
    assert not measured["fell"]
    data = client.get(f"/api/runs/{run_id}/mcap").content
    states = mcap_messages(data, "/pendulum/state")
    assert [s["k"] for s in states] == list(range(15))
    csv = client.get(f"/api/runs/{run_id}/csv").text.splitlines()
    assert csv[0].startswith("k,t,phi") and len(csv) == 16
    assert run_id in [x["id"] for x in client.get("/api/runs").json()]


def test_q0_plus_3_percent_is_exactly_1_03_q0(client):
    q0 = client.get("/api/controller").json()["q0"]
    r = client.post("/api/controller/adjust", json={"gain": "q0", "percent": 3})
    assert r.status_code == 200
    assert r.json()["q0"] == q0 * 1.03
    hist = client.get("/api/controller/history").json()
    assert hist[-1]["before"]["q0"] == q0 and hist[-1]["after"]["q0"] == q0 * 1.03
    assert client.post("/api/controller/undo", json={}).json()["q0"] == q0


def test_gain_change_mid_run_is_visible_in_the_next_sample(client):
    run_id = client.post("/api/runs", json={"phi0_deg": 0.6, "duration": 1.5}).json()["id"]
    time.sleep(0.45)
    before = DiscreteGains(**{k: client.get("/api/controller").json()[k] for k in ("q0", "q1", "q2", "gamma")})
    client.post("/api/controller/adjust", json={"gain": "q0", "percent": 3})
    info = wait_ended(client, run_id)
    entry = client.get("/api/controller/history").json()[-1]
    k = entry["k"]
    assert k is not None and 0 < k < info["samples"]
    states = mcap_messages(client.get(f"/api/runs/{run_id}/mcap").content, "/pendulum/state")
    e = [-s["phi"] for s in states]
    u = [s["u"] for s in states]

    def law(g, i):
        return (1 - g.gamma) * u[i - 1] + g.gamma * u[i - 2] + g.q0 * e[i] + g.q1 * e[i - 1] + g.q2 * e[i - 2]
    after = DiscreteGains(before.q0 * 1.03, before.q1, before.q2, before.gamma)
    assert u[k - 1] == pytest.approx(law(before, k - 1), rel=1e-9)   # the old gains up to the change
    assert u[k] == pytest.approx(law(after, k), rel=1e-9)            # the new ones from that sample on
    assert u[k] != pytest.approx(law(before, k), rel=1e-6)
    events = mcap_messages(client.get(f"/api/runs/{run_id}/mcap").content, "/pendulum/controller")
    assert events[0]["k"] == k and events[0]["q0"] == pytest.approx(before.q0 * 1.03)


def test_fall_ends_the_run_with_its_reason(client):
    run_id = client.post("/api/runs", json={"phi0_deg": 10, "fall_limit_deg": 30}).json()["id"]
    info = wait_ended(client, run_id)
    assert info["end_reason"] == "fell" and "30.0 deg" in info["end_message"]
    assert client.app.state.core.plant.hardware.plant.command == 0.0          # motors off


def test_stop_and_emergency_stop(client):
    run_id = client.post("/api/runs", json={}).json()["id"]
    time.sleep(0.3)
    assert client.post("/api/runs", json={}).status_code == 409      # one run at a time
    info = client.post(f"/api/runs/{run_id}/stop", json={}).json()
    assert info["end_reason"] == "stopped"
    run_id = client.post("/api/runs", json={}).json()["id"]
    time.sleep(0.2)
    client.post("/api/estop", json={})
    assert wait_ended(client, run_id)["end_reason"] == "emergency_stop"


class HeldRobot:
    """A robot held at a fixed lean (the wheels spin freely): the output saturates and stays there."""

    kind, sample_time, last_volts = "sim", 0.1, None

    def __init__(self, phi):
        self.phi, self.written, self.off = phi, [], 0

    def read(self):
        from service.hardware import Measurement
        return Measurement(self.phi, 0.0, 0.0, 0.0)

    def write(self, u, volts=False, steer=0.0):
        self.written.append(u)

    def motors_off(self):
        self.off += 1


def test_saturation_for_over_a_second_ends_the_run_and_nothing_else_does():
    import math

    from service.loop import ControlStep, Scheduler, SimulatedClock, StepConfig
    g = DiscreteGains(q0=-687.45, q1=912.55, q2=-238.49, gamma=0.5006)
    ends, robots = [], []
    for phi, limit in ((0.01, 0.5), (0.0, 0.5)):
        hw = HeldRobot(phi)
        step = ControlStep(hw, PidLaw(g, 0.1), StepConfig(0.1, 3.0, limit, math.radians(45)), on_event=lambda e: None)
        Scheduler(step, SimulatedClock(), 0.1, on_sample=lambda *a: None, on_end=ends.append).run()
        assert hw.off == 1
        robots.append(hw)
    saturated, upright = ends
    u = robots[0].written
    since = max(k for k, x in enumerate(u) if abs(x) < 0.5) + 1      # saturated from this sample on
    assert saturated.reason == "saturated" and saturated.k == since + 10 and len(u) == since + 11
    assert all(abs(x) == 0.5 for x in u[since:])
    assert upright.reason == "duration" and len(robots[1].written) == 30    # never saturated: its full 3 s


STATE_ROUTES = ["/api/controller", "/api/plant", "/api/controller/history", "/api/runs"]


def snapshot(client):
    return {r: client.get(r).json() for r in STATE_ROUTES}


@pytest.mark.parametrize("method,route,body,field", [
    ("post", "/api/controller/adjust", {"gain": "q7", "percent": 3}, "gain"),
    ("post", "/api/controller/adjust", {"gain": "q0", "percent": 80}, "percent"),
    ("post", "/api/controller/adjust", {"gain": "q0"}, "percent"),
    ("post", "/api/controller/adjust", {"gain": "q0", "percent": "many"}, "percent"),
    ("put", "/api/controller", {"q0": 1, "q1": 2, "q2": 3}, "gamma"),
    ("put", "/api/controller", {"q0": 1e9, "q1": 2, "q2": 3, "gamma": 0}, "q0"),
    ("put", "/api/controller", {"q0": -687, "q1": 912, "q2": -238, "gamma": 0.5, "sample_time": 5}, "sample_time"),
    ("put", "/api/controller", {"q0": 1, "q1": 0, "q2": 0, "gamma": 0}, "force"),          # unstable
    ("post", "/api/design", {"zeta": 0.7}, "zeta"),
    ("post", "/api/design", {"zeta": -1, "wn": 5}, "zeta"),
    ("post", "/api/design", {"zeta": 0.7, "wn": 5, "sample_time": 0}, "sample_time"),
    ("post", "/api/design", {"poles": [0.5, 0.4], "apply": True}, "poles"),
    ("post", "/api/design", {"poles": [[0.5, 0.1], 0.5, 0.2, 0.1], "apply": True}, "poles"),
    ("post", "/api/design", {"poles": [1.5, 0.5, 0.2, 0.1], "apply": True}, "poles"),
    ("post", "/api/design", {"domain": "continuous", "zeta": 0.7, "wn": 5, "apply": True}, "apply"),
    ("post", "/api/design", {"zeta": 0.7, "wn": 5, "colour": "red"}, "colour"),
    ("post", "/api/design", {"domain": "discrete", "model": "published", "poles": [0.2, 0.1, 0.3, 1.0001],
                             "apply": True}, "poles"),
    ("post", "/api/runs", {"phi0_deg": 60}, "phi0_deg"),
    ("post", "/api/runs", {"duration": -1}, "duration"),
    ("post", "/api/runs", {"fall_limit_deg": 0}, "fall_limit_deg"),
    ("put", "/api/plant", {"kind": "robot"}, "kind"),
    ("put", "/api/plant", {"kind": "sim", "fidelity": "full", "model": "published"}, "model"),
    ("put", "/api/plant", {"kind": "sim", "fidelity": "reduced", "input_mode": "volts"}, "input_mode"),
    ("put", "/api/plant", {"kind": "emulated", "robot": {"gap_deg": -1}}, "robot.gap_deg"),
    ("put", "/api/plant", {"kind": "emulated", "robot": {"gap_deg": 31}}, "robot.gap_deg"),
    ("put", "/api/plant", {"kind": "emulated", "robot": {"static": 0.001}}, "robot.static"),   # below Coulomb
    ("put", "/api/plant", {"kind": "emulated", "robot": {"wheels": 3}}, "robot.wheels"),
    ("put", "/api/plant", {"kind": "emulated", "robot": {"gap_deg": "wide"}}, "gap_deg"),
    ("put", "/api/plant", {"kind": "sim", "fidelity": "reduced", "model": "published", "robot": {"M": 0.7}},
     "robot"),
    ("put", "/api/controller/limit", {"u_limit": -3}, "u_limit"),
    ("post", "/api/plant/disturb", {"phi_dot_change": 50}, "phi_dot_change"),
    ("post", "/api/simulate", {"q0": 1.0}, "q0"),
    ("post", "/api/simulate", {"duration": 100}, "duration"),
])
def test_bad_input_gives_422_naming_the_field_and_changes_nothing(client, method, route, body, field):
    before = snapshot(client)
    r = getattr(client, method)(route, json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(field in [str(x) for x in d["loc"]] for d in detail), detail
    assert all(d["msg"] for d in detail)
    assert snapshot(client) == before


def test_unstable_change_is_applied_with_force(client):
    r = client.put("/api/controller", json={"q0": 1, "q1": 0, "q2": 0, "gamma": 0, "force": True})
    assert r.status_code == 200 and r.json()["q0"] == 1


def test_design_apply_and_model(client):
    r = client.post("/api/design", json={"zeta": 0.8, "wn": 6, "apply": True})
    assert r.status_code == 200 and r.json()["stable"]
    assert client.get("/api/controller").json()["q0"] == r.json()["q0"]
    m = client.get("/api/model").json()
    assert m["a21"] == pytest.approx(102.1875) and m["controllability_determinant"] < 0
    assert m["discrete_paper"]["G_z"]["num"][1] == pytest.approx(0, abs=1e-15)


def test_simulate_previews_without_changing_anything(client):
    before = snapshot(client)
    r = client.post("/api/simulate", json={"phi0_deg": 0.6, "duration": 3})
    assert r.status_code == 200 and len(r.json()["t"]) > 10 and not r.json()["fell"]
    assert r.json()["limit_cycle"]["simulated"]["measured"] is False       # the full model has no gears
    assert snapshot(client) == before


def test_the_preview_on_an_nxt_plant_predicts_the_limit_cycle_of_the_play(client):
    client.put("/api/plant", json={"kind": "emulated"})
    lc = client.post("/api/simulate", json={"phi0_deg": 0.6, "duration": 3}).json()["limit_cycle"]
    assert lc["simulated"]["measured"] and 0.01 < lc["simulated"]["phi_amplitude_deg"] < 1.0
    assert lc["simulated"]["frequency_hz"] > 0.2
    df = lc["describing_function"]                     # the default balancer crosses the play itself
    assert not df["applies"] and df["linear_law_alone"]["phi_amplitude_deg"] > lc["simulated"]["phi_amplitude_deg"]
    linear = client.post("/api/simulate", json={"design": {"kind": "balance", "weights": {}, "gearbox": False},
                                                "duration": 3}).json()["limit_cycle"]
    assert linear["describing_function"]["applies"] and linear["describing_function"]["frequency_hz"] > 5


def test_push_during_a_run_is_recorded(client):
    run_id = client.post("/api/runs", json={"phi0_deg": 0, "duration": 1.2}).json()["id"]
    time.sleep(0.5)
    assert client.post("/api/plant/disturb", json={"phi_dot_change": 0.05}).status_code == 200
    wait_ended(client, run_id)
    events = mcap_messages(client.get(f"/api/runs/{run_id}/mcap").content, "/pendulum/events")
    assert any(e["type"] == "push" for e in events)
    states = mcap_messages(client.get(f"/api/runs/{run_id}/mcap").content, "/pendulum/state")
    assert max(abs(s["phi"]) for s in states) > 1e-3


def test_plant_change_refused_during_a_run(client):
    run_id = client.post("/api/runs", json={}).json()["id"]
    assert client.put("/api/plant", json={"kind": "sim", "fidelity": "reduced"}).status_code == 409
    client.post(f"/api/runs/{run_id}/stop", json={})
    assert client.put("/api/plant", json={"kind": "sim", "fidelity": "reduced"}).json()["fidelity"] == "reduced"


@pytest.mark.parametrize("run_id", ["..%2F..%2Fetc%2Fpasswd", "20261213-000000-zzzzzz", "x" * 30])
def test_run_ids_are_validated(client, run_id):
    r = client.get(f"/api/runs/{run_id}/mcap")
    # a path that leaves /api/runs/{id}/mcap is no route (404); an id off the pattern is refused naming it
    assert r.status_code == (404 if "%2F" in run_id else 422)
    if r.status_code == 422:
        assert r.json()["detail"][0]["loc"][-1] == "run_id"
    assert client.get("/api/runs/20261213-000000-abcdef").status_code == 404


def test_body_size_is_limited(client):
    r = client.post("/api/design", content=b"{" + b" " * 100_000 + b"}", headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_token_required_beyond_loopback_on_every_route_and_the_websocket(tmp_path):
    from fastapi.testclient import TestClient
    from starlette.websockets import WebSocketDisconnect

    from service.http_api.app import create_app
    from service.settings import Settings
    with pytest.raises(ValueError, match="NXT_BALANCE_TOKEN"):
        Settings(host="0.0.0.0", runs_dir=tmp_path).validate()
    app = create_app(Settings(host="0.0.0.0", token="s3cret", runs_dir=tmp_path, allowed_hosts=["testserver"]))
    auth = {"authorization": "Bearer s3cret"}
    with TestClient(app, base_url=LOOPBACK) as c:
        for method, path in (("get", "/api/status"), ("get", "/api/runs"), ("get", "/api/controller/history")):
            assert getattr(c, method)(path).status_code == 401, path       # reads too, beyond loopback
            assert getattr(c, method)(path, headers=auth).status_code == 200
        assert c.post("/api/simulate", json={}).status_code == 401
        assert c.post("/api/controller/adjust", json={"gain": "q0", "percent": 3}).status_code == 401
        ok = c.post("/api/controller/adjust", json={"gain": "q0", "percent": 3}, headers=auth)
        assert ok.status_code == 200
        assert c.post("/api/estop").status_code == 401                     # stops pass every rule but the token
        assert c.post("/api/estop", headers=auth).status_code == 200
        wrong = c.get("/api/status", headers={"authorization": "Bearer t\u00f6ken".encode()})
        assert wrong.status_code == 401                                    # non-ASCII: refused, not a 500
        assert c.get("/").status_code == 200                               # the page loads, to ask for it
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("/ws/telemetry") as ws:
                ws.send_text('{"type": "auth", "token": "wrong"}')
                ws.receive_text()
        with c.websocket_connect("/ws/telemetry", headers=auth) as ws:      # a header, from scripts
            assert json.loads(ws.receive_text())["type"] == "status"
        with c.websocket_connect("/ws/telemetry") as ws:                    # the first message, from browsers
            ws.send_text('{"type": "auth", "token": "s3cret"}')
            assert json.loads(ws.receive_text())["type"] == "status"


# a wall-clock run: every sample on the fast socket (an overrun skips the slots it missed: k = 7 was missing with
# three workers beside it) and the slow one's rate in wall-clock time
@pytest.mark.realtime
def test_websocket_streams_samples_events_and_respects_rate(client):
    with client.websocket_connect("/ws/telemetry") as fast, client.websocket_connect("/ws/telemetry?rate=2") as slow:
        assert json.loads(fast.receive_text())["type"] == "status"
        assert json.loads(slow.receive_text())["type"] == "status"
        run_id = client.post("/api/runs", json={"duration": 1}).json()["id"]
        got_fast, got_slow, kinds = [], [], set()
        deadline = time.time() + 10
        while time.time() < deadline:
            msg = json.loads(fast.receive_text())
            kinds.add(msg["type"])
            if msg["type"] == "samples":
                got_fast += msg.get("samples", [])
            if msg["type"] == "event" and msg["event"]["type"] == "run_ended":
                break
        while True:
            msg = json.loads(slow.receive_text())
            if msg["type"] == "samples":
                got_slow += msg.get("samples", [])
            if msg["type"] == "event" and msg["event"]["type"] == "run_ended":
                break
        assert {"samples", "event"} <= kinds
        assert [s["k"] for s in got_fast] == list(range(10))
        wait_ended(client, run_id)
        # one record contract: what the WebSocket sent is what the file holds
        assert got_fast == mcap_messages(client.get(f"/api/runs/{run_id}/mcap").content, "/pendulum/state")
        assert {"t", "k", "phi", "phi_dot", "theta", "theta_dot", "u"} <= got_fast[0].keys()
        assert 2 <= len(got_slow) <= 3          # 2 samples/s over 1 s


def test_restart_rebuilds_the_run_list_and_repairs_crashed_files(tmp_path):
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    from service.settings import Settings
    runs = tmp_path / "runs"
    with TestClient(create_app(Settings(runs_dir=runs)), base_url=LOOPBACK) as c:
        run_id = c.post("/api/runs", json={"duration": 1, "realtime": False}).json()["id"]
        wait_ended(c, run_id)
    # a crashed run: cut a finished file in half
    crashed = runs / "20260101-000000-abcdef.mcap"
    data = (runs / f"{run_id}.mcap").read_bytes()
    crashed.write_bytes(data[: len(data) // 2])
    with TestClient(create_app(Settings(runs_dir=runs)), base_url=LOOPBACK) as c:
        listed = {r["id"]: r for r in c.get("/api/runs").json()}
        assert listed[run_id]["end_reason"] == "duration"
        assert listed["20260101-000000-abcdef"]["end_reason"] == "crashed"
        from mcap.reader import make_reader
        with open(crashed, "rb") as f:
            assert make_reader(f).get_summary() is not None      # complete and indexed now


# wall-clock runs on the emulated robot: the second ends on its duration only if the loop keeps its deadlines
# (with four workers beside it, it ended on deadline misses)
@pytest.mark.realtime
def test_emulated_unplug_ends_the_run_with_its_reason(client):
    assert client.put("/api/plant", json={"kind": "emulated"}).status_code == 200
    assert client.get("/api/controller").json()["kind"] == "balance"         # the emulated robot's default
    run_id = client.post("/api/runs", json={"duration": 5}).json()["id"]
    hw = client.app.state.core.plant.hardware
    time.sleep(0.5)
    hw.emulated.faults.unplug_after_commands = hw.emulated.handled + 5
    info = wait_ended(client, run_id)
    assert info["end_reason"] == "link_lost" and "lost" in info["end_message"]
    # the host sent coast on every path it could; a real NXT keeps its last duty over a dead cable,
    # so the emulated robot is treated as picked up (held) and the host's last motor command is known
    assert hw.robot.held
    from mcap.reader import make_reader
    data = client.get(f"/api/runs/{run_id}/mcap").content
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None and summary.statistics.message_count > 10
    # plugged back in: the next run reconnects and balances again
    hw.emulated.unplugged = False
    hw.emulated.faults.unplug_after_commands = None
    run_id = client.post("/api/runs", json={"duration": 0.5}).json()["id"]
    assert wait_ended(client, run_id)["end_reason"] == "duration"


def test_failing_disk_does_not_stop_the_loop(client, monkeypatch):
    from service.runs import recorder
    real = recorder.Writer.add_message
    calls = {"n": 0}

    def flaky(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 5:
            raise OSError("disk full")
        return real(self, *a, **kw)
    monkeypatch.setattr(recorder.Writer, "add_message", flaky)
    run_id = client.post("/api/runs", json={"duration": 1.5, "realtime": False}).json()["id"]
    info = wait_ended(client, run_id)
    assert info["end_reason"] == "duration" and info["samples"] == 15     # the loop ran on
    assert info["recording"] == "failed" and "write failed" in info["summary"]["recording_error"]
    from mcap.reader import make_reader
    data = client.get(f"/api/runs/{run_id}/mcap").content
    assert make_reader(io.BytesIO(data)).get_summary() is not None        # salvaged into a complete file


def test_real_nxt_plant_without_a_brick_is_refused_clearly(client):
    assert client.put("/api/plant", json={"kind": "nxt"}).status_code == 200
    r = client.post("/api/runs", json={})
    assert r.status_code == 409
    detail = r.json()["detail"]            # what is wrong, why and what to do (no NXT on this host's bus)
    assert detail.startswith("the NXT is not ready: no NXT on USB: no device with LEGO's NXT ids (0694:0002)")
    assert "Fix: plug the brick in with its USB cable" in detail
    assert client.get("/api/status").json()["run"] is None
    link = client.get("/api/plant").json()["link"]
    assert link["ready"] is False and link["problem"]["name"] == "bus"


def test_run_start_can_choose_plant_and_gains(client):
    g = client.get("/api/controller").json()
    body = {"plant": {"kind": "sim", "fidelity": "reduced"}, "duration": 0.5,
            "controller": {"q0": g["q0"] * 1.01, "q1": g["q1"], "q2": g["q2"], "gamma": g["gamma"]}}
    run = client.post("/api/runs", json=body).json()
    assert run["plant"]["fidelity"] == "reduced" and run["gains"]["q0"] == g["q0"] * 1.01
    wait_ended(client, run["id"])


def test_the_robots_gearbox_is_a_plant_setting(client):
    """The robot's physical parameters that differ from the defaults travel with the plant: the emulated brick's
    physics and the balancer designed for it."""
    r = client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt",
                                       "robot": {"gap_deg": 0, "coulomb": 0, "static": 0}})
    assert r.status_code == 200 and r.json()["robot"] == {"gap_deg": 0, "coulomb": 0, "static": 0}
    assert client.get("/api/plant").json()["robot"]["gap_deg"] == 0
    ideal = client.get("/api/controller").json()["design"]
    assert ideal["gearbox"] is None                       # an ideal gearbox: today's linear law
    client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt", "robot": {"gap_deg": 3}})
    design = client.get("/api/controller").json()["design"]
    # the search starts near no play (a model with less play than the robot is the stable side)
    assert design["gearbox"]["search_start"]["gap_deg"] == pytest.approx(3 * START_GAP)
