"""Physical parameters of the robot (paper Table 1) and the two model presets.

Sign convention, once for the whole project: phi > 0 means the body leans
forward, theta > 0 means the wheels have rolled forward.  SI units and radians.

Table 1 prints the wheel inertia as ``Jm = M R^2 / 2`` with M the *body* mass.
That is a typo: a wheel's inertia is its own mass, ``m R^2 / 2`` (NXTway-GS
uses the same).  We follow the physics; the reproduction report lists the
difference.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from sim.errors import ParameterError


@dataclass(frozen=True)
class PhysicalParams:
    """Table 1 of the paper plus the NXT motor constants used by the `nxt` plant.

    Lengths in m, masses in kg, inertias in kg m^2.  ``L`` and ``Jphi`` follow
    Table 1 (``L = H/2``, ``Jphi = M L^2 / 3``) unless given explicitly.
    """

    g: float = 9.81          # gravity, m/s^2
    m: float = 0.03          # mass of one wheel, kg
    R: float = 0.04          # wheel radius, m
    M: float = 0.6           # body mass, kg
    H: float = 0.144         # body height, m
    jm: float = 1e-5         # DC motor rotor inertia, kg m^2
    L_override: float | None = None     # axle -> body centre of mass, m (default H/2)
    Jphi_override: float | None = None  # body pitch inertia, kg m^2 (default M L^2/3)
    Jw_override: float | None = None    # wheel inertia, kg m^2 (default m R^2/2)
    # NXT motor (NXTway-GS, output-shaft referred); used by the `nxt` fidelity only.
    Rm: float = 6.69         # armature resistance, ohm
    Kb: float = 0.468        # back-EMF constant, V s/rad
    Kt: float = 0.317        # torque constant, N m/A
    n: float = 1.0           # gear ratio (Kb, Kt already at the output shaft)
    # The gearbox as it is (sim/physics/drivetrain.py, docs/physics.md).  Philo's no-load current, 60 mA at 9 V
    # (~176 rpm), is 0.019 N m of friction at the output: NXTway-GS folded it into fm = 0.0022 (0.04 N m at
    # that speed, twice the measured); here it is 0.012 N m Coulomb + 0.0004 viscous (0.019 N m), with a
    # static part 1.5 x the Coulomb one (the motor starts at ~5 % PWM).  The split is an assumption the
    # identification of a user's robot replaces.
    fm: float = 0.0004       # body-motor viscous friction, N m s/rad (NXTway-GS: 0.0022)
    fw: float = 0.0          # wheel-floor viscous friction, N m s/rad
    coulomb: float = 0.012   # gearbox Coulomb friction per motor, N m (motor side)
    static: float = 0.018    # gearbox static friction per motor, N m (>= coulomb)
    gap_deg: float = 4.0     # gear backlash, total, deg at the hub (hand measurements: +-2 deg)
    battery_resistance: float = 0.9   # ohm: 6 AA alkaline cells, ~0.15 ohm each fresh (Energizer's handbook)
    idle_current: float = 0.05        # A the brick itself draws (about 50 mA measured, no Bluetooth)
    # The robot seen from above (sim/physics/yaw.py, docs/physics.md): NXTway-GS's wheel spacing and body depth, and the
    # two motors as they come: NXT motors of one kit differ by a few per cent in speed at the same power (the
    # reason NXT-G's "move" block synchronises them); here the left one is 4 % weaker, so a straight drive needs
    # the yaw loop.  A strength scales the motor's voltage: its stall torque and its no-load speed alike.
    W: float = 0.14                   # wheel spacing, centre to centre, m
    D: float = 0.04                   # body depth (front to back), m: yaw inertia M (W^2 + D^2) / 12
    right_motor_strength: float = 1.0
    left_motor_strength: float = 0.96

    def __post_init__(self) -> None:
        for name in ("g", "m", "R", "M", "H", "jm", "Rm", "Kb", "Kt", "n", "W", "D", "right_motor_strength",
                     "left_motor_strength"):
            _check_positive(name, getattr(self, name))
        for name in ("fm", "fw", "coulomb", "static", "gap_deg", "battery_resistance", "idle_current"):
            _check_nonnegative(name, getattr(self, name))
        if self.static < self.coulomb:
            raise ParameterError("static", f"must be at least the Coulomb friction ({self.coulomb} N m): a gearbox "
                                           f"holds at least as much as it drags; got {self.static}")
        for name in ("right_motor_strength", "left_motor_strength"):
            if not 0.5 <= getattr(self, name) <= 1.5:
                raise ParameterError(name, f"must be within [0.5, 1.5] (1: a nominal motor); got {getattr(self, name)}")
        if self.gap_deg > 30:
            raise ParameterError("gap_deg", f"must be within [0, 30] deg; got {self.gap_deg}")
        for name in ("L_override", "Jphi_override", "Jw_override"):
            value = getattr(self, name)
            if value is not None:
                _check_positive(name.removesuffix("_override"), value)

    # -- derived quantities (Table 1) -------------------------------------
    @property
    def L(self) -> float:
        """Distance axle -> body centre of mass, m (Table 1: H/2)."""
        return self.H / 2 if self.L_override is None else self.L_override

    @property
    def Jphi(self) -> float:
        """Body pitch inertia about its centre of mass, kg m^2 (Table 1: M L^2/3)."""
        return self.M * self.L**2 / 3 if self.Jphi_override is None else self.Jphi_override

    @property
    def Jw(self) -> float:
        """Inertia of one wheel, kg m^2 (m R^2/2; see module docstring)."""
        return self.m * self.R**2 / 2 if self.Jw_override is None else self.Jw_override

    @property
    def wheel_inertia_term(self) -> float:
        """(2m + M) R^2 + 2 Jw: the theta-theta entry of the mass matrix, eq. (13)."""
        return (2 * self.m + self.M) * self.R**2 + 2 * self.Jw

    @property
    def body_inertia_term(self) -> float:
        """M L^2 + Jphi: the phi-phi entry of the mass matrix, eq. (14)."""
        return self.M * self.L**2 + self.Jphi

    @property
    def coupling(self) -> float:
        """M L R: the coupling coefficient of eqs. (13)-(14)."""
        return self.M * self.L * self.R

    @property
    def mean_motor_strength(self) -> float:
        """What the forward motion sees of the two motors' strengths (their mean)."""
        return 0.5 * (self.right_motor_strength + self.left_motor_strength)

    @property
    def Jyaw(self) -> float:
        """Body yaw inertia about the vertical through the axle's middle, kg m^2 (NXTway-GS: M (W^2 + D^2) / 12)."""
        return self.M * (self.W**2 + self.D**2) / 12

    def derived(self) -> dict[str, float]:
        """Every derived quantity, by name, for reports and the API."""
        return {
            "L": self.L,
            "Jphi": self.Jphi,
            "Jw": self.Jw,
            "Jw_as_printed_M_R2_over_2": self.M * self.R**2 / 2,
            "wheel_inertia_term": self.wheel_inertia_term,
            "body_inertia_term": self.body_inertia_term,
            "coupling_MLR": self.coupling,
            "A21": self.M * self.g * self.L / self.body_inertia_term,
            "B2": -self.coupling / self.body_inertia_term,
        }

    def as_record(self) -> dict[str, float]:
        """Every parameter and derived quantity, by name (a run's file metadata)."""
        return {k: getattr(self, k) for k in ("g", "m", "R", "M", "H", "jm", "Rm", "Kb", "Kt", "n", "fm", "fw",
                                              "coulomb", "static", "gap_deg", "battery_resistance",
                                              "idle_current", "W", "D", "right_motor_strength",
                                              "left_motor_strength")} | self.derived()

    def ideal_gearbox(self) -> PhysicalParams:
        """This robot with the gearbox the design model assumes: no play, no dry friction, no battery sag, two equal
        motors and NXTway-GS's viscous friction (the model every figure before the truer physics was measured on)."""
        return replace(self, coulomb=0.0, static=0.0, gap_deg=0.0, battery_resistance=0.0, fm=0.0022,
                       right_motor_strength=1.0, left_motor_strength=1.0)

    def with_changes(self, **changes: float) -> PhysicalParams:
        """A copy with some parameters changed; ``L`` and ``Jphi`` may be given directly."""
        mapped = {}
        for key, value in changes.items():
            if key in ("L", "Jphi", "Jw"):
                mapped[f"{key}_override"] = value
            elif key in self.__dataclass_fields__:
                mapped[key] = value
            else:
                raise ParameterError(key, "is not a parameter of the robot")
        return replace(self, **mapped)


