"""The record contract: every record the service produces, defined once.

From these models come the MCAP channels' JSON Schemas (``mcap_schema``), the
WebSocket payloads and MCAP messages (``to_json``: the very same bytes for both),
the CSV columns (``csv_columns``) and the OpenAPI response models of the REST API.
Conventions: SI units and radians; phi > 0 leans forward, theta > 0 rolls forward;
``t`` is seconds since the run started, ``k`` the sample index.
"""
from __future__ import annotations

import math
import re
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model

from sim.kinds.law_registry import KINDS, gain_names
from sim.studies.excitation import Excitation

RUN_ID = re.compile(r"^[0-9]{8}-[0-9]{6}-[0-9a-f]{6}$")     # e.g. 20261213-101500-a1b2c3
RUN_ID_PATTERN = RUN_ID.pattern


class Record(BaseModel):
    # NaN or infinity (a diverging plant) serialize as null: the JSON stays valid for every reader
    model_config = ConfigDict(ser_json_inf_nan="null")


class StateRecord(Record):
    """/pendulum/state: what the controller saw at sample k, and what it sent."""

    k: int
    t: float = Field(description="s since the run started")
    phi: float = Field(description="body angle, rad (> 0 leans forward)")
    phi_dot: float = Field(description="body rate, rad/s")
    theta: float = Field(description="wheel angle, rad (> 0 rolls forward)")
    theta_dot: float = Field(description="wheel rate, rad/s")
    u: float = Field(description="controller output (v in rad/s^2, or volts)")
    saturated: bool = Field(description="the output limit clipped u")
    gyro_raw: int | None = Field(None, description="HiTechnic gyro counts (NXT plants)")
    tacho_deg: float | None = Field(None, description="the wheels' mean tacho, deg (NXT plants; whole or half "
                                                      "degrees: the mean of two whole-degree counts)")
    tacho_right: int | None = Field(None, description="right wheel's tacho, whole degrees as it rolls forward (NXT)")
    tacho_left: int | None = Field(None, description="left wheel's tacho, whole degrees as it rolls forward (NXT)")
    heading: float | None = Field(None, description="rad from the two tachos, R/W (right - left) (> 0 turned left)")
    x: float | None = Field(None, description="m: the tachos' odometry, along the heading the run started with")
    y: float | None = Field(None, description="m: the tachos' odometry, to the left of it")
    steer: float | None = Field(None, description="V the yaw loop added to the right motor and took from the left")
    drive_speed: float | None = Field(None, description="driving: the commanded forward speed, m/s")
    drive_turn: float | None = Field(None, description="driving: the commanded turn rate, rad/s (> 0 left)")
    drive_fresh: bool | None = Field(None, description="driving: the command is younger than the dead-man time "
                                                       "(false: the references are returning to zero)")
    drive_age: float | None = Field(None, description="driving: s since the command in force arrived (null: none "
                                                      "yet this run)")
    ref_speed: float | None = Field(None, description="driving: the speed reference the balancer tracked, m/s")
    ref_turn: float | None = Field(None, description="driving: the turn-rate reference, rad/s")
    ref_theta: float | None = Field(None, description="driving: the wheels' angle reference, rad")
    ref_heading: float | None = Field(None, description="driving: the heading reference, rad")
    gyro_offset: float | None = Field(None, description="gyro offset as tracked by the slow low-pass, counts "
                                                        "(NXT plants)")
    read_to_write: float | None = Field(None, description="s from the first sensor telegram to the motor "
                                                          "telegram of this sample (NXT plants)")
    volts: float | None = Field(None, description="motor voltage commanded, V (NXT plants: u itself for the "
                                                  "balancing controller, u through the motor model for the PID)")
    battery_mv: float | None = Field(None, description="NXT plants: the battery's last reading, mV (the volts -> "
                                                       "PWM conversion used it)")
    excitation: float | None = Field(None, description="identification experiments: V added to the command (the "
                                                       "wheels-free motor test: the command itself)")
    true_phi: float | None = Field(None, description="simulated plants: the true state")
    true_phi_dot: float | None = None
    true_theta: float | None = None
    true_theta_dot: float | None = None
    true_x: float | None = Field(None, description="emulated and nxt-fidelity robots: the true position, m")
    true_y: float | None = None
    true_yaw: float | None = Field(None, description="the true heading, rad")


class TimingRecord(Record):
    """/pendulum/timing: how the loop kept its period at sample k."""

    k: int
    t: float
    lateness: float = Field(description="s the tick started after its deadline")
    period: float = Field(description="s since the previous tick started")
    compute: float = Field(description="s from the start of read to the end of write: on NXT plants the "
                                       "read-to-write latency of the link (sensor telegrams to motor telegram)")
    missed: int = Field(description="deadlines missed so far in the run")
    round_trip: float | None = Field(None, description="s for the sensor telegrams (NXT plants)")


class ShadowRecord(Record):
    """/pendulum/shadow: the design model in closed loop with a copy of the controller at sample k
    (sim/studies/model_check/shadow.py), beside the measured run."""

    k: int
    t: float
    phi: float = Field(description="rad, the model's body angle")
    u: float = Field(description="the model controller's output (the PID's u, or volts for the balancer)")
    phi_error: float = Field(description="rad, measured phi minus the model's")
    gap_rms: float = Field(description="rad, RMS of phi_error over the last 2 s")


