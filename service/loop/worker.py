"""The control loop's own process: hardware, law, step and scheduler, and nothing else.

Nothing of the service runs here (no web server, no WebSocket, no recorder, no shadow, no model
computation), so nothing of it can take the interpreter from the loop.  The service (service/loop/process.py)
sends commands over a pipe: prepare (build the hardware, calibrate), go, stop, law, push, motors_off,
faults, close.  Samples go out through shared memory (service/loop/ring.py), which the loop never waits on;
events (a gain change applied at k, the end) through a queue that a sender thread of this process drains
into the pipe.  A watchdog ends the run with the motors off when the service stops answering (its
heartbeat in the shared block is older than ``heartbeat_timeout``); when the service is dead it also
finishes the run's file (the repair start-up would make), since no one else will.
"""
from __future__ import annotations

import gc
import os
import queue
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim.control.drive import DriveLimits
from sim.kinds.control_law import ControlLaw
from sim.studies.excitation import Excitation

from ..hardware import Hardware, HardwareError, PlantConfig, make_hardware
from ..hardware.lifetime import process_alive
from ..hardware.realtime import raise_priority
from .clock import WallClock
from .control_step import ControlStep, LoopEnd, StepConfig, Tick
from .ring import SampleRing
from .scheduler import Scheduler, TickTiming

WATCH_PERIOD = 0.02          # s between the watchdog's looks at the heartbeat
ORPHAN_WAIT = 2.0            # s the loop waits, once the service's pipe has closed, to see the service gone


@dataclass
class RunSpec:
    """What a run needs in the loop's process (all of it picklable)."""

    plant: PlantConfig
    sample_time: float
    law: ControlLaw
    u_limit: float | None
    duration: float | None
    fall_limit: float
    phi0: float
    phi_dot0: float
    brick: tuple[str, bytes] | None          # the emulated brick's process: (address, authkey)
    path: str                                # the run's MCAP file (finished here only if the service died)
    service_pid: int
    excitation: Excitation | None = None     # an identification experiment's (sim/studies/excitation.py)
    drive_limits: DriveLimits = field(default_factory=DriveLimits)   # sim/control/drive.py: limits and the dead-man


