"""Safety and reliability (issue 12): what a client, a page, a disk or a signal must not be able to do.

Each test reproduces one failure the adversarial probe found; benchmarks/soak_reliability.py runs the
same scenarios at full size and prints a table.
"""
from __future__ import annotations

import errno
import io
import json
import math
import os
import random
import signal
import subprocess
import threading
import time

import httpx
import pytest

from nxt_link.brick import ALL_COAST
from service.domain import ServiceCore
from service.hardware import Measurement
from service.loop import LoopEnd, Scheduler, SimulatedClock, Tick
from service.records import RunRequest
from service.records.mcap_files import is_complete, read_messages, read_metadata
from service.settings import Settings
from tests.helpers import LOOPBACK, half_sent_request, nonzero_power_sets, silent_websocket, wait_ended


@pytest.mark.realtime          # 20 wall-clock runs on the emulated robot
def test_no_write_reaches_the_brick_after_an_emergency_stop_returns(tmp_path):
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path))
    rng = random.Random(1)
    late = []
    try:
        for _ in range(20):
            run = core.start_run(RunRequest(phi0=0.01))
            brick = core.plant.hardware.emulated
            time.sleep(rng.uniform(0.0, 0.05))
            before = brick.handled
            core.emergency_stop()
            assert core.store.info(run.id).end_reason == "emergency_stop"
            since = list(brick.log)[len(brick.log) - (brick.handled - before):]
            stop_at = since.index(ALL_COAST)                   # the estop's own motors-off telegram
            late += nonzero_power_sets(since[stop_at:])
            assert brick.motors_off()
    finally:
        core.shutdown()
    assert late == []


@pytest.mark.realtime          # a 2 s bound on the exit
def test_sigterm_with_ten_silent_clients_and_a_half_sent_request_exits_in_2_s_with_the_motors_off(server):
    # at T0 = 1 ms the samples fill the silent clients' socket buffers within a second or two
    design = {"zeta": 0.707, "wn": 5, "sample_time": 0.001, "apply": True}
    assert httpx.post(server.url + "/api/design", json=design).status_code == 200
    run_id = httpx.post(server.url + "/api/runs", json={"phi0_deg": 0.6}).json()["id"]
    clients = [silent_websocket(server.port) for _ in range(10)]
    clients.append(half_sent_request(server.port))
    time.sleep(3.0)
    sent = time.monotonic()
    server.proc.send_signal(signal.SIGTERM)
    try:
        server.proc.wait(5)
    except subprocess.TimeoutExpired:
        pytest.fail("the service did not exit within 5 s of SIGTERM")
    took = time.monotonic() - sent
    for c in clients:
        c.close()
    print(f"exit took {took:.2f} s")
    assert took < 2.0, f"exit took {took:.2f} s"
    path = server.runs_dir / f"{run_id}.mcap"
    assert is_complete(path)
    summary = read_metadata(path)["summary"]
    assert summary["end_reason"] == "shutdown"       # the loop ended, and ends with motors_off (scheduler)


def test_a_binary_websocket_frame_is_ignored_and_the_stream_goes_on(client):
    with client.websocket_connect("/ws/telemetry") as ws:
        assert ws.receive_json()["type"] == "status"
        ws.send_bytes(b"\x00\xff binary")
        ws.send_text('{"rate": 5}')
        run_id = client.post("/api/runs", json={"duration": 0.5}).json()["id"]
        kinds = set()
        while "samples" not in kinds:
            kinds.add(ws.receive_json()["type"])
    assert wait_ended(client.get, run_id)["end_reason"] == "duration"


EVIL = "http://evil.example"


