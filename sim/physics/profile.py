"""The robot profile: every physical parameter the `nxt` physics uses, each with where its value came from.

A profile is what a user says (or found out) their robot is: the paper's Table 1 and the NXTway-GS motor
constants are only its defaults.  Each parameter carries its provenance: ``default`` (Table 1, NXTway-GS,
the measured gearbox of sim/physics/params.py), ``user`` (entered), or ``identified`` (fitted to a recorded run,
with the run's id and an approximate 95 % interval).  The gyro's scale and offset behaviour and the
battery are parameters too; the wiring (which port has the gyro, which motors drive the wheels, which way
round) is the bring-up check's finding.

The file is TOML (read by the standard library, written by tomli-w): one line per parameter, meant to be
read, edited and kept in git beside the robot's program.  Pure values; no I/O here but text in and out.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from typing import Any

import tomli_w

from sim.errors import ParameterError
from sim.physics.nxt_io import BATTERY_DEFAULT_MV
from sim.physics.nxt_robot import GyroConfig
from sim.physics.params import PhysicalParams, robot_params, table1

SOURCES = ("default", "user", "identified")
DERIVED = ("L", "Jphi", "Jw")        # Table 1 derives them (H/2, M L^2/3, m R^2/2) until one is given


@dataclass(frozen=True)
class Spec:
    unit: str
    description: str
    low: float | None = None          # inclusive limits (the physics' own checks come on top)
    high: float | None = None


PARAMETERS: dict[str, Spec] = {
    "m": Spec("kg", "mass of one wheel", 1e-4, 1.0),
    "R": Spec("m", "wheel radius (the NXT kit's tyres: 0.028 or 0.0408)", 0.005, 0.2),
    "M": Spec("kg", "body mass (brick, batteries, motors, frame)", 0.01, 5.0),
    "H": Spec("m", "body height", 0.01, 1.0),
    "L": Spec("m", "axle to the body's centre of mass (Table 1: H/2)", 0.001, 1.0),
    "Jphi": Spec("kg m^2", "body pitch inertia about its centre of mass (Table 1: M L^2/3)", 1e-7, 1.0),
    "Jw": Spec("kg m^2", "inertia of one wheel (m R^2/2)", 1e-9, 0.1),
    "jm": Spec("kg m^2", "DC motor rotor inertia", 1e-8, 1e-2),
    "Rm": Spec("ohm", "armature resistance", 0.1, 100.0),
    "Kb": Spec("V s/rad", "back-EMF constant (output shaft)", 0.01, 5.0),
    "Kt": Spec("N m/A", "torque constant (output shaft)", 0.01, 5.0),
    "n": Spec("", "gear ratio (1: Kb, Kt already at the output shaft)", 0.01, 1000.0),
    "fm": Spec("N m s/rad", "viscous friction, body to motor", 0.0, 0.1),
    "fw": Spec("N m s/rad", "viscous friction, wheel to floor", 0.0, 0.1),
    "coulomb": Spec("N m", "gearbox Coulomb friction per motor", 0.0, 0.5),
    "static": Spec("N m", "gearbox static friction per motor (>= coulomb)", 0.0, 0.5),
    "gap_deg": Spec("deg", "gear backlash, total, at the hub", 0.0, 30.0),
    "battery_resistance": Spec("ohm", "the cells' internal resistance", 0.0, 10.0),
    "idle_current": Spec("A", "what the brick itself draws", 0.0, 1.0),
    "W": Spec("m", "wheel spacing, centre to centre (NXTway-GS: 0.14)", 0.02, 1.0),
    "D": Spec("m", "body depth, front to back (its yaw inertia: M (W^2 + D^2)/12)", 0.005, 1.0),
    "right_motor_strength": Spec("", "the right motor's voltage-to-torque and speed relative to nominal", 0.5, 1.5),
    "left_motor_strength": Spec("", "the left motor's, relative to nominal (NXT motors differ by a few %)", 0.5, 1.5),
    "battery_mv": Spec("mV", "the cells' open-circuit voltage", 4000.0, 10000.0),
    "gyro_scale": Spec("counts/(deg/s)", "HiTechnic gyro counts per deg/s", 0.2, 5.0),
    "gyro_offset": Spec("counts", "gyro reading at rest (nominal; calibrated at each run)", 0.0, 1023.0),
    "gyro_noise": Spec("counts", "standard deviation of a gyro reading", 0.0, 20.0),
    "gyro_drift": Spec("counts/sqrt(s)", "random walk of the gyro's offset", 0.0, 5.0),
}
PHYSICS = tuple(k for k in PARAMETERS if k not in ("battery_mv", "gyro_scale", "gyro_offset", "gyro_noise",
                                                    "gyro_drift"))
GYRO_FIELDS = {"gyro_scale": "counts_per_deg_s", "gyro_offset": "offset", "gyro_noise": "noise_counts",
               "gyro_drift": "drift_counts_per_sqrt_s"}


def default_values() -> dict[str, float]:
    p, g = table1(), GyroConfig()
    values = {k: float(getattr(p, k)) for k in PHYSICS}
    values.update({k: float(getattr(g, f)) for k, f in GYRO_FIELDS.items()})
    values["battery_mv"] = BATTERY_DEFAULT_MV
    return values


@dataclass(frozen=True)
class Provenance:
    source: str = "default"
    note: str = ""
    run: str | None = None                           # the run it was identified from
    interval: tuple[float, float] | None = None      # approximate 95 % interval of an identified value

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"source": self.source}
        if self.note:
            out["note"] = self.note
        if self.run:
            out["run"] = self.run
        if self.interval:
            out["interval"] = [float(self.interval[0]), float(self.interval[1])]
        return out


PORT_NAMES = ("A", "B", "C")
SENSOR_NAMES = ("S1", "S2", "S3", "S4")


@dataclass(frozen=True)
class Wiring:
    """How the robot is wired (the bring-up check finds it): NXTway-GS's by default."""

    gyro_port: int = 3                 # 0..3 = S1..S4
    gyro_sign: int = 1                 # +1: counts rise when the body pitches forward; -1 mounted the other way
    right_motor: int = 1               # 0..2 = A..C
    left_motor: int = 2
    right_sign: int = 1                # +1: positive power rolls that wheel forward
    left_sign: int = 1

    def __post_init__(self) -> None:
        if self.gyro_port not in range(4):
            raise ParameterError("wiring.gyro", f"must be one of {', '.join(SENSOR_NAMES)}; got {self.gyro_port}")
        for name in ("right_motor", "left_motor"):
            if getattr(self, name) not in range(3):
                raise ParameterError(f"wiring.{name}", f"must be one of {', '.join(PORT_NAMES)}")
        if self.right_motor == self.left_motor:
            raise ParameterError("wiring.left_motor", "must be another port than the right motor's")
        for name in ("gyro_sign", "right_sign", "left_sign"):
            if getattr(self, name) not in (1, -1):
                raise ParameterError(f"wiring.{name}", f"must be 1 or -1; got {getattr(self, name)}")

    def as_dict(self) -> dict[str, Any]:
        return {"gyro": SENSOR_NAMES[self.gyro_port], "gyro_sign": self.gyro_sign,
                "right_motor": PORT_NAMES[self.right_motor], "left_motor": PORT_NAMES[self.left_motor],
                "right_sign": self.right_sign, "left_sign": self.left_sign}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Wiring:
        known = {"gyro", "gyro_sign", "right_motor", "left_motor", "right_sign", "left_sign"}
        for key in d:
            if key not in known:
                raise ParameterError(f"wiring.{key}", f"is not a wiring entry; they are {', '.join(sorted(known))}")

        def port(key: str, names: tuple[str, ...], default: int) -> int:
            value = d.get(key)
            if value is None:
                return default
            if isinstance(value, str) and value.upper() in names:
                return names.index(value.upper())
            raise ParameterError(f"wiring.{key}", f"must be one of {', '.join(names)}; got {value!r}")

        w = cls()
        def sign(key: str) -> int:
            value = d.get(key, 1)
            if isinstance(value, bool) or value not in (1, -1):
                raise ParameterError(f"wiring.{key}", f"must be 1 or -1; got {value!r}")
            return int(value)

        return cls(port("gyro", SENSOR_NAMES, w.gyro_port), sign("gyro_sign"),
                   port("right_motor", PORT_NAMES, w.right_motor), port("left_motor", PORT_NAMES, w.left_motor),
                   sign("right_sign"), sign("left_sign"))


