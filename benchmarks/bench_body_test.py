"""The body test's accuracy over the rehearsal robots random:0-9 (issue 31's targets: M L within 5 %, Jphi and Kt
within 10 %), on the robot's own physics without the link (the swing and the pushes as tests/test_setup.py makes
them: the gear play, dry friction, the hand's tremor and the gyro's noise all in), the emulated person's taped
mass (0.2 kg at 0.2 m).  Prints each robot's errors and the worst.

Run (from the project root): .venv/bin/python -m benchmarks.bench_body_test
"""
from __future__ import annotations

import time

from sim.errors import ParameterError
from sim.physics.nxt_robot import NxtRobot
from sim.physics.profile import rehearsal_robot
from sim.studies.body.swings import body_from_swings, fit_swings
from tests.test_setup import _swing


def main() -> None:
    worst = {"ML": 0.0, "Jphi": 0.0, "Kt": 0.0}
    print("robot   M L %    Jphi %   Kt %    (s)")
    for seed in range(10):
        t0 = time.perf_counter()
        truth = rehearsal_robot(seed)
        p = truth.params()
        try:
            plain, taped = fit_swings([_swing(NxtRobot(p, gyro=truth.gyro()), 0.0, 0.0, pushes=True),
                                       _swing(NxtRobot(p, gyro=truth.gyro()), 0.2, 0.2, pushes=False)])
        except ParameterError as exc:
            print(f"random:{seed} no fit: {exc}")
            worst = {k: float("inf") for k in worst}
            continue
        body = body_from_swings(plain, taped, round(p.M + 2 * p.m, 3), round(p.m, 3), truth)
        v = {k: x[0] for k, x in body.values.items()}
        err = {"ML": (v["M"] * v["L"] / (p.M * p.L) - 1) * 100, "Jphi": (v["Jphi"] / p.Jphi - 1) * 100,
               "Kt": (v["Kt"] / p.Kt - 1) * 100}
        for k in worst:
            worst[k] = max(worst[k], abs(err[k]))
        print(f"random:{seed} {err['ML']:+6.1f}  {err['Jphi']:+7.1f}  {err['Kt']:+6.1f}   "
              f"({time.perf_counter() - t0:.1f})", flush=True)
    print(f"worst: M L {worst['ML']:.1f} %, Jphi {worst['Jphi']:.1f} %, Kt {worst['Kt']:.1f} % "
          f"(targets 5 / 10 / 10)")


if __name__ == "__main__":
    main()