def test_cross_site_simple_requests_cannot_drive_the_robot(client):
    """A page on another origin may send text/plain and form bodies without a preflight."""
    for headers, body, status, why in (
            ({"content-type": "text/plain", "origin": EVIL}, '{"duration": 5}', 403, "Origin"),
            ({"content-type": "text/plain"}, '{"duration": 5}', 415, "Content-Type"),
            ({"content-type": "application/x-www-form-urlencoded", "origin": EVIL}, "duration=5", 403, "Origin"),
            ({"content-type": "application/json", "origin": EVIL}, '{"duration": 5}', 403, "Origin"),
            ({"origin": "null"}, "", 403, "Origin")):
        r = client.post("/api/runs", content=body, headers=headers)
        assert r.status_code == status and why in r.json()["detail"], (headers, r.status_code, r.text)
    assert client.get("/api/status").json()["run"] is None              # nothing started
    assert client.post("/api/controller/undo", headers={"origin": EVIL}, json={}).status_code == 403
    assert client.post("/api/controller/undo").status_code == 415      # no type, no custom header
    own = client.post("/api/controller/adjust", json={"gain": "q0", "percent": 1},
                      headers={"origin": "http://127.0.0.1"})            # the dashboard's own origin
    assert own.status_code == 200


def test_a_stop_is_never_refused_for_a_header_a_body_or_an_origin(client):
    """`curl -X POST .../api/estop` (no Content-Type, no body) during a run ends it emergency_stop; a page on
    any origin, or any host name that reaches the service, may stop it too: stopping only makes it safer."""
    run_id = client.post("/api/runs", json={"duration": 30}).json()["id"]
    r = client.post("/api/estop")
    assert r.status_code == 200, r.text
    assert wait_ended(client.get, run_id)["end_reason"] == "emergency_stop"
    for headers in ({"origin": EVIL, "content-type": "text/plain"}, {"host": "rebind.evil.example"}, {}):
        run_id = client.post("/api/runs", json={"duration": 30}).json()["id"]
        r = client.post(f"/api/runs/{run_id}/stop", headers=headers, content=b"not json")
        assert r.status_code == 200, (headers, r.text)
        assert wait_ended(client.get, run_id)["end_reason"] == "stopped"
        assert client.post("/api/estop", headers=headers).status_code == 200


def test_foreign_host_headers_are_refused_dns_rebinding(client):
    for method in ("get", "post"):
        r = getattr(client, method)("/api/status", headers={"host": "rebind.evil.example"})
        assert r.status_code == 400 and "Host" in r.json()["detail"]
    assert client.get("/", headers={"host": "rebind.evil.example"}).status_code == 400
    assert client.get("/api/status", headers={"host": "localhost:8000"}).status_code == 200


def test_the_websocket_checks_origin(client):
    from starlette.websockets import WebSocketDisconnect
    with pytest.raises(WebSocketDisconnect):
        with client.websocket_connect("/ws/telemetry", headers={"origin": EVIL}) as ws:
            ws.receive_text()
    with client.websocket_connect("/ws/telemetry", headers={"origin": "http://testserver"}) as ws:
        assert ws.receive_json()["type"] == "status"


def test_configured_origins_and_hosts_are_allowed(tmp_path):
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    settings = Settings(runs_dir=tmp_path, cors_origins=["http://dash.example:3000"], allowed_hosts=["robot.lan"])
    with TestClient(create_app(settings), base_url="http://robot.lan:8000") as c:
        assert c.get("/api/status").status_code == 200
        r = c.post("/api/controller/adjust", json={"gain": "q0", "percent": 1},
                   headers={"origin": "http://dash.example:3000"})
        assert r.status_code == 200
        assert c.post("/api/controller/undo", json={}, headers={"origin": EVIL}).status_code == 403


@pytest.mark.parametrize("body", ['{"u_limit": NaN}', '{"u_limit": Infinity}', '{"u_limit": 1e999}',
                                  '{"u_limit": -Infinity}'])
def test_non_finite_literals_are_a_422_naming_the_field(client, body):
    r = client.put("/api/controller/limit", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "u_limit"]


def test_no_coercion_true_is_not_a_number(client):
    before = client.get("/api/controller").json()["u_limit"]
    r = client.put("/api/controller/limit", json={"u_limit": True})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "u_limit"]
    assert client.put("/api/controller", json={"q0": "1", "q1": 1, "q2": 1, "gamma": 0}).status_code == 422
    assert client.get("/api/controller").json()["u_limit"] == before             # nothing changed