@dataclass(frozen=True)
class BringUp:
    """The bring-up check's last result: a run on a robot that failed it is refused with ``reasons``."""

    checked: bool = False
    passed: bool = False
    reasons: tuple[str, ...] = ()
    battery_mv: float | None = None
    at: str = ""                                  # ISO time of the check
    done: tuple[str, ...] = ()                    # the steps made: motors, gyro_sign

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"checked": self.checked, "passed": self.passed, "reasons": list(self.reasons),
                               "done": list(self.done)}
        if self.battery_mv is not None:
            out["battery_mv"] = self.battery_mv
        if self.at:
            out["at"] = self.at
        return out


@dataclass(frozen=True)
class RobotProfile:
    """Values of every parameter (defaults filled in), their provenance, the wiring, the bring-up result."""

    name: str = "Table 1 (the paper) and NXTway-GS"
    values: dict[str, float] = field(default_factory=default_values)
    provenance: dict[str, Provenance] = field(default_factory=dict)
    wiring: Wiring = field(default_factory=Wiring)
    bring_up: BringUp = field(default_factory=BringUp)

    def source(self, name: str) -> Provenance:
        return self.provenance.get(name, Provenance())

    def _given(self, name: str) -> bool:
        return self.source(name).source != "default"

    # -- what the physics and the models take -----------------------------------------------------
    def physics_changes(self) -> dict[str, float]:
        """The physical parameters that differ from the defaults, as a plant's ``robot`` settings (derived
        ones, L, Jphi and Jw, only when given: otherwise they follow H, M, m and R as Table 1 says)."""
        defaults = default_values()
        out = {}
        for k in PHYSICS:
            if k in DERIVED:
                if self._given(k):
                    out[k] = self.values[k]
            elif self.values[k] != defaults[k]:
                out[k] = self.values[k]
        return out

    def params(self) -> PhysicalParams:
        return robot_params(self.physics_changes())

    def gyro(self) -> GyroConfig:
        return GyroConfig(**{f: self.values[k] for k, f in GYRO_FIELDS.items()}, sign=float(self.wiring.gyro_sign))

    # -- changes ----------------------------------------------------------------------------------
    def with_values(self, changes: dict[str, Any], provenance: Provenance) -> RobotProfile:
        """A copy with ``changes`` (name -> number), all checked before any is taken (ParameterError naming
        ``parameters.NAME`` and the limit)."""
        return self.with_entries({name: (value, provenance) for name, value in changes.items()})

    def with_entries(self, changes: dict[str, tuple[Any, Provenance]]) -> RobotProfile:
        """A copy with ``changes`` (name -> (number, its provenance)), taken together: the checks between
        parameters (static >= Coulomb) see them all at once."""
        values = dict(self.values)
        for name, (value, _prov) in changes.items():
            spec = PARAMETERS.get(name)
            if spec is None:
                raise ParameterError(f"parameters.{name}", f"is not a parameter of the robot; they are "
                                                           f"{', '.join(PARAMETERS)}")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParameterError(f"parameters.{name}", f"must be a finite number ({spec.unit}); got {value!r}")
            if (spec.low is not None and value < spec.low) or (spec.high is not None and value > spec.high):
                raise ParameterError(f"parameters.{name}", f"must be within [{spec.low:g}, {spec.high:g}] "
                                                           f"{spec.unit}; got {value:g}")
            values[name] = float(value)
        prov = dict(self.provenance)
        prov.update({name: p for name, (_value, p) in changes.items()})
        out = replace(self, values=_derive(values, prov), provenance=prov)
        try:
            out.params()                     # the physics' own checks (static >= coulomb, ...)
        except ParameterError as exc:
            raise ParameterError(f"parameters.{exc.field.removeprefix('robot.')}", exc.message) from None
        return out

    def with_robot_settings(self, robot: dict[str, float], note: str = "PUT /api/plant") -> RobotProfile:
        """The profile a plant's ``robot`` settings imply: those values entered, every other physical
        parameter back at its default (what `PUT /api/plant {"robot": ...}` has always meant)."""
        defaults = default_values()
        values = dict(self.values)
        prov = dict(self.provenance)
        for k in PHYSICS:
            if k in robot:
                values[k], prov[k] = float(robot[k]), Provenance("user", note)
            else:
                values[k] = defaults[k]
                prov.pop(k, None)
        return replace(self, values=_derive(values, prov), provenance=prov)

    # -- views --------------------------------------------------------------------------------------
    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name,
                "parameters": {k: {"value": self.values[k], "unit": PARAMETERS[k].unit,
                                   "description": PARAMETERS[k].description, **self.source(k).as_dict()}
                               for k in PARAMETERS},
                "wiring": self.wiring.as_dict(), "bring_up": self.bring_up.as_dict()}

    def to_toml(self) -> str:
        """The profile as a file: one line per parameter (an inline table, its unit and meaning as a comment)."""
        header = ("# nxt-balance robot profile: every physical parameter of the robot, with where it came from\n"
                  "# (source: default = Table 1 / NXTway-GS, user = entered, identified = fitted to a run, with\n"
                  "# its approximate 95 % interval).  Edit, keep in git, and start the service with\n"
                  "# `nxt-balance serve --robot THIS_FILE`.\n")
        lines = [header + tomli_w.dumps({"name": self.name}), "[parameters]"]
        for k in PARAMETERS:
            entry = ", ".join(f"{key} = {_toml_value(v)}" for key, v in
                              {"value": self.values[k], **self.source(k).as_dict()}.items())
            spec = PARAMETERS[k]
            lines.append(f"{k} = {{ {entry} }}  # {spec.unit + ': ' if spec.unit else ''}{spec.description}")
        lines.append("")
        lines.append(tomli_w.dumps({"wiring": self.wiring.as_dict()}))
        lines.append(tomli_w.dumps({"bring_up": self.bring_up.as_dict()}))
        return "\n".join(lines)

    @classmethod
    def from_toml(cls, text: str) -> RobotProfile:
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError("profile", f"is not valid TOML: {exc}") from None
        return cls.from_dict(doc)

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> RobotProfile:
        for key in doc:
            if key not in ("name", "parameters", "wiring", "bring_up"):
                raise ParameterError(key, "is not a part of a robot profile (name, parameters, wiring, bring_up)")
        profile = cls(name=str(doc.get("name", "my robot")))
        params = doc.get("parameters", {})
        if not isinstance(params, dict):
            raise ParameterError("parameters", "must be a table of NAME = {value = ..., source = ...}")
        by_source: dict[Provenance, dict[str, Any]] = {}
        for name, entry in params.items():
            if not isinstance(entry, dict):
                entry = {"value": entry, "source": "user"}
            unknown = set(entry) - {"value", "source", "note", "run", "interval"}
            if unknown:
                raise ParameterError(f"parameters.{name}.{sorted(unknown)[0]}",
                                     "is not a field of a parameter (value, source, note, run, interval)")
            if "value" not in entry:
                raise ParameterError(f"parameters.{name}.value", "is missing")
            source = entry.get("source", "user")
            if source not in SOURCES:
                raise ParameterError(f"parameters.{name}.source", f"must be one of {', '.join(SOURCES)}")
            prov = Provenance(source, str(entry.get("note", "")),
                              _optional_text(entry.get("run"), f"parameters.{name}.run"),
                              _interval(entry.get("interval"), f"parameters.{name}.interval"))
            by_source.setdefault(prov, {})[name] = entry["value"]
        for prov, changes in by_source.items():
            profile = profile.with_values(changes, prov)
        # defaults stay "default" in provenance (a file written by to_toml lists every parameter)
        prov_map = {k: v for k, v in profile.provenance.items() if v.source != "default"}
        profile = replace(profile, provenance=prov_map, values=_derive(dict(profile.values), prov_map))
        wiring_doc = doc.get("wiring", {}) or {}
        if not isinstance(wiring_doc, dict):
            raise ParameterError("wiring", "must be a table (gyro = \"S4\", right_motor = \"B\", ...)")
        wiring = Wiring.from_dict(wiring_doc)
        b = doc.get("bring_up", {}) or {}
        if not isinstance(b, dict) or not isinstance(b.get("reasons", []), list) or not isinstance(
                b.get("done", []), list):
            raise ParameterError("bring_up", "must be a table: checked, passed, reasons = [...], done = [...]")
        battery = b.get("battery_mv")
        if battery is not None and (isinstance(battery, bool) or not isinstance(battery, (int, float))):
            raise ParameterError("bring_up.battery_mv", f"must be a number of mV; got {battery!r}")
        bring_up = BringUp(bool(b.get("checked", False)), bool(b.get("passed", False)),
                           tuple(str(r) for r in b.get("reasons", [])), battery, str(b.get("at", "")),
                           tuple(str(d) for d in b.get("done", [])))
        return replace(profile, wiring=wiring, bring_up=bring_up)


