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
    alpha = (alpha / J1) J1,   Kt = alpha Rm / (n s)  (Rm, n, Jm and s, the motors' mean strength: the profile's;
    Rm is not identified here; the pushes drive both motors, so alpha is the mean of theirs).

Each swing is fitted by output error on the gyro's rate (scipy least_squares on the pendulum of
sim/kernels/replay_kernels.py ``swing_rates``), from the moment the body was let go (its largest excursion);
the pushes on ``push_rates``, where each push first crosses the gear play (left out, random:8's Kt read 10-15 %
low: its motor side crosses 2.75 deg at ~5 rad/s, ~10 ms of a 150 ms push).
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
from sim.kernels.replay_kernels import ENGAGE_WIDTH, push_rates, swing_rates
from sim.physics.nxt_io import ADC_MAX, max_motor_voltage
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


GAP_STARTS = (0.0, 0.03, 0.06, 0.1)      # rad: where the fit's play starts (each its own fit)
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
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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
    return t[keep], rate[keep], braked[keep], volts[keep], keep


def _frequency_guess(t: np.ndarray, rate: np.ndarray) -> float:
    """w2 from the rate's zero crossings (half periods)."""
    s = np.sign(rate)
    crossings = t[1:][np.diff(s) != 0]
    if crossings.size < 2:
        raise ParameterError("swing", "the body did not swing: lift it about 45 deg to one side and let go")
    half = float(np.median(np.diff(crossings)))
    return (math.pi / half) ** 2


@dataclass
class _Prepared:
    """One recording cut for the fit: the free swing and the pushes, the readings that count, the first guesses."""

    tf: np.ndarray
    rf: np.ndarray
    tp: np.ndarray
    rp: np.ndarray
    vp: np.ndarray
    ok_f: np.ndarray
    ok_p: np.ndarray
    w2: float
    delta0: float
    rate0: float
    driven: bool
    rms_signal: float


def _prepare(rec: SwingRecording) -> _Prepared:
    t, rate = np.asarray(rec.t, dtype=float), rec.rates()
    braked = np.asarray(rec.braked, dtype=float)
    duty = np.asarray(rec.duty, dtype=float)
    volts = duty / 100.0 * np.array([max_motor_voltage(b) for b in rec.battery_mv])
    if t.size < 100:
        raise ParameterError("swing", f"has {t.size} readings; a body test needs >= 100")
    k0 = _start(t, rate, braked < 0.5)
    t, rate, braked, volts = t[k0:] - t[k0], rate[k0:], braked[k0:], volts[k0:]
    t, rate, braked, volts, keep = _without_the_faded_swing(t, rate, braked, volts)
    free = braked < 0.5
    if np.max(np.abs(rate[free])) < math.radians(MIN_SWING_DEG_S):
        raise ParameterError("swing", f"the body swung at most {math.degrees(np.max(np.abs(rate[free]))):.0f} deg/s "
                                      f"(a swing from 45 deg reaches ~300): lift it about 45 deg and let go")
    w2_guess = _frequency_guess(t[free], rate[free])
    if t[free][-1] < MIN_CYCLES * 2 * math.pi / math.sqrt(w2_guess):
        raise ParameterError("swing", "the free swing was too short to time: let it swing until it stops")
    # the excursion at the let-go: half the angle the rate swings through over the first half period
    half = int(np.searchsorted(t, math.pi / math.sqrt(w2_guess)))
    angle = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    delta0 = -0.5 * (angle[half] - angle[0]) if half > 1 else 0.5
    # a reading at the ADC's ends is a rate past the gyro's range: not a measurement of it (the model runs on)
    raw = np.asarray(rec.raw, dtype=float)[k0:][keep]
    ok = (raw > 0) & (raw < ADC_MAX)
    pushed = ~free
    return _Prepared(t[free], rate[free], t[pushed] - (t[pushed][0] if pushed.any() else 0.0), rate[pushed],
                     volts[pushed], ok[free], ok[pushed], w2_guess, float(delta0), float(rate[0]),
                     bool(np.any(np.abs(volts) > 0)), float(np.sqrt(np.mean(rate * rate))))


# the shared parameter (one gearbox's play: an angle, whatever the inertia) first, then each recording's own
# (its friction is torque over its own inertia): w2, the two viscous rates, the dry friction, the push per volt and
# the two segments' starts
OWN = ("w2", "visc_float", "visc_brake", "coulomb", "motor", "delta0", "rate0", "delta0_push", "rate0_push")
N_OWN = len(OWN)


def _residual(x: np.ndarray, parts: list[_Prepared]) -> np.ndarray:
    """The free swings (one play, each its own pendulum and friction)."""
    gap = x[0]
    out = []
    for n, q in enumerate(parts):
        w2, vf, _vb, coulomb, _motor, d0, r0, _d0p, _r0p = x[1 + N_OWN * n: 1 + N_OWN * (n + 1)]
        model = swing_rates(q.tf, w2, vf, coulomb, gap, d0, r0, STEP)
        out.append((model - q.rf)[q.ok_f])
    joined: np.ndarray = np.concatenate(out)
    return joined


def _push_residual(y: np.ndarray, q: _Prepared, w2: float, coulomb: float, gap: float) -> np.ndarray:
    """The pushes of one swing (its pendulum, friction and play as the free swings found them; where the motor
    side sits in the play at the first push, fitted)."""
    vb, motor, d0p, r0p, side0 = y
    model = push_rates(q.tp, q.vp, w2, vb, coulomb, motor, gap, d0p, r0p, side0, STEP)
    out: np.ndarray = (model - q.rp)[q.ok_p]
    return out


