"""A real-time slot for the threads that keep the robot's time: the loop's, and the emulated brick's (which
stands in for a processor of its own)."""
from __future__ import annotations

import os
import threading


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
