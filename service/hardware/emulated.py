"""An NXT plant whose brick is emulated: the robot of sim/nxt_robot.py (the simulated `nxt` plant's own)
inside nxt_link's EmulatedBrick, reached over the real USB code path (the emulated pyusb backend).

What it adds to a real brick is what only a rehearsal has: the robot is held and let go by the
software (calibration), its true state travels with each measurement, it can be pushed, and the
link's faults can be injected (service/hardware/faults.py).
"""
from __future__ import annotations

from nxt_link.emulator import BrickConfig, EmulatedBrick
from nxt_link.usb_backend import EmulatedUsbBackend
from sim.nxt_robot import NxtRobot
from sim.params import table1

from . import faults
from .config import PlantConfig
from .interface import Measurement
from .nxt import NxtHardware

FIRMWARE_TELEGRAM_PERIOD = 0.001        # s: the firmware handles one telegram per 1 ms tick


class EmulatedNxtHardware(NxtHardware):
    def __init__(self, config: PlantConfig, sample_time: float) -> None:
        self.robot = NxtRobot(config.params() or table1())       # the robot's physics: its ``robot`` settings
        self._let_go = False
        self.emulated = EmulatedBrick(self.robot, BrickConfig(telegram_period=FIRMWARE_TELEGRAM_PERIOD))
        super().__init__(config, sample_time, EmulatedUsbBackend([self.emulated]))

    def _hold(self, phi0: float, phi_dot0: float) -> None:
        with self.emulated.lock:
            self.emulated.sync()
            self.robot.reset(phi0, phi_dot0)

    def _release(self) -> None:
        """The person holding the robot lets go when the loop runs: at the run's first reading, not when the
        calibration ends (the recording and the loop's thread start in between, a few hundred ms in which
        the released robot would fall from 0.6 deg to 2)."""
        self._let_go = True

    def read(self) -> Measurement:
        if self._let_go:
            with self.emulated.lock:
                self.emulated.sync()                  # held until now
                self.robot.release()
            self._let_go = False
        return super().read()

    def _true_state(self) -> list[float] | None:
        with self.emulated.lock:
            return [float(v) for v in self.robot.x]

    def disturb(self, phi_dot_change: float) -> None:
        with self.emulated.lock:
            self.emulated.sync()                      # the push lands now, not at the last telegram
            self.robot.push(phi_dot_change)

    def apply_faults(self, spec: faults.FaultSpec) -> None:
        faults.apply(spec, self.emulated)

    def motors_off(self) -> None:
        super().motors_off()
        with self.emulated.lock:
            self.emulated.sync()                      # it moved freely until now
            self.robot.hold()
