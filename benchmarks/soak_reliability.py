"""Reliability soak (issue 12): each adversarial scenario at full size, then a table of expected vs observed.

Not part of the test suite (it takes about two minutes and keeps wall-clock deadlines); the same
scenarios at test size are in tests/test_reliability.py.  Real servers where the scenario is about
the process (signals, sockets), the service core in-process where it is about the loop.

Run (from the project root): .venv/bin/python -m benchmarks.soak_reliability [--only NAME ...]
"""
from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx

from nxt_link.brick import ALL_COAST
from service.domain import ServiceCore, modeling
from service.records import RunRequest
from service.records.mcap_files import is_complete, read_metadata
from service.requests import commands
from service.requests.schemas import SimulateRequest
from service.settings import Settings
from sim.control.gains import DiscreteGains
from sim.kinds.control_law import DesignSpec
from sim.kinds.pid_law import PidLaw
from tests.helpers import Server, half_sent_request, nonzero_power_sets, silent_websocket

ROOT = Path(__file__).resolve().parent.parent

Row = tuple[str, str, str, bool]


def tmpdir() -> Path:
    return Path(tempfile.mkdtemp(prefix="nxt-soak-"))


def design_1ms(url: str) -> None:
    r = httpx.post(url + "/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": 0.001, "apply": True})
    r.raise_for_status()


# ------------------------------------------------------------------------------------------ scenarios
def sigterm() -> Row:
    runs = tmpdir() / "runs"
    runs.mkdir()
    s = Server(runs)
    design_1ms(s.url)
    run_id = httpx.post(s.url + "/api/runs", json={"phi0_deg": 0.6}).json()["id"]
    clients = [silent_websocket(s.port) for _ in range(10)] + [half_sent_request(s.port)]
    time.sleep(3.0)
    sent = time.monotonic()
    s.proc.send_signal(signal.SIGTERM)
    try:
        s.proc.wait(10)
        took = time.monotonic() - sent
    except subprocess.TimeoutExpired:
        took = math.inf
        s.proc.kill()
    s.stop()
    for c in clients:
        c.close()
    path = runs / f"{run_id}.mcap"
    end = read_metadata(path).get("summary", {}).get("end_reason") if is_complete(path) else None
    ok = took < 2.0 and end == "shutdown"
    return ("SIGTERM, 10 silent WS clients + a half-sent request", "exit < 2 s, run ended 'shutdown', file complete",
            f"exit {took:.2f} s, end {end}, complete {is_complete(path)}", ok)


def _reader_gaps(with_stuck: bool, seconds: float) -> tuple[float, int, int, int]:
    """(max gap s between the reader's sample batches, batches, missed deadlines, clients left at the end)."""
    import websockets.sync.client
    runs = tmpdir() / "runs"
    runs.mkdir()
    s = Server(runs)
    design_1ms(s.url)
    stuck = silent_websocket(s.port) if with_stuck else None
    arrivals: list[float] = []
    stop = threading.Event()

    def read() -> None:
        with websockets.sync.client.connect(s.url.replace("http", "ws") + "/ws/telemetry", max_size=None) as ws:
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    if ws.recv(timeout=0.5).startswith('{"type": "samples"'):
                        arrivals.append(time.monotonic())
    reader = threading.Thread(target=read)
    reader.start()
    time.sleep(0.5)
    run_id = httpx.post(s.url + "/api/runs", json={"phi0_deg": 0.6, "duration": seconds}).json()["id"]
    time.sleep(seconds + 1)
    stop.set()
    reader.join()
    clients = httpx.get(s.url + "/api/status").json()["clients"]
    missed = httpx.get(f"{s.url}/api/runs/{run_id}").json()["summary"]["measured"]["timing"]["missed"]
    if stuck is not None:
        stuck.close()
    s.stop()
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:], strict=False)] or [math.inf]
    return max(gaps), len(arrivals), missed, clients


