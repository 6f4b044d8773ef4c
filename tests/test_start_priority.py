"""The emulated brick's and the loop's processes start up at normal priority and take the loop's real-time slot
only once started.

Both run at SCHED_FIFO where the system allows it (service/hardware/realtime.py), and a SCHED_FIFO thread keeps
its core from every normal thread and from the real-time threads queued behind it.  Their start-ups (imports,
the compiled code's warm-up, the brick's collection of its heap) used to run after the switch: 0.85 of the
brick's 1.68 s of CPU and all of the loop process's 0.74 s (these tests on the old order).  A watcher sleeping
1 ms at SCHED_FIFO in a process of its own then woke ~103 ms late once or twice at every start of an emulated
service, and at its first run; since, none in three starts (and 0 s of CPU at SCHED_FIFO before ready, of
1.3-1.7 s and 0.6 s).  Each test samples the process's scheduling policy and CPU time from outside while it
starts, and bounds the CPU it spent at SCHED_FIFO before it was ready.
"""
import multiprocessing as mp
import os
import threading
import time

from tests.helpers import cpu_seconds, require_realtime_priority

FIFO_CPU_BEFORE_READY = 0.06     # s: a few scheduler ticks of CPU (/proc counts in 10 ms), not a warm-up


def _watch_start(pid_of, starting: threading.Thread) -> tuple[list[int], float | None, float]:
    """While ``starting`` runs (it returns once the process is ready), the policy of the process's main thread
    every millisecond; returns the policies seen, the CPU at the first SCHED_FIFO sample (None if never), and
    the CPU once ready.  (Before the switch the policy is the one it inherited: SCHED_OTHER, or SCHED_IDLE
    under a suite run at the idle class, benchmarks/bench_suite_phases.py.)"""
    policies: list[int] = []
    cpu_at_fifo: float | None = None
    pid = None
    deadline = time.monotonic() + 120
    while starting.is_alive() or cpu_at_fifo is None:
        assert time.monotonic() < deadline, "the process did not start"
        pid = pid or pid_of()
        if pid is not None:
            try:
                policy, cpu = os.sched_getscheduler(pid), cpu_seconds(pid)
            except (ProcessLookupError, FileNotFoundError):
                policy, cpu = None, 0.0
            if policy is not None:
                policies.append(policy)
                if policy == os.SCHED_FIFO and cpu_at_fifo is None:
                    cpu_at_fifo = cpu
                if not starting.is_alive() and policy != os.SCHED_FIFO:
                    break                                # ready, and still not real-time: the caller says so
        time.sleep(0.001)
    starting.join()
    assert pid is not None
    return policies, cpu_at_fifo, cpu_seconds(pid)


def test_the_emulated_brick_starts_at_normal_priority_and_serves_at_the_loops():
    require_realtime_priority()
    from service.hardware.brick_process import BrickHost
    from sim.physics.profile import RobotProfile
    made: list[BrickHost] = []
    starting = threading.Thread(target=lambda: made.append(BrickHost(RobotProfile())))

    def bricks() -> set[int]:
        return {p.pid for p in mp.active_children() if p.name == "nxt-balance-brick" and p.pid is not None}

    earlier = bricks()                                   # another test's brick, if one is still this worker's

    def brick_pid() -> int | None:
        return next(iter(bricks() - earlier), None)

    starting.start()
    try:
        policies, cpu_at_fifo, cpu_ready = _watch_start(brick_pid, starting)
    finally:
        starting.join()
        for host in made:
            host.close()
    print(f"the brick: {cpu_at_fifo} s of CPU before SCHED_FIFO, {cpu_ready} s once ready")
    assert policies[0] != os.SCHED_FIFO, "the start-up was never seen below the loop's priority"
    assert cpu_at_fifo is not None, f"the brick never took the loop's priority ({set(policies)})"
    assert cpu_ready - cpu_at_fifo <= FIFO_CPU_BEFORE_READY, (cpu_at_fifo, cpu_ready)
    assert cpu_ready >= 0.2                              # there was a start-up to keep off the real-time slot


def test_the_loop_process_warms_up_at_normal_priority_and_serves_at_the_loops():
    require_realtime_priority()
    from service.loop.process import LoopProcess
    loop = LoopProcess()
    try:
        answered = threading.Thread(target=loop.call, args=("stop", "test", "the process answers"))
        answered.start()
        policies, cpu_at_fifo, cpu_ready = _watch_start(lambda: loop.pid, answered)
    finally:
        loop.close()
    print(f"the loop's process: {cpu_at_fifo} s of CPU before SCHED_FIFO, {cpu_ready} s at its first answer")
    assert policies[0] != os.SCHED_FIFO, "the warm-up was never seen below the loop's priority"
    assert cpu_at_fifo is not None, f"the loop's process never took the loop's priority ({set(policies)})"
    assert cpu_ready - cpu_at_fifo <= FIFO_CPU_BEFORE_READY, (cpu_at_fifo, cpu_ready)
