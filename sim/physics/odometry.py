"""The robot's pose in the plane from its two tachos: differential-drive dead reckoning.

The tachos count each motor side relative to the body; adding the body's pitch gives each wheel's angle
(theta = tacho + phi).  Their mean times R is the distance rolled, their difference times R / W the heading
(sim/physics/yaw.py's psi); x and y integrate the distance along the heading at the middle of each step.  The gear
play sits between tacho and wheel, so the pose is as good as the tachos (whole degrees, the play).
"""
from __future__ import annotations

import math


class Odometry:
    """(x m, y m, heading rad) from the start of a run; heading > 0 turns left seen from above."""

    def __init__(self, wheel_radius: float, wheel_spacing: float) -> None:
        self.R = wheel_radius
        self.W = wheel_spacing
        self.x = self.y = 0.0
        self.heading = 0.0
        self._wheels: tuple[float, float] | None = None

    def update(self, tacho_right_deg: float, tacho_left_deg: float, phi: float) -> tuple[float, float, float]:
        right = math.radians(tacho_right_deg) + phi
        left = math.radians(tacho_left_deg) + phi
        heading = self.R / self.W * (right - left)
        if self._wheels is not None:
            ds = self.R * 0.5 * ((right - self._wheels[0]) + (left - self._wheels[1]))
            mid = 0.5 * (heading + self.heading)
            self.x += ds * math.cos(mid)
            self.y += ds * math.sin(mid)
        self._wheels = (right, left)
        self.heading = heading
        return self.x, self.y, self.heading
