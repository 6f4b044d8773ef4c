"""The robot turning about the vertical: NXTway-GS's yaw equation beside sim/physics/drivetrain.py's pitch and
forward motion.

NXTway-GS's 3-D model (Yamamoto, "NXTway-GS Model-Based Design", section 3) splits the two wheels' angles into
their mean theta = (theta_r + theta_l) / 2 (the forward motion, which sim/physics/drivetrain.py integrates with the
gear play, dry friction and battery sag) and the yaw psi = R / W (theta_r - theta_l).  Linear in the yaw
(the body's lean enters only through M L^2 sin^2 phi, a fraction of a per cent at the few degrees a balancing
robot leans, left out), the yaw obeys

    J psi'' = (W / 2R) alpha (V_r - V_l) - (W^2 / 2R^2) (beta + fw) psi' - (friction),
    J = m W^2 / 2 + M (W^2 + D^2) / 12 + (W^2 / 2R^2) (Jw + n^2 jm),

V_r, V_l each motor's voltage (its strength times its duty times the battery-limited maximum).  Dry friction:
each motor's Coulomb friction opposes its own motion.  While both motor sides turn the same way their
frictions are equal and act on the forward motion only; while they turn opposite ways (the yaw's share of
their motion, k psi' with k = W / 2R, outruns the common one) the frictions cancel in the forward motion and
act on the yaw as 2 k T_c (2 k T_s before it breaks away).  The gear play is the forward motion's only: a
play in the yaw is not modelled.  Integrated exactly over a tick (the torques held at their value at its
start, the rate stopped where friction would reverse it).
"""
from __future__ import annotations

import math

import numpy as np

from sim.jit import compiled
from sim.physics import drivetrain
from sim.physics.dynamics import Vector, motor_constants
from sim.physics.nxt_io import max_motor_voltage
from sim.physics.params import PhysicalParams

# yaw constants
J_YAW, DAMPING, HALF_TRACK, ALPHA, COULOMB_YAW, STATIC_YAW = 0, 1, 2, 3, 4, 5
N_YAW_CONSTANTS = 6
YAW, YAW_RATE = 0, 1


def yaw_constants(p: PhysicalParams) -> Vector:
    """[J (kg m^2), damping (N m s/rad), k = W / 2R, alpha (N m/V per motor), 2 k T_c, 2 k T_s (N m)]."""
    alpha, beta = motor_constants(p)
    k = p.W / (2 * p.R)
    inertia = 0.5 * p.m * p.W**2 + p.Jyaw + 2 * k * k * (p.Jw + p.n**2 * p.jm)
    return np.array([inertia, 2 * k * k * (beta + p.fw), k, alpha, 2 * k * p.coulomb, 2 * k * p.static],
                    dtype=np.float64)


TURNING_WINDOW = 0.05     # rad/s of a motor side: a yaw's share slower than this leaves the frictions where they were


@compiled
def counter_rotating(c: Vector, yaw_rate: float, omega_m: float) -> bool:
    """The two motor sides turn opposite ways: the yaw's share of their motion outruns the common one (and is
    more than a creep: Karnopp's window, so a robot whose drivetrain static friction holds is not set sliding
    by a yaw that friction is about to stop anyway)."""
    return bool(abs(c[HALF_TRACK] * yaw_rate) > max(abs(omega_m), TURNING_WINDOW))


@compiled
def yaw_tick(c: Vector, y: Vector, v_right: float, v_left: float, omega_m: float, h: float) -> None:
    """One tick of ``h`` s: y = [psi, psi'] moves on in place, with the motors at v_right, v_left volts and the
    motor sides' common rate omega_m (rad/s relative to the body: whether their frictions act on the yaw)."""
    inertia, damping = c[J_YAW], c[DAMPING]
    drive = c[HALF_TRACK] * c[ALPHA] * (v_right - v_left)
    w0 = y[YAW_RATE]
    friction = 0.0
    # the frictions act on the yaw while the motors turn opposite ways, and hold it while both are at rest
    if counter_rotating(c, w0, omega_m) or (w0 == 0.0 and omega_m == 0.0):
        if w0 == 0.0:
            if abs(drive) <= c[STATIC_YAW]:
                return                                     # held: static friction is enough
            friction = c[COULOMB_YAW] * (1.0 if drive > 0 else -1.0)
        else:
            friction = c[COULOMB_YAW] * (1.0 if w0 > 0 else -1.0)
    final = (drive - friction) / damping
    rate = damping / inertia
    span = h
    stops = friction != 0.0 and final * friction < 0 and w0 != 0.0
    if stops:                                              # friction would reverse the rate: it stops first
        span = min(h, math.log((w0 - final) / -final) / rate)
    k = math.exp(-span * rate)
    y[YAW] += final * span + (w0 - final) * (1.0 - k) / rate
    y[YAW_RATE] = 0.0 if stops and span < h else final + (w0 - final) * k


def turning_constants(c: Vector) -> Vector:
    """The forward motion's constants (sim/physics/drivetrain.py) while the motor sides turn opposite ways: their dry
    frictions cancel in it (they act on the yaw instead)."""
    out = c.copy()
    out[drivetrain.COULOMB] = out[drivetrain.STATIC] = 0.0
    return out


@compiled
def drive_tick(c: Vector, c_turning: Vector, yc: Vector, x: Vector, y: Vector, right: float, left: float,
               k_right: float, k_left: float, voc_mv: float, h: float) -> tuple[float, float]:
    """The robot on its wheels, one tick: the forward motion and pitch (drivetrain.robot_tick, ``c_turning`` while
    the motor sides counter-rotate) on the motors' strength-weighted mean duty, then the yaw on their
    difference (each motor's strength times its duty times the battery-limited maximum).  ``right``, ``left``:
    each wheel's duty, -1..1, as its cable turns it.  Returns (motor volts, battery terminal mV)."""
    mean = (k_right * right + k_left * left) / (k_right + k_left)    # x the mean strength: the constants'
    turning = counter_rotating(yc, y[YAW_RATE], x[drivetrain.OMEGA_M])
    volts, terminal_mv = drivetrain.robot_tick(c_turning if turning else c, x, mean, voc_mv, h)
    v_max = max_motor_voltage(terminal_mv)
    yaw_tick(yc, y, k_right * right * v_max, k_left * left * v_max, x[drivetrain.OMEGA_M], h)
    return volts, terminal_mv