def test_designs_and_previews_at_the_edges_of_floating_point_answer_without_a_500(client):
    tiny = client.post("/api/design", json={"zeta": 1e-300, "wn": 1e-300, "sample_time": 0.001,
                                            "allow_unstable": True})
    # a pair at z = 1 (asked for, allowed): placed, answered with finite gains and no settling time to report
    assert tiny.status_code == 200, tiny.text
    assert tiny.json()["predicted"]["dominant_settling_time_2pct"] is None and math.isfinite(tiny.json()["q0"])
    huge = client.post("/api/simulate", json={"q0": 1e308, "q1": -1e308, "q2": 1e308, "gamma": 0.5})
    assert huge.status_code == 200, huge.text
    assert "NaN" not in huge.text and "Infinity" not in huge.text                 # valid JSON: null


def test_a_chunked_body_over_the_limit_is_a_413(client):
    def chunks():
        for _ in range(80):
            yield b" " * 1024
    r = client.post("/api/design", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413 and "65536 bytes" in r.text


def test_put_plant_with_the_same_plant_keeps_the_output_limit(client):
    assert client.put("/api/controller/limit", json={"u_limit": 3.0}).status_code == 200
    plant = client.get("/api/plant").json()
    same = {k: plant[k] for k in ("kind", "fidelity", "model", "input_mode")}
    assert client.put("/api/plant", json=same).status_code == 200
    assert client.get("/api/controller").json()["u_limit"] == 3.0


def test_an_offline_run_is_bounded(client):
    """It computes in the service's process: an hour at 1 ms (3.6 million samples) is refused."""
    assert client.post("/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": 0.001, "apply": True}).is_success
    r = client.post("/api/runs", json={"duration": 3600, "realtime": False})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "duration"]
    assert "360000 samples" in r.json()["detail"][0]["msg"]
    r = client.post("/api/runs", json={"duration": 1, "realtime": False})
    assert r.status_code == 201
    assert wait_ended(client.get, r.json()["id"])["end_reason"] == "duration"


# ------------------------------------------------------------------------------------------ recording
class FillingDisk(io.FileIO):
    """A disk that is full ``full_after`` s after the file was opened (or past ``room`` bytes): then every
    write fails with ENOSPC."""

    room = 1 << 30
    full_after = 1e9
    full_at = math.inf              # monotonic time from which it is full (a test sets it once samples flow)

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.opened = time.monotonic()

    def write(self, data):
        now = time.monotonic()
        if self.tell() + len(data) > self.room or now - self.opened > self.full_after or now > self.full_at:
            raise OSError(errno.ENOSPC, "No space left on device")
        return super().write(data)


class StalledDisk(io.FileIO):
    """A disk that stops answering after the header (a hung NFS mount): writes block until released."""

    release = threading.Event()

    def write(self, data):
        if self.tell() > 0:
            self.release.wait()
        return super().write(data)


def _opener(cls):
    """open() for writing onto such a disk, buffered as open(path, "wb") is."""
    return lambda path, mode="r", *a, **k: io.BufferedWriter(cls(path, mode.replace("b", "") or "r"))


def test_a_runs_dir_that_cannot_be_written_refuses_the_start_at_once_and_stays_usable(tmp_path):
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the runs directory should be")
    with TestClient(create_app(Settings(runs_dir=blocker / "runs")), base_url=LOOPBACK) as c:
        for _ in range(2):                                 # refused each time: no wedge, no 409 after
            started = time.monotonic()
            r = c.post("/api/runs", json={"duration": 1})
            assert r.status_code == 507, r.text
            assert "cannot record" in r.json()["detail"] and "runs" in r.json()["detail"]
            assert time.monotonic() - started < 1.0
        assert c.get("/api/status").json()["run"] is None
        assert c.get("/api/runs").json() == []


