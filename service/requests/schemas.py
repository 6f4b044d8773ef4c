"""Request bodies, for every front end (REST, Foxglove services).  Limits live here so that a refusal names
the field and the bound."""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from sim.kinds.law_registry import KINDS, gain_names


def _one_of(choices: tuple[str, ...]) -> Callable[[str], str]:
    """A validator: the value is one of the registry's choices (a new controller kind brings its own)."""
    def check(value: str) -> str:
        if value not in choices:
            raise ValueError(f"must be one of {', '.join(choices)}")
        return value
    return check


class Strict(BaseModel):
    """Every request body: unknown fields refused; no coercion (true is not 1.0, "5" is not 5); NaN and
    infinities refused (JSON has no such numbers, but Python's parser reads NaN, Infinity and 1e999)."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


# a number or an [re, im] pair (a list: strict validation of parsed JSON refuses a list as a tuple)
PoleValue = float | Annotated[list[float], Field(min_length=2, max_length=2)]


class DesignRequest(Strict):
    kind: str = Field("pid", json_schema_extra={"enum": list(KINDS)},
                      description="pid: the paper's PID on the reduced model; balance: state feedback on body and "
                                  "wheels on the nxt model with motors and link delay (docs/balance.md)")
    domain: Literal["continuous", "discrete"] = "discrete"
    model: Literal["table1", "published"] = "table1"
    sample_time: float | None = Field(None, ge=0.001, le=1.0, description="T0, s (default 0.1; balance 0.01)")
    delay: float | Literal["measured"] = Field(0.003, description="balance: s from reading the sensors to the "
                                               "motors, within [0, 0.05]; \"measured\": the median read-to-write "
                                               "latency of the last run on an NXT plant")
    weights: dict[str, float] | None = Field(None, description="balance LQR: Q's diagonal by state name "
                                             "(phi, phi_dot, theta, theta_dot, theta_integral)")
    r: float | None = Field(None, gt=0, le=1e9, description="balance LQR: the weight of u^2, 1/V^2; omitted: the "
                            "default design's (890 under the gearbox part, 2000 without it)")
    gearbox: bool = Field(True, description="balance: on a robot with gear play or dry friction, add the part "
                                            "that searches for them and crosses the play (docs/balance.md, "
                                            "section 6); false: the linear law alone")
    discretization: Literal["zoh", "paper"] = "zoh"
    poles: list[PoleValue] | None = Field(None, min_length=1, max_length=8,
                                          description="numbers or [re, im] pairs; 3 s-plane or 4 z-plane poles")
    zeta: float | None = Field(None, gt=0, le=10)
    wn: float | None = Field(None, gt=0, le=10000, description="rad/s")
    extra: list[PoleValue] | None = Field(None, max_length=4)
    allow_unstable: bool = False
    apply: bool = False
    force: bool = False

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"domain": "discrete", "model": "table1", "zeta": 0.707, "wn": 5, "sample_time": 0.1, "apply": True},
        {"domain": "continuous", "model": "published", "poles": [[-3.535, 3.536], [-3.535, -3.536], -20]}]})


    _kind = field_validator("kind")(_one_of(tuple(KINDS)))

    @field_validator("delay")
    @classmethod
    def _delay(cls, v: float | str) -> float | str:
        if isinstance(v, float | int) and not (math.isfinite(v) and 0 <= v <= 0.05):
            raise ValueError("must be within [0, 0.05] s, or \"measured\"")
        return v


class GainsRequest(Strict):
    q0: float = Field(..., ge=-1e6, le=1e6)
    q1: float = Field(..., ge=-1e6, le=1e6)
    q2: float = Field(..., ge=-1e6, le=1e6)
    gamma: float = Field(..., ge=-10, le=10)
    sample_time: float | None = Field(None, ge=0.001, le=1.0)
    force: bool = False

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"q0": -687.45, "q1": 912.55, "q2": -238.49, "gamma": 0.5006}]})



class AdjustRequest(Strict):
    gain: str = Field(..., json_schema_extra={"enum": list(gain_names())},
                      description="a gain of the live controller's kind")
    percent: float = Field(..., ge=-50, le=50, description="relative change, %")
    force: bool = False

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"gain": "q0", "percent": 3}]})

    _gain = field_validator("gain")(_one_of(gain_names()))



class LimitRequest(Strict):
    u_limit: float | None = Field(..., gt=0, le=1000, description="bound on |u|; null = none")


class UndoRequest(Strict):
    force: bool = False


class PlantRequest(Strict):
    kind: Literal["sim", "emulated", "nxt"] = "sim"
    fidelity: Literal["reduced", "full", "nxt"] = "full"
    model: Literal["table1", "published"] = "table1"
    input_mode: Literal["v", "u", "volts"] | None = None
    robot: dict[str, float] | None = Field(None, description=(
        "omitted: the robot profile's physics stay as they are. Given: the physical parameters that differ from "
        "the defaults (Table 1 and the measured gearbox), by name, all others back at their defaults: "
        "gap_deg (gear backlash, deg), coulomb and static (gearbox friction per motor, N m), fm (viscous, "
        "N m s/rad), battery_resistance (ohm), idle_current (A), M, L, H, m, R, Jphi, Jw, jm, Rm, Kb, Kt, n, fw, "
        "g: the simulated or emulated robot's physics, on a real NXT the model of the robot"))

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"kind": "sim", "fidelity": "full"}, {"kind": "emulated", "input_mode": "v"},
        {"kind": "emulated", "robot": {"gap_deg": 0, "coulomb": 0, "static": 0}}]})


class RunStartRequest(Strict):
    plant: PlantRequest | None = Field(None, description="switch the plant first (as PUT /api/plant)")
    controller: GainsRequest | None = Field(None, description="set the gains first (as PUT /api/controller)")
    phi0_deg: float = Field(0.6, ge=-40, le=40, description="initial lean (simulated/emulated plants), degrees")
    phi_dot0: float = Field(0.0, ge=-5, le=5, description="initial body rate, rad/s")
    duration: float | None = Field(None, gt=0, le=3600, description="s; omitted = until stopped")
    fall_limit_deg: float = Field(45.0, ge=1, le=89, description="|phi| beyond this ends the run as a fall")
    realtime: bool = Field(True, description="false: run a simulated plant in simulated time, as fast as it "
                                             "integrates (needs a duration); the MCAP is recorded as for a live run")

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"phi0_deg": 0.6, "duration": 10}, {"duration": 30, "realtime": False}]})



SpreadField = dict[str, float | list[float]] | None
SPREAD_DESCRIPTION = ("what differs from the default spread, each entry [lo, hi] or one number: gap_deg, coulomb, "
                      "static, battery_mv, mass_and_length, delay_factor, offset_error_counts, noise_counts, "
                      "drift_counts_per_sqrt_s, phi0_deg")
SPREAD_EXAMPLES: dict[str, Any] = {"examples": [{"gap_deg": [0, 6], "coulomb": [0, 0.025], "static": [1, 2]}]}


class RobustnessRequest(Strict):
    runs: int = Field(1000, ge=1, le=5000, description="Monte Carlo runs")
    duration: float = Field(30.0, gt=0, le=60, description="s per run")
    seed: int = Field(0, ge=0, le=2**31 - 1)
    design: DesignRequest | None = Field(None, description="a candidate balancing design (kind balance) to "
                                         "estimate before applying it; omitted = the live design")
    spread: SpreadField = Field(None, description=SPREAD_DESCRIPTION, json_schema_extra=SPREAD_EXAMPLES)


class TuneCostRequest(Strict):
    """The robust cost's weights (sim/studies/autotune.py CostWeights)."""
    fell: float = Field(100.0, ge=0, le=1e6, description="per unit fraction of robots that fall")
    p95_phi_deg: float = Field(1.0, ge=0, le=1e6, description="per degree of p95 |phi|")
    p99_volts: float = Field(0.25, ge=0, le=1e6, description="per volt of p99 |V|")
    travel_m: float = Field(5.0, ge=0, le=1e6, description="per metre of p95 wheel travel")


