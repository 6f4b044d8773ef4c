"""The service's own eye on an NXT (real or emulated) while no run has it: a thread that finds the brick when it is
plugged in or woken, keeps it awake (its sleep timer turns it off after the minutes set on it, and only KEEPALIVE
or its buttons reset that), reads its battery, sees it unplugged, and keeps service/hardware/doctor.py's
diagnosis for GET /api/plant, the dashboard's plant card, a refused run and the log.

The link is one program's at a time: during a run it is the loop's.  Each look holds the service's lock
(without waiting for it: a start, a bring-up step or a plant change has it, and the look is skipped), and when
the loop runs in a process of its own the watch lets go of the brick before the run starts (``hand_over``).
"""
from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from nxt_link import usb_host
from nxt_link.errors import NxtError
from nxt_link.transport import UsbTransport

from ..errors import Conflict
from ..hardware import NxtHardware, PlantConfig
from ..hardware.doctor import (
    Check,
    Diagnosis,
    bus_only,
    check_battery,
    check_brick,
    check_bus,
    check_gyro,
    choose_by_name,
    diagnose,
)
from .plant import PlantOwner

LOOK_EVERY = 1.0           # s between looks: at the bus while no brick answers, at the battery while one does
BATTERY_EVERY = 5.0        # s between battery readings of an idle brick
KEEPALIVE_EVERY = 30.0     # s between KEEPALIVEs at most (a third of the brick's sleep limit when that is shorter;
#                            the shortest its menu offers is 2 min)
FRESH = 2.0                # s a diagnosis counts as now (older, a run start looks again)
PROBLEM_EVERY = 5.0        # s between walks while a brick on the bus cannot be used (each walk resets it)
REACHED = ("backend", "bus", "open", "claim", "firmware")   # the links that say the brick can be talked to
_MOTORS_BETWEEN_RUNS = Check("motors", "skipped", "not turned between runs (`nxt-balance doctor --motors`, with the "
                                                  "service stopped and the robot on its back, turns each one)")

log = logging.getLogger("nxt_balance.link")