@dataclass(frozen=True)
class LinearReducedModel:
    """The linearized reduced model (29)-(30): phi_ddot = a21 phi + b2 v.

    The nonlinear reduced model (27) has exactly the same two numbers:
    phi_ddot = a21 sin(phi) + b2 cos(phi) v, so this also defines it.
    """

    a21: float   # 1/s^2
    b2: float    # rad/s^2 per (rad/s^2) of wheel acceleration; negative
    name: str = "custom"
    physical: PhysicalParams | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        _check_finite("a21", self.a21)
        _check_finite("b2", self.b2)
        if self.b2 == 0:
            raise ParameterError("b2", "must be non-zero: with b2 = 0 the input has no effect (uncontrollable)")


PUBLISHED_A21 = 82.2128      # eq. (42) denominator
PUBLISHED_B2 = -0.335562     # eq. (42) numerator


def table1() -> PhysicalParams:
    """Table 1 of the paper, g = 9.81."""
    return PhysicalParams()


ROBOT_FIELDS = ("g", "m", "R", "M", "H", "jm", "L", "Jphi", "Jw", "Rm", "Kb", "Kt", "n", "fm", "fw", "coulomb",
                "static", "gap_deg", "battery_resistance", "idle_current", "W", "D", "right_motor_strength",
                "left_motor_strength")


