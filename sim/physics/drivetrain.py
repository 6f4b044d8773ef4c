"""The NXT drivetrain as it is: gear backlash, dry friction and battery sag around sim/physics/dynamics.py's model.

One compiled step, ``robot_tick``: the robot of sim/physics/nxt_robot.py (the simulated `nxt` plant's and the
emulated brick's) and the batch kernel (sim/kernels/batch_kernel.py) call it once per 1 ms tick.

What it adds to NXTway-GS's motor model (sources in docs/physics.md):
- **Backlash**: a gap of ``gap`` rad (total) between the motor side (rotor and gears up to the encoder,
  which the tacho reads) and the wheel.  In contact (on the front or the back flank) the motor side
  and the wheel turn together: today's equations, the rotor inertia merged.  In the gap no torque
  reaches the wheel: the body and wheels move freely, the rotor spins on its own
  (J psi_m'' = alpha V - beta psi_m' - T_friction) and meets the other flank in a plastic impact
  (the generalized momentum, the rotor's included, is conserved).  Hand measurements of the NXT motor
  give roughly +-2 deg of play at the hub.
- **Dry friction** on the motor side, beside the viscous fm: Coulomb ``coulomb`` N m per motor while it
  turns, static ``static`` N m before it breaks away (Karnopp's model: exact sticking, no smoothing).
  The no-load current (60 mA at 9 V, Philo's measurements) is 0.019 N m of friction at the output.
- **Battery sag**: the cells' internal resistance times the current (both motors' and the brick's own)
  lowers the voltage the PWM switches; the brick reports that terminal voltage.

State x (float64[8]): [phi, phi_dot, theta, theta_dot, psi_m, omega_m, mode, stuck] with psi_m the
motor side's angle relative to the body (what the tacho counts), omega_m its rate, mode +1 / -1 in
contact on the front / back flank (psi_m = theta - phi +- gap/2) or 0 in the gap, stuck 1 where static
friction holds (in contact: the drivetrain locked to the body; in the gap: the rotor at rest).
With gap, coulomb, static and the battery resistance all 0 the step is exactly sim/physics/dynamics.py's RK4 of
today's model, bit for bit (tests/test_drivetrain.py).
"""
from __future__ import annotations

import math

import numpy as np

from sim.jit import compiled, inlined
from sim.physics.dynamics import NXT, Vector, nxt_accelerations, nxt_constants, rk4, rk4_sum
from sim.physics.nxt_io import max_motor_voltage
from sim.physics.params import PhysicalParams
from sim.physics.vector_math import cos, sin

# robot constants: nxt_constants (8) and then
GAP, COULOMB, STATIC, ROTOR, RM, KB, R_BATTERY, I_IDLE, EVENT_TOLERANCE, STRENGTH = 8, 9, 10, 11, 12, 13, 14, 15, 16, 17
N_CONSTANTS = 18
PHI, PHI_DOT, THETA, THETA_DOT, PSI_M, OMEGA_M, MODE, STUCK = 0, 1, 2, 3, 4, 5, 6, 7
N_STATE = 8
MAX_SEGMENTS = 64           # events one tick may hold (contacts, stops, breakaways); then it integrates on
ROOT_TOLERANCE = 1e-8       # s: how precisely the robot's events are timed (a model of it may ask for less)


def robot_constants(p: PhysicalParams, event_tolerance: float = ROOT_TOLERANCE) -> Vector:
    """The drivetrain's constants: sim/physics/dynamics.py's nxt constants, then gap (rad), Coulomb and static
    friction (N m per motor), rotor inertia per motor (n^2 jm), Rm, n Kb, battery resistance, brick current,
    how precisely (s) events are timed, and the motors' mean strength (what the forward motion sees of them:
    a duty d drives as k d would drive a nominal motor)."""
    return np.concatenate([nxt_constants(p), np.array([
        math.radians(p.gap_deg), p.coulomb, p.static, p.n**2 * p.jm, p.Rm, p.n * p.Kb, p.battery_resistance,
        p.idle_current, event_tolerance, p.mean_motor_strength], dtype=np.float64)])


LYING_BODY_INERTIA = 1e3   # kg m^2: a body this heavy does not turn (the robot lying on its back)


