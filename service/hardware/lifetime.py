"""How long the service's helper processes live: whether a process is still there, and ending one whose
parent is gone (the emulated brick, the compute pool's worker: a SIGKILLed service leaves them behind)."""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable


def process_alive(pid: int) -> bool:
    """The process exists and is not a zombie (a killed one that its parent has not reaped)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def exit_when_orphaned(poll: float = 0.2, linger: float = 0.0, parent: int | None = None,
                       at_exit: Callable[[], None] = lambda: None) -> None:
    """A daemon thread that ends this process ``linger`` s after its parent is gone.  ``parent``: the pid of the
    process that started this one, as it told it; give it, because a parent killed while this process was still
    starting up (spawn's imports, a warm-up: seconds) has already left it to init, and ``os.getppid()`` then
    names init as the parent for good (seen: compute-pool workers of SIGKILLed test servers, 200 MB each,
    waiting on their queues after the suite had ended).  ``at_exit``: what to tidy up first (files)."""
    parent = os.getppid() if parent is None else parent

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll)
        time.sleep(linger)
        try:
            at_exit()
        finally:
            os._exit(0)
    threading.Thread(target=watch, name="orphan-watch", daemon=True).start()