def stuck_client(seconds: float = 25.0) -> Row:
    """At T0 = 1 ms the silent client's socket buffers fill within seconds, then the hub cuts it off;
    the probe saw every client frozen from that moment (~22 s in).  A run without it is the baseline."""
    base_gap, base_n, base_missed, _ = _reader_gaps(False, seconds)
    gap, n, missed, left = _reader_gaps(True, seconds)
    return (f"one client stops reading, T0 1 ms, {seconds:.0f} s", "the other's samples never > 1 s apart",
            f"max gap {gap * 1e3:.0f} ms ({n} batches; missed {missed}; silent client cut off: {left == 0}) | "
            f"without it: max gap {base_gap * 1e3:.0f} ms ({base_n} batches; missed {base_missed})", gap < 1.0)


def cross_site() -> Row:
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    evil = "http://evil.example"
    with TestClient(create_app(Settings(runs_dir=tmpdir())), base_url="http://127.0.0.1") as c:
        attempts = [c.post("/api/runs", content='{"duration": 5}', headers={"content-type": "text/plain",
                                                                            "origin": evil}),
                    c.post("/api/runs", content="duration=5", headers={"content-type":
                                                                       "application/x-www-form-urlencoded"}),
                    c.post("/api/estop", headers={"origin": evil}, json={}),
                    c.post("/api/controller/undo", headers={"origin": evil}, json={}),
                    c.post("/api/runs", json={"duration": 5}, headers={"host": "rebind.evil.example"}),
                    c.get("/api/runs", headers={"host": "rebind.evil.example"})]
        codes = [r.status_code for r in attempts]
        started = c.get("/api/status").json()["run"]
    ok = all(400 <= code < 500 for code in codes) and started is None
    return ("cross-site simple requests, foreign Host", "all refused (4xx), no run started",
            f"codes {codes}, run {started}", ok)


def _mount_tmpfs(path: Path, options: str) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    path.mkdir(parents=True, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True).returncode == 0


def _unmount(path: Path) -> None:
    subprocess.run(["umount", str(path)], capture_output=True)


def runs_dir_read_only() -> Row:
    base = tmpdir()
    ro = base / "ro"
    real = _mount_tmpfs(ro, "ro,size=1m")
    runs = ro if real else base / "a-file" / "runs"
    if not real:
        (base / "a-file").write_text("in the way")
    core = ServiceCore(Settings(runs_dir=runs))
    observed = []
    try:
        for _ in range(3):
            t0 = time.monotonic()
            try:
                core.start_run(RunRequest(phi0=0.01, duration=1))
                observed.append(("started", time.monotonic() - t0))
            except Exception as exc:  # noqa: BLE001
                observed.append((type(exc).__name__, time.monotonic() - t0))
    finally:
        core.shutdown()
        if real:
            _unmount(ro)
    ok = all(name == "StorageFailure" and took < 1.0 for name, took in observed) and core.runs.active is None
    kind = "read-only tmpfs" if real else "runs dir under a file (no root to mount a read-only tmpfs)"
    return (f"runs dir not writable ({kind})", "507 at once each time, no wedge",
            ", ".join(f"{n} in {t * 1e3:.0f} ms" for n, t in observed), ok)


def runs_dir_full() -> Row:
    base = tmpdir() / "full"
    if not _mount_tmpfs(base, "size=96k"):
        return ("runs dir fills mid-run", "run goes on; recording failed; no temp file",
                "skipped: mounting a small tmpfs needs root (the test injects ENOSPC instead)", True)
    core = ServiceCore(Settings(runs_dir=base, plant="sim", fidelity="nxt"))
    try:
        t0 = time.monotonic()
        core.start_run(RunRequest(phi0=0.01, duration=8))
        assert core.runs.active is not None
        run = core.runs.active
        run.wait(20)
        info = core.store.info(run.id)
        t1 = time.monotonic()
        temp = list(base.glob("*.tmp"))
        t2 = time.monotonic()
        try:                                        # no wedge: the next start answers at once (507: full)
            core.start_run(RunRequest(phi0=0.01, duration=0.3))
            second = "started"
        except Exception as exc:  # noqa: BLE001
            second = type(exc).__name__
        second += f" in {(time.monotonic() - t2) * 1e3:.0f} ms"
    except Exception as exc:  # noqa: BLE001
        return ("runs dir fills mid-run", "run goes on; recording failed; no temp file", f"error {exc}", False)
    finally:
        core.shutdown()
        _unmount(base)
    ok = info.end_reason == "duration" and info.recording == "failed" and not temp
    return ("runs dir fills mid-run (96 KiB tmpfs)", "run ends by duration; recording failed, reported; no temp file",
            f"end {info.end_reason} after {t1 - t0:.1f} s, recording {info.recording} "
            f"({(info.recording_error or '')[:40]}...), temp files {len(temp)}, next start {second}", ok)


