"""The guided setup as a background job: a new robot to a known one, step by step (setup_steps.py says what each
step asks of the person).

One job at a time, on a thread of its own: each step waits for the person (``continue``: they did what it asks;
the emulated brick's person does it when told), runs with its progress on the WebSocket (``setup`` messages),
shows what it found, and can be repeated or skipped, unless a later step needs it and it never passed.
Nothing holds the service's lock for longer than a check: the steps drive the brick one telegram at a time
(commissioning.py) or through a run the loop owns.  An emergency stop ends the step at its next telegram
(motors off at once by the stop itself), the job with it, the profile unchanged by that step; ``cancel``
likewise.  Each step that passes is recorded in the profile (``bring_up.done``).
"""
from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..errors import Conflict, Unprocessable
from .setup_steps import BY_NAME, INPUT_LIMITS, STEPS, StepSpec

PROGRESS_EVERY = 0.25          # s between progress messages of a running step


class Cancelled(Exception):
    """The step ended by a cancel or an emergency stop."""


@dataclass
class StepState:
    spec: StepSpec
    state: str = "pending"            # pending | waiting | running | passed | failed | skipped
    found: dict[str, Any] | None = None
    message: str = ""
    progress: float = 0.0
    prompt: str = ""                  # what to do now, while running (TILT NOW, LET GO)
    started: float | None = None
    seconds: float | None = None      # how long it ran

    def as_dict(self) -> dict[str, Any]:
        s = self.spec
        return {"name": s.name, "title": s.title, "instructions": s.instructions, "drawing": s.drawing,
                "needs": list(s.needs), "inputs": s.inputs, "state": self.state, "found": self.found,
                "message": self.message, "progress": round(self.progress, 3), "prompt": self.prompt,
                "seconds": self.seconds}


@dataclass
class SetupJob:
    id: str
    steps: list[StepState]
    state: str = "running"            # running | done | failed | cancelled
    message: str = ""
    index: int = 0
    started_at: float = field(default_factory=time.time)
    robot_seconds: float = 0.0        # s the robot was busy in steps
    version: int = 0                  # each snapshot's number (taken under the jobs' lock: higher is newer)

    def current(self) -> StepState | None:
        return self.steps[self.index] if self.state == "running" and self.index < len(self.steps) else None

    def as_dict(self) -> dict[str, Any]:
        cur = self.current()
        self.version += 1
        return {"id": self.id, "version": self.version, "state": self.state, "message": self.message,
                "steps": [s.as_dict() for s in self.steps], "current": cur.as_dict() if cur else None,
                "robot_seconds": round(self.robot_seconds, 1)}