def _optional_text(value: Any, field: str) -> str | None:
    if value is None or isinstance(value, str):
        return value
    raise ParameterError(field, f"must be text; got {value!r}")


def _interval(value: Any, field: str) -> tuple[float, float] | None:
    if value is None:
        return None
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
        raise ParameterError(field, f"must be [low, high], two numbers; got {value!r}")
    return float(value[0]), float(value[1])


def _toml_value(value: Any) -> str:
    return tomli_w.dumps({"v": value})[4:].strip()


def _derive(values: dict[str, float], prov: dict[str, Provenance]) -> dict[str, float]:
    """L, Jphi and Jw follow Table 1's formulas unless given."""
    out = dict(values)
    given = {k for k, p in prov.items() if p.source != "default"}
    if "L" not in given:
        out["L"] = out["H"] / 2
    if "Jphi" not in given:
        out["Jphi"] = out["M"] * out["L"] ** 2 / 3
    if "Jw" not in given:
        out["Jw"] = out["m"] * out["R"] ** 2 / 2
    return out


# --------------------------------------------------------------------------- a robot to rehearse on
REHEARSAL_SPREAD = 0.25             # +-25 % on M, L, R, Kt, Kb, friction (issue 19's targets)
REHEARSAL_GAP_DEG = (2.0, 4.0)