class TuneRequest(Strict):
    """An auto-tune job: candidates x (runs robots x duration s) on the live robot profile's spread."""
    candidates: int = Field(60, ge=1, le=2000, description="designs to evaluate (the first: the default one)")
    runs: int = Field(200, ge=1, le=100_000, description="Monte Carlo robots per candidate (the same for all)")
    duration: float = Field(10.0, gt=2, le=60, description="s per robot (the figures count from 2 s on)")
    seed: int = Field(0, ge=0, le=2**31 - 1)
    batch: int = Field(8, ge=1, le=64, description="candidates asked of the optimizer at once (run in parallel)")
    delay: float = Field(0.003, ge=0, le=0.02, description="s of link delay every candidate is designed for")
    sample_times: list[float] | None = Field(None, min_length=1, max_length=16,
                                             description="T0 choices, s, each within [0.006, 0.03] (the link's "
                                                         "budget); default 0.008, 0.01, 0.012, 0.015")
    cost: TuneCostRequest = Field(default_factory=TuneCostRequest)
    spread: SpreadField = Field(None, description=SPREAD_DESCRIPTION + " (widened where the profile has identified "
                                                  "intervals)", json_schema_extra=SPREAD_EXAMPLES)


class TuneApplyRequest(Strict):
    candidate: int = Field(..., ge=0, le=2000, description="the candidate's number in the job")
    force: bool = False