def test_a_disk_that_fills_mid_run_ends_the_file_not_the_run(client, monkeypatch):
    from service.runs import recorder
    monkeypatch.setattr(recorder, "open", _opener(FillingDisk), raising=False)
    monkeypatch.setattr(FillingDisk, "full_after", 1.0)
    with client.websocket_connect("/ws/telemetry") as ws:
        assert ws.receive_json()["type"] == "status"
        run_id = client.post("/api/runs", json={"duration": 3}).json()["id"]
        events = []
        while "run_ended" not in [e.get("type") for e in events]:
            msg = ws.receive_json()
            if msg["type"] == "event":
                events.append(msg["event"])
        info = wait_ended(client.get, run_id)
    assert info["end_reason"] == "duration"                 # the run went on to its end
    assert info["recording"] == "failed" and "No space left" in info["recording_error"]
    assert "recording_error" in info["summary"]
    types = [e["type"] for e in events]
    assert "recording_failed" in types and types.index("recording_failed") < types.index("run_ended")   # mid-run
    listed = {r["id"]: r for r in client.get("/api/runs").json()}[run_id]
    assert listed["recording"] == "failed"
    path = client.app.state.core.store.path(run_id)
    assert is_complete(path)                                # repaired: readable up to where it ended
    assert not list(path.parent.glob("*.tmp"))
    assert client.get(f"/api/runs/{run_id}/csv").status_code == 200


# a wall-clock run whose file must hold every sample up to the cut: a loop that overruns skips the slots it missed
# (service/loop/scheduler.py), and with three workers beside it the file lacked k = 3
@pytest.mark.realtime
def test_a_run_whose_disk_stayed_full_downloads_as_a_readable_file(client, monkeypatch):
    """The disk fills mid-run and stays full, so the repair at the run's end fails too: the download is still
    a readable MCAP of what was recorded up to the failure (repaired in memory), and the CSV answers; once
    there is room again the download repairs the file on disk."""
    import builtins

    from mcap.reader import make_reader

    from service.records import mcap_files
    from service.runs import recorder

    class FullDisk(FillingDisk):
        room = 0

    def disk_full_for_writing(path, mode="r", *a, **k):
        return _opener(FullDisk)(path, mode) if "w" in mode else builtins.open(path, mode, *a, **k)
    monkeypatch.setattr(recorder, "open", _opener(FillingDisk), raising=False)
    monkeypatch.setattr(mcap_files, "open", disk_full_for_writing, raising=False)
    run_id = client.post("/api/runs", json={"duration": 2.0}).json()["id"]
    # full 0.6 s after the first samples (the recorder flushes every 0.5 s): timed from the open of the file, a
    # start slowed by a loaded machine filled it before any sample was written (seen once under -n 2)
    while (client.get("/api/status").json().get("last_sample") or {}).get("k", -1) < 10:
        time.sleep(0.01)
    monkeypatch.setattr(FillingDisk, "full_at", time.monotonic() + 0.6)
    info = wait_ended(client.get, run_id)
    assert info["recording"] == "failed" and "could not repair" in info["recording_error"]
    path = client.app.state.core.store.path(run_id)
    assert not is_complete(path)                        # cut in the middle of a record, as the disk left it
    for _ in range(2):                                  # the disk still full: a copy repaired in memory
        r = client.get(f"/api/runs/{run_id}/mcap")
        assert r.status_code == 200
        reader = make_reader(io.BytesIO(r.content))
        states = [m for _s, c, m in reader.iter_messages() if c.topic == "/pendulum/state"]
        ks = [json.loads(m.data)["k"] for m in states]
        assert ks and ks == list(range(len(ks))) and len(ks) < 200   # cut mid-run: some of the 200 samples
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert "recording stopped mid-run" in meta["recording_cut"]["message"]
        assert meta["summary"]["recording"] == "failed"
    csv_rows = client.get(f"/api/runs/{run_id}/csv")
    assert csv_rows.status_code == 200 and len(csv_rows.text.splitlines()) == len(states) + 1
    assert not list(path.parent.glob("*.tmp")) and not is_complete(path)
    monkeypatch.undo()                                  # room again: the download repairs the file itself
    assert client.get(f"/api/runs/{run_id}/mcap").status_code == 200 and is_complete(path)
    with open(path, "rb") as f:                         # the same messages as the copy made in memory
        assert sum(c.topic == "/pendulum/state" for _s, c, _m in make_reader(f).iter_messages()) == len(states)


