"""CPU-heavy requests (previews: seconds of a run simulated offline) away from the control loop.

With `--loop thread` the loop is a thread of the service's process (service/loop/thread_run.py): anything
else that computes in that process in pure Python takes the GIL from it (``POST /api/simulate`` during a
run at T0 = 10 ms cost 27 missed deadlines and 56 ms of lateness).  While a run is active those computations go to a
separate process, which can only compete for a core, never for the GIL; between runs they run in
place (no process to start, no arguments to pickle).  At most ``MAX_IN_FLIGHT`` wait at a time:
more is answered 429, so a client hammering the route cannot queue unbounded work.
"""
from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from ..errors import Busy
from ..hardware.lifetime import exit_when_orphaned

T = TypeVar("T")

MAX_IN_FLIGHT = 2
TIMEOUT = 60.0         # s: no preview takes that long (30 s of simulated time is ~1 s)


def _warm_worker(service_pid: int) -> None:
    # the worker ends when the service is gone: a SIGKILLed service's pool worker otherwise waited on its
    # queue for good (24 of them, 5.4 GB, after a few suite runs that kill servers)
    exit_when_orphaned(poll=0.5, parent=service_pid)
    from sim.studies.warmup import warm_up
    warm_up()


class ComputePool:
    def __init__(self, max_in_flight: int = MAX_IN_FLIGHT) -> None:
        self._executor: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._slots = threading.BoundedSemaphore(max_in_flight)
        self.max_in_flight = max_in_flight

    def prestart(self) -> None:
        """Start the worker now (its imports and compiled code take seconds), not at the first request."""
        self._pool().submit(int).result(TIMEOUT)

    def _pool(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._executor is None:
                # spawn: the service has threads (loop, writer, event loop); a fork would copy their locks
                self._executor = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                                     initializer=_warm_worker, initargs=(os.getpid(),))
            return self._executor

    def run(self, isolate: bool, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` in the worker process when ``isolate`` (a run is active), else here."""
        if not self._slots.acquire(blocking=False):
            raise Busy(f"{self.max_in_flight} computations are already in flight; retry when one has answered")
        try:
            if not isolate:
                return fn(*args)
            return self._pool().submit(fn, *args).result(TIMEOUT)
        finally:
            self._slots.release()

    def close(self, timeout: float = 1.0) -> None:
        """Stop the worker; waits at most ``timeout`` s (a preview still computing is abandoned)."""
        with self._lock:
            executor, self._executor = self._executor, None
        if executor is not None:
            closer = threading.Thread(target=executor.shutdown, kwargs={"cancel_futures": True}, daemon=True)
            closer.start()
            closer.join(timeout)