def lying_constants(p: PhysicalParams, event_tolerance: float = ROOT_TOLERANCE,
                    strength: float | None = None) -> Vector:
    """The drivetrain of a robot lying on its back, wheels in the air (the wheels-free motor test): the same
    motor, gear play and friction, each wheel turning about its axle alone (inertia 2 Jw for the pair the
    equations hold, no translation, no floor friction), the body held still (no gravity torque, no coupling,
    an inertia no motor moves).  One state with these constants is one wheel driven by its own motor: the
    equations' two identical motors and wheels behave exactly as one of them does.  ``strength``: that wheel's
    motor's (default the right one's, the wheel the motor test reads)."""
    c = robot_constants(p, event_tolerance)
    c[0], c[1], c[2], c[3], c[7] = 2 * p.Jw, LYING_BODY_INERTIA, 0.0, 0.0, 0.0
    c[STRENGTH] = p.right_motor_strength if strength is None else strength
    return c


HELD_WHEEL_INERTIA = 1e3   # kg m^2: wheels held this firmly do not turn (the robot held by its wheels)


def hanging_constants(p: PhysicalParams, added_mass: float = 0.0, added_height: float = 0.0,
                      event_tolerance: float = ROOT_TOLERANCE) -> Vector:
    """The drivetrain of a robot held by its wheels, the body hanging below the axle (the body test): the same
    motor, gear play and friction between the body and the wheels, which a hand holds still (an inertia no
    motor moves, the axle fixed: no coupling, no floor friction); the body a compound pendulum about the axle.
    ``added_mass`` kg taped to the body ``added_height`` m from the axle along the line through its centre of
    mass adds m d^2 to the inertia about the axle and m g d to the gravity term."""
    c = robot_constants(p, event_tolerance)
    c[0], c[2], c[7] = HELD_WHEEL_INERTIA, 0.0, 0.0
    c[1] += added_mass * added_height**2
    c[3] += added_mass * p.g * added_height
    return c


def floating(c: Vector, p: PhysicalParams) -> Vector:
    """The same drivetrain with its motors' outputs floating (coast: the H-bridge open): no current flows, so no
    back-EMF torque and no draw on the battery; only the viscous fm and the gearbox's dry friction remain (the
    motor's torque per volt is kept: a floating output applies no volts)."""
    out = c.copy()
    out[6], out[KB] = p.fm, 0.0
    return out


def initial_state(phi0: float, phi_dot0: float, gap: float) -> Vector:
    """At rest relative to the body, the motor side in the middle of the gap (in contact when there is none)."""
    x = np.zeros(N_STATE)
    x[PHI], x[PHI_DOT] = phi0, phi_dot0
    x[PSI_M] = -phi0                       # theta - phi: the wheels at 0, the motor side centred on them
    x[MODE] = 1.0 if gap <= 0 else 0.0
    return x


# RK4's stages over one step of h s from (phi, phi_dot, theta, theta_dot): each component's four slopes
# (phi: phi_dot, d2, d3, d4; phi_dot: a1..a4; theta: theta_dot, w2, w3, w4; theta_dot: b1..b4), the start's own
# rates left out: d2, d3, d4, a1, a2, a3, a4, w2, w3, w4, b1, b2, b3, b4.  The step's end is ``rk4_end``; the state
# anywhere inside it is ``dense``, from the same slopes (no further step).
Stages = tuple[float, float, float, float, float, float, float, float, float, float, float, float, float, float]


@inlined
def rk4_end(phi: float, phi_dot: float, theta: float, theta_dot: float, h: float,
            k: Stages) -> tuple[float, float, float, float]:
    """The step's end: sim/physics/dynamics.py ``rk4``'s sums, bit for bit."""
    sixth = h / 6.0
    return (rk4_sum(phi, sixth, phi_dot, k[0], k[1], k[2]), rk4_sum(phi_dot, sixth, k[3], k[4], k[5], k[6]),
            rk4_sum(theta, sixth, theta_dot, k[7], k[8], k[9]), rk4_sum(theta_dot, sixth, k[10], k[11], k[12], k[13]))


@inlined
def dense(phi: float, phi_dot: float, theta: float, theta_dot: float, h: float, k: Stages,
          tau: float) -> tuple[float, float, float, float]:
    """The state tau s into the step (0 <= tau <= h) on RK4's continuous extension (Hairer, Norsett, Wanner,
    Solving ODEs I, II.6: weights b1(s) = s - 3 s^2/2 + 2 s^3/3, b2 = b3 = s^2 - 2 s^3/3, b4 = 2 s^3/3 - s^2/2
    at s = tau/h; RK4's 1/6, 1/3, 1/3, 1/6 at s = 1): a cubic in tau, third order (its error O(h^4) against
    the step's O(h^5)).  Events are located on it, as the issue asks: no RK4 step per guess."""
    if tau == 0.0:
        return phi, phi_dot, theta, theta_dot
    s = tau / h
    s2 = s * s
    s3 = s2 * s
    w1, w23, w4 = s - 1.5 * s2 + s3 * (2.0 / 3.0), s2 - s3 * (2.0 / 3.0), s3 * (2.0 / 3.0) - 0.5 * s2
    return (phi + h * (w1 * phi_dot + w23 * (k[0] + k[1]) + w4 * k[2]),
            phi_dot + h * (w1 * k[3] + w23 * (k[4] + k[5]) + w4 * k[6]),
            theta + h * (w1 * theta_dot + w23 * (k[7] + k[8]) + w4 * k[9]),
            theta_dot + h * (w1 * k[10] + w23 * (k[11] + k[12]) + w4 * k[13]))