class DisturbRequest(Strict):
    phi_dot_change: float = Field(..., ge=-5, le=5, description="body-rate jump, rad/s")



class DriveRequest(Strict):
    """A drive command: checked against the limits by service/domain/driving.py (the message names the limit)."""

    speed: float = Field(0.0, description="forward speed, m/s (> 0 forward; limit: GET /api/drive)")
    turn: float = Field(0.0, description="turn rate, rad/s (> 0 turns left, seen from above)")
    source: str = Field("rest", description="who drives: rest | dashboard | gamepad | foxglove")


class DriveSettingsRequest(Strict):
    deadman: float = Field(..., description="s a command stays in force without a fresh one (0.05-10)")


class SimulateRequest(Strict):
    q0: float | None = None
    q1: float | None = None
    q2: float | None = None
    gamma: float | None = None
    sample_time: float | None = Field(None, ge=0.001, le=1.0)
    fidelity: Literal["reduced", "full", "nxt"] | None = None
    input_mode: Literal["v", "u", "volts"] | None = None
    phi0_deg: float = Field(0.6, ge=-40, le=40)
    duration: float = Field(5.0, gt=0, le=30)
    u_limit: float | None = Field(None, gt=0, le=1000)
    use_u_limit: bool = True
    push_at: float | None = Field(None, ge=0, le=30)
    push: float | None = Field(None, ge=-5, le=5)
    design: DesignRequest | None = Field(None, description="a candidate balancing design (kind balance) to "
                                         "preview instead of the live controller")

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"q0": -687.45, "q1": 912.55, "q2": -238.49, "gamma": 0.5006, "phi0_deg": 0.6, "duration": 5}]})


class RobotRequest(Strict):
    """A change of the robot profile: some parameters entered by the user, or a whole profile as TOML."""

    parameters: dict[str, float] = Field(default_factory=dict, description=(
        "parameter -> value in the profile's units (GET /api/robot lists them with their units and limits), "
        "e.g. {\"R\": 0.028} for the NXT kit's 56 mm tyres; they become source \"user\""))
    note: str = Field("", max_length=200, description="why (kept as the parameters' provenance)")
    name: str | None = Field(None, min_length=1, max_length=100)
    toml: str | None = Field(None, max_length=32_000, description="a whole profile file (replaces the profile)")

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, json_schema_extra={"examples": [
        {"parameters": {"R": 0.028}, "note": "56 mm tyres"}, {"parameters": {"M": 0.65, "gap_deg": 3}}]})


