"""The balancing controller in the service: the default on NXT plants, designed, tuned and undone over REST."""
import io
import json
import math
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from mcap.reader import make_reader

from service.http_api.app import create_app
from service.settings import Settings
from tests.helpers import LOOPBACK, require_duration_end, wait_ended


def topic(data: bytes, name: str) -> list[dict]:
    return [json.loads(m.data) for _s, _c, m in make_reader(io.BytesIO(data)).iter_messages(topics=[name])]


@pytest.fixture
def emulated(tmp_path):
    with TestClient(create_app(Settings(plant="emulated", runs_dir=tmp_path / "runs")), base_url=LOOPBACK) as c:
        yield c


def test_nxt_plants_start_with_the_balancing_controller(emulated, client):
    c = emulated.get("/api/controller").json()
    assert c["kind"] == "balance" and c["sample_time"] == 0.01 and c["u_limit"] is None
    assert {"k_phi", "k_phi_dot", "k_theta", "k_theta_dot", "k_i", "k_u1"} <= c.keys()
    assert c["design"]["stable"] and c["design"]["estimator_poles"]
    # the simulated plant keeps the paper's PID; switching it to the nxt fidelity brings the balancer
    assert client.get("/api/controller").json()["kind"] == "pid"
    client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt"})
    assert client.get("/api/controller").json()["kind"] == "balance"
    assert client.get("/api/controller/history").json()[-1]["source"] == "plant"
    client.put("/api/plant", json={"kind": "sim", "fidelity": "full"})
    back = client.get("/api/controller").json()
    assert back["kind"] == "pid" and back["u_limit"] == 9.0 and "q0" in back


def test_a_30_s_run_on_the_nxt_physics_stays_up_and_in_place(client):
    client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt"})
    run = client.post("/api/runs", json={"duration": 30, "realtime": False, "phi0_deg": 2}).json()
    info = wait_ended(client.get, run["id"], timeout=30)
    assert info["end_reason"] == "duration" and info["samples"] == 3000
    states = topic(client.get(f"/api/runs/{run['id']}/mcap").content, "/pendulum/state")
    phi = np.degrees([abs(s["true_phi"]) for s in states if s["t"] > 2])
    travel = max(abs(s["true_theta"]) for s in states) * 0.04
    assert phi.max() < 2.0 and travel < 0.3 and max(abs(s["u"]) for s in states) < 8
    measured, predicted = info["summary"]["measured"], info["summary"]["predicted"]
    assert measured["iae"] == pytest.approx(predicted["iae"], rel=1e-9)      # the same physics, predicted
    assert info["gains"]["k_phi"] == client.get("/api/controller").json()["k_phi"]


def test_any_gain_of_the_balancer_adjusts_by_percent_and_undoes(emulated):
    before = emulated.get("/api/controller").json()
    r = emulated.post("/api/controller/adjust", json={"gain": "k_phi", "percent": 3})
    assert r.status_code == 200 and r.json()["k_phi"] == pytest.approx(before["k_phi"] * 1.03, rel=1e-15)
    entry = emulated.get("/api/controller/history").json()[-1]
    assert entry["kind_after"] == "balance" and entry["after"]["k_phi"] == r.json()["k_phi"]
    assert emulated.post("/api/controller/adjust", json={"gain": "k_u1", "percent": -10}).status_code == 200
    emulated.post("/api/controller/undo", json={})
    emulated.post("/api/controller/undo", json={})
    assert emulated.get("/api/controller").json()["k_phi"] == before["k_phi"]
    r = emulated.post("/api/controller/adjust", json={"gain": "q0", "percent": 3})
    assert r.status_code == 422 and "gain" in r.json()["detail"][0]["loc"]


def test_design_the_balancer_over_rest(emulated, client):
    r = emulated.post("/api/design", json={"kind": "balance", "weights": {"phi": 1e6}, "apply": True})
    assert r.status_code == 200 and r.json()["stable"] and r.json()["weights"]["phi"] == 1e6
    assert emulated.get("/api/controller").json()["k_phi"] == r.json()["k_phi"]
    r = emulated.post("/api/design", json={"kind": "balance", "poles": [0.95, 0.9, [0.85, 0.1], [0.85, -0.1],
                                                                          0.6, 0.2]})
    assert r.status_code == 200 and r.json()["method"] == "poles"
    for body, field in (({"kind": "balance", "weights": {"phi": -1}}, "weights.phi"),
                        ({"kind": "balance", "poles": [0.9, 0.8]}, "poles")):
        r = emulated.post("/api/design", json=body)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == field
    # on a plant without motors the balancer has nothing to drive
    r = client.post("/api/design", json={"kind": "balance", "apply": True})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "kind"
    assert client.get("/api/controller").json()["kind"] == "pid"