class LinkWatch:
    def __init__(self, plant: PlantOwner, lock: threading.RLock, may_look: Callable[[], bool],
                 sample_time: Callable[[], float], on_change: Callable[[], None] = lambda: None) -> None:
        self.plant, self.lock, self.may_look, self.sample_time = plant, lock, may_look, sample_time
        self.on_change = on_change
        self.diagnosis: Diagnosis | None = None
        self._keepalive_at = self._battery_at = self._next_walk = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._watch, name="link-watch", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)

    # -- what the service shows and checks ------------------------------------------------------------
    def state(self) -> dict[str, Any] | None:
        """The last diagnosis (None on a simulated plant)."""
        d = self.diagnosis
        return d.as_dict() if d is not None and self.plant.config.kind != "sim" else None

    def plant_info(self) -> dict[str, Any]:
        """The plant, and on an NXT plant what the link to the brick is (service/hardware/doctor.py's diagnosis)."""
        return {**self.plant.info(), "link": self.state()}

    @staticmethod
    def real_bus() -> dict[str, Any]:
        """Whether a real NXT is on USB (nothing opened), for a plant that is not the real NXT."""
        return bus_only(usb_host.system_backend()).as_dict()

    def check_ready(self, target: PlantConfig) -> None:
        """A realtime run on an NXT plant starts only when the chain to the brick is whole: Conflict naming the
        problem, its cause and its fix otherwise (nothing changed).  The caller holds the service's lock."""
        if target.kind == "sim":
            return
        if target.kind == self.plant.config.kind:
            d = self.fresh()
        elif target.kind == "nxt":                 # (a run asked for on another plant: its brick, looked at first)
            d = diagnose(usb_host.system_backend(), target.wiring, target.brick)
        else:
            return                                 # an emulated brick is started for the run: its start tells
        if not d.ready:
            raise Conflict(f"the NXT is not ready: {d.words()} (GET /api/plant has the whole diagnosis; `nxt-balance "
                           f"doctor` the same)")

    def fresh(self) -> Diagnosis:
        """A diagnosis of now (the caller holds the service's lock and no run is active): the last one if it is
        ready and recent, else a new look."""
        d = self.diagnosis
        if d is None or not d.ready or time.time() - d.checked_at > FRESH:
            self.look(force=True)
        assert self.diagnosis is not None
        return self.diagnosis

    def reachable_problem(self) -> Check | None:
        """The first problem on the way to the brick (not its battery or its gyro), after a fresh look."""
        p = self.fresh().problem
        return p if p is not None and p.name in REACHED else None

    def hand_over(self) -> None:
        """The service's link closed (motors off first), so that the loop's process can claim the brick."""
        hw = self.plant.hardware
        if isinstance(hw, NxtHardware):
            with hw.lock:
                hw.brick.close()

    # -- the looks ------------------------------------------------------------------------------------
    def _watch(self) -> None:
        while not self._stop.wait(LOOK_EVERY):
            if self.plant.config.kind == "sim" or not self.lock.acquire(blocking=False):
                continue
            try:
                if self.may_look():
                    self.look()
            except Exception:  # noqa: BLE001 - the watch must outlive any one look; the next one tries again
                log.exception("the look at the NXT failed")
            finally:
                self.lock.release()

    def look(self, force: bool = False) -> None:
        """One look (the caller holds the service's lock): keep a connected brick awake and read its battery, or
        walk the chain to one that is not connected (a problem past the bus is looked at again every
        ``PROBLEM_EVERY`` s, not every second, unless ``force``: each walk resets the device)."""
        if self.plant.config.kind == "sim":
            return
        hw = self.plant.hardware_for(self.sample_time(), start=False)
        assert isinstance(hw, NxtHardware)
        d, now = self.diagnosis, time.monotonic()
        if hw.brick.transport.connected and d is not None and _talks(d):
            if self._keep_up(hw, d, force):
                return
        elif not force and d is not None and d.problem is not None and d.problem.name != "bus" \
                and now < self._next_walk:
            return
        self._next_walk = now + PROBLEM_EVERY
        self._set(self._walk(hw))

    def _keep_up(self, hw: NxtHardware, d: Diagnosis, force: bool) -> bool:
        """KEEPALIVE and the battery now and then, and a battery or gyro problem looked at again; False when the
        brick stopped answering (unplugged, turned off): then the chain is walked anew."""
        now = time.monotonic()
        try:
            with hw.lock:
                if now - self._keepalive_at >= hw.brick.keep_alive_every(KEEPALIVE_EVERY):
                    hw.brick.keep_alive()
                    self._keepalive_at = now
                if d.problem is not None and (force or now >= self._next_walk):      # the battery, the gyro
                    self._next_walk = now + PROBLEM_EVERY
                    again = Diagnosis([c for c in d.checks if c.name in REACHED], d.bricks, d.brick)
                    check_battery(again, hw.brick.battery())
                    check_gyro(again, hw.brick, self.plant.config.wiring)
                    again.add(_MOTORS_BETWEEN_RUNS)
                    self._battery_at = now
                    self._set(again.finish())
                elif force or now - self._battery_at >= BATTERY_EVERY:
                    mv = hw.brick.battery()
                    self._battery_at = now
                    if d.battery_mv is None or abs(d.battery_mv - mv) >= 1:
                        again = Diagnosis(list(d.checks), d.bricks, d.brick)
                        check_battery(again, mv)
                        self._set(again.finish())
            if self.diagnosis is not None:
                self.diagnosis.checked_at = time.time()
            return True
        except NxtError as exc:
            log.warning("NXT: the brick stopped answering (%s); looking for it again", exc)
            with hw.lock:
                hw.brick.close()
            return False

    def _walk(self, hw: NxtHardware) -> Diagnosis:
        """The doctor's chain on the service's own link, which stays connected when the brick answered."""
        with hw.lock:
            hw.brick.close()
            transport = hw.brick.transport
            assert isinstance(transport, UsbTransport)
            backend = transport.backend or usb_host.system_backend()
            d = Diagnosis()
            wanted = self.plant.config.brick
            chosen = check_bus(d, backend, wanted)
            if chosen is not None:
                transport.serial = chosen.serial or None
            elif wanted is not None and d.problem is None:
                transport.serial = choose_by_name(backend, wanted)
                if transport.serial is None:
                    d.add(Check("bus", "problem", f"no NXT named '{wanted}' on USB", "the bricks there have other "
                                "names.", "start the service with --brick set to one of the serials GET /api/plant "
                                "lists, or unplug the others."))
            if d.problem is None:
                check_brick(d, hw.brick, self.plant.config.wiring)
            if _talks(d):
                self._keepalive_at = self._battery_at = time.monotonic()
                d.add(_MOTORS_BETWEEN_RUNS)
            else:
                hw.brick.close()
            return d.finish()

    def _set(self, d: Diagnosis) -> None:
        before, self.diagnosis = self.diagnosis, d
        if before is not None and before.words() == d.words() and before.battery_mv == d.battery_mv:
            return
        if before is None or before.words() != d.words():
            if d.ready:
                b = d.brick or {}
                log.info("NXT: ready: brick '%s' (%s), firmware %s, battery %.0f mV", b.get("name"),
                         b.get("address"), b.get("firmware"), d.battery_mv or 0)
            else:
                log.warning("NXT: %s", d.words())
        self.on_change()


def _talks(d: Diagnosis) -> bool:
    """The brick answered the handshake: every link up to the firmware is ok."""
    return all(c.state == "ok" for c in d.checks if c.name in REACHED) and any(c.name == "firmware" for c in d.checks)
