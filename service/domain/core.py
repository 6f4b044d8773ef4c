"""The service facade: one object the front ends (REST, Foxglove, tests) call, over parts with one job each.

- ``plant`` (plant.py): the one plant, its hardware and faults.
- ``tuner`` (tuning.py): the live controller, one commit path and one acceptance check for every kind.
- ``runs`` (service/runs/manager.py): the active run: start, stop, emergency stop, push, measured delay.
- ``modeling`` (modeling.py): model view, designs, previews, robustness; owns the compute pool.
- ``store`` (service/runs/store.py): the recorded runs and every query on them.
Framework-free: nothing here knows HTTP (tests/test_architecture.py checks it).
"""
from __future__ import annotations

import os
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from nxt_link import usb_host
from sim.autotune import TuneSettings
from sim.control_law import ControlLaw, DesignSpec, LoopContext
from sim.drive import DriveLimits
from sim.excitation import Excitation
from sim.params import table1
from sim.profile import Provenance, RobotProfile
from sim.robustness import Spread
from sim.warmup import warm_up

from .. import __version__
from ..errors import Conflict, Unprocessable
from ..hardware import FaultSpec, NxtHardware, PlantConfig, make_hardware
from ..hardware.doctor import bus_only, diagnose
from ..hardware.realtime import CPU_WAKE_SETTING, cpu_wake_limit
from ..records import RunInfo, RunRequest
from ..runs import RunManager, RunStore
from ..settings import Settings
from ..telemetry import TelemetryHub
from . import commissioning, replay
from .autotune import TuneJobs
from .compute_pool import ComputePool
from .driving import Driving
from .identification import Identification
from .link_watch import LinkWatch
from .modeling import Modeling, PreviewSpec, model_info
from .plant import PlantOwner
from .robot import RobotOwner
from .tuning import JournalEntry, Tuner