# --------------------------------------------------------------------------- the pieces of motion
# Each formula is written once, in a form given sin(phi) and cos(phi) and the constants one by one (``_sc``):
# robot_tick's segments call it through the p-vector forms below, and sim/kernels/balance_lanes.py's branch-free
# loops over lanes call it as it is (numba inlines it into both).
@inlined
def free_accelerations_sc(a: float, b: float, c: float, mgl: float, fw: float, s: float, co: float, phi_dot: float,
                          theta_dot: float) -> tuple[float, float]:
    m11, m12, m22 = a, c * co, b
    r1 = -2 * fw * theta_dot + c * phi_dot * phi_dot * s
    r2 = mgl * s
    det = m11 * m22 - m12 * m12
    return (m11 * r2 - m12 * r1) / det, (m22 * r1 - m12 * r2) / det


@compiled
def free_accelerations(p: Vector, phi: float, phi_dot: float, theta_dot: float) -> tuple[float, float]:
    """(phi_ddot, theta_ddot) of body and wheels with no torque through the gears (in the gap): the mass
    matrix without the rotors, the wheel-floor friction only."""
    return free_accelerations_sc(p[0], p[1], p[2], p[3], p[7], sin(phi), cos(phi), phi_dot, theta_dot)


@compiled
def _free_stages(p: Vector, phi: float, phi_dot: float, theta_dot: float, h: float) -> Stages:
    """RK4's stages over h s in the gap (``free_accelerations``): see ``Stages``."""
    a1, b1 = free_accelerations(p, phi, phi_dot, theta_dot)
    d2, w2 = phi_dot + 0.5 * h * a1, theta_dot + 0.5 * h * b1
    a2, b2 = free_accelerations(p, phi + 0.5 * h * phi_dot, d2, w2)
    d3, w3 = phi_dot + 0.5 * h * a2, theta_dot + 0.5 * h * b2
    a3, b3 = free_accelerations(p, phi + 0.5 * h * d2, d3, w3)
    d4, w4 = phi_dot + h * a3, theta_dot + h * b3
    a4, b4 = free_accelerations(p, phi + h * d3, d4, w4)
    return d2, d3, d4, a1, a2, a3, a4, w2, w3, w4, b1, b2, b3, b4


@inlined
def stuck_motion_sc(a: float, b: float, c: float, mgl: float, alpha: float, fw: float, s: float, co: float,
                    phi_dot: float, volts: float) -> tuple[float, float]:
    r1 = 2 * alpha * volts - 2 * fw * phi_dot + c * phi_dot * phi_dot * s
    r2 = -2 * alpha * volts + mgl * s
    acc = (r1 + r2) / (a + b + 2 * c * co)
    return acc, 0.5 * (r1 - (a + c * co) * acc)


@compiled
def stuck_motion(p: Vector, phi: float, phi_dot: float, volts: float) -> tuple[float, float]:
    """The drivetrain locked to the body by static friction: (the common angular acceleration, the friction
    torque per motor that keeps it locked).  The robot is one rigid body then; the motor's torque is internal."""
    return stuck_motion_sc(p[0], p[1], p[2], p[3], p[5], p[7], sin(phi), cos(phi), phi_dot, volts)


@compiled
def _stuck_stages(p: Vector, phi: float, phi_dot: float, volts: float, h: float) -> Stages:
    """RK4's stages over h s held by static friction (``stuck_motion``; theta's rows are phi's: the drivetrain
    turns with the body)."""
    a1, _ = stuck_motion(p, phi, phi_dot, volts)
    d2 = phi_dot + 0.5 * h * a1
    a2, _ = stuck_motion(p, phi + 0.5 * h * phi_dot, d2, volts)
    d3 = phi_dot + 0.5 * h * a2
    a3, _ = stuck_motion(p, phi + 0.5 * h * d2, d3, volts)
    d4 = phi_dot + h * a3
    a4, _ = stuck_motion(p, phi + h * d3, d4, volts)
    return d2, d3, d4, a1, a2, a3, a4, d2, d3, d4, a1, a2, a3, a4


