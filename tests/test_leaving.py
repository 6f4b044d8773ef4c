"""Every way a person leaves the service turns the motors off first (issue 27): SIGHUP, SIGTERM and SIGINT, to the
service alone or to its whole process group (a service manager's stop, Ctrl-C in its terminal), and a closed
terminal (a lost SSH session: the kernel hangs up the terminal, its shell sends SIGHUP to its jobs).

The brick is the emulated one in a process of its own that no such signal reaches (it leaves the service's
session, as a real brick is outside the host and keeps its last duty whatever happens to it); each test asks the
brick itself what its motors do 100 ms after the signal, and reads the run's end from its file.
"""
from __future__ import annotations

import os
import pty
import select
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest

from service.hardware.brick_process import RemoteBrick
from service.hardware.lifetime import process_alive
from service.records.mcap_files import is_complete, read_metadata
from tests.helpers import ROOT, MachineStalls, Server, free_port, wait_ended

pytestmark = pytest.mark.slow

AFTER = 0.1          # s after the signal at which the brick is asked: the target


def _brick(status: dict) -> RemoteBrick:
    b = status["loop"]["emulated_brick"]
    return RemoteBrick(b["socket"], bytes.fromhex(Path(b["key_file"]).read_text()))


TRIES = 3           # runs started at most for one that is still balancing when the signal is due


def _balancing(url: str, stalls: MachineStalls, wait: Callable[[float], None] = time.sleep) -> tuple[str, dict]:
    """A run started and still going 1 s later, when the signal is due (its id and the service's status then).

    A run the deadline guard ended while the machine itself stalled (``stalls`` saw it, during that run) leaves
    nothing to test, and is not a fault of ours: another run is started, up to TRIES, and then the test is skipped
    saying so.  Any other end before the signal fails the test."""
    for attempt in range(1, TRIES + 1):
        started = time.perf_counter()
        run_id = httpx.post(url + "/api/runs", json={"phi0_deg": 0.6}, timeout=30).json()["id"]
        wait(1.0)
        status = httpx.get(url + "/api/status").json()
        info = httpx.get(f"{url}/api/runs/{run_id}").json()
        if info["status"] == "running":
            return run_id, status
        info = wait_ended(lambda path: httpx.get(url + path), run_id)     # its end known, the next run allowed
        if not (info.get("end_reason") == "deadline_misses" and stalls.proven(since=started)):
            raise AssertionError(f"the run ended before the signal: {info}")
        print(f"run {attempt} ended by the deadline guard while the machine stalled "
              f"({stalls.describe(since=started)}): another run")
    pytest.skip(f"the machine stalled in each of {TRIES} runs before the signal ({stalls.describe()})")


def _driven(brick: RemoteBrick, within: float = 1.0) -> list[float]:
    """The duties at the first moment the balancing robot's motors are driven (asked every 5 ms, for at most
    ``within`` s): its command rounds to 0 % PWM now and then (seen at one instant, all three at 0 with the run
    balancing), so one look may find a driven robot idle.  The signal follows at once."""
    deadline = time.monotonic() + within
    duties = brick.motor_duties()
    while not any(d != 0 for d in duties) and time.monotonic() < deadline:
        time.sleep(0.005)
        duties = brick.motor_duties()
    return duties


def _ended(path: Path, timeout: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout
    while not is_complete(path):
        assert time.monotonic() < deadline, f"{path.name} was not finished within {timeout} s"
        time.sleep(0.05)
    return read_metadata(path)["summary"]


@pytest.mark.parametrize("target", ["service", "group"])
@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_signal_to_the_service_or_its_group_turns_the_motors_off_and_ends_the_run_shutdown(tmp_path, sig, target):
    runs = tmp_path / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated", new_session=True)
    try:
        with MachineStalls() as stalls:
            run_id, status = _balancing(server.url, stalls)
            brick, loop_pid = _brick(status), status["loop"]["pid"]
            before = _driven(brick)
            if target == "group":
                os.killpg(server.proc.pid, sig)
            else:
                server.proc.send_signal(sig)
            time.sleep(AFTER)
            after = brick.motor_duties()
        server.proc.wait(10)
        summary = _ended(runs / f"{run_id}.mcap")
        print(f"{sig.name} to the {target}: duties (PWM %) before {before}, {AFTER * 1e3:.0f} ms after {after}; run "
              f"ended {summary['end_reason']} ({summary.get('end_message')}); exit code {server.proc.returncode}")
        assert any(d != 0 for d in before), "the robot was balancing: its motors were driven"
        assert after == [0.0, 0.0, 0.0]
        assert summary["end_reason"] == "shutdown"
        assert not process_alive(loop_pid) or _gone_soon(loop_pid)
    finally:
        server.stop()


def _gone_soon(pid: int, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while process_alive(pid):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_closing_the_terminal_mid_run_turns_the_motors_off_within_100_ms(tmp_path):
    """`serve` typed into an interactive shell in a terminal (a pty), a run started, then the terminal closed:
    the kernel hangs it up, the shell sends SIGHUP to its job (the service and its loop's process)."""
    runs = tmp_path / "runs"
    runs.mkdir()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    shell, terminal = pty.fork()
    if shell == 0:                           # the shell leads the terminal's session, with job control
        os.chdir(ROOT)
        os.execvpe("bash", ["bash", "--norc", "--noprofile", "-i"], {**os.environ, "PS1": "$ ", "TERM": "dumb"})
    seen = bytearray()

    def read_terminal(wait: float = 0.0) -> None:
        while select.select([terminal], [], [], wait)[0]:
            try:
                chunk = os.read(terminal, 65536)
            except OSError:
                return
            if not chunk:
                return
            seen.extend(chunk)
            wait = 0.0

    try:
        os.write(terminal, f"{sys.executable} -m service.cli serve --plant emulated --port {port} --runs-dir {runs} "
                           f"--foxglove-port 0\n".encode())
        deadline = time.monotonic() + 60
        while True:
            read_terminal(0.1)
            try:
                if httpx.get(url + "/api/status", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "the service did not start: " + seen.decode(errors="replace")
        def reading_the_terminal(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                read_terminal(0.05)          # (a terminal nobody reads would block the service's log lines)

        with MachineStalls() as stalls:
            run_id, status = _balancing(url, stalls, wait=reading_the_terminal)
            brick, loop_pid = _brick(status), status["loop"]["pid"]
            before = _driven(brick)
            os.close(terminal)               # the window closed, the SSH session lost
            terminal = -1
            time.sleep(AFTER)
            after = brick.motor_duties()
        summary = _ended(runs / f"{run_id}.mcap")
        print(f"terminal closed: duties (PWM %) before {before}, {AFTER * 1e3:.0f} ms after {after}; run ended "
              f"{summary['end_reason']} ({summary.get('end_message')})")
        assert any(d != 0 for d in before) and after == [0.0, 0.0, 0.0]
        assert summary["end_reason"] == "shutdown"
        assert _gone_soon(loop_pid)
        with pytest.raises(httpx.HTTPError):             # the service is gone too
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                httpx.get(url + "/api/status", timeout=0.5)
                time.sleep(0.1)
    finally:
        if terminal >= 0:
            os.close(terminal)
        try:
            os.kill(shell, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(shell, 0)
