"""Why `make test`'s realtime phase runs alone (issue 30; not part of the test suite, ~24 min).

Runs the suite's two phases as `make test` runs them (the parallel phase, then the realtime phase alone) and then
two other ways: the realtime phase beside the parallel phase, the parallel phase at the idle scheduling class
(SCHED_IDLE: it gets a core only when nothing else wants it), and the realtime phase alone on two workers (its
tests two at a time).  Prints each phase's wall time and outcome, and the
loop timing of every wall-clock run the realtime tests recorded (read back from their MCAP files: ticks, missed
deadlines, the worst lateness).  Measured 2026-12-24: alone 1 missed of 13,573 ticks, lateness at most 2.8 ms;
beside, 158 of 13,115, at most 95 ms, and two tests failed (runs ended on deadline misses); two at a time,
4 and 5 tests failed in two runs (19:29, 19:38; the second: 48 of 10,872 ticks missed, lateness up to 74 ms).
Then the emulated brick's and the loop's processes stopped running their start-ups at SCHED_FIFO (4358176):
beside, 36 of 13,840 missed, at most 10.9 ms, 2 tests failed (20:13); two at a time, 1 and 2 failed (29 of
14,071 missed, 15.1 ms; 19 of 13,285, 12.8 ms).  Still not a way to run them.

Run (from the project root): .venv/bin/python -m benchmarks.bench_suite_phases [--only alone|beside|paired]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from service.records.mcap_files import read_metadata

PYTEST = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfs"]
PARALLEL = [*PYTEST, "-m", "not realtime", "-n", "2"]
REALTIME = [*PYTEST, "-m", "realtime"]


def _idle() -> None:
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def _outcome(text: str) -> str:
    """pytest's last line, and the tests that failed."""
    found = re.findall(r"^(?:=+ )?(\d+ (?:passed|failed).*?) in [\d.]+s", text, re.M)
    failed = re.findall(r"^FAILED (\S+)", text, re.M)
    summary = found[-1] if found else "no summary (see the output)"
    return summary + (f"; failed: {', '.join(failed)}" if failed else "")


def loop_timing(base: Path) -> dict[str, float]:
    """The realtime runs' ticks, missed deadlines and worst lateness, from the summaries of their MCAP files."""
    ticks = missed = runs = 0
    worst = 0.0
    for path in sorted(base.rglob("*.mcap")):
        if any(part.endswith("current") for part in path.parts):
            continue                                     # pytest's "current" links repeat the same runs
        try:
            meta = read_metadata(path)
        except Exception:  # noqa: BLE001 - a file a test cut short on purpose is not a run to count
            continue
        summary = meta.get("summary")
        if not summary or not json.loads(summary.get("request", "{}")).get("realtime", True):
            continue
        figures = json.loads(summary.get("summary") or "{}")
        timing = (figures.get("measured") or {}).get("timing") or figures.get("timing")
        if timing:
            runs += 1
            ticks += timing["ticks"]
            missed += timing["missed"]
            worst = max(worst, timing.get("lateness_ms_max", 0.0))
    return {"runs": runs, "ticks": ticks, "missed": missed, "lateness_ms_max": round(worst, 2)}


def alone() -> None:
    t0 = time.perf_counter()
    par = subprocess.run(PARALLEL, capture_output=True, text=True)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as base:
        rt = subprocess.run([*REALTIME, f"--basetemp={base}/t"], capture_output=True, text=True)
        t2 = time.perf_counter()
        timing = loop_timing(Path(base))
    print(f"one after the other: parallel {t1 - t0:.0f} s ({_outcome(par.stdout)}), realtime {t2 - t1:.0f} s "
          f"({_outcome(rt.stdout)}), {t2 - t0:.0f} s in all; the realtime runs' loops: {timing}")


def beside() -> None:
    t0 = time.perf_counter()
    par = subprocess.Popen(PARALLEL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=_idle)
    with tempfile.TemporaryDirectory() as base:
        rt = subprocess.run([*REALTIME, f"--basetemp={base}/t"], capture_output=True, text=True)
        t1 = time.perf_counter()
        timing = loop_timing(Path(base))
    out = par.communicate()[0]
    t2 = time.perf_counter()
    print(f"side by side (the parallel phase at SCHED_IDLE): realtime {t1 - t0:.0f} s ({_outcome(rt.stdout)}), "
          f"parallel {t2 - t0:.0f} s ({_outcome(out)}); the realtime runs' loops: {timing}")


def paired() -> None:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as base:
        rt = subprocess.run([*REALTIME, "-n", "2", f"--basetemp={base}/t"], capture_output=True, text=True)
        t1 = time.perf_counter()
        timing = loop_timing(Path(base))
    print(f"the realtime phase on two workers: {t1 - t0:.0f} s ({_outcome(rt.stdout)}); the runs' loops: {timing}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("alone", "beside", "paired"))
    args = ap.parse_args()
    if args.only in (None, "alone"):
        alone()
    if args.only in (None, "beside"):
        beside()
    if args.only in (None, "paired"):
        paired()


if __name__ == "__main__":
    main()