@inlined
def mesh_torque_sc(alpha: float, beta: float, rotor: float, volts: float, friction: float, phi_dot: float,
                   theta_dot: float, phi_ddot: float, theta_ddot: float) -> float:
    return alpha * volts - beta * (theta_dot - phi_dot) - friction - rotor * (theta_ddot - phi_ddot)


@compiled
def mesh_torque(p: Vector, phi: float, phi_dot: float, theta_dot: float, volts: float, friction: float) -> float:
    """In contact: the torque each motor side passes to its wheel through the gear mesh (> 0 pushes the wheel
    forward): what the motor makes, less friction and what accelerates the rotor."""
    alpha, beta, rotor = p[5], p[6], p[ROTOR]
    phi_ddot, theta_ddot = nxt_accelerations(p, phi, phi_dot, theta_dot, volts - friction / alpha)
    return float(mesh_torque_sc(alpha, beta, rotor, volts, friction, phi_dot, theta_dot, phi_ddot, theta_ddot))


@inlined
def stick_margins(static: float, alpha: float, volts: float, needed: float, mode: float) -> tuple[float, float]:
    """Held by static friction, the torque ``needed`` to stay held: (static friction still holds, the mesh still
    pushes), each > 0 while sticking may go on."""
    return static - abs(needed), mode * (alpha * volts - needed)


@inlined
def flank_margin(gap: float, flank: float, psi: float, rel: float) -> float:
    """In the gap: > 0 while the motor side (at psi) has not reached ``flank`` (+1 front, -1 back) of the gap
    about the wheel's angle relative to the body (rel = theta - phi)."""
    return 0.5 * gap - flank * (psi - rel)


@inlined
def contact_psi(theta: float, phi: float, mode: float, gap: float) -> float:
    """The motor side's angle in contact on flank ``mode``."""
    return theta - phi + mode * 0.5 * gap


@inlined
def slide_margin(friction: float, phi_dot: float, theta_dot: float) -> float:
    """Sliding in contact against ``friction``: > 0 while the relative motion goes on (friction opposes it)."""
    return (theta_dot - phi_dot) * _sign(friction)


@inlined
def sliding_friction(coulomb: float, static: float, omega: float) -> float:
    """Coulomb friction against a relative motion omega != 0 (none without dry friction)."""
    return coulomb * _sign(omega) if (coulomb > 0 or static > 0) else 0.0


@inlined
def rotor_direction(alpha: float, static: float, dry: bool, stuck: float, omega_m: float,
                    volts: float) -> tuple[float, float]:
    """In the gap at a segment's start: (which way the rotor turns, 0 at rest; the stuck flag after): a rotor at
    rest breaks away when its torque passes static friction, one turning goes on its way."""
    direction = 0.0
    if stuck > 0:
        if abs(alpha * volts) > static:
            direction = _sign(volts)
            stuck = 0.0
    elif dry:
        if omega_m != 0.0:
            direction = _sign(omega_m)
        elif abs(alpha * volts) > static:
            direction = _sign(volts)
        else:
            stuck = 1.0
    return direction, stuck


@inlined
def rotor_stop_time(alpha: float, beta: float, coulomb: float, rotor: float, dry: bool, omega_m: float, volts: float,
                    direction: float) -> float:
    """When the rotor alone, turning in ``direction``, stops (exact: it decelerates toward a rate of the other
    sign); inf when it does not."""
    if dry and direction != 0.0:
        final = (alpha * volts - coulomb * direction) / beta
        if final * direction < 0:
            return (rotor / beta) * math.log((omega_m - final) / -final)
    return math.inf


@inlined
def rotor_motion(alpha: float, beta: float, coulomb: float, rotor: float, omega0: float, volts: float,
                 direction: float, tau: float) -> tuple[float, float]:
    """The rotor alone (in the gap), turning in ``direction``: (its rate, the angle it turned) after tau s,
    exact: J w' = alpha V - beta w - T_c direction."""
    final = (alpha * volts - coulomb * direction) / beta
    k = math.exp(-tau * beta / rotor)
    return final + (omega0 - final) * k, final * tau + (omega0 - final) * (rotor / beta) * (1.0 - k)