class SetupJobs:
    """The setup job of the service.  ``run_step(name, inputs, ctx)`` does one step (the facade's parts behind
    it: setup_runner.py) and returns what it found; ``ctx`` gives it progress, prompts and the stop check."""

    def __init__(self, run_step: Callable[[str, dict[str, Any], StepContext], dict[str, Any]],
                 passed_before: Callable[[], set[str]], publish: Callable[[dict[str, Any]], None],
                 estops: Callable[[], int], check_plant: Callable[[], None]) -> None:
        self._run_step, self._passed_before, self._publish = run_step, passed_before, publish
        self._estops, self._check_plant = estops, check_plant
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._ids = itertools.count(1)
        self.job: SetupJob | None = None
        self._pending: tuple[str, dict[str, Any]] | None = None     # ("continue" | "skip", inputs)
        self._cancel = False
        self._thread: threading.Thread | None = None

    # -- the REST side --------------------------------------------------------------------------------------
    def start(self) -> dict[str, Any]:
        with self._lock:
            if self.job is not None and self.job.state == "running":
                raise Conflict(f"setup {self.job.id} is running: cancel it first (DELETE /api/robot/setup)")
        self._check_plant()
        with self._lock:
            job = SetupJob(str(next(self._ids)), [StepState(spec) for spec in STEPS])
            job.steps[0].state = "waiting"
            self.job, self._pending, self._cancel = job, None, False
            self._thread = threading.Thread(target=self._run, args=(job,), name=f"setup-{job.id}", daemon=True)
            self._thread.start()
            out = job.as_dict()
        self._publish(out)
        return out

    def get(self) -> dict[str, Any]:
        """The job; before any: state "none" and the steps it would take (what each asks, to read first)."""
        with self._lock:
            if self.job is None:
                return {"id": None, "state": "none", "message": "not started (POST /api/robot/setup)",
                        "steps": [StepState(spec).as_dict() for spec in STEPS], "current": None,
                        "robot_seconds": 0.0}
            return self.job.as_dict()

    def proceed(self, inputs: dict[str, Any] | None = None, step: str | None = None) -> dict[str, Any]:
        """``continue``: the person did what the waiting step asks (or its failure is to be tried again);
        ``step``: go back to an earlier step and do it again."""
        with self._lock:
            job = self._running_job()
            if step is not None:
                if step not in BY_NAME:
                    raise Unprocessable("step", f"must be one of {', '.join(BY_NAME)}; got {step!r}")
                target = next(i for i, s in enumerate(job.steps) if s.spec.name == step)
                if job.steps[job.index].state == "running":
                    raise Conflict(f"step {job.steps[job.index].spec.name} is running; wait for it or cancel")
                if target > job.index:
                    raise Unprocessable("step", f"{step} comes later: skip or do the steps before it")
                job.steps[job.index].state = "pending" if job.steps[job.index].state == "waiting" else \
                    job.steps[job.index].state
                job.index = target
            cur = job.steps[job.index]
            if cur.state == "running" or self._pending is not None:
                raise Conflict(f"step {cur.spec.name} is already running")
            values = _checked_inputs(cur.spec, inputs or {})
            cur.state = "waiting"
            self._pending = ("continue", values)
            self._wake.notify_all()
            return job.as_dict()

    def skip(self) -> dict[str, Any]:
        with self._lock:
            job = self._running_job()
            cur = job.steps[job.index]
            if cur.state == "running" or self._pending is not None:
                raise Conflict(f"step {cur.spec.name} is running: it cannot be skipped now")
            needed_by = [s.spec.name for s in job.steps[job.index + 1:]
                         if cur.spec.name in s.spec.needs and s.state != "skipped"]
            if needed_by and cur.spec.name not in self._passed_before() and cur.state != "passed":
                raise Conflict(f"{cur.spec.name} cannot be skipped: {', '.join(needed_by)} need(s) it, and it has "
                               f"not passed on this robot")
            self._pending = ("skip", {})
            self._wake.notify_all()
            return job.as_dict()

    def cancel(self) -> dict[str, Any]:
        """Ends the job (a running step at its next telegram, motors off)."""
        with self._lock:
            job = self.job
            if job is None or job.state != "running":
                raise Conflict("no setup is running")
            self._cancel = True
            self._wake.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        return self.get()

    def running(self) -> bool:
        with self._lock:
            return self.job is not None and self.job.state == "running"

    def busy_step(self) -> str | None:
        """The step now driving the robot, if any (a run or a change of the robot must wait for it)."""
        with self._lock:
            cur = self.job.current() if self.job else None
            return cur.spec.name if cur is not None and cur.state == "running" else None

    def _running_job(self) -> SetupJob:
        job = self.job
        if job is None or job.state != "running":
            raise Conflict("no setup is running: start one (POST /api/robot/setup)")
        return job

    # -- the job's thread ---------------------------------------------------------------------------------
    def _run(self, job: SetupJob) -> None:
        while True:
            with self._lock:
                while self._pending is None and not self._cancel:
                    self._wake.wait()
                if self._cancel:
                    self._end(job, "cancelled", "cancelled")
                    return
                action, inputs = self._pending or ("continue", {})
                cur = job.steps[job.index]
                if action == "skip":
                    cur.state, cur.message = "skipped", "skipped"
                    self._pending = None
                    self._next(job)
                    if job.state != "running":
                        return
                    continue
                missing = [n for n in cur.spec.needs if not self._has_passed(job, n)]
                if missing:
                    cur.state, cur.message = "failed", f"needs {', '.join(missing)} first (do it, or go back to it)"
                    self._pending = None
                    out = job.as_dict()
                    self._publish_unlocked(out)
                    continue
                cur.state, cur.message, cur.progress, cur.prompt, cur.found = "running", "", 0.0, "", None
                cur.started = time.monotonic()
                estops = self._estops()
                self._pending = None
                out = job.as_dict()
            self._publish(out)
            ctx = StepContext(self, job, cur, estops)
            try:
                found = self._run_step(cur.spec.name, inputs, ctx)
                outcome, message = ("failed", found.pop("failed")) if found.get("failed") else ("passed", "")
            except Exception as exc:  # noqa: BLE001 - a step's failure is the person's to read and retry
                if isinstance(exc, Cancelled) or ctx.stopped():
                    reason = str(exc) if isinstance(exc, Cancelled) else ctx.stop_reason()
                    with self._lock:
                        cur.state, cur.message, cur.prompt = "failed", reason, ""
                        self._end(job, "cancelled", f"{reason} during {cur.spec.name}: the step ended, motors off, "
                                                    f"the profile unchanged by it")
                    return
                found, outcome, message = None, "failed", getattr(exc, "message", None) or str(exc)
            with self._lock:
                cur.state, cur.found, cur.message, cur.prompt = outcome, found, message, ""
                cur.progress = 1.0 if outcome == "passed" else cur.progress
                cur.seconds = round(time.monotonic() - (cur.started or time.monotonic()), 2)
                job.robot_seconds += cur.spec.robot_seconds and cur.seconds or 0.0
                if self._cancel:
                    self._end(job, "cancelled", "cancelled")
                    return
                if outcome == "passed":
                    self._next(job)
                    if job.state != "running":
                        return
                out = job.as_dict()
            self._publish(out)

    def _has_passed(self, job: SetupJob, name: str) -> bool:
        step = next(s for s in job.steps if s.spec.name == name)
        return step.state == "passed" or name in self._passed_before()

    def _next(self, job: SetupJob) -> None:
        """(lock held) the next step waits; after the last the job is done."""
        job.index += 1
        if job.index >= len(job.steps):
            passed = [s.spec.name for s in job.steps if s.state == "passed"]
            self._end(job, "done", f"done: {len(passed)} steps passed, "
                                   f"{sum(s.state == 'skipped' for s in job.steps)} skipped")
            return
        job.steps[job.index].state = "waiting"
        self._publish_unlocked(job.as_dict())

    def _end(self, job: SetupJob, state: str, message: str) -> None:
        job.state, job.message = state, message
        for s in job.steps:
            if s.state in ("waiting", "running"):
                s.state = "pending" if s.state == "waiting" else "failed"
        self._publish_unlocked(job.as_dict())

    def _publish_unlocked(self, out: dict[str, Any]) -> None:
        # the hub only queues (service/telemetry/hub.py): safe under our lock
        self._publish(out)


