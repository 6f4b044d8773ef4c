"""A real-time slot for the threads that keep the robot's time: the loop's, and the emulated brick's (which
stands in for a processor of its own); and CPUs that wake at once while they do."""
from __future__ import annotations

import os
import struct
import threading

# The kernel's PM QoS interface: while a process holds this file open with a value written to it, no CPU
# enters an idle state whose exit latency is longer (rt-tests' cyclictest does the same).  Closing the file,
# or the process ending however it ends, drops the request.
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
CPU_WAKE_SETTING = "NXT_BALANCE_CPU_WAKE_US"     # µs the CPUs may take to wake during a run; "off": no request


def raise_priority() -> str:
    """Ask for a real-time (SCHED_FIFO) or at least a higher-priority slot for this thread.

    On a loaded 2-core machine the kernel otherwise deschedules the loop for whole time
    slices.  Needs root or CAP_SYS_NICE; without them the loop runs at normal priority.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))   # 0 = this thread on Linux
        return "SCHED_FIFO 10"
    except (AttributeError, PermissionError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), -10)
        return "nice -10"
    except (AttributeError, PermissionError, OSError):
        return "normal"


class CpuWakeLatency:
    """A PM QoS request that CPUs wake within ``limit_us`` µs, held until ``release()``.

    Why: an idle CPU halts, and a halted CPU of a virtual machine is given back to the host, which can take
    milliseconds to run it again.  Measured on this project's machines (a Firecracker VM whose cpuidle
    driver halts at once, haltpoll with guest_halt_poll_ns=0): a SCHED_FIFO thread sleeping 1 ms, 30 s on
    an otherwise idle machine, woke more than 5 ms late 3-8 times (worst 15.7 ms), and 0 times with this
    request held at 0 µs (the CPUs then poll instead of halting) or with both cores busy.  Stalls like those,
    on the loop's CPU or the emulated brick's, are what ended a 1 s run by the deadline guard in CI.
    The cost: CPUs that poll while a run is active instead of sleeping.  Without the permission (not root)
    nothing is held and ``held`` is False.
    """

    def __init__(self, limit_us: int | None = 0) -> None:
        self.limit_us = limit_us
        self._fd: int | None = None
        if limit_us is None:
            return
        try:
            fd = os.open(CPU_LATENCY_DEVICE, os.O_WRONLY)
        except OSError:
            return
        try:
            os.write(fd, struct.pack("i", limit_us))
        except OSError:
            os.close(fd)
            return
        self._fd = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def describe(self) -> str:
        if self.limit_us is None:
            return "CPU wake-up not asked"
        return f"CPU wake-up <= {self.limit_us} us" if self.held else "CPU wake-up not held (no permission)"

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)

    @classmethod
    def from_env(cls) -> CpuWakeLatency:
        """The request the setting asks for (default 0 µs; ``off`` for none, to let the CPUs sleep)."""
        return cls(cpu_wake_limit(os.environ.get(CPU_WAKE_SETTING, "0")))


def cpu_wake_limit(value: str) -> int | None:
    """The setting's µs (None for ``off``); ValueError naming the setting and its limit."""
    value = value.strip().lower()
    if value in ("off", "none", ""):
        return None
    try:
        limit = int(value)
    except ValueError:
        raise ValueError(f"{CPU_WAKE_SETTING} must be a whole number of µs >= 0 or 'off'; got {value!r}") from None
    if limit < 0:
        raise ValueError(f"{CPU_WAKE_SETTING} must be >= 0 µs or 'off'; got {limit}")
    return limit