@inlined
def terminal_mv_sc(r: float, rm: float, kb: float, i_idle: float, voc_mv: float, duty: float, omega_m: float) -> float:
    numerator = voc_mv - 1000.0 * r * (i_idle + 2.0 * duty * (-0.625 * duty - kb * omega_m) / rm)
    return numerator / (1.0 + r * 1.089 * 2.0 * duty * duty / rm)


@inlined
def motor_volts(duty: float, terminal_mv: float) -> float:
    """The voltage PWM ``duty`` switches from the battery's terminal voltage (sim/physics/nxt_io.py's full-PWM
    voltage, NXTway-GS's 1.089 V_t - 0.625)."""
    return duty * max_motor_voltage(terminal_mv)


@compiled
def _sign(v: float) -> float:
    return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)


@compiled
def _locate(g0: float, g1: float, lo: float, hi: float) -> float:
    """The next guess of an event's time between lo (g0 > 0) and hi (g1 <= 0): regula falsi."""
    if g1 == g0:
        return 0.5 * (lo + hi)
    return min(max(lo + (hi - lo) * g0 / (g0 - g1), lo), hi)


@compiled
def _narrow(lo: float, hi: float, g_lo: float, g_hi: float, tau: float, g: float,
            side: int) -> tuple[float, float, float, float, int]:
    """The bracket after the guess tau gave g (Illinois: an end kept twice has its g halved)."""
    if g > 0:
        if side == 1:
            g_hi *= 0.5
        return tau, hi, g, g_hi, 1
    if side == -1:
        g_lo *= 0.5
    return lo, tau, g_lo, g, -1


@compiled
def _rotor(p: Vector, omega0: float, volts: float, direction: float, tau: float) -> tuple[float, float]:
    return rotor_motion(p[5], p[6], p[COULOMB], p[ROTOR], omega0, volts, direction, tau)


# --------------------------------------------------------------------------- segments: up to an event
# Each segment takes one RK4 step over the ``span`` s it has (the common case: nothing happens in it, and that
# step is the tick), checks at the step's end whether an event fell inside it, and if so locates its first
# event on the step's dense output (``dense``: the same stages, no step per guess) to the constants'
# EVENT_TOLERANCE by regula falsi on the event's function, moves the state there by one RK4 step from the
# segment's start, applies what the event changes, and returns the time it used.  Event functions are > 0
# before the event.  The state at the event is RK4's, not the cubic's: the gearbox part's observers step whole
# sample periods (10 ms), where the cubic's O(h^4) state put the default robot's p95 |phi| at 0.44-3.35 deg over
# six seeds (0.45-0.60 with the RK4 step; 0.41-0.59 with an RK4 step a guess; 20 s runs of
# tests/test_gearbox_balancer.py's).
STOP, PULL, SLIP, MEET = 0, 1, 2, 3


@compiled
def _impact(p: Vector, x: Vector, flank: float) -> None:
    """The motor side meets a flank: one plastic impact, the generalized momentum (the rotors') conserved."""
    a, b, c, jm2 = p[0], p[1], p[2], p[4]
    co = cos(x[PHI])
    p_theta = a * x[THETA_DOT] + c * co * x[PHI_DOT] + jm2 * x[OMEGA_M]
    p_phi = c * co * x[THETA_DOT] + b * x[PHI_DOT] - jm2 * x[OMEGA_M]
    m11, m12, m22 = a + jm2, c * co - jm2, b + jm2
    det = m11 * m22 - m12 * m12
    x[THETA_DOT] = (m22 * p_theta - m12 * p_phi) / det
    x[PHI_DOT] = (m11 * p_phi - m12 * p_theta) / det
    x[OMEGA_M] = x[THETA_DOT] - x[PHI_DOT]
    x[PSI_M] = contact_psi(x[THETA], x[PHI], flank, p[GAP])
    x[MODE] = flank
    x[STUCK] = 0.0


@compiled
def _slide_stages(p: Vector, phi: float, phi_dot: float, theta_dot: float, volts: float, h: float) -> Stages:
    """RK4's stages over h s in contact (``nxt_accelerations`` at ``volts``, friction already taken off):
    sim/physics/dynamics.py ``rk4``'s NXT step, term for term."""
    a1, b1 = nxt_accelerations(p, phi, phi_dot, theta_dot, volts)
    p2, d2, w2 = phi + 0.5 * h * phi_dot, phi_dot + 0.5 * h * a1, theta_dot + 0.5 * h * b1
    a2, b2 = nxt_accelerations(p, p2, d2, w2, volts)
    p3, d3, w3 = phi + 0.5 * h * d2, phi_dot + 0.5 * h * a2, theta_dot + 0.5 * h * b2
    a3, b3 = nxt_accelerations(p, p3, d3, w3, volts)
    p4, d4, w4 = phi + h * d3, phi_dot + h * a3, theta_dot + h * b3
    a4, b4 = nxt_accelerations(p, p4, d4, w4, volts)
    return d2, d3, d4, a1, a2, a3, a4, w2, w3, w4, b1, b2, b3, b4


