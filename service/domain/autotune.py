"""Auto-tune jobs (POST /api/tune): sim/studies/autotune.py's search in the background, its chunks on Dask.

One job at a time, between runs (it takes every core; a run's loop must keep its deadlines): a run cannot start
while one computes, and a job cannot start during a run.  The job publishes its progress on the WebSocket
("tune" messages: a chunk finished, a batch of candidates evaluated, the end) and keeps its result; a cancel
is seen within one chunk.  Applying a candidate is a design applied through the one path of every change
(service/domain/tuning.py: checked, journaled as source "tune", undone by POST /api/controller/undo).
"""
from __future__ import annotations

import itertools
import math
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from sim.errors import SimError
from sim.kinds.control_law import DesignSpec, LoopContext
from sim.physics.profile import RobotProfile
from sim.studies.autotune import Candidate, Progress, TuneResult, TuneSettings, tune
from sim.studies.robustness import chunks

from ..errors import Conflict, NotFound, Unprocessable
from ..telemetry import TelemetryHub
from .cluster import SharedCluster

PROGRESS_PERIOD = 0.2          # s: at most five chunk messages a second


@dataclass
class TuneJob:
    id: str
    settings: TuneSettings
    started: float
    state: str = "running"                 # running | done | cancelled | failed
    error: str | None = None
    done: int = 0                          # candidates evaluated
    chunks_done: int = 0
    chunks_total: int = 0
    result: TuneResult | None = None
    finished: float | None = None
    cancel: threading.Event = field(default_factory=threading.Event, repr=False)
    chunks_base: int = 0                   # chunks of the candidates evaluated before this batch
    _last_push: float = 0.0

    def as_dict(self, full: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {"id": self.id, "state": self.state, "error": self.error,
                               "settings": self.settings.as_dict(), "started": self.started,
                               "finished": self.finished, "candidates_done": self.done,
                               "candidates_total": self.settings.candidates, "chunks_done": self.chunks_done,
                               "chunks_total": self.chunks_total}
        if self.result is not None:
            if full:
                out["result"] = self.result.as_dict()
            best = self.result.best(1)
            out["best"] = best[0].as_dict() if best else None
        return out


class TuneJobs:
    def __init__(self, hub: TelemetryHub, dask: str | None, lock: threading.RLock,
                 active_run: Callable[[], str | None], profile: Callable[[], RobotProfile],
                 context: Callable[[], LoopContext]) -> None:
        """``dask``: the scheduler's address (``--dask``), or None for local workers (service/domain/cluster.py: the
        cluster is started on first use and kept); ``lock``: the service's,
        which orders a job's start with a run's; ``active_run``: the id of the run in progress, or None;
        ``profile`` and ``context``: the live robot profile and loop a job is sized for."""
        self.hub, self._cluster, self._service_lock = hub, SharedCluster(dask), lock
        self._active_run, self._profile, self._context = active_run, profile, context
        self.jobs: dict[str, TuneJob] = {}
        self._ids = itertools.count(1)
        self._lock = threading.Lock()

    @property
    def running(self) -> TuneJob | None:
        with self._lock:
            return next((j for j in self.jobs.values() if j.state == "running"), None)

    def check_no_job(self, what: str) -> None:
        job = self.running
        if job is not None:
            raise Conflict(f"{what} must wait: auto-tune job {job.id} is computing on every core "
                           f"(cancel it: DELETE /api/tune/{job.id})")

    def start(self, settings: TuneSettings) -> TuneJob:
        """A job on the live profile and loop, unless a run is active or another job computes (Conflict)."""
        with self._service_lock:
            return self._start(settings, self._profile(), self._context())

    def _start(self, settings: TuneSettings, profile: RobotProfile, ctx: LoopContext) -> TuneJob:
        try:
            settings.checked()
        except SimError as exc:
            raise Unprocessable(exc.field, exc.message) from None
        if ctx.params is None or ctx.fidelity != "nxt":
            raise Conflict("auto-tune designs the balancing controller for the NXT physics; the plant is "
                           f"{ctx.fidelity} (PUT /api/plant with fidelity nxt, or an NXT plant)")
        run = self._active_run()
        if run is not None:
            raise Conflict(f"auto-tune takes every core, and run {run} needs one to keep its deadlines: stop the run "
                           f"first")
        p = ctx.params
        settings = settings.for_profile(profile)
        with self._lock:
            if any(j.state == "running" for j in self.jobs.values()):
                raise Conflict("an auto-tune job is already running (one at a time)")
            job = TuneJob(f"tune-{next(self._ids)}", settings, time.time())
            job.chunks_total = settings.candidates * len(chunks(settings.runs, settings.seed))
            self.jobs[job.id] = job
        threading.Thread(target=self._run, args=(job, p), name=f"tune {job.id}", daemon=True).start()
        self._publish(job, "started")
        return job

    def _run(self, job: TuneJob, p: Any) -> None:
        s = job.settings
        try:
            cluster = self._cluster()

            def chunk_done(done: int, total: int) -> None:
                job.chunks_done = job.chunks_base + done
                now = time.monotonic()
                if now - job._last_push >= PROGRESS_PERIOD:
                    job._last_push = now
                    self._publish(job, "chunk")

            estimator = cluster.estimator(s.runs, s.duration, s.spread, s.seed, p, chunk_done, job.cancel.is_set)

            def evaluated(pr: Progress) -> None:
                job.done = pr.done
                job.chunks_base = job.chunks_done
                self._publish(job, "candidates", pr.latest, pr.best)

            job.result = tune(p, s, estimator, evaluated, job.cancel.is_set)
            job.state = "cancelled" if job.result.cancelled else "done"
        except Exception as exc:  # noqa: BLE001 - a job's failure is its own, told to its clients
            job.state, job.error = "failed", f"{type(exc).__name__}: {exc}"
            traceback.print_exc()
        job.finished = time.time()
        self._publish(job, "finished")

    def _publish(self, job: TuneJob, event: str, latest: list[Candidate] | None = None,
                 best: Candidate | None = None) -> None:
        msg = {"job": job.id, "event": event, "state": job.state, "candidates_done": job.done,
               "candidates_total": job.settings.candidates, "chunks_done": job.chunks_done,
               "chunks_total": job.chunks_total, "error": job.error}
        if latest is not None:
            msg["latest"] = [c.as_dict() for c in latest]
        if best is not None:
            msg["best"] = best.as_dict()
        if event == "finished" and job.result is not None:
            msg["result"] = job.result.as_dict(best=10)
        self.hub.publish("tune", msg)

    def get(self, job_id: str) -> TuneJob:
        job = self.jobs.get(job_id)
        if job is None:
            raise NotFound(f"no auto-tune job {job_id!r}")
        return job

    def cancel(self, job_id: str) -> TuneJob:
        job = self.get(job_id)
        job.cancel.set()
        return job

    def candidate(self, job_id: str, number: int) -> tuple[TuneJob, Candidate]:
        job = self.get(job_id)
        if job.result is None:
            raise Conflict(f"auto-tune job {job_id} has no result yet (state {job.state})")
        for c in job.result.candidates:
            if c.number == number:
                if not math.isfinite(c.cost):
                    raise Unprocessable("candidate", f"candidate {number} has no design to apply ({c.error})")
                return job, c
        raise Unprocessable("candidate", f"job {job_id} has candidates 0 to {len(job.result.candidates) - 1}; "
                                         f"got {number}")

    def spec_of(self, job: TuneJob, c: Candidate) -> DesignSpec:
        return DesignSpec(kind="balance", sample_time=c.sample_time, delay=job.settings.delay,
                          weights=dict(c.weights), r=c.r)

    def close(self) -> None:
        for job in self.jobs.values():
            job.cancel.set()
        self._cluster.close()