@pytest.mark.realtime          # the emulated robot keeps its deadlines only on a quiet machine
def test_tuning_and_switching_kind_mid_run_are_recorded_and_bumpless(emulated, machine_stalls):
    # on the ideal gearbox: there 0.3 s of the paper's PID (forced: unstable on the robot) only leans the robot
    # a few degrees; with the default 4 deg of play it fell within those 0.3 s in 5 of 11 tries (its velocity
    # form takes over at the ~450 rad/s^2 the balancer's last volts give a wheel at rest, and the play decides)
    ideal = {"kind": "emulated", "robot": {"gap_deg": 0, "coulomb": 0, "static": 0, "battery_resistance": 0,
                                           "fm": 0.0022}}
    assert emulated.put("/api/plant", json=ideal).status_code == 200
    run = emulated.post("/api/runs", json={"duration": 1.6, "phi0_deg": 1}).json()
    time.sleep(0.4)
    k_phi = emulated.get("/api/controller").json()["k_phi"]
    assert emulated.post("/api/controller/adjust", json={"gain": "k_phi", "percent": 3}).status_code == 200
    time.sleep(0.3)
    pid = {"zeta": 0.707, "wn": 5, "sample_time": 0.01, "apply": True}
    assert emulated.post("/api/design", json=pid).status_code == 422              # unstable on the robot...
    assert emulated.post("/api/design", json={**pid, "force": True}).status_code == 200     # ...unless forced
    time.sleep(0.3)
    assert emulated.post("/api/design", json={"kind": "balance", "apply": True}).status_code == 200
    info = wait_ended(emulated.get, run["id"])
    require_duration_end(info, machine_stalls)
    data = emulated.get(f"/api/runs/{run['id']}/mcap").content
    changes = topic(data, "/pendulum/controller")
    assert [c["kind"] for c in changes] == ["balance", "pid", "balance"]
    assert changes[0]["k_phi"] == pytest.approx(k_phi * 1.03) and "q0" in changes[1] and changes[0]["k"] > 0
    states = {s["k"]: s for s in topic(data, "/pendulum/state")}
    for change in changes[1:]:          # the motor voltage does not jump where the kind changes
        k = change["k"]
        before = max(j for j in states if j < k)          # the sample before (a missed deadline skips k)
        assert abs(states[k]["volts"] - states[before]["volts"]) < 1.0, (k, states[before], states[k])
    # 0.3 s of the PID lets the robot lean a few degrees (it does not balance it); the balancer takes it back
    assert max(abs(s["true_phi"]) for s in states.values()) < math.radians(15)
    assert abs(states[max(states)]["true_phi"]) < math.radians(2)


def test_a_design_can_take_the_measured_read_to_write_delay(emulated):
    r = emulated.post("/api/design", json={"kind": "balance", "delay": "measured"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "delay"        # nothing measured yet
    run = emulated.post("/api/runs", json={"duration": 0.5}).json()
    info = wait_ended(emulated.get, run["id"])
    timing = info["summary"]["measured"]["timing"]
    measured = emulated.get("/api/status").json()["measured_delay"]
    # two paced sensor telegrams and the motor telegram: at least 2 ms, as the summary reports it
    assert 0.002 <= measured < 0.01 and timing["read_to_write_ms_p50"] == pytest.approx(measured * 1e3, rel=0.2)
    r = emulated.post("/api/design", json={"kind": "balance", "delay": "measured"})
    assert r.status_code == 200 and r.json()["delay"] == measured and r.json()["delay_source"] == "measured"
    # measured every sample, and sent with it (WebSocket and MCAP alike)
    states = topic(emulated.get(f"/api/runs/{run['id']}/mcap").content, "/pendulum/state")
    latencies = sorted(s["read_to_write"] for s in states)
    assert len(latencies) == info["samples"] and latencies[len(latencies) // 2] == pytest.approx(measured, rel=0.05)
    assert emulated.post("/api/design", json={"kind": "balance", "delay": 0.5}).status_code == 422


def test_robustness_of_the_live_design_over_rest(emulated, client):
    r = emulated.post("/api/robustness", json={"runs": 40, "duration": 5})
    body = r.json()
    assert r.status_code == 200 and body["robustness"]["runs"] == 40 and body["robustness"]["stayed_up"] >= 0.95
    assert body["design"]["k_phi"] == emulated.get("/api/controller").json()["k_phi"]
    assert client.post("/api/robustness", json={"runs": 5}).status_code == 409        # the PID is live there
    r = emulated.post("/api/robustness", json={"runs": 0})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "runs"


def test_the_papers_pid_on_an_nxt_plant_is_checked_on_the_loop_that_runs(emulated, client):
    """On the nxt physics the PID's loop (motor model, delay) has the wheels' modes on the unit circle
    or beyond: refused unless forced, where the reduced model would have called it stable."""
    body = {"zeta": 0.707, "wn": 5, "sample_time": 0.01, "apply": True}
    r = emulated.post("/api/design", json=body)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "force"
    assert max(abs(complex(*z)) for z in r.json()["detail"][0]["closed_loop_poles"]) >= 1.0
    assert emulated.get("/api/controller").json()["kind"] == "balance"            # nothing changed
    r = emulated.post("/api/design", json={**body, "force": True})
    assert r.status_code == 200 and emulated.get("/api/controller").json()["kind"] == "pid"
    assert client.post("/api/design", json=body).status_code == 200               # the full model: stable
