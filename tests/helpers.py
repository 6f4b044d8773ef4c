"""What tests and benchmarks share: a real server on loopback, waiting for a run, clients that misbehave.

A module of the ``tests`` package: tests import it as ``tests.helpers`` and the benchmarks (run as
``python -m benchmarks.NAME`` from the project root) the same way.
"""
from __future__ import annotations

import base64
import io
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

import httpx

from nxt_link import protocol as P

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = "http://127.0.0.1"      # TestClient's base URL: its default Host "testserver" is not served


def open_dashboard(browser, url: str):
    """The dashboard at ``url`` on a 1280 x 900 page, connected; (the page, the list its page errors go to)."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url + "/")
    page.wait_for_selector("#conn.on", timeout=10000)
    return page, errors


def wait_ended(get, run_id, timeout=20):
    """Poll GET /api/runs/{id} (``get`` is client.get or httpx.get with a base URL) until it ended."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        info = get(f"/api/runs/{run_id}").json()
        if info["status"] == "ended":
            return info
        time.sleep(0.05)
    raise AssertionError(f"run {run_id} did not end within {timeout} s")


def finished_run(url: str, run_id: str) -> tuple[dict, bytes]:
    """Wait (polling) until a run on a real server has ended; its info and its MCAP file's bytes."""
    while httpx.get(f"{url}/api/runs/{run_id}").json()["status"] != "ended":
        time.sleep(0.2)
    return httpx.get(f"{url}/api/runs/{run_id}").json(), httpx.get(f"{url}/api/runs/{run_id}/mcap").content


def mcap_topic(data: bytes, topic: str) -> list[dict]:
    """A recorded topic's JSON messages, in log-time order."""
    from mcap.reader import make_reader
    return [json.loads(m.data) for _s, _c, m in make_reader(io.BytesIO(data)).iter_messages(topics=[topic])]


def cpu_seconds(pid: int) -> float:
    """s of CPU a process's threads have used so far (/proc/PID/stat: utime + stime, in clock ticks)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def require_realtime_priority() -> None:
    """Skip the calling test where a thread cannot get SCHED_FIFO (not root, no CAP_SYS_NICE): asked of a
    thread of its own, so the test's thread keeps its priority."""
    import pytest

    from service.hardware.realtime import raise_priority
    got: list[str] = []
    probe = threading.Thread(target=lambda: got.append(raise_priority()))
    probe.start()
    probe.join()
    if not got[0].startswith("SCHED_FIFO"):
        pytest.skip(f"no real-time priority here ({got[0]})")


# MachineStalls' watcher, a process of its own: nothing but a 1 ms sleep at SCHED_FIFO and a line per late
# wake-up (its perf_counter, CLOCK_MONOTONIC, is the test's); it exits when the test's process is gone
WATCHER_PRIORITY = 50       # above the loop's and the emulated brick's 10 (service/hardware/realtime.py)
_STALL_WATCHER = """
import os, sys, time
late_limit, priority, parent = float(sys.argv[1]), int(sys.argv[2]), os.getppid()
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
except (AttributeError, PermissionError, OSError):
    pass
import signal
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
print("watching", flush=True)
n = 0
try:
    while True:
        t0 = time.perf_counter()
        time.sleep(0.001)
        late = time.perf_counter() - t0 - 0.001
        if late > late_limit:
            print(t0, late, flush=True)
        n += 1
        if n % 100 == 0 and os.getppid() != parent:
            break
finally:
    print("wakeups", n, flush=True)
"""