class ServiceCore:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        cpu_wake_limit(os.environ.get(CPU_WAKE_SETTING, "0"))   # the loop reads it at each run: wrong -> no start
        warm_up()                        # compiled plant and law code loaded (0.3 s) before any run's first tick
        # python-control (every design's LQR and pole placement) imported now, not inside the first request that
        # designs: its import takes 2.4 s here (scipy.signal, matplotlib), and a PUT /api/plant to an NXT plant
        # under the suite's load passed a client's 5 s timeout while it imported
        import control  # noqa: F401
        self.lock = threading.RLock()    # orders what spans parts: a start with its plant and gains, a plant change
        self.store, self.hub = RunStore(settings.runs_dir), TelemetryHub()
        self.hub.status_provider = self.status
        own_process = settings.loop == "process"         # the loop's, and the emulated brick's
        self.runs = RunManager(self.store, self.hub, settings.shadow, loop_process=own_process)
        self.runs.on_finished = lambda _session: self.hub.publish("status", self.status())
        fidelity = settings.fidelity if settings.plant == "sim" else "nxt"
        profile = settings.robot_profile()
        self.robot = RobotOwner(profile, settings.robot_file)
        self.rehearsal = settings.rehearsal_robot()          # the emulated brick's hidden robot, if any
        self.plant = PlantOwner(PlantConfig(kind=settings.plant, fidelity=fidelity, robot=profile.physics_changes(),
                                            profile=profile, rehearsal=self.rehearsal, brick=settings.brick),
                                FaultSpec.parse(settings.faults), brick_process=own_process)
        self.runs.loop_place = lambda: self.plant.loop_place(self.runs.loop_process)
        self.tuner = Tuner.for_plant(self.context(), self.runs, self.hub, self.context)
        self.modeling = Modeling(ComputePool())
        self.extras: dict[str, Callable[[], Any]] = {}         # more status: name -> what to show
        self.store.rebuild_index()
        self.identification = Identification(self.store)
        self._cluster: Any = None
        self._cluster_lock = threading.Lock()
        self.autotune = TuneJobs(self.hub, self.cluster, self._why_no_tune)
        self.driving = Driving(self.runs, lambda: self.tuner.law, DriveLimits(deadman=settings.drive_deadman))
        # the brick between runs: found, kept awake, its battery read, its diagnosis kept (domain/link_watch.py)
        self.link = LinkWatch(self.plant, self.lock, lambda: self.runs.active is None and not self.runs.closing,
                              lambda: self.tuner.law.sample_time, lambda: self.hub.publish("status", self.status()))
        self.link.start()

    def context(self) -> LoopContext:
        """The loop a law would run in now: the plant's model and the delay measured on it."""
        return self.plant.config.loop_context(self.runs.measured_delay)

    # -- plant ----------------------------------------------------------------------------------
    def set_plant(self, config: PlantConfig) -> dict[str, Any]:
        """A new plant starts with its own default controller (the tuner's policy).  Its ``robot`` settings are
        the profile's physical parameters: the profile follows them (journaled as a change of the profile)."""
        with self.lock:
            self.runs.check_idle("the plant can be changed")
            before = self.robot.profile
            same = config.robot == before.physics_changes() or config.model == "published"   # (no physics there)
            profile = before if same else before.with_robot_settings(config.robot)
            config = replace(config, profile=profile, rehearsal=self.rehearsal if config.kind == "emulated" else None,
                             brick=self.settings.brick)
            self._replace_plant(config)
            if profile is not before:
                self.robot.save(profile)
                self.robot.record(before, profile, "plant", "PUT /api/plant robot settings")
        return self.plant.info()

    def _replace_plant(self, config: PlantConfig) -> None:
        before = (self.plant.config.model, self.plant.config.robot, self.plant.config.kind)
        if self.plant.replace(config):
            self.tuner.plant_changed(self.context(), robot_changed=(config.model, config.robot) != before[:2])
            if config.kind != before[2]:
                self.link.diagnosis = None           # another brick, or none: looked at anew

    def plant_info(self) -> dict[str, Any]:
        """The plant, and on an NXT plant what the link to the brick is (service/hardware/doctor.py's diagnosis)."""
        return {**self.plant.info(), "link": self.link.state()}

    def real_bus(self) -> dict[str, Any]:
        """Whether a real NXT is on USB (nothing opened), for a plant that is not the real NXT."""
        return bus_only(usb_host.system_backend()).as_dict()

    def check_link(self, target: PlantConfig) -> None:
        """A realtime run on an NXT plant starts only when the chain to the brick is whole: Conflict naming the
        problem, its cause and its fix otherwise (nothing changed)."""
        if target.kind == "sim":
            return
        if target.kind == self.plant.config.kind:
            d = self.link.fresh()
        elif target.kind == "nxt":                 # (a run asked for on another plant: its brick, looked at first)
            d = diagnose(usb_host.system_backend(), target.wiring, target.brick)
        else:
            return                                 # an emulated brick is started for the run: its start tells
        if not d.ready:
            raise Conflict(f"the NXT is not ready: {d.words()} (GET /api/plant has the whole diagnosis; `nxt-balance "
                           f"doctor` the same)")

    # -- the robot profile --------------------------------------------------------------------------
    def robot_info(self) -> dict[str, Any]:
        return self.robot.info()

    def change_robot(self, profile: RobotProfile, source: str, note: str) -> dict[str, Any]:
        """Make ``profile`` the live one: checked, saved to the profile file, the plant's model changed, journaled;
        nothing changes when any step before the last fails."""
        with self.lock:
            self.runs.check_idle("the robot profile can be changed")
            before = self.robot.profile
            config = replace(self.plant.config, robot=profile.physics_changes(), profile=profile)
            config.validate()
            self.robot.save(profile)
            self._replace_plant(config)
            entry = self.robot.record(before, profile, source, note)
        self.hub.publish("status", self.status())
        return {"profile": self.robot.info(), "change": entry.as_dict() if entry else None}

    def set_robot_parameters(self, changes: dict[str, Any], note: str = "", name: str | None = None) -> dict[str, Any]:
        profile = self.robot.profile.with_values(changes, Provenance("user", note or "PUT /api/robot"))
        if name is not None:
            profile = replace(profile, name=name)
        return self.change_robot(profile, "put", note or "PUT /api/robot")

    def undo_robot(self) -> dict[str, Any]:
        with self.lock:
            entry = self.robot.last_undoable()
            out = self.change_robot(entry.before, "undo", f"undo of change {entry.id} ({entry.source})")
            self.robot.undone()
            return out

    def fit_robot(self, run_ids: list[str]) -> dict[str, Any]:
        """Fit the profile to recorded experiments (kept under an id; the profile changes when applied).  Not
        during a run: a balancing fit takes both cores for seconds, the loop's (and the emulated brick's)."""
        self.runs.check_idle("a fit")
        return self.identification.fit(run_ids, self.robot.profile)

    def apply_fit(self, fit_id: str, redesign: bool = False) -> dict[str, Any]:
        """A fit's values into the profile (identified, with their runs and intervals; journaled, undoable),
        then, if asked, the controller redesigned on it."""
        profile = self.robot.profile
        for result in self.identification.get(fit_id):
            profile = result.applied_to(profile)
        out = self.change_robot(profile, "identified", f"fit {fit_id}")
        if redesign:
            out["redesign"] = self.redesign()
        return out

    def redesign(self) -> dict[str, Any]:
        """The balancer designed on the live profile and applied; beside it the paper's PID by pole placement on
        the reduced model the profile implies (applied on a simulated plant, shown on an NXT one)."""
        ctx = self.context()
        on_nxt = ctx.fidelity == "nxt"
        balance = self.design(DesignSpec(kind="balance", sample_time=0.01), apply=on_nxt, force=False)
        pid = self.design(DesignSpec(kind="pid", domain="discrete", sample_time=0.1, zeta=0.707, wn=5.0),
                          apply=not on_nxt, force=False)             # (the paper's T0, zeta and wn)
        return {"balance": balance, "pid": pid}

    def bring_up(self, step: str, robot_lying: bool = False, seconds: float = 5.0,
                 on_ready: Callable[[], None] = lambda: None) -> dict[str, Any]:
        """One step of the bring-up check (service/domain/commissioning.py), its findings into the profile's
        wiring and bring-up result (journaled); an emergency stop meanwhile ends it, motors off."""
        with self.lock:
            self.runs.check_idle("the bring-up check")
            kind = self.plant.config.kind
            if kind == "sim":
                raise Unprocessable("plant", "the bring-up check needs an NXT (--plant emulated or nxt)")
            problem = self.link.reachable_problem()
            if problem is not None:
                raise Conflict(f"the NXT cannot be reached: {problem.found}: {problem.cause} Fix: {problem.fix}")
            if step == "motors" and kind == "nxt" and not robot_lying:
                raise Unprocessable("robot_lying", "lay the robot on its back, wheels free, then say so with "
                                                   "robot_lying: true (each motor turns for a moment)")
            hw = self.plant.hardware_for(self.tuner.law.sample_time)
            assert isinstance(hw, NxtHardware)            # (the plant is an NXT: checked above)
            estops = self.runs.estops
            try:
                profile, found = commissioning.run_step(step, hw, self.robot.profile, seconds,
                                                        lambda: self.runs.estops != estops, on_ready)
            finally:
                self.plant.close_hardware()           # motors off; the link is the loop's again (a real NXT takes one)
            out = self.change_robot(profile, "bring_up", f"bring-up check: {step}")
            out["found"] = found
            return out

    def check_bring_up(self, config: PlantConfig) -> None:
        """A run on a robot whose bring-up check failed is refused, saying why (sim plants have no wiring)."""
        b = config.profile.bring_up
        if config.kind != "sim" and b.checked and not b.passed:
            raise Conflict("the robot failed its bring-up check: " + "; ".join(b.reasons)
                           + " (fix it and run the check again: POST /api/robot/bring-up)")

    def set_faults(self, spec: FaultSpec) -> dict[str, Any]:
        with self.lock:
            self.plant.set_faults(spec, running=self.runs.active is not None)
            self.runs.publish_event({"type": "faults", "message": f"faults injected: "
                                                                  f"{spec.model_dump(exclude_defaults=True)}"})
            return self.plant.get_faults()

    # -- model, design, preview -------------------------------------------------------------------
    def model_info(self) -> dict[str, Any]:
        return model_info(self.plant.config, self.tuner.law.sample_time)

    def design(self, spec: DesignSpec, apply: bool, force: bool) -> dict[str, Any]:
        out, law = self.modeling.design(spec, self.context())
        if apply:
            if law is None:
                raise Unprocessable("apply", "only a discrete design can drive the loop; use domain=discrete")
            out["applied"] = self.tuner.change(law, "design", force).as_dict()
        return out

    def preview(self, law: ControlLaw | None, spec: PreviewSpec) -> dict[str, Any]:
        """The live law (or ``law``) simulated offline; in the compute process while a run is active."""
        return self.modeling.preview(law or self.tuner.law, self.context(), spec, self.tuner.u_limit,
                                     isolate=self.runs.active is not None)

    def robustness(self, runs: int, duration: float, seed: int, candidate: DesignSpec | None = None,
                   spread: Spread | None = None) -> dict[str, Any]:
        ctx = self.context()
        law = self.modeling.candidate(candidate, ctx) if candidate is not None else self.tuner.law
        return self.modeling.robustness(law, ctx, runs, duration, seed, running=self.runs.active is not None,
                                        spread=spread)

    # -- auto-tune ------------------------------------------------------------------------------
    def cluster(self) -> Any:
        """The Dask cluster the tuner's chunks run on (service/domain/cluster.py): ``--dask ADDRESS``'s scheduler, or a
        LocalCluster of one worker process per core, started at the first job (seconds) and kept."""
        from .cluster import Cluster
        with self._cluster_lock:
            if self._cluster is None:
                address = self.settings.dask
                self._cluster = Cluster.connect(address) if address else Cluster.local()
                self._cluster.warm()
            return self._cluster

    def _why_no_tune(self) -> str | None:
        run = self.runs.active
        if run is not None:
            return (f"auto-tune takes every core, and run {run.id} needs one to keep its deadlines: stop the run "
                    f"first")
        return None

    def start_tune(self, settings: TuneSettings) -> dict[str, Any]:
        with self.lock:
            return self.autotune.start(settings, self.robot.profile, self.context()).as_dict(full=False)

    def apply_tune(self, job_id: str, number: int, force: bool) -> dict[str, Any]:
        """A candidate of a job made the live controller: designed again on the live profile, checked and
        journaled (source "tune"; undo: POST /api/controller/undo)."""
        job, c = self.autotune.candidate(job_id, number)
        _out, law = self.modeling.design(self.autotune.spec_of(job, c), self.context())
        assert law is not None
        entry = self.tuner.change(law, "tune", force)
        return {**self.tuner.as_dict(), "applied": entry.as_dict(), "candidate": c.as_dict()}

    # -- runs -----------------------------------------------------------------------------------
    def start_run(self, request: RunRequest, plant: PlantConfig | None = None,
                  law: tuple[ControlLaw, bool] | None = None) -> RunInfo:
        """Start a run, optionally on another plant and with another law (as PUT /api/plant and
        PUT /api/controller would), all checked before anything changes."""
        with self.lock:
            self.runs.check_startable()
            self.autotune.check_no_job("a run")
            target = plant or self.plant.config
            if plant is not None:
                plant.validate()
            if law is not None:
                self.tuner.check(law[0], target.loop_context(self.runs.measured_delay), law[1])
            self.runs.check_request(request, target, (law[0] if law else self.tuner.law).sample_time)
            self.check_bring_up(target if plant is None else replace(plant, profile=self.robot.profile))
            if request.realtime:
                self.check_link(target)
            if plant is not None:                      # everything checked: now change what was asked for
                self.set_plant(plant)
            if law is not None:
                self.tuner.change(law[0], "put", law[1])
            hw = self.plant.hardware_for(self.tuner.law.sample_time)
            if self.runs.loop_process is not None and request.realtime:
                self.link.hand_over()                  # the loop's process claims the brick: this one lets go
            geometry = self.plant.config.params() or table1()
            return self.runs.start(request, hw, self.plant.config, self.context(), self.tuner.law,
                                   self.tuner.u_limit, self._run_metadata(), (geometry.R, geometry.L),
                                   self.tuner.applied_at)

    def start_experiment(self, excitation: Excitation, robot_lying: bool = False) -> RunInfo:
        """An identification experiment (sim/excitation.py), recorded as a run with its excitation: the
        wheels-free motor test (the robot on its back: the emulated brick's is laid down by the service, a
        real one by its user, who says so with ``robot_lying``) or a balancing run with a PRBS added."""
        kind = self.plant.config.kind
        if excitation.open_loop:
            if kind == "sim":
                raise Unprocessable("experiment", "the wheels-free motor test needs an NXT (--plant emulated or "
                                                  "nxt): a simulated plant has no robot to lay down")
            if kind == "nxt" and not robot_lying:
                raise Unprocessable("robot_lying", "lay the robot on its back, wheels free of anything, then say "
                                                   "so with robot_lying: true (the motors will turn both ways)")
            request = RunRequest(phi0=0.0, duration=excitation.duration, excitation=excitation)
        else:
            if not self.tuner.law.outputs_volts:
                raise Unprocessable("experiment", f"balance_prbs adds volts to a balancing controller's output; "
                                                  f"the live controller is {self.tuner.law.kind}")
            request = RunRequest(duration=excitation.duration, excitation=excitation)
        return self.start_run(request)

    def replay(self, run_id: str, design: DesignSpec | None = None,
               adjust: tuple[str, float] | None = None) -> RunInfo:
        """A recorded run re-simulated with another controller on the live profile's model, as an offline run
        of its own (service/domain/replay.py)."""
        plan = replay.plan(self.store.info(run_id), self.store, self.plant.config, self.runs.measured_delay,
                           self.tuner.last_of_kind, self.modeling.candidate, design, adjust)
        with self.lock:
            self.runs.check_startable()
            self.autotune.check_no_job("a replay")
            self.runs.check_request(plan.request, plan.plant, plan.law.sample_time)
            geometry = plan.plant.params() or table1()
            metadata = {**self._run_metadata(), **plan.metadata}
            return self.runs.start(plan.request, make_hardware(plan.plant, plan.law.sample_time), plan.plant, plan.ctx,
                                   plan.law, self.tuner.u_limit, metadata, (geometry.R, geometry.L), lambda *_: None,
                                   plan.law_changes)

    def _run_metadata(self) -> dict[str, dict[str, Any]]:
        linear, params, law = self.plant.config.linear_model(), self.plant.config.params(), self.tuner.law
        return {"software": {"name": "nxt-balance", "version": __version__},
                "controller": {"kind": law.kind, **law.gains(), "design": law.describe()},
                "model": {"preset": self.plant.config.model, "a21": linear.a21, "b2": linear.b2},
                **({"parameters": params.as_record()} if params is not None else {})}

    def stop_run(self, run_id: str) -> RunInfo:
        return self.runs.stop(run_id, hw=self.plant.hardware)

    def emergency_stop(self) -> dict[str, Any]:
        """Never waits for a lock: motors off from the caller's thread first (service/runs/manager.py)."""
        return self.runs.emergency_stop(self.plant.hardware)

    def disturb(self, phi_dot_change: float) -> dict[str, Any]:
        return self.runs.push(self.plant.hardware, phi_dot_change)

    def drive(self, speed: object, turn: object, source: str = "rest") -> dict[str, Any]:
        """No core lock: commands come tens a second and must never wait for a bring-up (domain/driving.py)."""
        return self.driving.command(speed, turn, source)

    # -- status and shutdown ------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        runs = self.runs.status()
        runs["loop"].update(self.plant.brick_info())
        return {"plant": self.plant_info(), **runs, "controller": self.tuner.as_dict(),
                "clients": len(self.hub.clients), **{name: show() for name, show in self.extras.items()}}

    def shutdown(self, timeout: float = 5.0) -> None:
        """Motors off, the run ended and its file finished (within ``timeout``), no new run after."""
        self.runs.shutdown(self.plant.hardware, timeout)
        self.link.stop()
        self.plant.leave()
        self.modeling.close()
        self.autotune.close()
        with self._cluster_lock:
            cluster, self._cluster = self._cluster, None
        if cluster is not None:
            cluster.close()


__all__ = ["JournalEntry", "ServiceCore"]