class LoopWorker:
    def __init__(self, conn: Any, ring: SampleRing, heartbeat_timeout: float) -> None:
        self.conn, self.ring, self.heartbeat_timeout = conn, ring, heartbeat_timeout
        self.out: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self.hw: Hardware | None = None
        self.spec: RunSpec | None = None
        self.step: ControlStep | None = None
        self.scheduler: Scheduler | None = None
        self.running = False
        self.service_lost = False
        self._ended: LoopEnd | None = None           # how the last run ended, once it has
        self._finish_lock = threading.Lock()
        self._leaving = False
        self._sender: threading.Thread | None = None

    # -- commands (this process's main thread) -----------------------------------------------------
    def serve(self) -> None:
        self._sender = threading.Thread(target=self._send_out, name="loop-sender", daemon=True)
        self._sender.start()
        threading.Thread(target=self._watch, name="loop-watchdog", daemon=True).start()
        while True:
            try:
                msg = self.conn.recv()
            except (EOFError, OSError):
                self._service_gone("the service's end of the pipe closed")
                self._wait_for_the_run()          # its end (motors off) before the process exits
                self._finish_if_orphaned(ORPHAN_WAIT)      # a dying process closes its pipe before it is gone
                return
            op, rid, args = msg
            if op == "close":
                self._halt()
                return
            try:
                result = getattr(self, f"cmd_{op}")(*args)
                self.out.put(("reply", rid, True, result))
            except HardwareError as exc:
                self.out.put(("reply", rid, False, (exc.reason, str(exc))))
            except Exception as exc:  # noqa: BLE001 - the service hears of it; the loop goes on
                self.out.put(("reply", rid, False, ("error", f"{type(exc).__name__}: {exc}")))

    def cmd_prepare(self, spec: RunSpec) -> dict[str, Any]:
        """Build the hardware for the run and calibrate it (HardwareError if that fails: nothing started)."""
        self._close_hardware()
        self.spec, self._ended = spec, None
        brick = None
        if spec.brick is not None:
            from ..hardware.brick_process import RemoteBrick
            brick = RemoteBrick(*spec.brick)
        self.hw = make_hardware(spec.plant, spec.sample_time, brick=brick)   # faults: the service sets them
        config = StepConfig(spec.sample_time, spec.duration, spec.u_limit, spec.fall_limit,
                            excitation=spec.excitation, drive_limits=spec.drive_limits)
        calibration = self.hw.start(spec.phi0, spec.phi_dot0, config.lying) or {}
        self.step = ControlStep(self.hw, spec.law, config,
                                on_event=lambda e: self.out.put(("event", e)), phi0=spec.phi0)
        self.scheduler = Scheduler(self.step, WallClock(), spec.sample_time, on_sample=self._on_sample,
                                   on_end=self._on_end)
        return calibration

    def cmd_go(self) -> None:
        assert self.scheduler is not None
        self.running = True
        # no cyclic garbage collection while the loop runs: this process makes almost only acyclic garbage,
        # which reference counting frees at once, and a collection pass is a pause the loop would wait for
        gc.disable()
        self.scheduler.start()

    def cmd_stop(self, reason: str, message: str) -> None:
        if self.step is not None:
            self.step.stop(reason, message)

    def cmd_law(self, law: ControlLaw, event: dict[str, Any]) -> None:
        if self.step is not None:
            self.step.request_law(law, event)

    def cmd_drive(self, speed: float, turn: float) -> bool:
        return self.step.drive(speed, turn) if self.step is not None and self.running else False

    def cmd_drive_limits(self, limits: DriveLimits) -> None:
        if self.step is not None:
            self.step.set_drive_limits(limits)

    def cmd_motors_off(self) -> None:
        if self.hw is not None:
            self.hw.motors_off()

    def cmd_push(self, phi_dot_change: float) -> int:
        if self.hw is None or not self.running:
            raise HardwareError("not_running", "a push needs an active run")
        self.hw.disturb(phi_dot_change)
        return self.scheduler.k if self.scheduler is not None else 0

    def cmd_ping(self) -> int:
        return os.getpid()

    # -- the loop's thread: hand off only ---------------------------------------------------------------
    def _on_sample(self, tick: Tick, timing: TickTiming) -> None:
        self.ring.write(tick, timing)

    def _on_end(self, end: LoopEnd) -> None:
        """After motors off (the scheduler's finally): tell the service, close the link."""
        self.running = False
        self._ended = end
        findings = self.step.controller.findings() if self.step is not None else {}
        priority = self.scheduler.priority if self.scheduler is not None else "normal"
        self._close_hardware()          # the brick let go of before the service hears the end: it claims it next
        self.out.put(("ended", end, priority, findings, self.ring.written()))
        gc.enable()
        self._finish_if_orphaned()

    def _finish_if_orphaned(self, wait: float = 0.0) -> None:
        """Once the run has ended for a lost service and the service is seen gone (up to ``wait`` s), finish
        the run's file: its recorder is gone.  Called where either can come last: the run's end, the
        watchdog seeing the service dead, the pipe's close.  (Judged only at the run's end, a service killed
        mid-run was often not yet gone there: its pipe closes before the kernel has made it a zombie, and the
        file stayed unfinished until the next start-up.)"""
        spec, end = self.spec, self._ended
        if spec is None or end is None or not self.service_lost:
            return
        deadline = time.monotonic() + wait
        while process_alive(spec.service_pid):
            if time.monotonic() >= deadline:
                return
            time.sleep(0.01)
        with self._finish_lock:
            _finish_orphaned_file(Path(spec.path), end)

    def _close_hardware(self) -> None:
        hw, self.hw = self.hw, None
        if hw is not None:
            try:
                hw.close()
            except Exception:  # noqa: BLE001 - closing a lost link must not stop the next run
                pass

    # -- the sender and the watchdog ------------------------------------------------------------------
    def _send_out(self) -> None:
        while True:
            item = self.out.get()
            if item is None:
                return
            try:
                self.conn.send(item)
            except (OSError, ValueError):
                return               # the service is gone: the watchdog ends the run

    def _watch(self) -> None:
        while True:
            time.sleep(WATCH_PERIOD)
            spec = self.spec
            dead = spec is not None and not process_alive(spec.service_pid)
            if dead or self.ring.heartbeat_age() > self.heartbeat_timeout:
                self._service_gone("the service died" if dead else
                                   f"the service has not answered for {self.ring.heartbeat_age():.2f} s")
                if dead:
                    self._finish_if_orphaned()
                    return
            else:
                self.service_lost = False

    def _service_gone(self, why: str) -> None:
        """Motors off now and the run ended; nobody could stop it otherwise."""
        if not self.running or self.service_lost:
            return
        self.service_lost = True
        if self.hw is not None:
            self.hw.motors_off()
        if self.step is not None:
            self.step.stop("service_lost", f"{why}: the loop turned the motors off and ended the run")

    def on_signal(self, signum: int, _frame: Any) -> None:
        """SIGTERM or SIGHUP to this process (a service manager's stop to the whole group, a closed terminal): the
        motors off and the run ended ``shutdown``, as the service ends it, whichever of the two hears it first;
        then this process ends.  On a thread: the handler interrupts the main thread wherever it is."""
        name = signal.Signals(signum).name
        threading.Thread(target=self._leave, args=(name,), name="loop-leave", daemon=True).start()

    def _leave(self, name: str) -> None:
        if self._leaving:
            return
        self._leaving = True
        if self.hw is not None:
            self.hw.motors_off()                 # first, whatever comes after
        if self.step is not None and self.running:
            self.step.stop("shutdown", f"{name} reached the loop's process: it turned the motors off and ended the "
                                       "run")
        self._wait_for_the_run()
        self._close_hardware()
        if self.spec is not None and self._ended is not None and not process_alive(self.spec.service_pid):
            with self._finish_lock:              # the service went first: no recorder is left to finish it
                _finish_orphaned_file(Path(self.spec.path), self._ended)
        self.out.put(None)                       # everything queued before it (the run's end) is sent first
        if self._sender is not None:
            self._sender.join(2.0)
        os._exit(0)

    def _wait_for_the_run(self) -> None:
        if self.scheduler is not None and self.scheduler.thread.is_alive():
            self.scheduler.thread.join(10)

    def _halt(self) -> None:
        if self.step is not None:
            self.step.stop("shutdown", "the service is shutting down")
        self._wait_for_the_run()
        self._close_hardware()
        self.out.put(None)