class MachineStalls:
    """What the machine itself did during a wall-clock test: a process at SCHED_FIFO above our own real-time
    threads that sleeps 1 ms and notes every wake-up more than 5 ms late.  It runs no code of the project and
    none of ours can hold it back, so a stall it sees is the machine's:
    on these virtual machines the host takes a CPU away for milliseconds now and then, even with the CPUs
    kept out of halt (benchmarks/bench_idle_wakeup.py: up to 26 ms on an idle machine), and a CI host can
    do it for longer.  The loop's deadline guard then ends a run (100 ms of overruns), as it should on a
    robot; a test that needs the run to reach its duration can tell that case from a fault of ours.

    It was a thread of the test's at the loop's priority, and saw two things of ours as the machine's: the
    test's own work (a thread waits for the interpreter lock too: 10-30 ms every second or so while a test
    polled a run over HTTP, none of them seen by a watcher beside it in a process of its own), and our
    real-time threads' start-ups (~103 ms at an emulated service's start and first run, unseen at priority 50;
    fixed in 4358176), on which tests/test_leaving.py skipped as if the machine had stalled."""

    LATE = 0.005            # s past the 1 ms sleep that counts as a stall
    PROVEN_WORST = 0.020    # s: one stall this long, or
    PROVEN_TOTAL = 0.050    # s of stalls in all, is the machine's doing, not ours

    def __init__(self) -> None:
        self.stalls: list[tuple[float, float]] = []         # (perf_counter at the sleep, s late)
        self.wakeups = 0                                     # known once the watch has ended
        self._proc: subprocess.Popen | None = None
        self._reader: threading.Thread | None = None

    def _read(self, out: IO[str]) -> None:
        for line in out:
            first, second = line.split()
            if first == "wakeups":
                self.wakeups = int(second)
            else:
                self.stalls.append((float(first), float(second)))

    def __enter__(self) -> MachineStalls:
        self._proc = subprocess.Popen([sys.executable, "-c", _STALL_WATCHER, repr(self.LATE),
                                       str(WATCHER_PRIORITY)], stdout=subprocess.PIPE, text=True)
        assert self._proc.stdout is not None
        first = self._proc.stdout.readline()             # watching from here on
        assert first.strip() == "watching", f"the stall watcher did not start: {first!r}"
        self._reader = threading.Thread(target=self._read, args=(self._proc.stdout,), name="machine-stalls",
                                        daemon=True)
        self._reader.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._proc is not None:
            self._proc.terminate()
            self._proc.wait(10)
        if self._reader is not None:
            self._reader.join(10)

    def proven(self, since: float = -math.inf) -> bool:
        """Stalls enough to be the machine's doing, among those from perf_counter ``since`` on."""
        lates = [late for t, late in self.stalls if t >= since]
        return bool(lates) and (max(lates) >= self.PROVEN_WORST or sum(lates) >= self.PROVEN_TOTAL)

    def describe(self, since: float = -math.inf) -> str:
        lates = [late * 1e3 for t, late in self.stalls if t >= since]
        return (f"{len(lates)} stalls of the machine, worst {max(lates):.0f} ms, {sum(lates):.0f} ms in all"
                if lates else "no stall of the machine")


def require_duration_end(info: dict, stalls: MachineStalls) -> None:
    """The run reached its duration; or the deadline guard ended it while the machine (seen by ``stalls``)
    stalled: then the test cannot be made on this machine now, and is skipped saying so."""
    import pytest
    if info["end_reason"] == "deadline_misses" and stalls.proven():
        pytest.skip(f"the machine stalled during the run ({stalls.describe()}); the deadline guard ended it "
                    f"({info.get('end_message') or info.get('message')})")
    assert info["end_reason"] == "duration", (info, stalls.describe())


def answers(url: str, proc: subprocess.Popen, timeout: float, headers: dict | None = None) -> bool:
    """True once the service at ``url`` answers /api/status; False if ``proc`` exits first or ``timeout`` s pass."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        try:
            if httpx.get(url + "/api/status", timeout=1, headers=headers).status_code == 200:
                return True
        except httpx.HTTPError:
            time.sleep(0.1)
    return False


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """A real `nxt-balance serve` on loopback, in its own process."""

    def __init__(self, runs_dir: Path, plant: str = "sim", env: dict | None = None, foxglove_port: int = 0,
                 args: list[str] | None = None, new_session: bool = False) -> None:
        """``new_session``: the service leads a process group of its own (with its loop's process), which a test
        can signal whole, as a service manager or a closed terminal does, without signalling the test."""
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.runs_dir = runs_dir
        self.log = open(runs_dir.parent / f"server-{self.port}.log", "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--plant", plant, "--port", str(self.port),
             "--runs-dir", str(runs_dir), "--foxglove-port", str(foxglove_port), *(args or [])], cwd=ROOT,
            stdout=self.log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})}, start_new_session=new_session)
        token = (env or {}).get("NXT_BALANCE_TOKEN")
        if answers(self.url, self.proc, 30, {"authorization": f"Bearer {token}"} if token else None):
            return
        self.stop()
        raise RuntimeError("server did not start: " + (runs_dir.parent / f"server-{self.port}.log").read_text())

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.log.close()


CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# `make test` installs Debian's chromium; without it the browser tests fail rather than skip, so a
# missing browser can never pass silently.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]



def nonzero_power_sets(telegrams: list[bytes]) -> list[bytes]:
    """SETOUTPUTSTATE telegrams that drive a motor (power byte != 0)."""
    return [t for t in telegrams if len(t) > 3 and t[1] == P.SETOUTPUTSTATE and t[3] != 0]


def silent_websocket(port: int, path: str = "/ws/telemetry") -> socket.socket:
    """A client that completes the WebSocket handshake and then never reads, nor answers a close."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)      # before connect: the window stays small
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    reply = b""
    while b"\r\n\r\n" not in reply:
        reply += s.recv(1)                   # the handshake only, byte by byte: nothing after it is read
    assert reply.startswith(b"HTTP/1.1 101"), reply
    return s


def half_sent_request(port: int) -> socket.socket:
    """A client that sends a request's headers and never its body: the request stays in flight."""
    s = socket.create_connection(("127.0.0.1", port))
    s.sendall(f"POST /api/simulate HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
              "Content-Length: 1000\r\n\r\n{".encode())
    return s