def test_a_stalled_disk_never_blocks_finishing_nor_the_next_start(client, monkeypatch):
    from service.runs import recorder
    monkeypatch.setattr(recorder, "open", _opener(StalledDisk), raising=False)
    StalledDisk.release.clear()
    try:
        run_id = client.post("/api/runs", json={"duration": 0.5}).json()["id"]
        info = wait_ended(client.get, run_id, timeout=10)
        assert info["end_reason"] == "duration"
        assert info["recording"] == "failed" and "did not finish" in info["recording_error"]
        monkeypatch.undo()
        assert client.post("/api/runs", json={"duration": 0.2}).status_code == 201   # not wedged in "ending"
    finally:
        StalledDisk.release.set()


def test_repair_on_a_full_disk_leaves_no_temporary_file_and_the_original_intact(tmp_path, monkeypatch):
    from service.records import mcap_files
    path = tmp_path / "20261213-000000-abcdef.mcap"
    path.write_bytes(mcap_files.MAGIC + b"\x01" * 100)       # an unfinished file
    before = path.read_bytes()
    monkeypatch.setattr(FillingDisk, "room", 10)
    writing = _opener(FillingDisk)
    monkeypatch.setattr(mcap_files, "open", lambda p, mode="r", *a, **k: open(p, mode) if "r" in mode
                        else writing(p, mode), raising=False)
    with pytest.raises(mcap_files.RepairFailed, match="No space left"):
        mcap_files.repair(path)
    assert path.read_bytes() == before and list(tmp_path.iterdir()) == [path]


def test_a_bit_flipped_file_with_an_intact_footer_is_listed_unreadable_and_answers_409(client):
    run_id = client.post("/api/runs", json={"duration": 5, "realtime": False}).json()["id"]
    wait_ended(client.get, run_id)
    path = client.app.state.core.store.path(run_id)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10                              # inside a chunk; the footer is untouched
    path.write_bytes(bytes(data))
    assert is_complete(path)
    assert client.get(f"/api/runs/{run_id}/csv").status_code == 409      # found on reading: 409, not 500
    assert client.get(f"/api/runs/{run_id}").json()["status"] == "unreadable"
    store = client.app.state.core.store
    store.rebuild_index()                                     # and at start-up, before anyone reads it
    assert store.get(run_id).status == "unreadable"
    assert client.get(f"/api/runs/{run_id}/mcap").status_code == 409


# ------------------------------------------------------------------------------------------ loop isolation
class StallingStep:
    """A control step whose tick ``stall_at`` takes ``stall`` s of the clock (a GIL wait, a page fault)."""

    def __init__(self, clock: SimulatedClock, stall_at: int, stall: float, ticks: int) -> None:
        self.clock, self.stall_at, self.stall, self.ticks = clock, stall_at, stall, ticks
        self.hw = type("Hw", (), {"motors_off": lambda self: None})()

    def before(self, k, t):
        return LoopEnd("duration", "done", k, t) if k >= self.ticks else None

    def tick(self, k, t, now):
        if k == self.stall_at:
            self.clock._t += self.stall
        return Tick(k, t, Measurement(0.0, 0.0, 0.0, 0.0), 0.0, False, 0.0)

    def after(self, tick):
        return None


@pytest.mark.parametrize("sample_time,stall,ends", [(0.002, 0.020, False), (0.002, 0.150, True),
                                                    (0.1, 0.150, True), (0.1, 0.05, False)])
def test_the_missed_deadline_limit_is_time_without_control_not_a_tick_count(sample_time, stall, ends):
    """Ten ticks in a row ended a run after one 20 ms stall at T0 = 2 ms; 100 ms is the limit now."""
    clock = SimulatedClock()
    ended: list[LoopEnd] = []
    scheduler = Scheduler(StallingStep(clock, 5, stall, 200), clock, sample_time, on_sample=lambda *a: None,
                          on_end=ended.append)
    scheduler.run()
    assert (ended[0].reason == "deadline_misses") is ends, ended[0]


