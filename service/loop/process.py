"""The service's side of the loop's own process (service/loop/worker.py): start it, talk to it, watch it.

``LoopProcess`` is the process, started once (by the forkserver: a fork of a clean, preloaded process,
not of the service with its threads) and started again after a crash.  A reader thread takes what the
worker sends (replies, events, the end); a heartbeat thread stamps the shared block every
``HEARTBEAT_PERIOD`` so the worker knows the service answers.

``ProcessRun`` is one run in it, with the interface RunSession drives (service/runs/session.py): prepare
(calibrate there), go, stop, law, push, motors off.  Its pump thread takes the samples from shared memory
and events from the reader, in order of k, and hands each to the session exactly as the in-process loop
would (``on_sample``, ``on_event``, ``on_end``); the timing the summary needs is rebuilt from the samples.
If the worker dies, the pump ends the run as ``loop_crashed`` after ``on_crash`` (the service turning the
motors off through the link itself).
"""
from __future__ import annotations

import itertools
import multiprocessing as mp
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from multiprocessing import forkserver
from typing import Any

import numpy as np

from sim.control.drive import DriveLimits
from sim.kinds.control_law import ControlLaw

from ..hardware import HardwareError
from ..hardware.realtime import raise_priority
from .control_step import LoopEnd, Tick
from .ring import SampleRing
from .scheduler import MAX_TIMING_KEPT, TickTiming, Timing
from .worker import RunSpec

HEARTBEAT_PERIOD = 0.05      # s between the service's heartbeats
HEARTBEAT_TIMEOUT = 0.5      # s without one before the loop ends the run on its own: "stops answering"
PUMP_PERIOD = 0.001          # s between the pump's looks at the shared block
MOTORS_OFF_WAIT = 0.5       # s an emergency stop waits for the loop's process to confirm the motors are off
REPLY_TIMEOUT = 30.0         # s a command waits for its answer (prepare calibrates: ~0.2 s)
PRELOAD = ["service.loop.worker", "service.hardware", "sim.studies.warmup"]


class LoopProcess:
    def __init__(self, heartbeat_timeout: float = HEARTBEAT_TIMEOUT) -> None:
        self.heartbeat_timeout = heartbeat_timeout
        self.ring = SampleRing.create()
        self._ids = itertools.count(1)
        self._waiting: dict[int, Future[Any]] = {}
        self._lock = threading.Lock()
        self.run: ProcessRun | None = None
        self.closing = False
        self.process: Any = None
        self._start()
        threading.Thread(target=self._heartbeat, name="loop-heartbeat", daemon=True).start()

    @staticmethod
    def start_forkserver() -> None:
        """The forkserver started now: its preload (0.7-1.0 s of imports here) runs on the other core while the
        service loads its own, and the first ``LoopProcess`` waits only for a fork.  Idempotent (``_start`` calls
        it too)."""
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        forkserver.ensure_running()

    def _start(self) -> None:
        self.start_forkserver()
        ctx = mp.get_context("forkserver")
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=_worker_main, args=(child, self.ring.name, self.heartbeat_timeout),
                                   name="nxt-balance-loop", daemon=True)
        self.process.start()
        child.close()
        self.reader = threading.Thread(target=self._read, args=(self.conn, self.process), name="loop-reader",
                                       daemon=True)
        self.reader.start()

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else None

    def alive(self) -> bool:
        return self.process is not None and self.process.is_alive()

    def ensure_running(self) -> None:
        """A new run after a crash: a fresh process."""
        if not self.alive() and not self.closing:
            self._start()

    # -- commands ----------------------------------------------------------------------------------
    def call(self, op: str, *args: Any, timeout: float = REPLY_TIMEOUT) -> Any:
        future = self.send(op, *args)
        try:
            ok, value = future.result(timeout)
        except TimeoutError:
            raise HardwareError("loop_unresponsive", f"the loop's process did not answer {op} within "
                                                     f"{timeout:.0f} s") from None
        if not ok:
            raise HardwareError(*value)
        return value

    def send(self, op: str, *args: Any) -> Future[Any]:
        future: Future[Any] = Future()
        rid = next(self._ids)
        with self._lock:
            self._waiting[rid] = future
            try:
                self.conn.send((op, rid, args))
            except (OSError, ValueError):
                self._waiting.pop(rid, None)
                future.set_result((False, ("loop_crashed", "the loop's process is gone")))
        return future

    # -- what the worker sends -----------------------------------------------------------------------
    def _read(self, conn: Any, process: Any) -> None:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                break
            kind = msg[0]
            if kind == "reply":
                with self._lock:
                    future = self._waiting.pop(msg[1], None)
                if future is not None:
                    future.set_result((msg[2], msg[3]))
            elif self.run is not None:
                self.run.received(msg)
        process.join(1)
        with self._lock:                       # whoever waits for an answer hears that none comes
            waiting, self._waiting = self._waiting, {}
        for future in waiting.values():
            future.set_result((False, ("loop_crashed", "the loop's process died")))
        if self.run is not None and process is self.process:
            self.run.crashed(process.exitcode)

    def _heartbeat(self) -> None:
        # at the loop's priority where the system allows it: the heartbeat says the service is there, and a
        # loaded machine's other processes (2 cores: a browser, builds, a second server) must not hold it
        # back past HEARTBEAT_TIMEOUT and end a run the service would have answered for
        raise_priority()
        while not self.closing:
            self.ring.beat()
            time.sleep(HEARTBEAT_PERIOD)

    def close(self) -> None:
        if self.closing:
            return
        self.closing = True
        if self.alive():
            self.send("close")
            self.process.join(5)
            if self.process.is_alive():
                self.process.kill()
        self.ring.close()