@compiled
def _slide_event(p: Vector, x: Vector, k: Stages, h: float, volts: float, friction: float, tau: float,
                 which: int) -> float:
    f, fd, _t, td = dense(x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT], h, k, tau)
    if which == STOP:                       # the relative motion goes on (friction opposes it)
        return slide_margin(friction, fd, td)
    return float(x[MODE] * mesh_torque(p, f, fd, td, volts, friction))   # PULL: the mesh still pushes


@compiled
def _slide_root(p: Vector, x: Vector, k: Stages, h: float, volts: float, friction: float, span: float,
                which: int, g_end: float) -> float:
    lo, hi, side = 0.0, span, 0
    g_lo, g_hi = _slide_event(p, x, k, h, volts, friction, 0.0, which), g_end
    for _ in range(100):
        tau = _locate(g_lo, g_hi, lo, hi)
        lo, hi, g_lo, g_hi, side = _narrow(lo, hi, g_lo, g_hi, tau,
                                           _slide_event(p, x, k, h, volts, friction, tau, which), side)
        if hi - lo < p[EVENT_TOLERANCE]:
            break
    return hi


@compiled
def _slide(p: Vector, x: Vector, volts: float, span: float) -> float:
    """In contact, the drivetrain turning relative to the body (Coulomb friction against it): until the span,
    the relative motion stops (then static friction decides) or the mesh would have to pull (the gap).
    One RK4 over the span when nothing happens in it (the common case); an event is located on its cubic."""
    dry = p[COULOMB] > 0 or p[STATIC] > 0
    omega = x[THETA_DOT] - x[PHI_DOT]
    friction = 0.0
    if dry:
        if omega == 0.0:
            _acc, needed = stuck_motion(p, x[PHI], x[PHI_DOT], volts)
            if abs(needed) <= p[STATIC]:
                x[STUCK] = 1.0
                return 0.0
            friction = p[COULOMB] * _sign(needed)
        else:
            friction = sliding_friction(p[COULOMB], p[STATIC], omega)
    phi, phi_dot, theta, theta_dot = x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT]
    veff = volts - friction / p[5]
    k = _slide_stages(p, phi, phi_dot, theta_dot, veff, span)
    end, event = span, -1
    f, fd, t, td = rk4_end(phi, phi_dot, theta, theta_dot, span, k)
    if dry and friction != 0.0:
        g = slide_margin(friction, fd, td)
        if g <= 0:
            end, event = _slide_root(p, x, k, span, volts, friction, span, STOP, g), STOP
            f, fd, t, td = rk4_end(phi, phi_dot, theta, theta_dot, end,
                                   _slide_stages(p, phi, phi_dot, theta_dot, veff, end))
    if p[GAP] > 0:
        g = x[MODE] * mesh_torque(p, f, fd, td, volts, friction)
        if g < 0:
            end, event = _slide_root(p, x, k, span, volts, friction, end, PULL, g), PULL
            f, fd, t, td = rk4_end(phi, phi_dot, theta, theta_dot, end,
                                   _slide_stages(p, phi, phi_dot, theta_dot, veff, end))
    x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT] = f, fd, t, td
    x[PSI_M] = contact_psi(t, f, x[MODE], p[GAP])
    x[OMEGA_M] = td - fd
    if event == STOP:                      # stopped relative to the body: static friction decides next
        x[THETA_DOT] = fd
        x[OMEGA_M] = 0.0
    elif event == PULL:                    # the motor side leaves the flank, at the wheel's rate
        x[MODE] = 0.0
        x[STUCK] = 0.0
    return max(end, 1e-12)


@compiled
def _stick_event(p: Vector, x: Vector, k: Stages, h: float, volts: float, tau: float, which: int) -> float:
    f, fd, _t, _td = dense(x[PHI], x[PHI_DOT], x[PHI], x[PHI_DOT], h, k, tau)
    slip, pull = _stick_checks(p, volts, f, fd, x[MODE])
    return float(slip if which == SLIP else pull)     # static friction still holds; PULL: the mesh still pushes


