"""Fits of the robot profile to recorded experiments, kept until applied (sim/studies/identify.py does the numbers).

A fit reads the runs' state records and loop timing, fits what each experiment shows and keeps the result
under an id; the profile changes only when a fit is applied (RobotSetup.apply_fit: journaled, undone with
the profile's undo).  The motor tests go first (their motor constants and friction are what a balancing
run's replay uses); a balancing run gives the gear play: from where the balancing controller's own search
settled, the value whose replay predicts the run best (sim/studies/identify.py ``fit_gear_play``).
"""
from __future__ import annotations

import itertools
import threading
import time
from typing import Any

from sim.errors import ParameterError
from sim.kinds.control_law import ControlLaw
from sim.physics.profile import RobotProfile
from sim.studies.body.swings import BodyFound, SwingRecording, body_from_swings, fit_swings
from sim.studies.excitation import Excitation
from sim.studies.identify import FitResult, Recording, fit_gear_play, fit_motor_test
from sim.studies.model_check.trust import play_from_windows, samples_of

from ..errors import Conflict, NotFound, Unprocessable
from ..records import RunRequest
from ..runs import RunStore

Fitted = FitResult | BodyFound

GAP_SEARCH_STEP = 0.25      # deg: the balancing controller's search grid for the play (sim/control/balance/hybrid.py)
KEPT = 20                   # fits kept for applying


def experiment_request(excitation: Excitation, plant_kind: str, law: ControlLaw, robot_lying: bool) -> RunRequest:
    """The run an identification experiment is (sim/studies/excitation.py), recorded with its excitation: the
    wheels-free motor test (the robot on its back: the emulated brick's is laid down by the service, a real one
    by its user, who says so with ``robot_lying``) or a balancing run with a PRBS added to ``law``'s volts."""
    if excitation.open_loop:
        if plant_kind == "sim":
            raise Unprocessable("experiment", "the wheels-free motor test needs an NXT (--plant emulated or nxt): "
                                              "a simulated plant has no robot to lay down")
        if plant_kind == "nxt" and not robot_lying:
            raise Unprocessable("robot_lying", "lay the robot on its back, wheels free of anything, then say so "
                                               "with robot_lying: true (the motors will turn both ways)")
        return RunRequest(phi0=0.0, duration=excitation.duration, excitation=excitation)
    if not law.outputs_volts:
        raise Unprocessable("experiment", f"balance_prbs adds volts to a balancing controller's output; the live "
                                          f"controller is {law.kind}")
    return RunRequest(duration=excitation.duration, excitation=excitation)


