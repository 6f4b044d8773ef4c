"""warm_up loads every compiled function a run calls: no loop meets a compile (seconds) on a tick."""
import subprocess
import sys

from tests.helpers import ROOT

PROBE = r'''
import math, sys, tempfile
from pathlib import Path
import sim
from sim.control import laws
from sim.kernels import batch_kernel
from sim.physics import drivetrain, dynamics, nxt_io
from sim.control.balance import hybrid
from sim.studies.warmup import warm_up

def signatures():
    out = {}
    for module in (dynamics, laws, nxt_io, batch_kernel, drivetrain, hybrid):
        for name in dir(module):
            fn = getattr(module, name)
            if hasattr(fn, "signatures") and hasattr(fn, "py_func"):
                out[f"{module.__name__}.{name}"] = len(fn.signatures)
    return out

warm_up()
before = signatures()
from service.domain import ServiceCore
from service.hardware import EmulatedNxtHardware, PlantConfig
from service.loop import ControlStep, StepConfig
from service.records import RunRequest
from service.settings import Settings
for fidelity in ("full", "nxt"):
    core = ServiceCore(Settings(plant="sim", fidelity=fidelity, runs_dir=Path(tempfile.mkdtemp())))
    info = core.start_run(RunRequest(phi0=0.01, duration=0.5, realtime=False))
    core.runs.active.wait(30)
    assert core.store.info(info.id).end_reason == "duration"
    core.shutdown()
hw = EmulatedNxtHardware(PlantConfig(kind="emulated"), 0.01)
core = ServiceCore(Settings(plant="emulated", runs_dir=Path(tempfile.mkdtemp())))
step = ControlStep(hw, core.tuner.law, StepConfig(0.01, None, None, math.radians(45)), on_event=lambda e: None)
hw.start(0.01, 0.0)
import time
for k in range(20):
    step.tick(k, k * 0.01, time.perf_counter)
hw.close()
core.shutdown()
after = signatures()
grown = {name: (before.get(name), n) for name, n in after.items() if n != before.get(name)}
print("GROWN", grown)
sys.exit(1 if grown else 0)
'''


def test_no_compiled_function_is_compiled_again_during_a_run():
    """In a fresh interpreter: warm_up, then runs on the simulated full and nxt plants and ticks on the
    emulated brick; no compiled function gained a signature (a compile in the loop)."""
    proc = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "GROWN {}" in proc.stdout