def rehearsal_robot(seed: int, spread: float = REHEARSAL_SPREAD) -> RobotProfile:
    """A robot that is not Table 1, drawn from ``seed``: M, L, R, Kt, Kb, fm, coulomb (static 1.5 x) each
    uniform within +-``spread`` of the default, the gap uniform in 2-4 deg, Jphi = M L^2/3 of the drawn body,
    the gyro's scale within +-5 % and its offset within 560-640 counts.  What the emulated brick is given
    with ``--emulated-robot random:SEED``: the truth an identification is tested against."""
    import numpy as np
    rng = np.random.default_rng(int(seed))
    d = default_values()

    def scaled(name: str) -> float:
        return float(d[name] * (1 + rng.uniform(-spread, spread)))
    values = {k: scaled(k) for k in ("M", "R", "Kt", "Kb", "fm", "coulomb")}
    values["L"] = float(d["H"] / 2 * (1 + rng.uniform(-spread, spread)))
    values["Jphi"] = values["M"] * values["L"] ** 2 / 3
    values["static"] = 1.5 * values["coulomb"]
    values["gap_deg"] = float(rng.uniform(*REHEARSAL_GAP_DEG))
    values["gyro_scale"] = float(d["gyro_scale"] * (1 + rng.uniform(-0.05, 0.05)))
    values["gyro_offset"] = float(rng.uniform(560, 640))
    return RobotProfile(name=f"rehearsal robot random:{seed}").with_values(
        values, Provenance("user", f"drawn by random:{seed} (+-{spread:.0%})"))


