"""An NXT plant whose brick is emulated: the robot of sim/physics/nxt_robot.py (the simulated `nxt` plant's own)
inside nxt_link's EmulatedBrick, reached over the real USB code path (the emulated pyusb backend).

What it adds to a real brick is what only a rehearsal has: the robot is held and let go by the
software (calibration), its true state travels with each measurement, it can be pushed, and the
link's faults can be injected (service/hardware/faults.py).  The brick is a ``LocalBrick`` in this
process, or a ``RemoteBrick`` (service/hardware/brick_process.py): the same brick in a process of its own,
which outlives the loop's process as a real brick outlives its host.
"""
from __future__ import annotations

from typing import Any, Protocol, cast

from nxt_link.emulator import BrickConfig, EmulatedBrick
from nxt_link.usb_backend import EmulatedUsbBackend
from sim.physics.nxt_robot import NxtRobot
from sim.physics.profile import RobotProfile

from . import faults
from .config import PlantConfig
from .interface import Measurement
from .nxt import NxtHardware

FIRMWARE_TELEGRAM_PERIOD = 0.001        # s: the firmware handles one telegram per 1 ms tick


class BrickEndpoint(Protocol):
    """The emulated brick as the hardware sees it: a device for the USB backend, and the rehearsal's extras."""

    def hold(self, phi0: float, phi_dot0: float) -> None: ...
    def lie_down(self) -> None: ...
    def tilt(self, rate: float) -> None: ...
    def turn_over(self, duration: float) -> None: ...
    def release(self) -> None: ...
    def hang(self, added_mass: float = 0.0, added_height: float = 0.0, seed: int = 0) -> None: ...
    def lift(self, angle: float, rate: float = 0.0) -> None: ...
    def true_state(self) -> list[float]: ...
    def push(self, phi_dot_change: float) -> None: ...
    def apply_faults(self, spec: faults.FaultSpec) -> None: ...
    def park(self) -> None: ...
    def unplug(self) -> None: ...
    def plug_in(self) -> None: ...
    def wake(self) -> None: ...