class ModelTrustRecord(Record):
    """/pendulum/model_trust: how well the profile's drivetrain explains the run (sim/studies/model_check/trust.py): a
    window of 0.4 s from sample k, its start fitted; what no start explains, against what an exact model leaves."""

    k: int
    t: float
    window_counts: float = Field(description="gyro counts: RMS of what the window's best fit leaves")
    figure_counts: float | None = Field(None, description="gyro counts: the 10th percentile of the windows over "
                                                          "the last 10 s")
    floor_counts: float = Field(description="gyro counts: what an exact model leaves (the gyro's noise, rounded)")
    ratio: float | None = Field(None, description="figure / floor: 1 for an exact model")


class EventRecord(Record):
    """/pendulum/events: run started or ended, a push, a gain change."""

    k: int
    t: float
    type: str
    message: str
    phi_dot_change: float | None = Field(None, description="a push: the body rate's jump, rad/s (what a replay "
                                                           "gives again)")


class _ControllerChange(Record):
    k: int
    t: float
    kind: str = Field("pid", description=f"the controller kind: {' | '.join(KINDS)}")
    source: str = Field(description="design | adjust | put | undo | plant | foxglove")


# /pendulum/controller: gains in force from sample k on.  One optional field per gain of every registered
# controller kind (sim/kinds/law_registry.py): a new kind's gains join the record, its schema and the file.
_GAIN_FIELDS: dict[str, Any] = {name: (float | None, None) for name in gain_names()}
ControllerRecord: type[Record] = create_model("ControllerRecord", __base__=_ControllerChange, **_GAIN_FIELDS)
ControllerRecord.__doc__ = "/pendulum/controller: the gains in force from sample k on (the live kind's)."


class RunRequest(BaseModel):
    """What a run was asked to do, in SI units (the REST body takes degrees)."""

    model_config = ConfigDict(frozen=True)

    phi0: float = Field(math.radians(0.6), description="initial lean, rad")
    phi_dot0: float = Field(0.0, description="initial body rate, rad/s")
    duration: float | None = Field(None, description="s; null = until stopped")
    fall_limit: float = Field(math.radians(45.0), description="rad")
    realtime: bool = Field(True, description="false: simulated time, as fast as the machine goes")
    excitation: Excitation | None = Field(None, description="an identification experiment (sim/studies/excitation.py)")
    replay_of: str | None = Field(None, description="a replay: the recorded run it re-simulates")
    pushes: tuple[tuple[int, float], ...] = Field((), description="a replay: (sample, rad/s) pushes to give")
    drives: tuple[tuple[int, float, float], ...] = Field((), description="a replay: (sample, m/s, rad/s) drive "
                                                         "commands in force from that sample on")


class RunInfo(BaseModel):
    """One run as the API lists it; the MCAP file's metadata holds the same fields."""

    model_config = ConfigDict(ser_json_inf_nan="null")

    id: str
    status: Literal["running", "ending", "ended", "unreadable"]
    started_at: float | None = Field(None, description="unix time, s")
    duration: float | None = Field(None, description="s of run time (simulated time for offline runs)")
    end_reason: str | None = None
    end_message: str | None = None
    plant: dict[str, Any] | None = None
    gains: dict[str, float] | None = None
    sample_time: float | None = None
    u_limit: float | None = None
    request: RunRequest | None = None
    calibration: dict[str, Any] = Field(default_factory=dict)
    summary: dict[str, Any] = Field(default_factory=dict)
    samples: int = 0
    gain_changes: list[dict[str, Any]] = Field(default_factory=list, description="every change applied during "
                                               "the run: sample k, time t, journal entry, source, kind, gains")
    recording: Literal["ok", "failed"] = Field("ok", description="failed: the file ended early (see "
                                                "recording_error); what it holds is readable up to there")
    recording_error: str | None = None


# --------------------------------------------------------------------------- derived forms
CHANNELS: dict[str, tuple[str, type[Record]]] = {
    "/pendulum/state": ("pendulum.State", StateRecord),
    "/pendulum/timing": ("pendulum.Timing", TimingRecord),
    "/pendulum/events": ("pendulum.Event", EventRecord),
    "/pendulum/controller": ("pendulum.Controller", ControllerRecord),
    "/pendulum/shadow": ("pendulum.Shadow", ShadowRecord),
    "/pendulum/model_trust": ("pendulum.ModelTrust", ModelTrustRecord),
}


def mcap_schema(name: str, model: type[BaseModel]) -> dict[str, Any]:
    """The JSON Schema of a channel, in the subset every viewer reads (reference section 4.1):
    one plain type per property, no ``null`` and no type lists (optional fields are omitted
    from a message instead)."""
    properties = {}
    for field, spec in model.model_json_schema()["properties"].items():
        choices = spec.get("anyOf", [spec])
        kind = next(c["type"] for c in choices if c.get("type") != "null")
        entry = {"type": kind}
        if "description" in spec:
            entry["description"] = spec["description"]
        properties[field] = entry
    return {"type": "object", "title": name, "properties": properties}


def to_json(record: Record) -> str:
    """The one serialization of a record, for MCAP and the WebSocket alike (absent fields omitted)."""
    return record.model_dump_json(exclude_none=True)


def csv_columns() -> list[str]:
    """The state record's fields, in order: the CSV download's header."""
    return list(StateRecord.model_fields)
