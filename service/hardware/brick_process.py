"""The emulated brick as a device of its own: a process that outlives whoever drives it.

A real NXT keeps running its motors when the host process that commanded them dies; only a telegram
turns them off.  So that rehearsal is true to that, the service runs the emulated brick (nxt_link's
EmulatedBrick with the robot of sim/physics/nxt_robot.py) in a process of its own, and every process that talks
to it (the loop's, the service's for faults and for turning the motors off after the loop died) does so
over the real USB code path: the emulated pyusb backend, whose device forwards each telegram here.

``BrickHost`` (in the service) starts and stops the process; ``RemoteBrick`` is one connection to it, with
the interface of ``LocalBrick`` (service/hardware/emulated.py): the telegram handler the backend calls and
the rehearsal's extras (hold, let go, push, true state, faults).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import secrets
import tempfile
import threading
from multiprocessing.connection import Client, Connection, Listener
from pathlib import Path
from typing import Any

from nxt_link.emulator import Unplugged
from sim.physics.profile import RobotProfile

from .faults import FaultSpec

CALLS = ("hold", "lie_down", "tilt", "turn_over", "release", "true_state", "push", "apply_faults", "park",
         "motor_duties", "telegrams", "unplug", "plug_in", "wake", "hang", "lift")


class _Address:
    """What the USB backend reads of a brick's configuration: its address (the serial in its descriptor)."""

    def __init__(self, address: bytes) -> None:
        self.address = address


class RemoteBrick:
    """One connection to the brick's process (thread-safe: one call at a time)."""

    def __init__(self, address: str, authkey: bytes) -> None:
        self.conn: Connection = Client(address, family="AF_UNIX", authkey=authkey)
        self._lock = threading.Lock()
        self.unplugged = False
        self.config = _Address(self._call("address"))

    def _call(self, op: str, *args: Any) -> Any:
        with self._lock:
            try:
                self.conn.send((op, args))
                ok, value = self.conn.recv()
            except (EOFError, OSError) as exc:       # the brick's process is gone: as if unplugged
                self.unplugged = True
                raise Unplugged() from exc
        if not ok:
            if value == "unplugged":
                self.unplugged = True
                raise Unplugged()
            raise RuntimeError(value)
        return value

    # -- what the pyusb backend calls ---------------------------------------------------------------
    def handle(self, telegram: bytes) -> bytes | None:
        reply: bytes | None = self._call("handle", bytes(telegram))
        return reply

    def present(self) -> bool:
        """On the bus (plugged in, awake): asked at each enumeration."""
        try:
            present = bool(self._call("present"))
        except Unplugged:
            return False
        self.unplugged = not present
        return present

    def claim_usb(self, _owner: object) -> bool:
        """This connection holds the brick's interface (the brick counts claims per connection, as the kernel
        does per open device file: a process that dies lets go of it)."""
        return bool(self._call("claim"))

    def release_usb(self, _owner: object) -> None:
        self._call("release_claim")

    def usb_held_by_another(self, _owner: object) -> bool:
        return bool(self._call("held_by_another"))

    # -- the rehearsal's extras (LocalBrick's interface) -------------------------------------------
    def hold(self, phi0: float, phi_dot0: float) -> None:
        self._call("hold", phi0, phi_dot0)

    def lie_down(self) -> None:
        self._call("lie_down")

    def tilt(self, rate: float) -> None:
        self._call("tilt", rate)

    def turn_over(self, duration: float) -> None:
        self._call("turn_over", duration)

    def release(self) -> None:
        self._call("release")

    def hang(self, added_mass: float = 0.0, added_height: float = 0.0, seed: int = 0) -> None:
        self._call("hang", added_mass, added_height, seed)

    def lift(self, angle: float, rate: float = 0.0) -> None:
        self._call("lift", angle, rate)

    def true_state(self) -> list[float]:
        state: list[float] = self._call("true_state")
        return state

    def push(self, phi_dot_change: float) -> None:
        self._call("push", phi_dot_change)

    def apply_faults(self, spec: FaultSpec) -> None:
        self._call("apply_faults", spec.model_dump())

    def park(self) -> None:
        self._call("park")

    def motor_duties(self) -> list[float]:
        """What the brick's three outputs drive now (PWM percent): what a test asks after a crash."""
        duties: list[float] = self._call("motor_duties")
        return duties

    def telegrams(self, since: int) -> tuple[int, list[bytes]]:
        """(telegrams the brick has handled, those after the first ``since``): what a test checks reached it."""
        result: tuple[int, list[bytes]] = self._call("telegrams", since)
        return result

    # -- a person with the brick -------------------------------------------------------------------
    def unplug(self) -> None:
        self._call("unplug")

    def plug_in(self) -> None:
        self._call("plug_in")

    def wake(self) -> None:
        self._call("wake")

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass


ORPHAN_LINGER = 5.0        # s the brick runs on after the service is gone (a test can still ask it), then exits


