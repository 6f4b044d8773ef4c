"""The service facade: the one lock and the one place of policy (what spans parts: a run's start with its plant and
law, a plant change, stopping, status, shutdown) over parts with one job each, which the front ends reach where
the facade would only pass through: ``plant``, ``link``, ``robot``, ``robot_setup``, ``tuner``, ``designs``,
``replays``, ``autotune``, ``driving``, ``setup``, ``runs``,
``store``.  Framework-free (tests/test_architecture.py checks it)."""
from __future__ import annotations

import gc
import os
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from sim.control.drive import DriveLimits
from sim.kinds.control_law import ControlLaw, LoopContext
from sim.studies.warmup import warm_up

from ..errors import Unprocessable
from ..hardware import FaultSpec, PlantConfig
from ..hardware.realtime import CPU_WAKE_SETTING, cpu_wake_limit
from ..loop.process import LoopProcess
from ..records import RunInfo, RunRequest
from ..runs import RunManager, RunStore
from ..settings import Settings
from ..telemetry import TelemetryHub
from . import commissioning, replay
from .autotune import TuneJobs
from .designs import Designs
from .driving import Driving
from .link_watch import LinkWatch
from .modeling import Modeling
from .plant import PlantOwner
from .robot import RobotOwner
from .robot_setup import RobotSetup
from .setup_job import SetupJobs
from .setup_runner import SetupRunner
from .tuning import Tuner


