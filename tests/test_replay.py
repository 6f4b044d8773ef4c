"""Replay (issue 19): a recorded run's start, pushes and gain changes re-simulated with another controller on
the profile's model, written as a run of its own that Foxglove's reader opens beside the original."""
from __future__ import annotations

import time

import pytest

from tests.helpers import mcap_topic, wait_ended
from tests.test_mcap_foxglove import read_with_mcap_core

JSON = {"content-type": "application/json"}


@pytest.fixture
def recorded(client):
    """A 2.5 s balancing run of the simulated `nxt` robot, pushed at ~1 s and its k_phi raised 3 % at ~1.5 s."""
    assert client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt"}).status_code == 200
    run = client.post("/api/runs", json={"phi0_deg": 1, "duration": 2.5}).json()
    time.sleep(1.0)
    assert client.post("/api/plant/disturb", json={"phi_dot_change": 0.3}).status_code == 200
    time.sleep(0.5)
    assert client.post("/api/controller/adjust", json={"gain": "k_phi", "percent": 3}).status_code == 200
    info = wait_ended(client.get, run["id"])
    assert len(info["gain_changes"]) == 1
    return info


@pytest.mark.realtime            # the recorded run keeps wall-clock time (its push lands between samples)
def test_a_replay_gives_the_same_pushes_and_gain_changes_to_another_controller(client, recorded, tmp_path):
    live_before = client.get("/api/controller").json()
    r = client.post(f"/api/runs/{recorded['id']}/replay", json={"adjust": {"gain": "k_phi", "percent": 3}})
    assert r.status_code == 201, r.text
    rep = wait_ended(client.get, r.json()["id"])
    assert rep["request"]["replay_of"] == recorded["id"] and rep["request"]["realtime"] is False
    assert rep["end_reason"] == "duration" and abs(rep["samples"] - round(recorded["duration"] / 0.01)) <= 1
    assert rep["gains"]["k_phi"] == pytest.approx(recorded["gains"]["k_phi"] * 1.03)
    original = client.get(f"/api/runs/{recorded['id']}/mcap").content
    replay = client.get(f"/api/runs/{rep['id']}/mcap").content
    pushes = [e for e in mcap_topic(original, "/pendulum/events") if e["type"] == "push"]
    replayed = [e for e in mcap_topic(replay, "/pendulum/events") if e["type"] == "push"]
    assert [(e["k"], e["phi_dot_change"]) for e in replayed] == [(e["k"], e["phi_dot_change"]) for e in pushes]
    [change] = rep["gain_changes"]
    assert change["k"] == recorded["gain_changes"][0]["k"] and change["source"] == "replay"
    assert change["k_phi"] == pytest.approx(recorded["gain_changes"][0]["k_phi"] * 1.03)   # the same relative step
    # its own file, marked, and Foxglove's reader opens both
    for name, data in (("original", original), ("replay", replay)):
        (tmp_path / f"{name}.mcap").write_bytes(data)
        seen = read_with_mcap_core(tmp_path / f"{name}.mcap")
        assert "error" not in seen["indexed"] and seen["indexed"]["topics"]["/pendulum/state"] > 200
    assert client.get("/api/controller").json() == live_before                      # the live loop untouched

    r = client.post(f"/api/runs/{recorded['id']}/replay", json={"design": {"kind": "balance", "r": 4000}})
    assert r.status_code == 201
    other = wait_ended(client.get, r.json()["id"])
    assert other["end_reason"] == "duration" and other["gains"]["k_phi"] != rep["gains"]["k_phi"]
    [change] = other["gain_changes"]                   # the same kind: the recorded +3 % of k_phi, on its k_phi
    assert change["k_phi"] == pytest.approx(other["gains"]["k_phi"] * 1.03)


@pytest.mark.parametrize("body,status,text", [
    ({"adjust": {"gain": "k_phi", "percent": 3}, "design": {"kind": "balance"}}, 422, "either"),
    ({"adjust": {"gain": "k_phi", "percent": 90}}, 422, "percent"),
    ({"design": {"kind": "nonsense"}}, 422, "kind"),
    ({"colour": 1}, 422, "colour"),
])
def test_a_bad_replay_is_refused_naming_the_field_and_records_nothing(client, body, status, text):
    run = client.post("/api/runs", json={"duration": 1, "realtime": False}).json()
    wait_ended(client.get, run["id"])
    r = client.post(f"/api/runs/{run['id']}/replay", json=body)
    assert r.status_code == status and text in r.text
    assert [x["id"] for x in client.get("/api/runs").json()] == [run["id"]]


def test_a_replay_of_a_run_that_does_not_exist_is_404(client):
    r = client.post("/api/runs/20200101-000000-000000/replay", json={})
    assert r.status_code == 404 and client.get("/api/runs").json() == []
