"""The balancing controller: state feedback on body and wheels, designed on the `nxt` plant that runs.

The paper's PID acts on phi alone; on the `nxt` physics the wheels then run away until the motors
saturate (architecture notes, "On the floor").  Every NXT balancer that works (NXTway-GS, HTWay)
feeds back the wheels too.  This package designs that controller on the model of the plant the loop
drives (docs/balance.md):

1. sim/models/nxt_linear.py: the full model with both DC motors linearized at upright; state
   x = [phi, phi_dot, theta, theta_dot], input the motor voltage V (both wheels).
2. sim/models/delayed.py: exact ZOH at T0 with the link's input delay d (the past commands become
   states), plus xi, the integral of theta (keeps the robot in place).
3. ``design``: LQR (python-control ``dlqr``) or every closed-loop pole placed (``place``): K with
   u(k) = -K z(k); ``estimator``: the state from the gyro and the tacho (``dlqe``), in current form.
4. ``loop``: the loop that runs (plant, delay, integral, estimator) as one matrix: by the separation
   principle its poles are the controller's and the estimator's, which tests check.
5. ``tuning``: one gain scaled, the estimator kept, the loop checked again.
"""
from sim.control.balance.design import BalanceDesign, design_lqr, design_poles
from sim.control.balance.estimator import MEASURED, Estimator, design_estimator
from sim.control.balance.gains import (
    DEFAULT_DELAY,
    DEFAULT_NOISE,
    DEFAULT_Q,
    DEFAULT_R,
    DEFAULT_SAMPLE_TIME,
    STATE,
    BalanceGains,
)
from sim.control.balance.loop import closed_loop_matrix, closed_loop_poles
from sim.control.balance.tuning import scaled, with_gains

__all__ = ["DEFAULT_DELAY", "DEFAULT_NOISE", "DEFAULT_Q", "DEFAULT_R", "DEFAULT_SAMPLE_TIME", "MEASURED", "STATE",
           "BalanceDesign", "BalanceGains", "Estimator", "closed_loop_matrix", "closed_loop_poles", "design_estimator",
           "design_lqr", "design_poles", "scaled", "with_gains"]