def parse_rehearsal(spec: str, read_text: Any = None) -> RobotProfile:
    """``random:SEED`` or a profile file, then optionally ``,KEY=VALUE`` wiring changes that wire the
    emulated robot wrongly on purpose (gyro=S2, gyro_sign=-1, right_motor=A, left_sign=-1, ...)."""
    head, *wiring_items = [part.strip() for part in spec.split(",")]
    if head.startswith("random:"):
        try:
            seed = int(head.removeprefix("random:"))
        except ValueError:
            raise ParameterError("emulated_robot", f"random:SEED needs a whole number; got {head!r}") from None
        profile = rehearsal_robot(seed)
    else:
        if read_text is None:
            from pathlib import Path
            read_text = lambda name: Path(name).read_text()  # noqa: E731
        try:
            text = read_text(head)
        except OSError as exc:
            raise ParameterError("emulated_robot", f"cannot read {head!r}: {exc.strerror}") from None
        profile = RobotProfile.from_toml(text)
    if wiring_items:
        changes: dict[str, Any] = profile.wiring.as_dict()
        for item in wiring_items:
            key, sep, value = item.partition("=")
            if not sep:
                raise ParameterError("emulated_robot", f"{item!r} is not KEY=VALUE (e.g. gyro=S2, left_sign=-1)")
            changes[key.strip()] = int(value) if key.strip().endswith("sign") else value.strip()
        profile = replace(profile, wiring=Wiring.from_dict(changes))
    return profile


def profile_file(items: list[str]) -> str | None:
    """The profile file among ``--robot FILE|NAME=VALUE ...`` items (the one that is not NAME=VALUE), if any."""
    files = [item for item in items if "=" not in item]
    if len(files) > 1:
        raise ParameterError("robot", f"one profile file at most; got {', '.join(files)}")
    return files[0] if files else None


def profile_from_arguments(items: list[str], read_text: Any = None) -> RobotProfile:
    """``--robot FILE|NAME=VALUE ...``: the profile file's (at most one; else the defaults), then the NAME=VALUE
    changes (sim/physics/params.py ``parse_robot``), as the user's."""
    from pathlib import Path

    from sim.physics.params import parse_robot
    path = profile_file(items)
    profile = RobotProfile()
    if path is not None:
        try:
            text = (read_text or (lambda f: Path(f).read_text()))(path)
        except OSError as exc:
            raise ParameterError("robot", f"cannot read the profile {path!r}: {exc.strerror}") from None
        profile = RobotProfile.from_toml(text)
    changes = parse_robot([item for item in items if "=" in item])
    return profile.with_values(changes, Provenance("user", "--robot")) if changes else profile