class StepContext:
    """What a running step may tell the person and ask the job: progress, a prompt, whether to stop."""

    def __init__(self, jobs: SetupJobs, job: SetupJob, step: StepState, estops: int) -> None:
        self._jobs, self._job, self._step, self._estops = jobs, job, step, estops
        self._last = 0.0

    def stopped(self) -> bool:
        return self._jobs._cancel or self._jobs._estops() != self._estops

    def check(self) -> None:
        if self._jobs._estops() != self._estops:
            raise Cancelled("an emergency stop")
        if self._jobs._cancel:
            raise Cancelled("cancelled")

    def stop_reason(self) -> str:
        return "an emergency stop" if self._jobs._estops() != self._estops else "cancelled"

    def progress(self, fraction: float, prompt: str | None = None) -> None:
        now = time.monotonic()
        changed = prompt is not None and prompt != self._step.prompt
        self._step.progress = max(0.0, min(1.0, float(fraction))) if math.isfinite(fraction) else 0.0
        if prompt is not None:
            self._step.prompt = prompt
        if changed or now - self._last >= PROGRESS_EVERY:
            self._last = now
            with self._jobs._lock:
                out = self._job.as_dict()
            self._jobs._publish(out)


def _checked_inputs(spec: StepSpec, inputs: dict[str, Any]) -> dict[str, float]:
    """The step's inputs, each a number within its limits (a 422 naming it otherwise); unknown ones refused."""
    out: dict[str, float] = {}
    for name, value in inputs.items():
        if name not in spec.inputs:
            raise Unprocessable(f"inputs.{name}", f"{spec.name} takes {', '.join(spec.inputs) or 'no inputs'}")
        lo, hi = INPUT_LIMITS[name]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
                or not lo <= value <= hi:
            raise Unprocessable(f"inputs.{name}", f"must be a number within {lo}-{hi}; got {value!r}")
        out[name] = float(value)
    return out


__all__ = ["Cancelled", "SetupJobs", "StepContext"]
