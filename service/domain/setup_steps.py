"""The guided setup's steps: what each asks of the person (in words, and the name of its drawing in the dashboard),
what it needs done before it, and what it takes as input (issue 31).  Pure data; setup_job.py runs them."""
from __future__ import annotations

from dataclasses import dataclass, field

from .commissioning import REQUIRED


@dataclass(frozen=True)
class StepSpec:
    name: str
    title: str
    instructions: str
    drawing: str                                   # web/js/setup_drawings.js draws it
    needs: tuple[str, ...] = ()                    # steps that must have passed (here or before: the profile)
    inputs: dict[str, str] = field(default_factory=dict)     # name -> what it is (unit, limits in words)
    robot_seconds: float = 0.0                     # about how long the robot is busy


WIRING = REQUIRED                                    # balancing is refused until these passed

STEPS: tuple[StepSpec, ...] = (
    StepSpec("connection", "Connect the NXT",
             "Plug the NXT into this computer with its USB cable and switch it on (the orange button). Nothing "
             "else: the service finds the brick and reads its firmware and battery.", "usb"),
    StepSpec("motors", "Motors and sensors",
             "Lay the robot on its back, wheels in the air and free of anything. Each motor turns for a moment; "
             "the service finds which ports have the motors and the gyro.", "on_back", ("connection",),
             robot_seconds=4),
    StepSpec("gyro_sign", "Which way the gyro turns",
             "Hold the robot upright and still. When this panel says TILT NOW, tilt it forward (nose down) by "
             "about 20 degrees, slowly, and hold it there.", "tilt", ("motors",), robot_seconds=5),
    StepSpec("directions", "Which way the wheels turn",
             "Stand the robot on the floor and hold it lightly at the top with two fingers, so that it can rock "
             "a little. Each wheel pushes for a moment.", "held_top", ("gyro_sign",), robot_seconds=3),
    StepSpec("gyro_scale", "The gyro's scale: one full turn",
             "Hold the robot still in your hands. When this panel says TURN NOW, turn it one full turn forward "
             "about its axle, slowly (3 seconds or more), and hold it still again as it was.", "turn",
             ("motors",), robot_seconds=9),
    StepSpec("motor_test", "Motor test",
             "Lay the robot on its back again, wheels free. The motors run both ways for 40 seconds; keep "
             "fingers and cables away from the wheels.", "on_back", ("motors",), robot_seconds=41),
    StepSpec("body_swing", "Body test: the swing",
             "Weigh the whole robot on a kitchen scale, then one wheel (pull it off and push it back on); enter "
             "both. Then hold the robot up by both wheels, the body hanging below the axle, still. When this "
             "panel says LET GO, lift the body about 45 degrees to one side and let it go; keep holding the "
             "wheels still while it swings and the motors push it (about 10 seconds).", "hang", ("motors",),
             {"robot_mass_kg": "the whole robot on the scale, kg (0.05-5)",
              "wheel_mass_kg": "one wheel with its tyre, kg (0.001-1)"}, robot_seconds=11),
    StepSpec("body_swing_mass", "Body test: the swing with a mass taped on",
             "Tape a known mass of 100-200 g (weigh it: a phone, a battery pack) to the body as far from the axle "
             "as you can, on the body's middle line; enter its mass and its distance from the axle. Then as "
             "before: hold the robot up by its wheels, and when this panel says LET GO, lift the body about 45 "
             "degrees and let it go. Take the mass off afterwards.", "hang_mass", ("body_swing",),
             {"added_mass_kg": "the taped mass, kg (0.02-1)",
              "added_height_m": "its distance from the axle, m (0.02-0.5)"}, robot_seconds=11),
    StepSpec("balancing_test", "Balancing test",
             "Stand the robot upright on the floor with a metre of room around it and hold it still. It "
             "calibrates for a moment and then balances for 60 seconds with a small test signal added; let go "
             "when this panel says LET GO, and keep a hand near it.", "upright", WIRING, robot_seconds=62),
    StepSpec("fit", "Fit the model",
             "Nothing to do with the robot: the service fits its model to the experiments just recorded (the "
             "latest of each kind) and shows what it found beside the defaults.", "fit", (), robot_seconds=0),
    StepSpec("apply", "Apply and redesign",
             "Nothing to do with the robot: the values found go into the robot's profile (journaled: undo "
             "puts the old ones back) and the balancer is designed on them.", "apply", ("fit",)),
    StepSpec("first_balance", "First balance",
             "Stand the robot upright on the floor and hold it still; let go when this panel says LET GO. It "
             "balances for 20 seconds on its new design.", "upright", WIRING, robot_seconds=22),
)
BY_NAME = {s.name: s for s in STEPS}
INPUT_LIMITS = {"robot_mass_kg": (0.05, 5.0), "wheel_mass_kg": (0.001, 1.0), "added_mass_kg": (0.02, 1.0),
                "added_height_m": (0.02, 0.5)}
