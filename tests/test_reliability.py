"""Safety and reliability (issue 12): what a client, a page, a disk or a signal must not be able to do.

Each test reproduces one failure the adversarial probe found; benchmarks/soak_reliability.py runs the
same scenarios at full size and prints a table.
"""
from __future__ import annotations

import random
import time

import pytest

from nxt_link import protocol as P
from nxt_link.brick import ALL_COAST
from service.core import ServiceCore
from service.records import RunRequest
from service.settings import Settings


def _nonzero_power_sets(telegrams: list[bytes]) -> list[bytes]:
    """SETOUTPUTSTATE telegrams that drive a motor (power byte != 0)."""
    return [t for t in telegrams if len(t) > 3 and t[1] == P.SETOUTPUTSTATE and t[3] != 0]


@pytest.mark.slow
def test_no_write_reaches_the_brick_after_an_emergency_stop_returns(tmp_path):
    core = ServiceCore(Settings(plant="emulated", runs_dir=tmp_path))
    rng = random.Random(1)
    late = []
    try:
        for _ in range(20):
            run = core.start_run(RunRequest(phi0=0.01))
            brick = core.hardware.emulated
            time.sleep(rng.uniform(0.0, 0.05))
            before = brick.handled
            core.emergency_stop()
            assert core.run_info(run.id).end_reason == "emergency_stop"
            since = list(brick.log)[len(brick.log) - (brick.handled - before):]
            stop_at = since.index(ALL_COAST)                   # the estop's own motors-off telegram
            late += _nonzero_power_sets(since[stop_at:])
            assert brick.motors_off()
    finally:
        core.shutdown()
    assert late == []