def estops(n: int = 100) -> Row:
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmpdir()))
    rng = random.Random(7)
    late = 0
    try:
        for _ in range(n):
            run = core.start_run(RunRequest(phi0=0.01))
            brick = core.plant.hardware.emulated
            time.sleep(rng.uniform(0.0, 0.05))
            before = brick.handled
            core.emergency_stop()
            since = list(brick.log)[len(brick.log) - (brick.handled - before):]
            late += len(nonzero_power_sets(since[since.index(ALL_COAST):]))
            assert core.store.info(run.id).end_reason == "emergency_stop"
    finally:
        core.shutdown()
    return (f"{n} emergency stops on the emulated brick", "no motor write after the estop's motors-off",
            f"{late} writes after motors-off", late == 0)


def adjusts(n: int = 100) -> Row:
    core = ServiceCore(Settings(runs_dir=tmpdir()))
    q0 = core.tuner.law.pid.q0
    journal = len(core.tuner.journal)
    with concurrent.futures.ThreadPoolExecutor(16) as pool:
        list(pool.map(lambda i: core.tuner.adjust("q0", 0.5 if i % 2 else -0.5, True), range(n)))
    expected = q0 * (1.005 * 0.995) ** (n // 2)
    lost = n - (len(core.tuner.journal) - journal)
    ok = lost == 0 and math.isclose(core.tuner.law.pid.q0, expected, rel_tol=1e-12)
    core.shutdown()
    return (f"{n} concurrent adjusts of q0 (+-0.5 %)", "none lost (journal +100, q0 exact)",
            f"lost {lost}, q0 error {abs(core.tuner.law.pid.q0 / expected - 1):.1e}", ok)


def _run_hammered(hammer: Callable[[ServiceCore], None], seconds: float) -> dict:
    core = ServiceCore(Settings(runs_dir=tmpdir(), plant="sim", fidelity="nxt"))   # balancer at T0 = 10 ms
    core.modeling.pool.prestart()
    stop = threading.Event()
    try:
        core.start_run(RunRequest(phi0=0.01, duration=seconds))
        run = core.runs.active
        threads = [threading.Thread(target=lambda: [hammer(core) for _ in iter(stop.is_set, True)])
                   for _ in range(2)]
        for t in threads:
            t.start()
        run.wait(seconds + 10)
        stop.set()
        for t in threads:
            t.join()
        timing = core.store.info(run.id).summary["measured"]["timing"]
    finally:
        core.shutdown()
    return timing


def simulate_hammer(seconds: float = 10.0) -> Row:
    body = SimulateRequest(q0=-600.0, q1=800.0, q2=-210.0, gamma=0.5, duration=5.0)

    def in_process(core: ServiceCore) -> None:           # what POST /api/simulate did before
        law = PidLaw(DiscreteGains(body.q0, body.q1, body.q2, body.gamma), 0.1)
        modeling.preview(law, core.context(), modeling.PreviewSpec(duration=body.duration), core.tuner.u_limit)

    def isolated(core: ServiceCore) -> None:             # what it does now during a run
        with contextlib.suppress(Exception):
            commands.simulate(core, body)
    base = _run_hammered(in_process, seconds)
    now = _run_hammered(isolated, seconds)
    ok = now["missed"] == 0
    return (f"POST /api/simulate hammered (2 threads) during a run, T0 10 ms, {seconds:.0f} s",
            "no missed deadline (in-process baseline beside it)",
            f"isolated: missed {now['missed']}, p99 lateness {now['lateness_ms_p99']:.2f} ms, max "
            f"{now['lateness_ms_max']:.1f} ms | in-process: missed {base['missed']}, p99 {base['lateness_ms_p99']:.2f}"
            f" ms, max {base['lateness_ms_max']:.1f} ms", ok)


def recording_at_2ms(seconds: float = 20.0) -> Row:
    """The probe saw one ~20 ms stall at T0 = 2 ms (the loop waiting for the GIL while the writer
    compressed) end a run.  The writer compresses 64 KiB chunks (zstd, which releases the GIL)."""
    core = ServiceCore(Settings(runs_dir=tmpdir(), plant="sim", fidelity="reduced"))
    try:
        core.designs.design(DesignSpec(zeta=0.707, wn=5, sample_time=0.002), apply=True, force=False)
        core.start_run(RunRequest(phi0=0.01, duration=seconds))
        run = core.runs.active
        run.wait(seconds + 10)
        info = core.store.info(run.id)
    finally:
        core.shutdown()
    timing = info.summary["measured"]["timing"]
    ok = info.end_reason == "duration" and timing["lateness_ms_max"] < 5.0
    return (f"recording MCAP at T0 2 ms, {seconds:.0f} s", "run ends by duration; no stall over 5 ms",
            f"end {info.end_reason}, {info.samples} samples, missed {timing['missed']}, lateness p99 "
            f"{timing['lateness_ms_p99']:.2f} ms, max {timing['lateness_ms_max']:.2f} ms", ok)


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return math.nan


def memory(n: int = 20) -> Row:
    core = ServiceCore(Settings(runs_dir=tmpdir(), plant="sim", fidelity="nxt"))
    rss = []
    try:
        for _ in range(n):
            info = core.start_run(RunRequest(phi0=0.01, duration=120, realtime=False))   # 12,000 samples
            deadline = time.monotonic() + 60
            while core.runs.active is not None and time.monotonic() < deadline:
                time.sleep(0.02)
            assert core.store.info(info.id).status == "ended"
            rss.append(rss_mb())
    finally:
        core.shutdown()
    growth = rss[-1] - rss[1]                              # after the first run the allocator has warmed up
    return (f"RSS over {n} runs of 12,000 samples", "flat (growth < 10 MB from run 2 to run 20)",
            f"{rss[0]:.0f} -> {rss[1]:.0f} -> {rss[-1]:.0f} MB (growth {growth:+.1f} MB)", growth < 10)


def fuzz() -> Row:
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_fuzz_api.py"],
                       cwd=ROOT, capture_output=True, text=True)
    last = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr[-200:]
    return ("schemathesis over the OpenAPI (valid + invalid)", "no 5xx", last, r.returncode == 0)