class LocalBrick:
    """The brick and its robot in this process."""

    def __init__(self, profile: RobotProfile, **brick: Any) -> None:
        """The robot ``profile`` describes, wired as its wiring says (a rehearsal may wire it wrongly); ``brick``:
        BrickConfig's fields that differ (its name, address, firmware, sensors, sleep timer)."""
        w = profile.wiring
        self.robot = NxtRobot(profile.params(), gyro=profile.gyro(), battery_mv=profile.values["battery_mv"],
                              wheels=((w.right_motor, w.right_sign), (w.left_motor, w.left_sign)))
        self.device = EmulatedBrick(self.robot, BrickConfig(**{"telegram_period": FIRMWARE_TELEGRAM_PERIOD,
                                                               "gyro_port": w.gyro_port, **brick}))

    def hold(self, phi0: float, phi_dot0: float) -> None:
        with self.device.lock:
            self.device.sync()
            self.robot.reset(phi0, phi_dot0)

    def lie_down(self) -> None:
        """The person lays the robot on its back, wheels in the air (the wheels-free motor test)."""
        with self.device.lock:
            self.device.sync()
            self.robot.lie_down()

    def tilt(self, rate: float) -> None:
        """The person holding the robot tilts it at ``rate`` rad/s (> 0: forward), 0 to stop (bring-up)."""
        with self.device.lock:
            self.device.sync()
            if self.robot.lying is not None or not self.robot.held:      # picked up, upright, held still
                self.robot.reset(0.0, 0.0)
            self.robot.held_rate = float(rate)

    def turn_over(self, duration: float) -> None:
        """The person turns the robot one full turn about its axle in ``duration`` s and holds it as it was."""
        with self.device.lock:
            self.device.sync()
            self.robot.turn_over(duration)

    def release(self) -> None:
        with self.device.lock:
            self.device.sync()                  # held until now
            self.robot.release()

    def hang(self, added_mass: float = 0.0, added_height: float = 0.0, seed: int = 0) -> None:
        """The person holds the robot up by its wheels, the body hanging below the axle (with ``added_mass`` kg
        taped ``added_height`` m from the axle), their hand as a hand is (sim/physics/hand.py)."""
        with self.device.lock:
            self.device.sync()
            self.robot.hang(added_mass, added_height, seed)

    def lift(self, angle: float, rate: float = 0.0) -> None:
        """The person lifts the hanging body ``angle`` rad to one side and lets go."""
        with self.device.lock:
            self.device.sync()
            self.robot.lift(angle, rate)

    def true_state(self) -> list[float]:
        """[phi, phi_dot, theta, theta_dot, x, y, yaw]: the body and wheels, then the pose in the plane."""
        with self.device.lock:
            return [float(v) for v in self.robot.x] + list(self.robot.true_pose())

    def push(self, phi_dot_change: float) -> None:
        with self.device.lock:
            self.device.sync()                  # the push lands now, not at the last telegram
            self.robot.push(phi_dot_change)

    def apply_faults(self, spec: faults.FaultSpec) -> None:
        faults.apply(spec, self.device)

    def park(self) -> None:
        """Motors off: someone picks the robot up (it moved freely until now)."""
        with self.device.lock:
            self.device.sync()
            self.robot.hold()

    def motor_duties(self) -> list[float]:
        with self.device.lock:
            return [self.device.motor_duty(p) for p in range(3)]

    def telegrams(self, since: int) -> tuple[int, list[bytes]]:
        """(telegrams handled so far, the ones handled after the first ``since`` that the log still holds)."""
        with self.device.lock:
            handled, log = self.device.handled, list(self.device.log)
        return handled, log[max(0, len(log) - (handled - since)):]

    # -- a person with the brick: the cable out and in, the orange button ---------------------------------
    def unplug(self) -> None:
        with self.device.lock:
            self.device.unplug()

    def plug_in(self) -> None:
        self.device.plug_in()

    def wake(self) -> None:
        self.device.wake()



class EmulatedNxtHardware(NxtHardware):
    def __init__(self, config: PlantConfig, sample_time: float, brick: BrickEndpoint | None = None) -> None:
        endpoint = brick if brick is not None else LocalBrick(config.brick_robot())
        self.brick_endpoint: BrickEndpoint = endpoint
        local = endpoint if isinstance(endpoint, LocalBrick) else None
        self.robot = local.robot if local is not None else None          # in-process tests reach the robot
        self.emulated: Any = local.device if local is not None else endpoint
        self._let_go = False
        device = cast(EmulatedBrick, self.emulated)      # a RemoteBrick has the same face for the backend
        super().__init__(config, sample_time, EmulatedUsbBackend([device]))

    def _hold(self, phi0: float, phi_dot0: float, lying: bool = False) -> None:
        if lying:
            self.brick_endpoint.lie_down()
        else:
            self.brick_endpoint.hold(phi0, phi_dot0)

    def _release(self) -> None:
        """The person holding the robot lets go when the loop runs: at the run's first reading, not when the
        calibration ends (the recording and the loop's thread start in between, a few hundred ms in which
        the released robot would fall from 0.6 deg to 2)."""
        self._let_go = True

    def read(self) -> Measurement:
        if self._let_go:
            self.brick_endpoint.release()
            self._let_go = False
        return super().read()

    def _true_state(self) -> list[float] | None:
        return self.brick_endpoint.true_state()

    def disturb(self, phi_dot_change: float) -> None:
        self.brick_endpoint.push(phi_dot_change)

    def apply_faults(self, spec: faults.FaultSpec) -> None:
        self.brick_endpoint.apply_faults(spec)

    def motors_off(self) -> None:
        super().motors_off()
        try:
            self.brick_endpoint.park()
        except Exception:  # noqa: BLE001 - motors_off never raises; the telegram above is what turned them off
            pass
