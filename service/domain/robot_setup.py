"""Setting the robot up: the live profile changed through one path (checked, saved, the plant's model changed,
journaled, undoable) by the parameters a person enters, a fit to recorded experiments, or a bring-up step.

Every change happens between runs under the service's lock; a bring-up step drives the motors outside any run,
and an emergency stop meanwhile ends it, motors off (commissioning.py).
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from nxt_link.errors import NxtError
from sim.physics.profile import Provenance, RobotProfile
from sim.studies.body.swings import SwingRecording

from ..errors import Conflict, Unprocessable
from ..hardware import NxtHardware, PlantConfig, body_test
from ..runs import RunManager, RunStore
from . import commissioning
from .experiments import Experiments
from .identification import Identification
from .link_watch import LinkWatch
from .plant import PlantOwner
from .robot import RobotOwner

log = logging.getLogger("nxt_balance.setup")


class RobotSetup:
    def __init__(self, lock: threading.RLock, runs: RunManager, robot: RobotOwner, plant: PlantOwner,
                 link: LinkWatch, store: RunStore, sample_time: Callable[[], float],
                 replace_plant: Callable[[PlantConfig], None], changed: Callable[[], None],
                 redesign: Callable[[], dict[str, Any]]) -> None:
        """``replace_plant``: the facade's one way to a new plant config (the live controller follows);
        ``changed``: tell the clients; ``redesign``: the controller designed on the live profile."""
        self.lock, self.runs, self.robot, self.plant, self.link = lock, runs, robot, plant, link
        self.experiments = Experiments(store)
        self.identification, self.sample_time = Identification(store), sample_time
        self.busy: str | None = None          # the step now driving the brick outside any run
        self.replace_plant, self.changed, self.redesign = replace_plant, changed, redesign

    def info(self) -> dict[str, Any]:
        return self.robot.info()

    def change(self, profile: RobotProfile, source: str, note: str) -> dict[str, Any]:
        """Make ``profile`` the live one: checked, saved to the profile file, the plant's model changed, journaled;
        nothing changes when any step before the last fails."""
        with self.lock:
            self.runs.check_idle("the robot profile can be changed")
            before = self.robot.profile
            config = replace(self.plant.config, profile=profile)
            config.validate()
            self.robot.save(profile)
            self.replace_plant(config)
            entry = self.robot.record(before, profile, source, note)
        self.changed()
        return {"profile": self.robot.info(), "change": entry.as_dict() if entry else None}

    def set_parameters(self, changes: dict[str, Any], note: str = "", name: str | None = None) -> dict[str, Any]:
        profile = self.robot.profile.with_values(changes, Provenance("user", note or "PUT /api/robot"))
        if name is not None:
            profile = replace(profile, name=name)
        return self.change(profile, "put", note or "PUT /api/robot")

    def undo(self) -> dict[str, Any]:
        with self.lock:
            entry = self.robot.last_undoable()
            out = self.change(entry.before, "undo", f"undo of change {entry.id} ({entry.source})")
            self.robot.undone()
            return out

    def fit(self, run_ids: list[str]) -> dict[str, Any]:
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
        out = self.change(profile, "identified", f"fit {fit_id}")
        if redesign:
            out["redesign"] = self.redesign()
        return out

    def check_not_busy(self, what: str) -> None:
        if self.busy is not None:
            raise Conflict(f"{what} must wait: the setup's {self.busy} step is driving the robot")

    def _brick_step(self, step: str, lying_needed: bool) -> NxtHardware:
        """(the lock held) the checks before a step that drives the brick outside any run; marks it busy."""
        self.runs.check_idle("the bring-up check")
        self.check_not_busy("another step")
        kind = self.plant.config.kind
        if kind == "sim":
            raise Unprocessable("plant", "the bring-up check needs an NXT (--plant emulated or nxt)")
        problem = self.link.reachable_problem()
        if problem is not None:
            raise Conflict(f"the NXT cannot be reached: {problem.found}: {problem.cause} Fix: {problem.fix}")
        if lying_needed:
            raise Unprocessable("robot_lying", "lay the robot on its back, wheels free, then say so with "
                                               "robot_lying: true (each motor turns for a moment)")
        hw = self.plant.hardware_for(self.sample_time())
        assert isinstance(hw, NxtHardware)            # (the plant is an NXT: checked above)
        self.busy = step
        return hw

    def _end_brick_step(self) -> None:
        with self.lock:
            try:
                self.plant.close_hardware()           # motors off; the link is the loop's again (a real NXT takes one)
            finally:
                self.busy = None

    def bring_up(self, step: str, robot_lying: bool = False, seconds: float = 5.0,
                 on_ready: Callable[[], None] = lambda: None,
                 stopped: Callable[[], bool] = lambda: False) -> dict[str, Any]:
        """One step of the bring-up check (commissioning.py), its findings into the profile's wiring and bring-up
        result (journaled); an emergency stop (or ``stopped()``) meanwhile ends it, motors off.  The service's lock
        is held for the checks and the change only: a run or another step is refused meanwhile (``busy``)."""
        with self.lock:
            hw = self._brick_step(step, step == "motors" and self.plant.config.kind == "nxt" and not robot_lying)
            estops = self.runs.estops
        try:
            profile, found = commissioning.run_step(step, hw, self.robot.profile, seconds,
                                                    lambda: self.runs.estops != estops or stopped(), on_ready)
        finally:
            self._end_brick_step()
        out = self.change(profile, "bring_up", f"bring-up check: {step}")
        out["found"] = found
        return out

    def body_test(self, added_mass: float, added_height: float, let_go: Callable[[], None],
                  progress: Callable[[float], None], stopped: Callable[[], bool], seed: int = 0
                  ) -> SwingRecording:
        """One body test on the brick (service/hardware/body_test.py), the recording kept with the experiments;
        the emulated brick's person hangs the robot by its wheels (with the mass taped on) first."""
        with self.lock:
            hw = self._brick_step("body test", False)
            estops = self.runs.estops
            profile = self.robot.profile
        emulated = getattr(hw, "brick_endpoint", None)
        w = profile.wiring
        brick: Any = commissioning.GuardedBrick(hw, lambda: self.runs.estops != estops or stopped())
        try:
            with hw.lock:
                if not hw.brick.transport.connected:
                    hw.brick.open()
            if emulated is not None:
                emulated.hang(added_mass, added_height, seed)
            rec = body_test.record_swing(brick, w.gyro_port, [(w.right_motor, w.right_sign),
                                                               (w.left_motor, w.left_sign)],
                                         float(profile.values["gyro_scale"]), w.gyro_sign, added_mass, added_height,
                                         let_go, progress)
        except commissioning.Stopped:
            raise Conflict("an emergency stop ended the body test (motors off); nothing was recorded") from None
        except NxtError as exc:
            raise Conflict(f"the body test lost the brick: {exc}") from None
        finally:
            self._end_brick_step()
        try:
            self.experiments.save_swing(rec)
        except OSError as exc:               # a failing disk loses the file, not the step (the fit needs it later)
            log.warning("the body test could not be kept: %s", exc)
        return rec

    def mark_done(self, step: str) -> None:
        """A setup step passed: recorded in the profile (journaled)."""
        profile = self.robot.profile
        b = profile.bring_up
        if step in b.done:
            return
        self.change(replace(profile, bring_up=replace(b, done=tuple(sorted(set(b.done) | {step})))), "setup",
                    f"setup: {step} passed")

    def fit_latest(self, body: dict[str, float] | None = None) -> dict[str, Any]:
        """The fit of the latest experiment of each kind recorded on this robot (no run ids to pick): motor
        test, balancing run, and the body tests with the scale's masses (``body``: robot_mass_kg, wheel_mass_kg)."""
        self.runs.check_idle("a fit")
        latest = self.experiments.latest_runs()
        swings = self.experiments.latest_swings()
        if not latest and not (swings and body):
            raise Unprocessable("runs", "no experiment recorded on this robot yet: run the motor test, the body "
                                        "tests or the balancing test first")
        return self.identification.fit(list(latest.values()), self.robot.profile, swings=swings, body=body)