class ExperimentRequest(Strict):
    """An identification experiment (issue 19), recorded as a run with its excitation."""

    kind: Literal["motor_test", "balance_prbs"] = Field(..., description=(
        "motor_test: the robot on its back, wheels in the air; steps and a PRBS of volts on both motors, open "
        "loop (the back-EMF, the friction). balance_prbs: the live balancer holds the robot up and a small PRBS "
        "is added to its volts after 5 s of balancing (the gear play; the gyro's scale comes from the bring-up's "
        "full turn; what the experiments cannot give: docs/identification.md)"))
    amplitude: float | None = Field(None, gt=0, description="V: motor_test <= 7 (default 6), balance_prbs <= 0.6 "
                                                            "(default 0.3)")
    bit_time: float | None = Field(None, ge=0.01, le=2.0, description="s a PRBS value is held (default 0.15 / 0.05)")
    duration: float | None = Field(None, ge=5, le=120, description="s (default 40 / 60)")
    seed: int = Field(1, ge=0, le=2**31 - 1)
    robot_lying: bool = Field(False, description="motor_test on a real NXT: the user laid the robot on its back")


class FitRequest(Strict):
    runs: list[Annotated[str, Field(pattern=r"^\d{8}-\d{6}-[0-9a-f]{6}$")]] = Field(
        [], max_length=8, description="recorded experiments to fit (ids of runs); none: the latest of each kind "
                                      "recorded on this robot (GET /api/robot/experiments)")
    body: dict[Literal["robot_mass_kg", "wheel_mass_kg"], Annotated[float, Field(gt=0, le=5)]] | None = Field(
        None, description="the kitchen scale's readings for the body tests (kg): the whole robot and one wheel")


class ApplyFitRequest(Strict):
    redesign: bool = Field(False, description="then design the controller on the identified profile and apply it")


class BringUpRequest(Strict):
    step: Literal["motors", "gyro_sign", "directions", "gyro_scale"] = Field(..., description=(
        "motors: the robot on its back, wheels free: the battery, the gyro's port, each motor's port and its "
        "tacho's sense. gyro_sign: the robot held upright, then tilted forward (nose down) by hand while the check "
        "reads the gyro. directions: the robot upright on the floor, held lightly at the top: each wheel's motor "
        "pushed forward for 0.15 s, the body's reaction read. gyro_scale (a calibration, not a condition for "
        "runs): the robot held still, then turned one full turn about its axle, slowly (3 s or more), and held as "
        "it was: the gyro's counts per deg/s"))
    robot_lying: bool = Field(False, description="motors on a real NXT: the user laid the robot on its back")
    seconds: float | None = Field(None, ge=1.0, le=20.0, description=(
        "gyro_sign and gyro_scale: how long the check reads the gyro, s (default 4 and 8)"))

    def reading_time(self) -> float:
        return self.seconds if self.seconds is not None else (8.0 if self.step == "gyro_scale" else 4.0)


class ReplayRequest(Strict):
    """Another controller on a recorded run: a design, or the recorded controller with one gain changed."""

    design: DesignRequest | None = Field(None, description="a design (as POST /api/design) to replay with")
    adjust: AdjustRequest | None = Field(None, description="the recorded controller with one gain changed by a "
                                                           "percentage, e.g. {\"gain\": \"q0\", \"percent\": 3}")

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, json_schema_extra={"examples": [
        {"adjust": {"gain": "k_phi", "percent": 3}}, {"design": {"kind": "balance", "r": 4000}}]})


class SetupContinueRequest(Strict):
    """The person did what the setup's waiting step asks (a failed step: try it again)."""

    inputs: dict[str, float] | None = Field(None, description=(
        "what the step asks to enter: body_swing robot_mass_kg (0.05-5) and wheel_mass_kg (0.001-1); "
        "body_swing_mass added_mass_kg (0.02-1) and added_height_m (0.02-0.5). On the emulated brick its person "
        "reads them off the scale when left out"))
    step: str | None = Field(None, description="go back to this earlier step and do it again")
