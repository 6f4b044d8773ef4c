"""Nothing in the service holds back the heartbeat the loop's process watches (0.5 s without one ends the run).

A full collection of the service's start-up heap (~240,000 objects) holds the GIL 0.15-0.33 s on this machine.
In CI, on a loaded host, one stalled the heartbeat the loop's process watches past its 0.5 s, and a 30 s run
ended "service_lost" (tests/test_dashboard.py's emergency-stop row test).  Two sources:
- automatic full collections of the start-up heap: the service freezes it once it is built;
- the scheduler's collect-and-freeze before a run: it is done only before a wall-clock run, never before a
  run on a simulated clock (a replay, a preview), which has no deadline to protect.
Each is checked in a fresh interpreter, so freezing does not touch the test worker's heap.  And the heartbeat's
thread runs at the loop's priority where the system allows it, so a loaded machine's other processes do not hold
it back.  Measured over the whole parallel phase of `make test` (heartbeat gaps over 0.15 s, logged): worst
0.30-0.39 s with the gc fixes alone, 0.178 s with the priority too.
"""
import os
import subprocess
import sys
import threading
import time

from tests.helpers import ROOT, require_realtime_priority

PROBE = r'''
import gc, math, tempfile, time
from pathlib import Path
from service.domain import ServiceCore
from service.records import RunRequest
from service.settings import Settings

core = ServiceCore(Settings(plant="sim", fidelity="nxt", runs_dir=Path(tempfile.mkdtemp())))
print("FROZEN", gc.get_freeze_count())

calls = []
collect = gc.collect
gc.collect = lambda *a: calls.append("collect") or collect(*a)
info = core.start_run(RunRequest(phi0=0.01, duration=0.3, realtime=False))
core.runs.active.wait(30)
assert core.store.info(info.id).end_reason == "duration"
print("SIMULATED", len(calls))

from service.hardware import PlantConfig, SimulatedHardware
from service.loop import ControlStep, StepConfig, WallClock
from service.loop.scheduler import Scheduler
hw = SimulatedHardware(PlantConfig(kind="sim", fidelity="full"), 0.01)
hw.start(0.01, 0.0)
ends = []
step = ControlStep(hw, core.tuner.law, StepConfig(0.01, 0.05, None, math.radians(45)), on_event=lambda e: None)
scheduler = Scheduler(step, WallClock(), 0.01, on_sample=lambda t, timing: None, on_end=ends.append)
scheduler.start()
scheduler.thread.join(10)
print("WALL", len(calls), ends[0].reason)
core.shutdown()
'''


def _probe() -> dict[str, list[str]]:
    proc = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return {line.split()[0]: line.split()[1:] for line in proc.stdout.splitlines() if line.split()}


def test_the_service_freezes_its_start_up_heap_and_collects_only_before_a_wall_clock_run():
    out = _probe()
    assert int(out["FROZEN"][0]) > 100_000           # the app, numpy, control and the kernels, out of reach
    assert out["SIMULATED"] == ["0"]                 # a simulated-clock run: no collection in the service
    assert out["WALL"][0] == "1"                     # a wall-clock run: one, before its first tick


def test_the_heartbeat_runs_at_the_loops_priority_where_the_system_allows_it():
    from service.loop.process import LoopProcess
    require_realtime_priority()
    loop = LoopProcess()
    try:
        beat = next(t for t in threading.enumerate() if t.name == "loop-heartbeat")
        deadline = time.monotonic() + 5
        while os.sched_getscheduler(beat.native_id) != os.SCHED_FIFO and time.monotonic() < deadline:
            time.sleep(0.01)
        assert os.sched_getscheduler(beat.native_id) == os.SCHED_FIFO
    finally:
        loop.close()
