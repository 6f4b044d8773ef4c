"""The control loop in its own process (issue 18): what crosses the boundary, and what either side dying does.

Both SIGKILL scenarios run on the emulated brick, which lives in a process of its own (as a real brick
outlives its host): the test asks the brick itself what its motors do 100 ms after the kill.
"""
from __future__ import annotations

import json
import math
import os
import random
import signal
import time
from pathlib import Path

import httpx
import pytest

from service.domain import ServiceCore
from service.hardware.brick_process import RemoteBrick
from service.hardware.lifetime import process_alive
from service.records import RunRequest
from service.records.mcap_files import is_complete, read_messages, read_metadata
from service.settings import Settings
from tests.helpers import Server, require_duration_end, wait_ended

pytestmark = pytest.mark.slow


def _brick(info: dict) -> RemoteBrick:
    b = info["emulated_brick"]
    return RemoteBrick(b["socket"], bytes.fromhex(Path(b["key_file"]).read_text()))


def _wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"{what} within {timeout} s")


@pytest.mark.realtime          # a wall-clock run that must reach its duration: alone on the machine
def test_a_run_loops_in_its_own_process_and_every_sample_and_gain_change_crosses_in_order(tmp_path, machine_stalls):
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path, loop="process"))
    try:
        run = core.start_run(RunRequest(phi0=math.radians(0.6), duration=2.0))
        assert core.status()["loop"]["pid"] != os.getpid()
        time.sleep(0.5)
        entry = core.tuner.adjust("k_phi", 2.0, force=False)            # lands at a sample boundary there
        info = wait_ended(lambda path: _get(core, path), run.id, 10)
        require_duration_end(info, machine_stalls)
        assert info["summary"]["loop"] == "process"
        path = core.store.path(run.id)
        ks = [m["k"] for topic, _ns, m in read_messages(path, ["/pendulum/state"])]
        timing = [m["k"] for topic, _ns, m in read_messages(path, ["/pendulum/timing"])]
        # every tick the loop ran reached the file, in order (k skips only a deadline the loop missed)
        assert ks == timing == sorted(set(ks)) and len(ks) == info["samples"] and len(ks) > 100
        assert ks[-1] >= 195
        changes = info["gain_changes"]
        assert len(changes) == 1 and 40 <= changes[0]["k"] <= 80           # journaled with the k it landed at
        assert entry.k == changes[0]["k"]
    finally:
        core.shutdown()


def _holds_cpu_wake_request(pid: int) -> bool:
    from service.hardware.realtime import CPU_LATENCY_DEVICE
    fds = Path(f"/proc/{pid}/fd")
    return any(os.readlink(fd) == CPU_LATENCY_DEVICE for fd in fds.iterdir() if fd.is_symlink())


@pytest.mark.skipif(not os.access("/dev/cpu_dma_latency", os.W_OK), reason="needs write access to PM QoS")
def test_the_loop_keeps_the_cpus_awake_during_a_run_and_only_then(tmp_path, monkeypatch):
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path, loop="process"))
    try:
        pid = core.status()["loop"]["pid"]
        assert not _holds_cpu_wake_request(pid)                       # an idle service lets its CPUs sleep
        run = core.start_run(RunRequest(phi0=math.radians(0.6), duration=0.6))
        _wait(lambda: _holds_cpu_wake_request(pid), 1.0, "the loop's process holds the PM QoS request")
        info = wait_ended(lambda path: _get(core, path), run.id, 10)
        assert "CPU wake-up <= 0 us" in info["summary"]["measured"]["timing"]["priority"]
        _wait(lambda: not _holds_cpu_wake_request(pid), 1.0, "the request is dropped when the run ends")
    finally:
        core.shutdown()


def test_a_wrong_cpu_wake_setting_stops_the_service_from_starting(tmp_path, monkeypatch):
    monkeypatch.setenv("NXT_BALANCE_CPU_WAKE_US", "-5")
    with pytest.raises(ValueError, match="NXT_BALANCE_CPU_WAKE_US must be >= 0"):
        ServiceCore(Settings(plant="sim", runs_dir=tmp_path))
    monkeypatch.setenv("NXT_BALANCE_CPU_WAKE_US", "soon")
    with pytest.raises(ValueError, match="whole number of µs"):
        ServiceCore(Settings(plant="sim", runs_dir=tmp_path))


def _get(core, path):
    class Answer:
        def __init__(self, body):
            self.body = body

        def json(self):
            return self.body
    run_id = path.rsplit("/", 1)[1]
    return Answer(core.store.info(run_id).model_dump())


def test_no_write_reaches_the_brick_after_an_emergency_stop_returns_across_the_boundary(tmp_path):
    """The emergency stop's promise with the loop in another process: once POST /api/estop has returned, no
    motor command reaches the brick (whose own log, in its own process, says what arrived)."""
    from nxt_link.brick import ALL_COAST
    from tests.helpers import nonzero_power_sets
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path, loop="process"))
    rng = random.Random(2)
    late = []
    try:
        for _ in range(8):
            run = core.start_run(RunRequest(phi0=0.01))
            brick = _brick(core.status()["loop"])
            time.sleep(rng.uniform(0.05, 0.3))
            before, _ = brick.telegrams(0)
            core.emergency_stop()
            assert core.store.info(run.id).end_reason == "emergency_stop"
            time.sleep(0.05)                                 # anything still in flight would have landed
            _handled, since = brick.telegrams(before)
            stop_at = since.index(ALL_COAST)
            late += nonzero_power_sets(since[stop_at:])
            assert brick.motor_duties() == [0.0, 0.0, 0.0]
            brick.close()
    finally:
        core.shutdown()
    assert late == []