def robot_params(changes: dict[str, float], field_prefix: str = "robot") -> PhysicalParams:
    """Table 1 and the measured gearbox with some parameters changed by name (a plant's ``robot`` settings);
    a ParameterError names the field as ``robot.NAME`` and says the limit."""
    for name, value in changes.items():
        if name not in ROBOT_FIELDS:
            raise ParameterError(f"{field_prefix}.{name}", f"is not a parameter of the robot; they are "
                                                           f"{', '.join(ROBOT_FIELDS)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterError(f"{field_prefix}.{name}", f"must be a finite number; got {value!r}")
    try:
        return table1().with_changes(**{k: float(v) for k, v in changes.items()})
    except ParameterError as exc:
        raise ParameterError(f"{field_prefix}.{exc.field}", exc.message) from None


def linear_model_from_params(p: PhysicalParams, name: str = "table1") -> LinearReducedModel:
    """A21 = M g L / (M L^2 + Jphi), B2 = -M L R / (M L^2 + Jphi): eq. (30)."""
    return LinearReducedModel(
        a21=p.M * p.g * p.L / p.body_inertia_term,
        b2=-p.coupling / p.body_inertia_term,
        name=name,
        physical=p,
    )


def published_model() -> LinearReducedModel:
    """The reduced linear model exactly as printed in eq. (42)."""
    return LinearReducedModel(a21=PUBLISHED_A21, b2=PUBLISHED_B2, name="published")


MODEL_PRESETS = ("table1", "published")


def model_preset(name: str) -> LinearReducedModel:
    """``table1`` (physics of Table 1) or ``published`` (eq. (42) as printed)."""
    if name == "table1":
        return linear_model_from_params(table1(), "table1")
    if name == "published":
        return published_model()
    raise ParameterError("model", f"must be one of {', '.join(MODEL_PRESETS)}; got {name!r}")


def _check_finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ParameterError(name, f"must be a finite number; got {value!r}")


def _check_positive(name: str, value: float) -> None:
    _check_finite(name, value)
    if value <= 0:
        raise ParameterError(name, f"must be > 0; got {value!r}")


def _check_nonnegative(name: str, value: float) -> None:
    _check_finite(name, value)
    if value < 0:
        raise ParameterError(name, f"must be >= 0; got {value!r}")


def parse_robot(items: list[str]) -> dict[str, float]:
    """``NAME=VALUE`` items (the CLI's --robot) as a plant's robot settings, checked as robot_params checks them."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ParameterError("robot", f"{item!r} is not NAME=NUMBER (e.g. gap_deg=2)") from None
    robot_params(out)
    return out