def _serve(address: str, authkey: bytes, robot: RobotProfile, ready: Any, service_pid: int) -> None:
    """The brick's process: one thread per connection, every call under the brick's own lock."""
    import signal

    from sim.studies.warmup import warm_up
    # a real brick is outside the host: no signal to the service's process group (Ctrl-C, a closed terminal's
    # SIGHUP, a service manager's SIGTERM to the group) reaches it, so none may reach the emulated one
    os.setsid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)      # (its terminal, which it no longer has, hung up before)
    from .emulated import LocalBrick
    from .lifetime import exit_when_orphaned
    from .realtime import raise_priority
    warm_up()                         # the robot's compiled code loaded before the first telegram, not during it
    brick = LocalBrick(robot)
    listener = Listener(address, family="AF_UNIX", authkey=authkey)
    exit_when_orphaned(linger=ORPHAN_LINGER, parent=service_pid, at_exit=lambda: _remove_files(Path(address).parent))
    # no collector pauses in a device: everything alive now (numpy, numba, the robot) frozen out of the cyclic
    # collector's reach, which is then off (a telegram's garbage is acyclic; reference counting frees it).
    # Without this a full collection over the imported modules stalled a reply for ~100 ms: a run on the
    # emulated brick ended by the deadline guard (100 ms of missed deadlines) 42 s in.
    import gc
    gc.collect()
    gc.freeze()
    gc.disable()
    # a real brick has a processor of its own; on the service's machine the emulated one runs at the loop's
    # priority (the threads that serve its connections, started after this, inherit it), so that a busy
    # service cannot delay its replies (under the issue-18 load, before this and the collector fix above: 17
    # missed deadlines in 60 s at T0 = 10 ms and a run ended by the deadline guard; the two fixes were not
    # measured apart).  Only now, after the start-up's imports, warm-up and collection (1.3-1.7 s of CPU): at
    # SCHED_FIFO those held a core from every other thread of the machine, and other real-time threads (the
    # loop's) queued behind them for ~100 ms at a run's start
    raise_priority()
    ready.set()

    def serve_one(conn: Connection) -> None:
        owner = object()                   # this connection, as the holder of the brick's interface
        try:
            serve_calls(conn, owner)
        finally:
            brick.device.release_usb(owner)    # a connection gone (its process died) lets go of the brick

    def serve_calls(conn: Connection, owner: object) -> None:
        while True:
            try:
                op, args = conn.recv()
            except (EOFError, OSError):
                return
            try:
                if op == "handle":
                    result: Any = brick.device.handle(args[0])
                elif op == "address":
                    result = brick.device.config.address
                elif op == "present":
                    result = brick.device.present()
                elif op == "claim":
                    result = brick.device.claim_usb(owner)
                elif op == "release_claim":
                    brick.device.release_usb(owner)
                    result = None
                elif op == "held_by_another":
                    result = brick.device.usb_held_by_another(owner)
                elif op == "apply_faults":
                    brick.apply_faults(FaultSpec.model_validate(args[0]))
                    result = None
                elif op in CALLS:
                    result = getattr(brick, op)(*args)
                else:
                    raise ValueError(f"unknown call {op!r}")
                reply: tuple[bool, Any] = (True, result)
            except Unplugged:
                reply = (False, "unplugged")
            except Exception as exc:  # noqa: BLE001 - the caller hears of it; the brick goes on
                reply = (False, f"{type(exc).__name__}: {exc}")
            try:
                conn.send(reply)
            except OSError:
                return

    while True:
        conn = listener.accept()
        threading.Thread(target=serve_one, args=(conn,), daemon=True).start()


class BrickHost:
    """The emulated brick's process, started by the service for `--plant emulated`."""

    def __init__(self, robot: RobotProfile) -> None:
        self.authkey = secrets.token_bytes(16)
        self.dir = tempfile.mkdtemp(prefix="nxt-brick-")         # 0700: only this user reaches the brick
        self.address = str(Path(self.dir) / "brick.sock")
        # the key beside the socket, for rehearsal tools and tests that ask the brick what its motors do
        key = Path(self.dir) / "key"
        key.touch(mode=0o600)
        key.write_text(self.authkey.hex())
        ctx = mp.get_context("spawn")
        ready = ctx.Event()
        self.process = ctx.Process(target=_serve, args=(self.address, self.authkey, robot, ready, os.getpid()),
                                   name="nxt-balance-brick", daemon=True)
        self.process.start()
        if not ready.wait(60):
            self.close()
            raise RuntimeError("the emulated brick's process did not start")
        self.robot = robot

    def connect(self) -> RemoteBrick:
        return RemoteBrick(self.address, self.authkey)

    def close(self) -> None:
        """The brick put away (another plant chosen): its process ends now."""
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5)
        _remove_files(Path(self.dir))

    def leave(self) -> None:
        """The service leaves: the brick stays on as a real one would, ``ORPHAN_LINGER`` s (with the motors as the
        service left them: off), then its process ends and removes its files."""
        # multiprocessing ends a daemonic child at the parent's exit (and would wait for another): neither for a
        # brick that outlives its host, so it is no longer one of this process's children to it
        children = getattr(mp.process, "_children", None)
        if isinstance(children, set):
            children.discard(self.process)

    def info(self) -> dict[str, Any]:
        return {"pid": self.process.pid, "socket": self.address, "key_file": str(Path(self.dir) / "key")}


def _remove_files(folder: Path) -> None:
    for name in ("brick.sock", "key"):
        (folder / name).unlink(missing_ok=True)
    try:
        folder.rmdir()
    except OSError:
        pass