def test_previews_during_a_run_are_computed_in_another_process_and_bounded(tmp_path):
    import concurrent.futures

    from service.domain.modeling import PreviewSpec, preview
    from service.errors import Busy
    from service.requests.commands import simulate
    from service.requests.schemas import SimulateRequest
    core = ServiceCore(Settings(runs_dir=tmp_path))
    try:
        body = SimulateRequest(duration=2.0)
        here = simulate(core, body)                                # no run: computed in place
        assert core.modeling.pool._executor is None
        core.start_run(RunRequest(phi0=0.01, duration=30))
        isolated = simulate(core, body)                            # during the run: in the worker process
        assert core.modeling.pool._executor is not None
        pid = core.modeling.pool._executor.submit(os.getpid).result(30)
        assert pid != os.getpid()
        assert isolated["phi"] == here["phi"]                      # the same computation, elsewhere
        with concurrent.futures.ThreadPoolExecutor(6) as pool:     # six at once: two compute, four are refused
            calls = [pool.submit(core.modeling.pool.run, True, preview, core.tuner.law, core.context(),
                                 PreviewSpec(duration=30.0), core.tuner.u_limit) for _ in range(6)]
            outcomes = [type(f.exception()).__name__ if f.exception() else "ok" for f in calls]
        assert outcomes.count("ok") >= 2 and outcomes.count(Busy.__name__) >= 1, outcomes
        assert set(outcomes) <= {"ok", Busy.__name__}
    finally:
        core.shutdown()


# ------------------------------------------------------------------------------------------ memory, history
def test_a_finished_run_is_freed(tmp_path):
    """gc.freeze() at each run start pinned the previous run (its samples, its cycles) for good."""
    import weakref
    core = ServiceCore(Settings(runs_dir=tmp_path))
    try:
        core.start_run(RunRequest(phi0=0.01, duration=0.3))
        first = weakref.ref(core.runs.active)
        assert first() is not None and first().wait(5)
        for _ in range(2):                                       # each start freezes what is alive then
            core.start_run(RunRequest(phi0=0.01, duration=0.3))
            assert core.runs.active.wait(5)
        assert first() is None                                   # no explicit collect: the runs' own
    finally:
        core.shutdown()


def test_the_gain_history_of_a_run_is_in_its_info_metadata_and_summary(client):
    run_id = client.post("/api/runs", json={"duration": 1.0}).json()["id"]
    for percent in (3, -2):
        assert client.post("/api/controller/adjust", json={"gain": "q0", "percent": percent}).status_code == 200
        time.sleep(0.25)
    info = wait_ended(client.get, run_id)
    changes = info["gain_changes"]
    assert [c["source"] for c in changes] == ["adjust", "adjust"]
    assert changes[0]["k"] < changes[1]["k"]
    journal = client.get("/api/controller/history").json()[-2:]
    assert [c["q0"] for c in changes] == [e["after"]["q0"] for e in journal]
    assert info["summary"]["gain_changes"] == changes
    assert "start gains" in info["summary"]["predicted"]["note"]
    meta = read_metadata(client.app.state.core.store.path(run_id))
    assert '"adjust"' in meta["summary"]["gain_changes"]


# ------------------------------------------------------------------------------------------ fault injection
def test_faults_are_for_the_emulated_brick_and_validated(client):
    r = client.put("/api/plant/faults", json={"latency": 0.004})
    assert r.status_code == 409 and "emulated" in r.json()["detail"]
    assert client.put("/api/plant", json={"kind": "emulated"}).status_code == 200
    r = client.put("/api/plant/faults", json={"latency": 5})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "latency"]
    assert client.put("/api/plant/faults", json={"unplug_at": 0.5}).json()["unplug_at"] == 0.5
    assert client.get("/api/plant/faults").json()["unplug_at"] == 0.5


def test_fault_flags_of_serve_are_checked():
    from service.hardware.faults import parse_cli
    assert parse_cli(["latency=0.004", "unplug_after=100"]).unplug_after == 100
    for bad, message in ((["bogus=1"], "NAME one of"), (["latency=fast"], "not a number"),
                         (["latency=9"], "latency")):
        with pytest.raises(ValueError, match=message):
            parse_cli(bad)
    with pytest.raises(ValueError, match="--plant emulated"):
        Settings(plant="sim", faults=["latency=0.001"]).validate()