SCENARIOS = {"sigterm": sigterm, "stuck_client": stuck_client, "cross_site": cross_site,
             "read_only": runs_dir_read_only, "full": runs_dir_full, "estops": estops, "adjusts": adjusts,
             "simulate": simulate_hammer, "recording_2ms": recording_at_2ms, "memory": memory, "fuzz": fuzz}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=sorted(SCENARIOS))
    args = ap.parse_args()
    rows = []
    for name in args.only or SCENARIOS:
        t0 = time.monotonic()
        try:
            row = SCENARIOS[name]()
        except Exception as exc:  # noqa: BLE001 - a scenario that breaks is a failed row, not a crashed soak
            row = (name, "runs", f"{type(exc).__name__}: {exc}", False)
        rows.append(row)
        print(f"[{time.monotonic() - t0:5.1f} s] {'ok ' if row[3] else 'FAIL'} {row[0]}: {row[2]}", flush=True)
    widths = [max(len(r[i]) for r in rows + [("scenario", "expected", "observed", True)]) for i in range(3)]
    print()
    print(" | ".join(h.ljust(w) for h, w in zip(("scenario", "expected", "observed"), widths, strict=True)) + " | ok")
    print("-+-".join("-" * w for w in widths) + "-+---")
    for r in rows:
        print(" | ".join(c.ljust(w) for c, w in zip(r[:3], widths, strict=True)) + f" | {'yes' if r[3] else 'NO'}")
    return 0 if all(r[3] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
