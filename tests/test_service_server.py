"""The service as users run it: a real uvicorn process on loopback."""
import json
import os
import signal
import time

import httpx
import pytest
from mcap.exceptions import McapError
from mcap.records import Message
from mcap.stream_reader import StreamReader

from service.hardware.lifetime import process_alive
from tests.helpers import Server, require_duration_end
from tests.helpers import wait_ended as _wait_ended

pytestmark = pytest.mark.slow


def wait_ended(url, run_id, timeout=20):
    return _wait_ended(lambda path: httpx.get(url + path), run_id, timeout)


def stream_states(path):
    """Messages of /pendulum/state from a file that may be unfinished (stream reading)."""
    channels, states = {}, []
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f).records:
                if type(r).__name__ == "Channel":
                    channels[r.id] = r.topic
                elif isinstance(r, Message) and channels.get(r.channel_id) == "/pendulum/state":
                    states.append((r.log_time, json.loads(r.data)))
        except McapError:
            pass            # the end of what a killed writer left
    return states


def test_whole_run_on_a_real_server(server):
    r = httpx.post(server.url + "/api/runs", json={"phi0_deg": 0.6, "duration": 1})
    assert r.status_code == 201
    info = wait_ended(server.url, r.json()["id"])
    assert info["end_reason"] == "duration" and not info["summary"]["measured"]["fell"]
    assert httpx.get(server.url + "/docs").status_code == 200
    spec = httpx.get(server.url + "/openapi.json").json()
    assert "/api/controller/adjust" in spec["paths"] and "/api/runs/{run_id}/mcap" in spec["paths"]


@pytest.mark.realtime          # the emulated robot balancing in wall-clock time
def test_whole_run_on_the_emulated_nxt(tmp_path, machine_stalls):
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, plant="emulated")
    try:
        assert httpx.get(s.url + "/api/plant").json()["kind"] == "emulated"
        assert httpx.get(s.url + "/api/controller").json()["kind"] == "balance"      # nothing else set
        run = httpx.post(s.url + "/api/runs", json={"phi0_deg": 0.6, "duration": 1}).json()
        assert run["calibration"]["gyro_offset"] == pytest.approx(600, abs=5)
        info = wait_ended(s.url, run["id"])
        require_duration_end(info, machine_stalls)
        assert info["samples"] >= 95
        data = httpx.get(f"{s.url}/api/runs/{run['id']}/mcap").content
        (tmp_path / "run.mcap").write_bytes(data)
        states = stream_states(tmp_path / "run.mcap")
        assert all(isinstance(st["gyro_raw"], int) for _, st in states)
        assert max(abs(st["true_phi"]) for _, st in states) < 0.05                 # balanced
        from mcap.reader import make_reader
        with open(tmp_path / "run.mcap", "rb") as f:
            rtts = [json.loads(m.data)["round_trip"] for _, _, m in make_reader(f).iter_messages(
                topics=["/pendulum/timing"])]
        # the link's round trip, measured every cycle: never below the firmware's pacing of one telegram
        # per ms (two reads), typically far inside the period (its spread is machine load: a benchmark's job)
        assert len(rtts) == len(states) and all(x >= 0.001 for x in rtts)
        assert sorted(rtts)[len(rtts) // 2] < 0.01
    finally:
        s.stop()


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    parents[int(entry)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
    found, frontier = [], [pid]
    while frontier:
        p = frontier.pop()
        children = [c for c, parent in parents.items() if parent == p]
        found += children
        frontier += children
    return found


def test_kill_9_mid_run_leaves_a_readable_file(server):
    run_id = httpx.post(server.url + "/api/runs", json={"phi0_deg": 0.6}).json()["id"]
    time.sleep(1.6)                  # past three 0.5 s flushes
    family = descendants(server.proc.pid)      # the loop's process (via the forkserver), the compute pool, ...
    assert len(family) >= 2
    killed_at_ns = time.time_ns()
    os.kill(server.proc.pid, signal.SIGKILL)
    server.proc.wait(10)
    path = server.runs_dir / f"{run_id}.mcap"
    states = stream_states(path)
    assert states, "nothing readable after the kill"
    last_ns = states[-1][0]
    assert (killed_at_ns - last_ns) / 1e9 <= 1.0          # at most 1 s lost
    assert [s["k"] for _, s in states] == list(range(len(states)))
    # nothing the service started outlives it for long (a pool worker used to wait on its queue for good)
    deadline = time.monotonic() + 5
    while [p for p in family if process_alive(p)] and time.monotonic() < deadline:
        time.sleep(0.1)
    assert [p for p in family if process_alive(p)] == []
    # the next start repairs it and marks the crash
    s2 = Server(server.runs_dir)
    try:
        info = httpx.get(f"{s2.url}/api/runs/{run_id}").json()
        assert info["end_reason"] == "crashed"
        assert httpx.get(f"{s2.url}/api/runs/{run_id}/mcap").status_code == 200
    finally:
        s2.stop()


def test_sigterm_mid_run_ends_it_cleanly(server):
    run_id = httpx.post(server.url + "/api/runs", json={"phi0_deg": 0.6}).json()["id"]
    time.sleep(0.5)
    server.proc.send_signal(signal.SIGTERM)
    server.proc.wait(15)
    from mcap.reader import make_reader
    with open(server.runs_dir / f"{run_id}.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert json.loads(json.dumps(meta["summary"]))["end_reason"] == "shutdown"
