"""What each setup step does (setup_steps.py says what it asks of the person), over the facade's parts: the
bring-up checks and the body tests on the brick outside any run (robot_setup.py), the motor test and the
balancing runs through the loop, the fit of the latest experiments, the profile changed and the balancer
redesigned.  On the emulated brick its person does what each step asks (the service lays the robot down,
tilts, turns, hangs and lets it go as a person would) and reads the scale for the body tests."""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from sim.physics.profile import default_values
from sim.studies.excitation import Excitation

from ..errors import Conflict, Unprocessable
from ..records import RunRequest
from .identification import experiment_request
from .setup_job import Cancelled, StepContext

EXPERIMENT = {"motor_test": ("motor_test", 6.0, 0.15, 40.0), "balancing_test": ("balance_prbs", 0.3, 0.05, 60.0)}
FIRST_BALANCE_SECONDS = 20.0
LIFT_DEG = 45.0                  # how far the emulated person lifts the hanging body before letting go
EMULATED_TAPE = (0.2, 0.2)       # kg, m: the emulated person's taped mass and its distance from the axle
POLL = 0.1


class SetupRunner:
    def __init__(self, core: Any) -> None:
        """``core``: the facade (service/domain/core.py: its parts, start_run and stop_run; not imported here, it
        imports this)."""
        self.core = core
        self.body: dict[str, float] = {}            # the scale's readings of this setup (robot, wheel)

    def __call__(self, step: str, inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        found = getattr(self, f"_{step}")(inputs, ctx)
        if not found.get("failed"):
            self.core.robot_setup.mark_done(step)
        return found

    # -- the steps --------------------------------------------------------------------------------------
    def _connection(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        c = self.core
        with c.lock:
            c.runs.check_idle("the setup")
            d = c.link.fresh()
        ctx.progress(1.0)
        problem = d.problem
        found: dict[str, Any] = {"brick": d.brick, "battery_mv": d.battery_mv,
                                 "checks": [{"name": k.name, "state": k.state, "found": k.found} for k in d.checks]}
        if problem is not None:
            found["failed"] = f"{problem.found}: {problem.cause} Fix: {problem.fix}"
        return found

    def _bring_up(self, step: str, seconds: float, prompt: str, ctx: StepContext) -> dict[str, Any]:
        ctx.progress(0.05)
        out = self.core.robot_setup.bring_up(step, robot_lying=True, seconds=seconds,
                                            on_ready=lambda: ctx.progress(0.2, prompt), stopped=ctx.stopped)
        ctx.check()
        found = dict(out["found"])
        reasons = [r for r in self.core.robot.profile.bring_up.reasons if r.startswith(f"[{step}]")]
        reasons += list(found.get("reasons") or [])
        if step == "gyro_sign" and found.get("gyro_sign") is None:
            reasons.append("no forward tilt seen: tilt the robot forward (nose down) while the step reads")
        if step == "gyro_scale" and found.get("gyro_scale") is None:
            reasons.append("no full turn read: turn it one full turn while the step reads")
        if reasons:
            found["failed"] = "; ".join(dict.fromkeys(reasons))
        return found

    def _motors(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        return self._bring_up("motors", 4.0, "", ctx)

    def _gyro_sign(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        return self._bring_up("gyro_sign", 4.0, "TILT NOW: forward, nose down", ctx)

    def _directions(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        return self._bring_up("directions", 4.0, "", ctx)

    def _gyro_scale(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        return self._bring_up("gyro_scale", 8.0, "TURN NOW: one full turn forward, slowly", ctx)

    def _run(self, request: RunRequest, duration: float, ctx: StepContext, let_go: bool) -> dict[str, Any]:
        """A run through the loop, waited for (a cancel stops it; an emergency stop has already)."""
        c = self.core
        ctx.check()
        info = c.start_run(request)
        t0 = time.monotonic()
        if let_go:
            ctx.progress(0.0, "LET GO (keep a hand near it)")
        while True:
            now = c.store.info(info.id)
            if now.status in ("ended", "unreadable"):
                break
            if ctx.stopped():
                reason = ctx.stop_reason()
                if c.runs.active is not None and c.runs.active.id == info.id:
                    c.stop_run(info.id)
                raise Cancelled(reason)
            ctx.progress((time.monotonic() - t0) / duration)
            time.sleep(POLL)
        ctx.check()
        found: dict[str, Any] = {"run": info.id, "end_reason": now.end_reason, "duration": now.duration}
        if let_go:
            found.update(_lean(c.store.topic_export(info.id, "/pendulum/state")))
        if now.end_reason != "duration":
            found["failed"] = f"the run ended {now.end_reason}: {now.end_message}"
        return found

    def _experiment(self, step: str, ctx: StepContext) -> dict[str, Any]:
        kind, amplitude, bit_time, duration = EXPERIMENT[step]
        excitation = Excitation(kind, amplitude, bit_time, duration, 1)
        request = experiment_request(excitation, self.core.plant.config.kind, self.core.tuner.law, True)
        return self._run(request, duration, ctx, let_go=step == "balancing_test")

    def _motor_test(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        return self._experiment("motor_test", ctx)

    def _balancing_test(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        return self._experiment("balancing_test", ctx)

    def _first_balance(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        return self._run(RunRequest(duration=FIRST_BALANCE_SECONDS), FIRST_BALANCE_SECONDS, ctx, let_go=True)

    def _scale(self, names: tuple[str, ...], inputs: dict[str, Any]) -> dict[str, float]:
        """The person's readings: given, or on the emulated brick read off its hidden robot (a kitchen scale to the
        gram, a tape measure to the millimetre)."""
        out = {n: float(inputs[n]) for n in names if n in inputs}
        missing = [n for n in names if n not in out]
        truth = self.core.rehearsal if self.core.plant.config.kind == "emulated" else None
        if missing and truth is None:
            raise Unprocessable(f"inputs.{missing[0]}", "enter what the scale (or the tape measure) reads: "
                                                        + "; ".join(f"{n}" for n in missing))
        if missing and truth is not None:
            p = truth.params()
            reading = {"robot_mass_kg": round(p.M + 2 * p.m, 3), "wheel_mass_kg": round(p.m, 3),
                       "added_mass_kg": EMULATED_TAPE[0], "added_height_m": EMULATED_TAPE[1]}
            out.update({n: reading[n] for n in missing})
        return out

    def _swing(self, added: tuple[float, float], ctx: StepContext) -> dict[str, Any]:
        from sim.studies.body.swings import fit_swing
        c = self.core
        emulated = c.plant.config.kind == "emulated"
        rng = np.random.default_rng(len(c.robot_setup.experiments.swings()))

        def let_go() -> None:
            ctx.progress(0.05, "LET GO: lift the body about 45 degrees to one side and let it go")
            hw = c.plant.hardware
            endpoint = getattr(hw, "brick_endpoint", None)
            if emulated and endpoint is not None:
                time.sleep(float(rng.uniform(0.3, 0.8)))          # a person's reaction, then the lift
                endpoint.lift(math.radians(LIFT_DEG + float(rng.uniform(-5, 5))), float(rng.normal(0, 0.05)))
        rec = c.robot_setup.body_test(added[0], added[1], let_go, lambda f: ctx.progress(f), ctx.stopped,
                                      seed=int(rng.integers(1 << 30)))
        ctx.check()
        try:
            fit = fit_swing(rec)
        except Exception as exc:  # noqa: BLE001 - the person reads why and swings again
            return {"failed": getattr(exc, "message", str(exc)), "readings": len(rec.t)}
        w2 = fit.value("w2")
        return {"readings": len(rec.t), "period_s": round(2 * math.pi / math.sqrt(w2), 4), "w2": round(w2, 3),
                "w2_interval": [round(v, 3) for v in fit.values["w2"][1:]],
                "motor_per_volt": round(fit.value("motor"), 3), "rms_error_rad_s": round(fit.rms_error, 4),
                "added_mass_kg": added[0], "added_height_m": added[1]}

    def _body_swing(self, inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        self.body = self._scale(("robot_mass_kg", "wheel_mass_kg"), inputs)
        return {**self._swing((0.0, 0.0), ctx), **self.body}

    def _body_swing_mass(self, inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        taped = self._scale(("added_mass_kg", "added_height_m"), inputs)
        return self._swing((taped["added_mass_kg"], taped["added_height_m"]), ctx)

    def _fit(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        c = self.core
        ctx.progress(0.1, "fitting")
        body = self.body or None
        before = c.robot.profile
        out = c.robot_setup.fit_latest(body)
        profile = before
        for result in c.robot_setup.identification.get(out["id"]):
            profile = result.applied_to(profile)
        defaults = default_values()
        truth = c.rehearsal.values if c.rehearsal is not None and c.plant.config.kind == "emulated" else None
        table = []
        for name in sorted(profile.values):
            prov = profile.source(name)
            if prov.source != "identified" or profile.source(name) == before.source(name):
                continue
            row = {"name": name, "value": profile.values[name], "default": defaults.get(name),
                   "before": before.values.get(name), "interval": list(prov.interval) if prov.interval else None,
                   "from": prov.note + (f" (run {prov.run})" if prov.run else "")}
            if truth is not None:
                row["truth"] = truth.get(name)
            table.append(row)
        return {"fit": out["id"], "experiments": c.robot_setup.experiments.latest_runs(),
                "body_tests": bool(body), "values": table}

    def _apply(self, _inputs: dict[str, Any], ctx: StepContext) -> dict[str, Any]:
        c = self.core
        job = c.setup.job
        fit_step = next(s for s in job.steps if s.spec.name == "fit") if job else None
        fit_id = (fit_step.found or {}).get("fit") if fit_step is not None else None
        if fit_id is None:
            raise Conflict("no fit to apply: run the fit step first")
        ctx.progress(0.3, "applying and redesigning")
        out = c.robot_setup.apply_fit(str(fit_id), redesign=True)
        return {"change": (out.get("change") or {}).get("id"), "redesign": bool(out.get("redesign"))}


def _lean(states: list[dict[str, Any]], settle: float = 2.0) -> dict[str, Any]:
    """p95 and max |phi| (deg) of a balancing run after its first ``settle`` s, from its state records."""
    phi = np.array([abs(s["phi"]) for s in states if s.get("t", 0.0) >= settle and s.get("phi") is not None])
    if phi.size == 0:
        return {}
    return {"p95_abs_phi_deg": round(math.degrees(float(np.percentile(phi, 95))), 3),
            "max_abs_phi_deg": round(math.degrees(float(phi.max())), 3)}
