"""Foxglove live (issue 10): a protocol client against a real `nxt-balance serve` with its Foxglove server.

The client (tests/foxglove_client.py) speaks foxglove.sdk.v1 as the Foxglove app does; the server is
foxglove-sdk's.  Real processes and wall-clock runs: these are `slow` tests.
"""
from __future__ import annotations

import json
import math
import select
import subprocess
import time
from pathlib import Path

import httpx
import pytest
from mcap.reader import make_reader

from tests.foxglove_client import FoxgloveClient
from tests.helpers import Server, finished_run, free_port, mcap_topic, wait_ended

pytestmark = pytest.mark.slow


@pytest.fixture
def live(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    port = free_port()
    server = Server(runs, foxglove_port=port)
    client = FoxgloveClient(f"ws://127.0.0.1:{port}")
    client.pump_for(0.3)                                  # services and parameters are advertised after
    yield server, client
    client.close()
    server.stop()


def _mcap(server: Server, run_id: str):
    data = httpx.get(f"{server.url}/api/runs/{run_id}/mcap").content
    import io
    reader = make_reader(io.BytesIO(data))
    schemas = {ch.topic: (reader.get_summary().schemas[ch.schema_id], ch)
               for ch in reader.get_summary().channels.values()}
    messages: dict[str, list] = {}
    for _schema, channel, message in reader.iter_messages():
        messages.setdefault(channel.topic, []).append(message)
    return schemas, messages


def test_live_channels_are_the_mcap_channels_and_carry_every_sample_at_10_ms(live):
    server, client = live
    # the simulated `nxt` fidelity runs the balancing controller at T0 = 10 ms
    assert httpx.put(server.url + "/api/plant", json={"kind": "sim", "fidelity": "nxt"}).status_code == 200
    subs = {topic: client.subscribe(topic) for topic in client.channels}
    client.pump_for(0.3)
    run_id = httpx.post(server.url + "/api/runs", json={"phi0_deg": 1, "duration": 2}).json()["id"]
    info = wait_ended(lambda p: httpx.get(server.url + p), run_id)
    client.pump_for(0.5)
    schemas, recorded = _mcap(server, run_id)

    # the same channels, schemas and encodings as the file
    assert set(client.channels) == set(schemas)
    for topic, advertised in client.channels.items():
        schema, channel = schemas[topic]
        assert advertised["encoding"] == channel.message_encoding == "json"
        assert advertised["schemaName"] == schema.name
        assert json.loads(advertised["schema"]) == json.loads(schema.data)
        assert advertised.get("schemaEncoding", "jsonschema") == schema.encoding

    # >= 95 % of the state samples, in order, the very bytes and log times the file holds
    live_state = client.received("/pendulum/state")
    file_state = {m.log_time: m.data for m in recorded["/pendulum/state"]}
    # every sample the run produced is in the file (a deadline the loop missed skips one at the source)
    assert len(file_state) == info["samples"] == 200 - info["summary"]["measured"]["timing"]["missed"]
    assert len(live_state) >= 0.95 * len(file_state), (len(live_state), len(file_state))
    ks = [m.json()["k"] for m in live_state]
    assert ks == sorted(ks) and len(set(ks)) == len(ks)
    assert all(file_state[m.log_time] == m.payload for m in live_state)
    for topic in ("/tf", "/scene", "/pendulum/timing", "/pendulum/events"):
        assert client.received(topic), topic
        file_msgs = {m.log_time: m.data for m in recorded[topic]}
        assert all(file_msgs.get(m.log_time) == m.payload for m in client.received(topic)), topic
    assert subs


def test_set_parameters_changes_the_live_gain_exactly_with_a_journal_entry_and_refuses_unstable(live):
    server, client = live
    params = client.get_parameters()
    assert params["controller.kind"] == "pid" and {"q0", "q1", "q2", "gamma", "sample_time", "u_limit"} <= set(params)
    client.subscribe_parameter_updates(list(params))
    run_id = httpx.post(server.url + "/api/runs", json={"duration": 3}).json()["id"]
    client.pump_for(0.3)
    target = params["q0"] * 1.002                                    # a small, stable step
    after = client.set_parameters({"q0": target})
    assert after["q0"] == target
    assert httpx.get(server.url + "/api/controller").json()["q0"] == target
    entry = httpx.get(server.url + "/api/controller/history").json()[-1]
    assert entry["source"] == "foxglove" and entry["after"]["q0"] == target and entry["run_id"] == run_id

    unstable = params["q0"] * 1.5
    before = len(httpx.get(server.url + "/api/controller/history").json())
    after = client.set_parameters({"q0": unstable})
    assert after["q0"] == target                                     # refused: nothing changed
    assert len(httpx.get(server.url + "/api/controller/history").json()) == before
    assert client.statuses[-1]["level"] == 2 and "unstable" in client.statuses[-1]["message"]

    forced = client.set_parameters({"force": True, "q0": unstable})  # as REST's force
    assert forced["q0"] == unstable and forced["force"] is False     # a force is good for one change
    info = wait_ended(lambda p: httpx.get(server.url + p), run_id)
    assert [c["source"] for c in info["gain_changes"]] == ["foxglove", "foxglove"]
    journal = httpx.get(server.url + "/api/controller/history").json()
    assert journal[-1]["k"] is not None and journal[-2]["k"] < journal[-1]["k"]    # applied at their samples
    undone = httpx.post(server.url + "/api/controller/undo", json={"force": True}).json()
    assert undone["q0"] == target                                    # undo covers it like any change
    client.pump_for(0.5)                                             # REST changes reach the panel too
    assert client.parameter_updates()[-1]["q0"] == target


def test_services_start_adjust_design_stop_with_the_rest_validation(live):
    server, client = live
    assert set(client.services) == {"start_run", "stop", "emergency_stop", "adjust", "design"}
    status, message = client.call("adjust", {"gain": "q0", "percent": 99})
    assert status == "error" and "percent" in message and "50" in message
    status, message = client.call("start_run", {"duration": -1})
    assert status == "error" and "duration" in message
    status, run = client.call("start_run", {"duration": 10})
    assert status == "ok" and run["status"] == "running"
    status, busy = client.call("start_run", {})
    assert status == "error" and "active" in busy
    status, adjusted = client.call("adjust", {"gain": "q0", "percent": 0.2})
    assert status == "ok" and adjusted["applied"]["source"] == "foxglove"
    status, ended = client.call("stop")
    assert status == "ok" and ended["end_reason"] == "stopped"
    status, designed = client.call("design", {"zeta": 0.8, "wn": 5, "sample_time": 0.1, "apply": True})
    assert status == "ok" and designed["applied"]["source"] == "design"
    status, _ = client.call("start_run", {"duration": 10})
    status, stopped = client.call("emergency_stop")
    assert status == "ok" and stopped["end_reason"] == "emergency_stop"


def test_on_the_real_robot_foxglove_may_stop_but_not_drive(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    port = free_port()
    server = Server(runs, plant="nxt", foxglove_port=port)
    client = FoxgloveClient(f"ws://127.0.0.1:{port}")
    try:
        client.pump_for(0.3)
        before = client.get_parameters()
        gain = next(k for k in before if k.startswith("k_"))
        after = client.set_parameters({gain: before[gain] * 1.01})
        assert after[gain] == before[gain] and "--foxglove-control" in client.statuses[-1]["message"]
        status, message = client.call("start_run", {"duration": 1})
        assert status == "error" and "--foxglove-control" in message
        assert client.call("emergency_stop")[0] == "ok"
        assert httpx.get(server.url + "/api/status").json()["foxglove"]["control"] is False
    finally:
        client.close()
        server.stop()


def test_foxglove_s_own_client_library_subscribes_and_receives_every_sample(live):
    """@foxglove/ws-protocol (what Foxglove's tools are built on) against the SDK server in the service."""
    server, client = live
    script = Path(__file__).resolve().parent / "js" / "foxglove_subscribe.mjs"
    url = f"ws://127.0.0.1:{client.url.rsplit(':', 1)[1]}"
    node = subprocess.Popen(["node", str(script), url, "/pendulum/state", "60"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    # subscribed before the run starts: the script says so once the server has answered after its subscription
    # (a fixed sleep here missed the first samples when node started slowly beside the CPU-bound tests)
    assert select.select([node.stdout], [], [], 60)[0], "Foxglove's client library never subscribed"
    assert node.stdout.readline().strip() == "ready"
    run_id = httpx.post(server.url + "/api/runs", json={"duration": 2}).json()["id"]
    info, data = finished_run(server.url, run_id)
    # every sample the run recorded, in order: against the file, not range(samples), since a tick the loop
    # could not keep (a loaded CI machine: sample 18 once) is skipped and counted, never recorded
    recorded = [m["k"] for m in mcap_topic(data, "/pendulum/state")]
    out = json.loads(node.communicate(f"{recorded[-1]}\n", timeout=90)[0])
    assert out["protocol"] == "foxglove.sdk.v1" and out["errors"] == []
    assert out["channel"] == {"topic": "/pendulum/state", "encoding": "json", "schemaName": "pendulum.State"}
    assert len(recorded) == info["samples"] and out["ks"] == recorded


@pytest.mark.realtime          # the emulated robot balancing in wall-clock time while it is driven
def test_foxglove_teleop_drives_the_robot_and_a_lost_client_lets_its_command_lapse(tmp_path):
    """@foxglove/ws-protocol advertising a geometry_msgs/Twist channel and publishing on it at 10 Hz, as Foxglove's
    Teleop panel does; then the client disconnects without a word: the command lapses by the dead-man rule."""
    runs = tmp_path / "runs"
    runs.mkdir()
    port = free_port()
    server = Server(runs, plant="emulated", foxglove_port=port)
    try:
        run_id = httpx.post(server.url + "/api/runs", json={"duration": 12}).json()["id"]
        time.sleep(2.0)
        script = Path(__file__).resolve().parent / "js" / "foxglove_teleop.mjs"
        done = subprocess.run(["node", str(script), f"ws://127.0.0.1:{port}", "0.15", "0.5", "3", "10"],
                              capture_output=True, text=True, timeout=30)
        out = json.loads(done.stdout)
        assert "clientPublish" in out["capabilities"] and out["sent"] >= 25 and out["errors"] == []
        assert out["statuses"] == []                                      # nothing refused
        drive = httpx.get(server.url + "/api/drive").json()
        assert drive["last_command"]["source"] == "foxglove" and drive["last_command"]["speed"] == 0.15
        assert httpx.get(server.url + "/api/status").json()["foxglove"]["teleop"]["received"] >= 25
        time.sleep(3.0)
        httpx.post(server.url + f"/api/runs/{run_id}/stop")
        info, data = finished_run(server.url, run_id)
    finally:
        server.stop()
    assert info["end_reason"] == "stopped"
    states = mcap_topic(data, "/pendulum/state")
    fresh = [s for s in states if s["drive_fresh"]]
    assert fresh and max(s["ref_speed"] for s in states) == pytest.approx(0.15, rel=0.02)
    lapse = next(s for s in states if s["t"] > fresh[-1]["t"])           # the first sample after the last fresh one
    assert 0.5 < lapse["drive_age"] <= 0.5 + 0.011                       # the dead-man time after the last message
    later = [s for s in states if s["t"] >= lapse["t"] + 2.5]
    assert later and abs(later[0]["ref_speed"]) < 0.01 and abs(later[0]["ref_turn"]) < 0.01
    assert states[-1]["x"] > 0.15 and states[-1]["heading"] > 0.5          # it drove and turned left
    assert max(abs(s["true_phi"]) for s in states) < math.radians(8)
