"""The body identified from swings: the robot held up by its wheels, the body a compound pendulum below the axle.

What a person can do with things at hand (issue 31): a kitchen scale weighs the robot and a wheel; held by its
wheels, the body lifted to one side and let go swings below the axle with the motors' outputs floating, and the
gyro reads its rate.  For small swings about hanging, with J1 = Jphi + M L^2 + 2 n^2 Jm the inertia about the
axle (the rotors turn with the body relative to the held wheels):

    J1 delta'' = -M g L sin(delta) - 2 fm delta' - 2 T_c sign(delta')            (floating)

so the period gives w2 = M g L / J1 and the decay the drivetrain's friction.  Then the motors push the body
a few times (brake mode: their back-EMF brakes it too), J1 delta'' = ... - 2 alpha V, which gives alpha / J1.
A second swing with a mass m taped d from the axle (w2' = (M g L + m g d) / (J1 + m d^2)) separates the two:

    J1 = m d (d w2' - g) / (w2 - w2'),   M L = J1 w2 / g,   L = M L / M,   Jphi = J1 - M L^2 - 2 n^2 Jm,
    alpha = (alpha / J1) J1,   Kt = alpha Rm / n  (Rm, n, Jm: the profile's; Rm is not identified here).

Each swing is fitted by output error on the gyro's rate (scipy least_squares on the pendulum of
sim/kernels/replay_kernels.py ``swing_rates``), from the moment the body was let go (its largest excursion).
What it leaves out: the rotors' inertia crossing the gear play at each reversal (2 n^2 Jm is ~0.5 % of J1) and
the hand's motion (noise on the rate; sim/physics/hand.py).  Pure computation: arrays in, numbers out.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from sim.errors import ParameterError
from sim.kernels.replay_kernels import swing_rates
from sim.physics.nxt_io import max_motor_voltage
from sim.physics.profile import Provenance, RobotProfile

G = 9.81
STEP = 0.002                 # s: the fit's integration step
MIN_SWING_DEG_S = 30.0       # a let-go swing reaches at least this rate (else nobody let go of anything)
START_RATE_DEG_S = 3.0      # the body counts as at rest below this (the gyro's noise is ~0.5)
MIN_CYCLES = 1.0             # the free swing must last this many periods to give one


@dataclass(frozen=True)
class SwingRecording:
    """One body test: the gyro's raw counts at times t (s since the person was told to let go), the wheels' duty
    (percent PWM, forward) and whether the outputs floated at each; the rest offset read hanging still, the
    battery read during the pushes, the taped mass and its distance from the axle (0, 0: none)."""

    t: list[float]
    raw: list[float]
    duty: list[float]
    braked: list[bool]
    offset: float
    battery_mv: list[float]             # the terminal voltage at each sample (read during the pushes)
    added_mass: float = 0.0
    added_height: float = 0.0
    gyro_scale: float = 1.0             # counts per deg/s the rates were converted with (the profile's)
    gyro_sign: int = 1
    at: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SwingRecording:
        return cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})

    def rates(self) -> np.ndarray:
        """rad/s of the body, from the counts."""
        raw = np.asarray(self.raw, dtype=float)
        out: np.ndarray = np.radians(self.gyro_sign * (raw - self.offset) / self.gyro_scale)
        return out


@dataclass
class SwingFit:
    """One swing's pendulum: w2 = M g L / J1 (1/s^2), the floating and the braked viscous rates (1/s), the dry
    friction (rad/s^2) and the motors' push per volt (rad/s^2 per V), each with an approximate 95 % interval;
    how well it predicts (rms rad/s, of a signal of rms ...)."""

    values: dict[str, tuple[float, float, float]]
    rms_error: float
    rms_signal: float
    samples: int
    added_mass: float
    added_height: float
    notes: list[str] = field(default_factory=list)

    def value(self, name: str) -> float:
        return self.values[name][0]

    def as_dict(self) -> dict[str, Any]:
        return {"values": {k: list(v) for k, v in self.values.items()}, "rms_error_rad_s": self.rms_error,
                "rms_signal_rad_s": self.rms_signal, "samples": self.samples, "added_mass_kg": self.added_mass,
                "added_height_m": self.added_height, "notes": self.notes}


NAMES = ("w2", "visc_float", "visc_brake", "coulomb", "motor", "gap")
FADED = 0.2                  # the free swing is fitted while its peaks exceed this share of the first (below, the
#                              gearbox's static friction and play hold a body that only rocks in the play)


def _start(t: np.ndarray, rate: np.ndarray, free: np.ndarray) -> int:
    """The sample the body was let go at: back from its first fast swing to where it was at rest (a person lifts
    it, holds it, lets go: the rate there is ~0, or of the lift's sense)."""
    idx = np.flatnonzero(free)
    if idx.size == 0:
        return 0
    fast = np.abs(rate[idx]) > math.radians(MIN_SWING_DEG_S)
    k = int(idx[np.argmax(fast)]) if fast.any() else int(idx[0])
    sense = math.copysign(1.0, rate[k])
    while k > idx[0] and rate[k - 1] * sense > math.radians(START_RATE_DEG_S):
        k -= 1
    return k - 1 if k > idx[0] else k


def _without_the_faded_swing(t: np.ndarray, rate: np.ndarray, braked: np.ndarray, volts: np.ndarray
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The free swing up to its first half swing whose peak is under FADED x the first's, then the pushes."""
    free = np.flatnonzero(braked < 0.5)
    s = np.sign(rate[free])
    edges = np.concatenate([[0], np.flatnonzero(np.diff(s) != 0) + 1, [free.size]])
    peaks = [np.max(np.abs(rate[free][a:b])) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]
    cut = free.size
    for i, peak in enumerate(peaks):
        if peak < FADED * peaks[0]:
            cut = int(edges[i])
            break
    keep = np.concatenate([free[:cut], np.flatnonzero(braked >= 0.5)])
    return t[keep], rate[keep], braked[keep], volts[keep]


def _frequency_guess(t: np.ndarray, rate: np.ndarray) -> float:
    """w2 from the rate's zero crossings (half periods)."""
    s = np.sign(rate)
    crossings = t[1:][np.diff(s) != 0]
    if crossings.size < 2:
        raise ParameterError("swing", "the body did not swing: lift it about 45 deg to one side and let go")
    half = float(np.median(np.diff(crossings)))
    return (math.pi / half) ** 2


def fit_swing(rec: SwingRecording) -> SwingFit:
    """The pendulum of one body test (module docstring), fitted to its rates from the let-go on."""
    t, rate = np.asarray(rec.t, dtype=float), rec.rates()
    braked = np.asarray(rec.braked, dtype=float)
    duty = np.asarray(rec.duty, dtype=float)
    volts = duty / 100.0 * np.array([max_motor_voltage(b) for b in rec.battery_mv])
    if t.size < 100:
        raise ParameterError("swing", f"has {t.size} readings; a body test needs >= 100")
    k0 = _start(t, rate, braked < 0.5)
    t, rate, braked, volts = t[k0:] - t[k0], rate[k0:], braked[k0:], volts[k0:]
    free = braked < 0.5
    t, rate, braked, volts = _without_the_faded_swing(t, rate, braked, volts)
    free = braked < 0.5
    if np.max(np.abs(rate[free])) < math.radians(MIN_SWING_DEG_S):
        raise ParameterError("swing", f"the body swung at most {math.degrees(np.max(np.abs(rate[free]))):.0f} deg/s "
                                      f"(a swing from 45 deg reaches ~300): lift it about 45 deg and let go")
    w2_guess = _frequency_guess(t[free], rate[free])
    if t[free][-1] < MIN_CYCLES * 2 * math.pi / math.sqrt(w2_guess):
        raise ParameterError("swing", "the free swing was too short to time: let it swing until it stops")
    # the excursion at the let-go: the angle the rate swings through (its integral's half range over the first
    # half period), refined by the fit
    half = int(np.searchsorted(t, math.pi / math.sqrt(w2_guess)))
    angle = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    delta0 = -0.5 * (angle[half] - angle[0]) if half > 1 else 0.5
    driven = bool(np.any(np.abs(volts) > 0))
    x0 = np.array([w2_guess, 0.1, 5.0, 0.5, 20.0 if driven else 0.0, 0.03, delta0, rate[0], 0.0, 0.0])
    lo = np.array([1.0, 0.0, 0.0, 0.0, -1e3 if driven else -1e-9, 0.0, -2.0, -5.0, -0.5, -5.0])
    hi = np.array([1e4, 50.0, 200.0, 100.0, 1e3 if driven else 1e-9, 0.2, 2.0, 5.0, 0.5, 5.0])
    pushed = ~free
    tf, rf = t[free], rate[free]
    tp, rp, vp, bp = t[pushed], rate[pushed], volts[pushed], braked[pushed]

    def residual(x: np.ndarray) -> np.ndarray:
        """The free swing from the let-go, the pushes from their start (each its own initial state)."""
        model_free = swing_rates(tf, np.zeros(tf.size), np.zeros(tf.size), x[0], x[1], x[2], x[3], x[4], x[5],
                                 x[6], x[7], STEP)
        if tp.size == 0:
            free_only: np.ndarray = model_free - rf
            return free_only
        model_push = swing_rates(tp - tp[0], vp, bp, x[0], x[1], x[2], x[3], x[4], x[5], x[8], x[9], STEP)
        both: np.ndarray = np.concatenate([model_free - rf, model_push - rp])
        return both

    # diff_step: the play's switch falls on the integration grid (a cost flat in steps of h): differences wider
    result = least_squares(residual, x0, bounds=(lo, hi), x_scale="jac", method="trf", diff_step=1e-3)
    r = result.fun
    dof = max(r.size - x0.size, 1)
    sigma2 = float(r @ r) / dof
    try:
        cov = np.linalg.pinv(result.jac.T @ result.jac) * sigma2
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        sd = np.full(x0.size, math.inf)
    # the residuals are correlated (the hand, the play): widen by the lag-1 autocorrelation's factor
    rho = float(np.corrcoef(r[1:], r[:-1])[0, 1]) if r.size > 3 else 0.0
    widen = math.sqrt((1 + max(rho, 0.0)) / (1 - min(max(rho, 0.0), 0.99)))
    values = {}
    for i, name in enumerate(NAMES):
        v, e = float(result.x[i]), 1.96 * widen * float(sd[i])
        values[name] = (v, v - e, v + e)
    notes = []
    if not driven:
        notes.append("no pushes recorded: the motors' torque per volt not measured")
    return SwingFit(values, float(np.sqrt(np.mean(r * r))), float(np.sqrt(np.mean(rate * rate))), int(r.size),
                    rec.added_mass, rec.added_height, notes)


@dataclass
class BodyFound:
    """The body from two swings and the scale: each value (value, low, high), what it was computed with, and the
    two swings' fits."""

    values: dict[str, tuple[float, float, float]]
    fixed: dict[str, float]
    swings: tuple[SwingFit, ...] = ()
    kind: str = "body_test"
    note: str = "body test: two swings held by the wheels and a kitchen scale"

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "run": None,
                "parameters": {k: {"value": v, "interval": [lo, hi]} for k, (v, lo, hi) in self.values.items()},
                "fixed": self.fixed, "swings": [s.as_dict() for s in self.swings], "note": self.note}

    def applied_to(self, profile: RobotProfile) -> RobotProfile:
        entries = {k: (v[0], Provenance("identified", self.note, None, (v[1], v[2])))
                   for k, v in self.values.items() if k in ("M", "m", "L", "Jphi", "Kt")}
        return profile.with_entries(entries)


def body_from_swings(plain: SwingFit, taped: SwingFit, robot_mass: float, wheel_mass: float,
                     profile: RobotProfile) -> BodyFound:
    """M, L, Jphi and Kt (module docstring) from the swing without and the swing with the taped mass, the
    robot's and a wheel's mass on the scale, and the profile's Jm, n and Rm; intervals by propagating each
    swing's (a first-order sum of the parts' relative errors, each part's its own)."""
    if taped.added_mass <= 0 or taped.added_height <= 0:
        raise ParameterError("added_mass", "the second swing needs a known mass taped at a known distance from the "
                                           "axle (both > 0)")
    if robot_mass <= 2 * wheel_mass:
        raise ParameterError("robot_mass", f"must be more than the two wheels' {2 * wheel_mass:.3f} kg; got "
                                           f"{robot_mass}")
    m, d = taped.added_mass, taped.added_height
    p = profile.params()
    rotors = 2 * p.n ** 2 * p.jm
    M = robot_mass - 2 * wheel_mass

    def body(w2a: float, w2b: float, push: float) -> tuple[float, float, float, float]:
        if w2b >= w2a:
            raise ParameterError("added_height", "the taped mass did not slow the swing: tape it farther from "
                                                 "the axle than the body's centre of mass (at the far end)")
        j1 = m * d * (d * w2b - G) / (w2a - w2b)
        ml = j1 * w2a / G
        L = ml / M
        return L, j1 - M * L ** 2 - rotors, abs(push) * j1 / 2.0 * p.Rm / p.n, j1

    w2a, w2b, push = plain.value("w2"), taped.value("w2"), plain.value("motor")
    L, jphi, kt, j1 = body(w2a, w2b, push)
    # the spread: each input at its interval's ends, the others held (a first-order propagation)
    spans: dict[str, float] = {"L": 0.0, "Jphi": 0.0, "Kt": 0.0}
    for which in ("a", "b", "push"):
        for end in (1, 2):
            xa = plain.values["w2"][end] if which == "a" else w2a
            xb = taped.values["w2"][end] if which == "b" else w2b
            xp = plain.values["motor"][end] if which == "push" else push
            try:
                Le, je, ke, _ = body(xa, xb, xp)
            except ParameterError:
                continue
            spans["L"] = max(spans["L"], abs(Le - L))
            spans["Jphi"] = max(spans["Jphi"], abs(je - jphi))
            spans["Kt"] = max(spans["Kt"], abs(ke - kt))
    # the scale's resolution (1 g) and the tape measure's (1 mm) on top
    spans["L"] += L * (0.001 / max(M, 1e-3) + 0.001 / d)
    values = {"M": (M, M - 0.002, M + 0.002), "m": (wheel_mass, wheel_mass - 0.001, wheel_mass + 0.001),
              "L": (L, L - spans["L"], L + spans["L"]),
              "Jphi": (jphi, jphi - spans["Jphi"] - 2 * spans["L"] * M * L,
                       jphi + spans["Jphi"] + 2 * spans["L"] * M * L),
              "Kt": (kt, kt - spans["Kt"], kt + spans["Kt"])}
    if plain.value("motor") == 0.0:
        del values["Kt"]
    fixed = {"J1_kg_m2": j1, "M_L_kg_m": M * L, "rotors_kg_m2": rotors, "Rm_ohm": p.Rm, "n": p.n,
             "w2_plain": w2a, "w2_taped": w2b, "added_mass_kg": m, "added_height_m": d}
    return BodyFound(values, fixed, (plain, taped))