@compiled
def _stick_root(p: Vector, x: Vector, k: Stages, h: float, volts: float, span: float, which: int,
                g_end: float) -> float:
    lo, hi, side = 0.0, span, 0
    g_lo, g_hi = _stick_event(p, x, k, h, volts, 0.0, which), g_end
    for _ in range(100):
        tau = _locate(g_lo, g_hi, lo, hi)
        lo, hi, g_lo, g_hi, side = _narrow(lo, hi, g_lo, g_hi, tau, _stick_event(p, x, k, h, volts, tau, which),
                                           side)
        if hi - lo < p[EVENT_TOLERANCE]:
            break
    return hi


@compiled
def _stick_checks(p: Vector, volts: float, phi: float, phi_dot: float, mode: float) -> tuple[float, float]:
    """(static friction still holds, the mesh still pushes): > 0 while sticking may go on."""
    _acc, needed = stuck_motion(p, phi, phi_dot, volts)
    return stick_margins(p[STATIC], p[5], volts, needed, mode)


@compiled
def _stick(p: Vector, x: Vector, volts: float, span: float) -> float:
    """In contact, the drivetrain held by static friction (the robot one rigid body): until the span, friction
    no longer suffices (it slides) or the mesh would have to pull (the gap)."""
    gap = p[GAP] > 0
    slip0, pull0 = _stick_checks(p, volts, x[PHI], x[PHI_DOT], x[MODE])
    if not gap:
        pull0 = 1.0
    if slip0 < 0 or pull0 < 0:
        x[STUCK] = 0.0
        if pull0 < 0:
            x[PSI_M] = contact_psi(x[THETA], x[PHI], x[MODE], p[GAP])
            x[MODE] = 0.0
        return 0.0
    phi, phi_dot = x[PHI], x[PHI_DOT]
    k = _stuck_stages(p, phi, phi_dot, volts, span)
    end, event = span, -1
    f, fd, _t, _td = rk4_end(phi, phi_dot, phi, phi_dot, span, k)
    slip, pull = _stick_checks(p, volts, f, fd, x[MODE])
    if slip < 0:
        end, event = _stick_root(p, x, k, span, volts, span, SLIP, slip), SLIP
        f, fd, _t, _td = rk4_end(phi, phi_dot, phi, phi_dot, end, _stuck_stages(p, phi, phi_dot, volts, end))
        _slip, pull = _stick_checks(p, volts, f, fd, x[MODE])
    if gap and pull < 0:
        end, event = _stick_root(p, x, k, span, volts, end, PULL, pull), PULL
        f, fd, _t, _td = rk4_end(phi, phi_dot, phi, phi_dot, end, _stuck_stages(p, phi, phi_dot, volts, end))
    x[THETA] += f - x[PHI]
    x[PHI], x[PHI_DOT], x[THETA_DOT] = f, fd, fd
    x[OMEGA_M] = 0.0
    x[PSI_M] = contact_psi(x[THETA], x[PHI], x[MODE], p[GAP])
    if event >= 0:
        x[STUCK] = 0.0
    if event == PULL:
        x[MODE] = 0.0
    return max(end, 1e-12)


@compiled
def _gap_at(p: Vector, x: Vector, k: Stages, h: float, volts: float, direction: float,
            tau: float) -> tuple[float, float, float, float, float, float]:
    """In the gap: body and wheels free (the step's dense output), the rotor alone (exact); the state tau s on,
    with psi_m and omega_m."""
    if tau == 0.0:
        return x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT], x[PSI_M], x[OMEGA_M]
    if tau == h:
        f, fd, t, td = rk4_end(x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT], h, k)
    else:
        f, fd, t, td = dense(x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT], h, k, tau)
    if x[STUCK] > 0:
        return f, fd, t, td, x[PSI_M], 0.0
    w, turned = _rotor(p, x[OMEGA_M], volts, direction, tau)
    return f, fd, t, td, x[PSI_M] + turned, w


@compiled
def _gap_event(p: Vector, x: Vector, k: Stages, h: float, volts: float, direction: float, flank: float,
               tau: float) -> float:
    """> 0 while the motor side has not reached ``flank`` (the gap's edge ahead of it)."""
    f, _fd, t, _td, psi, _w = _gap_at(p, x, k, h, volts, direction, tau)
    return float(flank_margin(p[GAP], flank, psi, t - f))