class ServiceCore:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        cpu_wake_limit(os.environ.get(CPU_WAKE_SETTING, "0"))   # the loop reads it at each run: wrong -> no start
        if settings.loop == "process":
            LoopProcess.start_forkserver()   # its preload runs beside the loading below (answers ~0.3 s sooner)
        warm_up()                        # compiled plant and law code loaded (0.3 s) before any run's first tick
        import control  # noqa: F401  (2.4 s: now, not inside the first request that designs, past a client's timeout)
        self.lock = threading.RLock()    # orders what spans parts: a start with its plant and gains, a plant change
        self.store, self.hub = RunStore(settings.runs_dir), TelemetryHub()
        self.hub.status_provider = self.status
        self.runs = RunManager(self.store, self.hub, settings.shadow, loop_process=settings.loop == "process")
        self.runs.on_finished = lambda _session: self.publish_status()
        self.robot = RobotOwner(settings.robot_profile(), settings.robot_file)
        self.rehearsal = settings.rehearsal_robot()          # the emulated brick's hidden robot, if any
        config = PlantConfig(kind=settings.plant, fidelity=settings.fidelity if settings.plant == "sim" else "nxt",
                             profile=self.robot.profile, rehearsal=self.rehearsal, brick=settings.brick)
        self.plant = PlantOwner(config, FaultSpec.parse(settings.faults), self.runs.loop_process is not None)
        self.runs.loop_place = lambda: self.plant.loop_place(self.runs.loop_process)
        self.tuner = Tuner.for_plant(self.context(), self.runs, self.hub, self.context)
        self.extras: dict[str, Callable[[], Any]] = {}         # more status: name -> what to show
        self.store.rebuild_index()
        self.autotune = TuneJobs(self.hub, settings.dask, self.lock,
                                 lambda: self.runs.active.id if self.runs.active else None, lambda: self.robot.profile,
                                 self.context)
        self.modeling = Modeling()
        self.designs = Designs(self.modeling, self.tuner, self.plant, self.autotune, self.context,
                               lambda: self.runs.active is not None)
        self.driving = Driving(self.runs, lambda: self.tuner.law, DriveLimits(deadman=settings.drive_deadman))
        # the brick between runs: found, kept awake, its battery read, its diagnosis kept (domain/link_watch.py)
        self.link = LinkWatch(self.plant, self.lock, lambda: self.runs.active is None and not self.runs.closing
                              and self.robot_setup.busy is None, lambda: self.tuner.law.sample_time,
                              self.publish_status)
        self.replays = replay.Replays(self.lock, self.runs, self.plant, self.tuner, self.modeling, self.autotune)
        self.robot_setup = RobotSetup(self.lock, self.runs, self.robot, self.plant, self.link,
                                      self.store, lambda: self.tuner.law.sample_time,
                                      self._replace_plant, self.publish_status, self.designs.redesign)
        self.setup = SetupJobs(SetupRunner(self), lambda: set(self.robot.profile.bring_up.done),
                               lambda job: self.hub.publish("setup", job), lambda: self.runs.estops, self._check_setup)
        self.link.start()
        # the start-up heap (the app, numpy, control, the compiled kernels: ~240,000 objects) out of the
        # collector's reach: a full collection of it holds the GIL 0.15-0.33 s on this machine, longer on a
        # loaded CI host, which stalled the heartbeat the loop's process watches past its 0.5 s and ended a
        # run "service_lost"
        gc.collect()
        gc.freeze()

    def _check_setup(self) -> None:
        if self.plant.config.kind == "sim":
            raise Unprocessable("plant", "the setup is for a robot: it needs an NXT (--plant emulated or nxt; "
                                         "PUT /api/plant)")
        self.runs.check_idle("the setup")

    def context(self) -> LoopContext:
        """The loop a law would run in now: the plant's model and the delay measured on it."""
        return self.plant.config.loop_context(self.runs.measured_delay)

    def set_plant(self, config: PlantConfig) -> dict[str, Any]:
        """A new plant starts with its own default controller (the tuner's policy).  Its profile (the live one,
        or the one its ``robot`` settings imply) becomes the live profile, journaled as a change of it."""
        with self.lock:
            self.runs.check_idle("the plant can be changed")
            before = self.robot.profile
            self._replace_plant(replace(config, rehearsal=self.rehearsal if config.kind == "emulated" else None,
                                        brick=self.settings.brick))
            if config.profile is not before:
                self.robot.save(config.profile)
                self.robot.record(before, config.profile, "plant", "PUT /api/plant robot settings")
        return self.plant.info()

    def _replace_plant(self, config: PlantConfig) -> None:
        before = (self.plant.config.model, self.plant.config.robot, self.plant.config.kind)
        if self.plant.replace(config):
            self.tuner.plant_changed(self.context(), robot_changed=(config.model, config.robot) != before[:2])
            if config.kind != before[2]:
                self.link.diagnosis = None           # another brick, or none: looked at anew

    def set_faults(self, spec: FaultSpec) -> dict[str, Any]:
        with self.lock:
            return self.plant.set_faults(spec, self.runs.active is not None, self.runs.publish_event)

    def start_run(self, request: RunRequest, plant: PlantConfig | None = None,
                  law: tuple[ControlLaw, bool] | None = None) -> RunInfo:
        """Start a run, optionally on another plant and with another law (as PUT /api/plant and
        PUT /api/controller would), all checked before anything changes."""
        with self.lock:
            self.runs.check_startable()
            self.autotune.check_no_job("a run")
            self.robot_setup.check_not_busy("a run")
            target = plant or self.plant.config
            if plant is not None:
                plant.validate()
            if law is not None:
                self.tuner.check(law[0], target.loop_context(self.runs.measured_delay), law[1])
            self.runs.check_request(request, target, (law[0] if law else self.tuner.law).sample_time)
            commissioning.refuse_failed(target)
            if request.realtime:
                self.link.check_ready(target)
            commissioning.refuse_unwired(target, request)
            if plant is not None:                      # everything checked: now change what was asked for
                self.set_plant(plant)
            if law is not None:
                self.tuner.change(law[0], "put", law[1])
            hw = self.plant.hardware_for(self.tuner.law.sample_time)
            if self.runs.loop_process is not None and request.realtime:
                self.link.hand_over()                  # the loop's process claims the brick: this one lets go
            return self.runs.start(request, hw, self.plant.config, self.context(), self.tuner.law,
                                   self.tuner.u_limit, self.tuner.applied_at)

    def stop_run(self, run_id: str) -> RunInfo:
        return self.runs.stop(run_id, hw=self.plant.hardware)

    def emergency_stop(self) -> dict[str, Any]:
        """Never waits for a lock: motors off from the caller's thread first (service/runs/manager.py)."""
        return self.runs.emergency_stop(self.plant.hardware)

    def disturb(self, phi_dot_change: float) -> dict[str, Any]:
        return self.runs.push(self.plant.hardware, phi_dot_change)

    def status(self) -> dict[str, Any]:
        runs = self.runs.status()
        runs["loop"].update(self.plant.brick_info())
        return {"plant": self.link.plant_info(), **runs, "controller": self.tuner.as_dict(),
                "clients": len(self.hub.clients), **{name: show() for name, show in self.extras.items()}}

    def publish_status(self) -> None:
        self.hub.publish("status", self.status())

    def shutdown(self, timeout: float = 5.0) -> None:
        """Motors off, the run ended and its file finished (within ``timeout``), no new run after."""
        if self.setup.running():
            self.setup.cancel()
        self.runs.shutdown(self.plant.hardware, timeout)
        self.link.stop()
        self.plant.leave()
        self.modeling.close()
        self.autotune.close()