def _worker_main(conn: Any, ring_name: str, heartbeat_timeout: float) -> None:
    from .worker import main
    main(conn, ring_name, heartbeat_timeout)


class ProcessRun:
    """One run in the loop's process, seen from the service."""

    def __init__(self, loop: LoopProcess, spec: RunSpec, on_sample: Callable[[Tick, TickTiming], None],
                 on_event: Callable[[dict[str, Any]], None], on_end: Callable[[LoopEnd], None],
                 on_crash: Callable[[], None]) -> None:
        self.loop, self.spec = loop, spec
        self.on_sample, self.on_event, self.on_end, self.on_crash = on_sample, on_event, on_end, on_crash
        self.timing = Timing()
        self.k = 0
        self.last_tick: Tick | None = None
        self.priority = "normal"
        self.lost = 0
        self.crossing: list[float] = []      # s from the loop's write to the hand-off here, per sample
        self._findings: dict[str, Any] | None = None
        self._events: list[dict[str, Any]] = []
        self._end: tuple[LoopEnd, int] | None = None
        self._crash: int | None | bool = False
        self._cond = threading.Condition()
        self.pump = threading.Thread(target=self._pump, name="loop-pump", daemon=True)

    # -- what RunSession calls ------------------------------------------------------------------------
    def prepare(self) -> dict[str, Any]:
        self.loop.ensure_running()
        self.loop.run = self
        self.loop.ring.reset_reader()
        try:
            calibration: dict[str, Any] = self.loop.call("prepare", self.spec)
        except BaseException:
            self.loop.run = None            # nothing started: a later crash is not this run's
            raise
        return calibration

    def go(self) -> None:
        self.pump.start()
        self.loop.call("go")

    def stop(self, reason: str, message: str) -> None:
        self.loop.send("stop", reason, message)

    def request_law(self, law: ControlLaw, event: dict[str, Any]) -> None:
        self.loop.send("law", law, event)

    def motors_off(self) -> None:
        """Sent at once; waits (briefly) for the loop's process to say the motors are off."""
        try:
            self.loop.send("motors_off").result(MOTORS_OFF_WAIT)
        except TimeoutError:
            pass                            # the stop that follows ends the run with the motors off anyway

    def push(self, phi_dot_change: float) -> int:
        k: int = self.loop.call("push", phi_dot_change, timeout=2.0)
        return k

    def drive(self, speed: float, turn: float) -> bool:
        """Sent without waiting (a stick sends tens a second; the loop takes the newest at its next sample);
        True while the law in force drives (as the service last heard)."""
        self.loop.send("drive", speed, turn)
        return True

    def set_drive_limits(self, limits: DriveLimits) -> None:
        self.loop.send("drive_limits", limits)

    def findings(self) -> dict[str, Any] | None:
        return self._findings

    def crossing_ms(self) -> dict[str, float]:
        """The process boundary's cost: ms from the loop writing a sample to this process handing it on."""
        if not self.crossing:
            return {}
        ms = np.asarray(self.crossing) * 1e3
        return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max())}

    # -- from the reader thread --------------------------------------------------------------------
    def received(self, msg: tuple[Any, ...]) -> None:
        with self._cond:
            if msg[0] == "event":
                self._events.append(msg[1])
            elif msg[0] == "ended":
                _kind, end, self.priority, self._findings, written = msg
                self._end = (end, written)
            self._cond.notify()

    def crashed(self, exitcode: int | None) -> None:
        with self._cond:
            self._crash = exitcode
            self._cond.notify()

    # -- the pump: samples and events in order, then the end -------------------------------------------
    def _pump(self) -> None:
        ring = self.loop.ring
        while True:
            with self._cond:
                end, crash = self._end, self._crash
                if end is None and crash is False:
                    self._cond.wait(PUMP_PERIOD)
            slots, lost = ring.read_new()
            self.lost += lost
            for slot in slots:
                self._deliver_events(slot.tick.k)
                self.timing.add(slot.timing.lateness, slot.tick.compute, slot.timing.missed)
                self.k, self.last_tick = slot.tick.k, slot.tick
                if len(self.crossing) < MAX_TIMING_KEPT:
                    self.crossing.append(time.monotonic() - slot.written_at)
                self.on_sample(slot.tick, slot.timing)
            if end is not None and ring.read_at >= end[1]:
                self._deliver_events(None)
                self.loop.run = None
                self.on_end(end[0])
                return
            if crash is not False and end is None:
                self._deliver_events(None)
                self.loop.run = None
                self.on_crash()
                t = self.last_tick.t if self.last_tick is not None else 0.0
                self.on_end(LoopEnd("loop_crashed", f"the control loop's process died (exit code {crash}); the "
                                    "service turned the motors off through the link", self.k, t))
                return

    def _deliver_events(self, up_to_k: int | None) -> None:
        with self._cond:
            ready = [e for e in self._events if up_to_k is None or int(e.get("k", 0)) <= up_to_k]
            self._events = [e for e in self._events if not (up_to_k is None or int(e.get("k", 0)) <= up_to_k)]
        for event in ready:
            self.on_event(event)


__all__ = ["LoopProcess", "ProcessRun", "RunSpec"]