@compiled
def _gap(p: Vector, x: Vector, volts: float, span: float) -> float:
    """In the gap: until the span, the rotor stops (static friction may hold it) or the motor side meets a
    flank (a plastic impact, then contact)."""
    alpha, static = p[5], p[STATIC]
    dry = p[COULOMB] > 0 or static > 0
    direction, x[STUCK] = rotor_direction(alpha, static, dry, x[STUCK], x[OMEGA_M], volts)
    end, event = span, -1
    stop = rotor_stop_time(alpha, p[6], p[COULOMB], p[ROTOR], dry, x[OMEGA_M], volts, direction)
    if stop < end:
        end, event = stop, STOP
    k = _free_stages(p, x[PHI], x[PHI_DOT], x[THETA_DOT], end)
    f, fd, t, td, psi, w = _gap_at(p, x, k, end, volts, direction, end)
    for flank in (1.0, -1.0):
        g = flank_margin(p[GAP], flank, psi, t - f)         # > 0 while the motor side has not reached it
        if g <= 0:
            lo, hi, side = 0.0, end, 0
            g_lo, g_hi = _gap_event(p, x, k, end, volts, direction, flank, 0.0), g
            for _ in range(100):
                tau = _locate(g_lo, g_hi, lo, hi)
                lo, hi, g_lo, g_hi, side = _narrow(lo, hi, g_lo, g_hi, tau,
                                                   _gap_event(p, x, k, end, volts, direction, flank, tau), side)
                if hi - lo < p[EVENT_TOLERANCE]:
                    break
            f, fd, t, td, psi, w = _gap_at(p, x, _free_stages(p, x[PHI], x[PHI_DOT], x[THETA_DOT], hi), hi, volts,
                                           direction, hi)
            end, event = hi, MEET + (0 if flank > 0 else 1)
            break
    x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT], x[PSI_M], x[OMEGA_M] = f, fd, t, td, psi, w
    if event == STOP:                      # the rotor stopped: held by static friction, or back the other way
        x[OMEGA_M] = 0.0
        x[STUCK] = 1.0 if abs(alpha * volts) <= static else 0.0
    elif event >= MEET:
        _impact(p, x, 1.0 if event == MEET else -1.0)
    return max(end, 1e-12)


# --------------------------------------------------------------------------- one tick
@compiled
def battery_terminal_mv(p: Vector, voc_mv: float, duty: float, omega_m: float) -> float:
    """The voltage at the battery's terminals, mV, with both motors at PWM ``duty`` (-1..1; as strong motors
    see it: the commanded duty times their strength) turning at omega_m:
    V_t = V_oc - R (I_brick + 2 d I_motor), I_motor = (d V_max(V_t) - Kb w) / Rm, V_max = 1.089 V_t - 0.625
    (NXTway-GS's full-PWM voltage): linear in V_t, solved in closed form."""
    return float(terminal_mv_sc(p[R_BATTERY], p[RM], p[KB], p[I_IDLE], voc_mv, duty, omega_m))


@compiled
def open_circuit_mv(p: Vector, terminal_mv: float, duty: float, omega_m: float) -> float:
    """The battery's open-circuit voltage, mV, from a terminal voltage read with the motors at ``duty`` turning
    at omega_m: battery_terminal_mv solved the other way (a reading under load is lower than the cells' emf)."""
    r, rm, kb = p[R_BATTERY], p[RM], p[KB]
    return float(terminal_mv * (1.0 + r * 1.089 * 2.0 * duty * duty / rm)
                 + 1000.0 * r * (p[I_IDLE] + 2.0 * duty * (-0.625 * duty - kb * omega_m) / rm))


@compiled
def robot_tick(p: Vector, x: Vector, duty: float, voc_mv: float, h: float) -> tuple[float, float]:
    """One tick of ``h`` s with both motors at PWM ``duty`` (-1..1): the state x moves on in place.
    Returns (the motor voltage applied, the battery's terminal voltage, mV)."""
    duty = duty * p[STRENGTH]              # the motors as strong as they are: a weaker one drives as a lower duty
    terminal = battery_terminal_mv(p, voc_mv, duty, x[OMEGA_M])
    volts = motor_volts(duty, terminal)
    left = h
    for _ in range(MAX_SEGMENTS):
        if left <= 1e-12:
            break
        if x[MODE] != 0.0:
            used = _stick(p, x, volts, left) if x[STUCK] > 0 else _slide(p, x, volts, left)
        else:
            used = _gap(p, x, volts, left)
        left -= used
    if left > 1e-12:                       # chattering events: finish the tick in contact, events aside
        x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT] = rk4(NXT, p, x[PHI], x[PHI_DOT], x[THETA], x[THETA_DOT],
                                                         volts, left, 1)
    return volts, terminal
