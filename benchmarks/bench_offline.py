"""Offline runs (simulated time) benchmark: not part of the test suite.

A 30 s run of the simulated full plant at T0 = 0.1 s and at 0.01 s through the
service's whole run path (step, scheduler, records, MCAP file, summary), against
a baseline measured in the same run: the bare closed-loop simulation of the same
plant and gains (sim.studies.simulate.simulate_sampled), which the run cannot beat.

Run (from the project root): .venv/bin/python -m benchmarks.bench_offline
"""
from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path

from service.domain import ServiceCore
from service.records import RunRequest
from service.settings import Settings
from sim.control.design import PoleSpec, design_discrete
from sim.kinds.pid_law import PidLaw
from sim.physics.params import model_preset, table1
from sim.physics.plants import make_plant
from sim.studies.simulate import simulate_sampled

DURATION = 30.0


def timed(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    core = ServiceCore(Settings(runs_dir=Path(tempfile.mkdtemp()) / "runs"))
    print(f"== {DURATION:g} s runs of the simulated full plant in simulated time (median of 5)")
    for T in (0.1, 0.01):
        gains = design_discrete(model_preset("table1"), PoleSpec(zeta=0.707, wn=5.0), T).gains
        core.tuner.change(PidLaw(gains, T), "put", force=False)
        core.tuner.set_u_limit(None)

        def service_run() -> None:
            info = core.start_run(RunRequest(phi0=math.radians(0.6), duration=DURATION, realtime=False))
            session = core.runs.active
            assert session is not None and session.id == info.id
            session.wait(60)
            assert session.end is not None and session.end.reason == "duration"

        def bare(gains=gains, T=T) -> None:
            simulate_sampled(make_plant("full", params=table1()), gains, T, DURATION, phi0=math.radians(0.6))

        run_s, bare_s = timed(service_run), timed(bare)
        samples = int(round(DURATION / T))
        print(f"T0 = {T:5.2f} s, {samples:5d} samples: service run {run_s * 1e3:7.1f} ms "
              f"({DURATION / run_s:6.0f} x real time); bare simulation {bare_s * 1e3:7.1f} ms; "
              f"ratio {run_s / bare_s:4.2f} x")


if __name__ == "__main__":
    main()