@pytest.mark.realtime          # the emulated robot in wall-clock time
def test_an_unplug_rehearsed_on_the_emulated_brick_ends_the_run_as_link_lost_then_clears(tmp_path):
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    with TestClient(create_app(Settings(plant="emulated", runs_dir=tmp_path)), base_url=LOOPBACK) as c:
        run_id = c.post("/api/runs", json={"phi0_deg": 0.3, "duration": 5}).json()["id"]
        time.sleep(0.3)
        assert c.put("/api/plant/faults", json={"unplug_at": 0.3}).status_code == 200   # during the run: now
        info = wait_ended(c.get, run_id)
        assert info["end_reason"] == "link_lost"
        assert 0.5 < info["duration"] < 1.5                    # 0.3 s in, then 0.3 s later
        assert c.put("/api/plant/faults", json={}).status_code == 200         # plugged back in
        run_id = c.post("/api/runs", json={"phi0_deg": 0.3, "duration": 0.5}).json()["id"]
        assert wait_ended(c.get, run_id)["end_reason"] == "duration"


# ------------------------------------------------------------------------------------------ gain changes
def test_concurrent_adjusts_lose_no_increment(client):
    import concurrent.futures
    q0 = client.get("/api/controller").json()["q0"]
    journal = len(client.get("/api/controller/history").json())
    with concurrent.futures.ThreadPoolExecutor(8) as pool:
        # 20 up and 20 down: the product is the same in any order (forced: the PID's margin in q0 is
        # under 1 %, and some orders pass through unstable gains on the way)
        codes = list(pool.map(lambda i: client.post("/api/controller/adjust", json={
            "gain": "q0", "percent": 0.5 if i % 2 else -0.5, "force": True}).status_code, range(40)))
    assert codes == [200] * 40
    assert client.get("/api/controller").json()["q0"] == pytest.approx(q0 * (1.005 * 0.995) ** 20, rel=1e-12)
    assert len(client.get("/api/controller/history").json()) == journal + 40


def test_changes_within_one_period_are_each_applied_at_their_own_sample_in_order(client):
    run_id = client.post("/api/runs", json={"duration": 3.0}).json()["id"]
    time.sleep(0.3)
    for i in range(8):                                    # all within one 0.1 s period (+-1 %: stays stable)
        r = client.post("/api/controller/adjust", json={"gain": "q0", "percent": 1 if i % 2 else -1})
        assert r.status_code == 200, r.text
    info = wait_ended(client.get, run_id)
    ks = [c["k"] for c in info["gain_changes"]]
    assert len(ks) == 8 and ks == sorted(set(ks))          # eight distinct samples, in order
    entries = client.get("/api/controller/history").json()[-8:]
    assert [e["k"] for e in entries] == ks                 # the journal says where each took effect
    controller = [m for _t, _ns, m in read_messages(client.app.state.core.store.path(run_id),
                                                    ["/pendulum/controller"])]
    assert [m["q0"] for m in controller] == [e["after"]["q0"] for e in entries]


def test_a_refused_run_start_changes_neither_plant_nor_gains(client):
    before_plant, before_gains = client.get("/api/plant").json(), client.get("/api/controller").json()
    unstable = {"q0": 1.0, "q1": 1.0, "q2": 1.0, "gamma": 0.0}
    r = client.post("/api/runs", json={"plant": {"kind": "sim", "fidelity": "reduced"}, "controller": unstable})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "force"]
    r = client.post("/api/runs", json={"plant": {"kind": "emulated"}, "duration": 5, "realtime": False})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "realtime"]
    assert client.get("/api/plant").json() == before_plant
    assert client.get("/api/controller").json() == before_gains


def test_the_openapi_schema_documents_the_refusals(client):
    spec = client.get("/openapi.json").json()
    responses = spec["paths"]["/api/runs"]["post"]["responses"]
    for code in ("400", "401", "403", "404", "409", "413", "415", "422", "429", "507"):
        assert code in responses, code
    assert "/api/plant/faults" in spec["paths"]