class Identification:
    def __init__(self, store: RunStore) -> None:
        self.store = store
        self.fits: dict[str, tuple[Fitted, ...]] = {}
        self._ids = itertools.count(1)
        self.lock = threading.Lock()

    def fit(self, run_ids: list[str], profile: RobotProfile, swings: dict[str, SwingRecording] | None = None,
            body: dict[str, float] | None = None) -> dict[str, Any]:
        """Each run's fit, starting from ``profile`` (ParameterError naming the run when it cannot be fitted); then,
        given the two body tests (``swings``: plain and taped) and the scale's masses (``body``), the body.
        The body goes first: the motor test's and the balancing run's replays use it."""
        if not run_ids and not (swings and body):
            raise ParameterError("runs", "give at least one recorded experiment (POST /api/robot/experiments)")
        results: list[Fitted] = []
        if swings and body:
            if "plain" not in swings or "taped" not in swings:
                raise ParameterError("body_tests", "the body needs both swings, without and with the taped mass; "
                                                   f"recorded: {', '.join(swings) or 'none'}")
            try:
                plain, taped = fit_swings([swings["plain"], swings["taped"]])      # one gearbox's play
                found = body_from_swings(plain, taped, body["robot_mass_kg"], body["wheel_mass_kg"], profile)
            except KeyError as exc:
                raise ParameterError(str(exc.args[0]), "the scale's reading is needed for the body") from None
            results.append(found)
            profile = found.applied_to(profile)
        experiments = []
        for run_id in run_ids:
            info = self.store.info(run_id)                     # NotFound for a run that does not exist
            if info.status != "ended":
                raise Conflict(f"run {run_id} has not ended")
            excitation = info.request.excitation if info.request is not None else None
            if excitation is None:
                raise ParameterError("runs", f"run {run_id} is not an identification experiment (it has no "
                                             f"excitation): record one with POST /api/robot/experiments")
            experiments.append((excitation.kind != "motor_test", run_id, info, excitation))
        for _balancing, run_id, info, excitation in sorted(experiments, key=lambda e: e[0]):   # motor tests first
            states = self.store.topic_export(run_id, "/pendulum/state")
            timing = self.store.topic_export(run_id, "/pendulum/timing")      # when each read really began
            try:
                rec = Recording.from_states(states, info.sample_time or 0.01, excitation.kind, run_id, timing)
                if excitation.kind == "motor_test":
                    results.append(fit_motor_test(rec, profile))
                    profile = results[-1].applied_to(profile)      # the next fit starts from this one's result
                else:        # the play: what best explains the run's windows, or from the balancer's search, the
                    #              best replay's (a recording without each wheel's tacho)
                    searched = _found_by_the_balancer(run_id, info.summary or {}, profile)
                    result = _play_from_windows(rec, profile) if rec.tachos is not None else \
                        fit_gear_play(rec, searched.applied_to(profile))
                    result.fixed["balancer_search_gap_deg"] = searched.parameters["gap_deg"][0]
                    results.append(result)
                    profile = result.applied_to(profile)
            except ParameterError as exc:
                raise ParameterError("runs", f"run {run_id}: {exc.message}") from None
        with self.lock:
            fit_id = str(next(self._ids))
            self.fits[fit_id] = tuple(results)
            for old in list(self.fits)[:-KEPT]:
                del self.fits[old]
        return {"id": fit_id, "fits": [r.as_dict() for r in results]}

    def get(self, fit_id: str) -> tuple[Fitted, ...]:
        with self.lock:
            if fit_id not in self.fits:
                raise NotFound(fit_id, f"no fit {fit_id} (fits are kept until the service restarts, the last "
                                       f"{KEPT})")
            return self.fits[fit_id]


def _play_from_windows(rec: Recording, profile: RobotProfile) -> FitResult:
    """The play with which the profile's physics (its body and motor as found so far) best explains the balancing
    run's 0.4 s windows, each from a fitted start (sim/studies/model_check/trust.py ``play_from_windows``).  Over
    the emulated brick, random:0-9, it found the play within a few % where the one-sample-ahead replay
    (``fit_gear_play``) was 57-244 % off on three robots of nine and a first balance fell on its value."""
    started = time.perf_counter()
    scale = float(profile.values["gyro_scale"]) * float(profile.wiring.gyro_sign)
    gap, (low, high), figures = play_from_windows(samples_of(rec), profile.params(), scale, rec.sample_time)
    return FitResult("balance_prbs", rec.run_id, {"gap_deg": (gap, low, high)},
                     {"gap_deg": float(profile.values["gap_deg"])}, {}, {}, time.perf_counter() - started,
                     len(figures),
                     fixed={"method": "the play whose physics best explains the run's windows (their median "
                                      "model-trust figure; the interval: the plays tried either side)",
                            "figure_counts_by_play_deg": {f"{g:.3f}": round(v, 3) for g, v in sorted(figures.items())},
                            "gyro_scale": scale, "Kb": profile.params().Kb, "Kt": profile.params().Kt})


def _found_by_the_balancer(run_id: str, summary: dict[str, Any], profile: RobotProfile) -> FitResult:
    found = (summary.get("controller_found") or {}).get("gearbox")
    if not found:
        raise ParameterError("runs", f"run {run_id}: the balancing controller reported no gearbox search (an "
                                     f"ideal-gearbox design?): nothing to take from it")
    gap = float(found["gap_deg"])
    interval = (max(gap - GAP_SEARCH_STEP, 0.0), gap + GAP_SEARCH_STEP)
    return FitResult("balancer_search", run_id, {"gap_deg": (gap, *interval)},
                     {"gap_deg": float(profile.values["gap_deg"])}, {}, {}, 0.0, 0,
                     fixed={"source": "the balancing controller's search for the play during the run"})