def _finish_orphaned_file(path: Path, end: LoopEnd) -> None:
    """The service died mid-run: its recorder is gone, so finish the file here (what it had flushed)."""
    from ..records.mcap_files import RepairFailed, is_complete, repair
    if not path.exists() or is_complete(path):
        return
    try:
        repair(path, {"crash": {"message": f"the service died during the run; the loop ended it ({end.reason}: "
                                           f"{end.message}) and finished this file"}})
    except RepairFailed:
        pass                     # the next start-up repairs it


def main(conn: Any, ring_name: str, heartbeat_timeout: float) -> None:
    """The loop process's entry point (service/loop/process.py starts it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C reaches the service, which stops the run in order
    from sim.studies.warmup import warm_up
    warm_up()                                         # compiled code loaded before the first tick
    # every thread of this process at the loop's priority (the threads started after this inherit it): a
    # normal-priority thread (the watchdog, the sender) preempted by the busy service while it holds the
    # interpreter lock would hold up the loop thread behind it (measured: 7 missed deadlines in 60 s at T0 =
    # 2 ms under load).  After the warm-up, not before: at SCHED_FIFO its 0.6-0.7 s of CPU held a core from
    # every other thread of the machine
    raise_priority()
    ring = SampleRing.attach(ring_name)
    worker = LoopWorker(conn, ring, heartbeat_timeout)
    for sig in (signal.SIGTERM, signal.SIGHUP):       # their default would end it with the motors as they were
        signal.signal(sig, worker.on_signal)
    worker.serve()
