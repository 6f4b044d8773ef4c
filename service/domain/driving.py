"""Driving the robot while it balances: commands from REST, the dashboard and Foxglove's Teleop panel, checked once.

A command is a forward speed (m/s) and a turn rate (rad/s, > 0 turns left).  It is checked here (finite, within
the limits), refused with the reason when nothing can drive (no run, an identification experiment, a law
with no wheel loop: the paper's PID) and otherwise sent to the run's loop, which takes the newest at its next
sample (sim/control/drive.py turns it into references).  Nothing here waits for the core's lock: a stick sends tens of
commands a second and a bring-up may hold that lock for seconds.

The dead-man rule lives in the loop: a command is in force for ``deadman`` s after the sample it arrived at,
then the references return smoothly to zero; a client that is gone (a closed tab, a lost WebSocket or
Foxglove connection) sends nothing, so its last command lapses the same way.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from sim.control.drive import DriveLimits, check_command
from sim.errors import ParameterError
from sim.kinds.control_law import ControlLaw

from ..errors import Conflict
from ..hardware import HardwareError
from ..runs import RunManager

SOURCES = ("rest", "dashboard", "gamepad", "foxglove")


class Driving:
    def __init__(self, runs: RunManager, live_law: Callable[[], ControlLaw], limits: DriveLimits) -> None:
        self.runs, self.live_law = runs, live_law
        self.limits = limits
        runs.drive_limits = limits
        self.last: dict[str, Any] | None = None       # the last command accepted: for status and the dashboard
        self.commands = 0
        self._lock = threading.Lock()

    def command(self, speed: object, turn: object, source: str = "rest") -> dict[str, Any]:
        """Check and send one command; ParameterError (422) for a bad field, Conflict (409) when nothing can
        drive now.  A refused command changes nothing: the robot goes on as it was."""
        if source not in SOURCES:
            raise ParameterError("source", f"must be one of {', '.join(SOURCES)}; got {source!r}")
        v, w = check_command(speed, turn, self.limits)
        run = self.runs.active
        if run is None or run.status != "running":
            raise Conflict("a drive command needs an active run: start one (POST /api/runs) first")
        if run.request.excitation is not None:
            raise Conflict("an identification experiment is running: its excitation is the robot's command; "
                           "drive after it ends")
        law = self.live_law()
        if law.drive is None:
            raise Conflict(f"the live controller (kind {law.kind}) has no wheel loop to drive with: the paper's "
                           "PID holds the body angle only; design the balancing controller (kind balance) on an "
                           "NXT plant to drive")
        try:
            run.drive(v, w)
        except HardwareError as exc:                 # the run is between its start and its loop, or ending
            raise Conflict(f"the run cannot take a drive command now: {exc}") from exc
        with self._lock:
            self.commands += 1
            self.last = {"speed": v, "turn": w, "source": source, "run": run.id, "at": time.time()}
        return {"speed": v, "turn": w, "source": source, "run": run.id, "deadman": self.limits.deadman,
                "limits": self.limits.as_dict()}

    def set_deadman(self, seconds: object) -> dict[str, Any]:
        """A new dead-man time for the run in progress and the next ones (checked as DriveLimits checks it: a
        ParameterError names the field and the limit, and nothing changes)."""
        limits = self.limits.with_deadman(seconds)
        self.limits = limits
        self.runs.drive_limits = limits
        run = self.runs.active
        if run is not None:
            run.set_drive_limits(limits)
        return self.status()

    def status(self) -> dict[str, Any]:
        law = self.live_law()
        with self._lock:
            last = dict(self.last) if self.last is not None else None
        if last is not None:
            last["age"] = time.time() - last.pop("at")
        run = self.runs.active
        return {"available": law.drive is not None, "kind": law.kind, "limits": self.limits.as_dict(),
                "deadman": self.limits.deadman, "last_command": last, "commands": self.commands,
                "run": run.id if run is not None else None,
                "yaw_loop": law.drive.as_dict() if law.drive is not None else None}