def test_sigkill_of_the_loop_process_leaves_the_motors_off_and_the_service_running(tmp_path):
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path, loop="process"))
    try:
        run = core.start_run(RunRequest(phi0=math.radians(0.6)))
        time.sleep(1.0)
        brick = _brick(core.status()["loop"])
        # the duties over 50 ms: a balancing robot's command rounds to 0 % now and then (seen once, both wheels)
        before: list[float] = []
        for _ in range(10):
            before += brick.motor_duties()
            time.sleep(0.005)
        pid = core.status()["loop"]["pid"]
        os.kill(pid, signal.SIGKILL)
        killed = time.monotonic()
        time.sleep(0.1)
        after = brick.motor_duties()
        print(f"motor duties (PWM %) just before the SIGKILL {before}, 100 ms after {after}")
        assert any(d != 0 for d in before) and after == [0.0, 0.0, 0.0]
        info = _wait(lambda: core.store.info(run.id).status == "ended" and core.store.info(run.id), 5,
                     "the run did not end")
        assert info.end_reason == "loop_crashed" and "motors off" in info.end_message
        print(f"run ended loop_crashed {time.monotonic() - killed:.3f} s after the kill")
        assert is_complete(core.store.path(run.id))
        again = core.start_run(RunRequest(phi0=math.radians(0.6), duration=0.5))     # a fresh loop process
        assert core.status()["loop"]["pid"] != pid
        assert _wait(lambda: core.store.info(again.id).status == "ended", 10, "the next run did not end")
        assert core.store.info(again.id).end_reason == "duration"
    finally:
        core.shutdown()


def test_the_loop_finishes_a_lost_services_file_once_the_service_is_gone_not_before(tmp_path):
    """A killed service closes its pipe before the kernel has made it a zombie: the run can end while it still
    looks alive.  The file is finished when it is seen gone, by whichever of the loop's paths comes last."""
    import subprocess
    import types

    from mcap.writer import Writer

    from service.loop.control_step import LoopEnd
    from service.loop.worker import LoopWorker
    path = tmp_path / "run.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        channel = w.register_channel("/t", "json", w.register_schema("t", "jsonschema", b"{}"))
        for i in range(50):
            w.add_message(channel, i, b'{"i": %d}' % i, i)
        w.finish()
    path.write_bytes(path.read_bytes()[:-64])        # cut where the dying recorder left it
    dying = subprocess.Popen(["sleep", "0.3"])
    worker = LoopWorker(None, None, 1.0)
    worker.spec = types.SimpleNamespace(service_pid=dying.pid, path=str(path))
    worker.service_lost, worker._ended = True, LoopEnd("service_lost", "the service's end of the pipe closed", 5, 0.05)
    worker._finish_if_orphaned()
    assert not is_complete(path)                      # still alive: not the loop's file to finish yet
    worker._finish_if_orphaned(wait=5.0)
    dying.wait()
    assert is_complete(path) and "service_lost" in read_metadata(path)["crash"]["message"]
    assert [m["i"] for _t, _ns, m in read_messages(path, ["/t"])] == list(range(50))


def test_sigkill_of_the_service_leaves_the_motors_off_and_the_runs_file_finished(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated")
    try:
        run_id = httpx.post(server.url + "/api/runs", json={"phi0_deg": 0.6}).json()["id"]
        time.sleep(1.0)
        loop = httpx.get(server.url + "/api/status").json()["loop"]
        brick = _brick(loop)
        before = brick.motor_duties()
        server.proc.send_signal(signal.SIGKILL)
        server.proc.wait(5)
        time.sleep(0.1)
        after = brick.motor_duties()
        print(f"motor duties (PWM %) just before the SIGKILL {before}, 100 ms after {after}")
        assert any(d != 0 for d in before) and after == [0.0, 0.0, 0.0]
        path = runs / f"{run_id}.mcap"
        _wait(lambda: is_complete(path), 5, "the loop did not finish the run's file")
        meta = read_metadata(path)
        assert "the loop ended it (service_lost" in json.loads(json.dumps(meta["crash"]))["message"]
        _wait(lambda: not process_alive(loop["pid"]), 5, "the loop's process did not exit")
    finally:
        server.stop()


def test_a_helper_whose_parent_died_while_it_started_still_ends():
    """exit_when_orphaned with the parent's pid as the parent told it: a process already left to init when its
    watch starts (its parent killed during its start-up) ends at once instead of waiting for good."""
    import subprocess
    import sys
    code = ("import time; from service.hardware.lifetime import exit_when_orphaned; "
            f"exit_when_orphaned(poll=0.05, parent={os.getpid() + 10_000_000}); time.sleep(30)")
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-c", code], check=True, timeout=20)
    assert time.monotonic() - t0 < 10