def _interval_factor(r: np.ndarray) -> float:
    """The residuals are correlated (the hand, the play): intervals widened by the lag-1 autocorrelation's factor."""
    rho = float(np.corrcoef(r[1:], r[:-1])[0, 1]) if r.size > 3 else 0.0
    return math.sqrt((1 + max(rho, 0.0)) / (1 - min(max(rho, 0.0), 0.99)))


def _sd(result: Any, count: int) -> np.ndarray:
    r = result.fun
    sigma2 = float(r @ r) / max(r.size - count, 1)
    try:
        out: np.ndarray = np.sqrt(np.maximum(np.diag(np.linalg.pinv(result.jac.T @ result.jac) * sigma2), 0.0))
    except np.linalg.LinAlgError:
        out = np.full(count, math.inf)
    widened: np.ndarray = out * (1.96 * _interval_factor(r))
    return widened


def _fit_pushes(q: _Prepared, w2: float, coulomb: float, gap: float) -> Any:
    """The pushes' drag and torque per volt, from each flank and the middle of the play at the first push (where
    the motor side sat after the faded swing is not seen: the best of the three kept)."""
    reach = 0.5 * gap + ENGAGE_WIDTH
    best = None
    for side in (-0.5 * gap, 0.0, 0.5 * gap):
        trial = least_squares(_push_residual, np.array([5.0, 20.0, 0.0, 0.0, side]),
                              bounds=(np.array([0.0, -1e3, -0.5, -5.0, -reach - 1e-9]),
                                      np.array([200.0, 1e3, 0.5, 5.0, reach + 1e-9])),
                              x_scale="jac", method="trf", diff_step=1e-4, args=(q, w2, coulomb, gap))
        if best is None or trial.cost < best.cost:
            best = trial
    return best


def fit_swings(recs: list[SwingRecording]) -> list[SwingFit]:
    """The pendulums of body tests of one robot (module docstring), fitted from each let-go on.  First the free
    swings together (one gearbox's play shared, each its own w2 and friction); then each one's pushes with its
    pendulum held as found (the pushes' model, the motor's back-EMF and the command's timing, must not move the
    period: fitted with them, w2 came out 0.2-1.7 % low over the USB path)."""
    parts = [_prepare(rec) for rec in recs]
    x0, lo, hi = [0.03], [0.0], [0.2]
    for q in parts:
        x0 += [q.w2, 0.1, 5.0, 0.5, 0.0, q.delta0, q.rate0, 0.0, 0.0]
        lo += [1.0, 0.0, 5.0 - 1e-9, 0.0, -1e-9, -2.0, -5.0, -1e-9, -1e-9]
        hi += [1e4, 50.0, 5.0 + 1e-9, 100.0, 1e-9, 2.0, 5.0, 1e-9, 1e-9]
    start, bounds = np.array(x0), (np.array(lo), np.array(hi))
    # the play's size moves the cost only through where the drag comes in: started from a few sizes, the best kept
    result = None
    for gap in GAP_STARTS:
        start[0] = gap
        trial = least_squares(_residual, start.copy(), bounds=bounds, x_scale="jac", method="trf", diff_step=1e-4,
                              args=(parts,))
        if result is None or trial.cost < result.cost:
            result = trial
    assert result is not None
    x, spread = result.x, _sd(result, start.size)

    def entry(i: int) -> tuple[float, float, float]:
        return float(x[i]), float(x[i] - spread[i]), float(x[i] + spread[i])
    fits = []
    for n, (rec, q) in enumerate(zip(recs, parts, strict=True)):
        base = 1 + N_OWN * n
        values = {"w2": entry(base), "visc_float": entry(base + 1), "coulomb": entry(base + 3), "gap": entry(0)}
        values["visc_brake"] = values["motor"] = (0.0, 0.0, 0.0)
        free_error = (swing_rates(q.tf, x[base], x[base + 1], x[base + 3], x[0], x[base + 5], x[base + 6], STEP)
                      - q.rf)[q.ok_f]
        errors = [free_error]
        notes = []
        if q.driven and q.tp.size:
            push = _fit_pushes(q, x[base], x[base + 3], x[0])
            ps = _sd(push, 5)
            values["visc_brake"] = (float(push.x[0]), float(push.x[0] - ps[0]), float(push.x[0] + ps[0]))
            values["motor"] = (float(push.x[1]), float(push.x[1] - ps[1]), float(push.x[1] + ps[1]))
            errors.append(push.fun)
        else:
            notes.append("no pushes recorded: the motors' torque per volt not measured")
        mine = np.concatenate(errors)
        fits.append(SwingFit({k: values[k] for k in NAMES}, float(np.sqrt(np.mean(mine * mine))), q.rms_signal,
                             int(mine.size), rec.added_mass, rec.added_height, notes))
    return fits


def fit_swing(rec: SwingRecording) -> SwingFit:
    """One body test's pendulum alone (``fit_swings`` of one)."""
    return fit_swings([rec])[0]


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
        return L, j1 - M * L ** 2 - rotors, abs(push) * j1 / 2.0 * p.Rm / p.n / p.mean_motor_strength, j1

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
