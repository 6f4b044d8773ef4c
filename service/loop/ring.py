"""Samples from the loop's process to the service's, through shared memory the loop never waits on.

One writer (the loop's thread, in the loop process), one reader (the service's sample pump).  A header of
int64/float64 words, then ``SLOTS`` fixed slots of float64 fields.  The writer fills slot ``seq % SLOTS``
and then publishes ``seq + 1`` in the header (x86-64 keeps stores in order, and an aligned 8-byte store is
atomic, so a reader that sees the count sees the slot).  A reader more than ``SLOTS`` behind has lost
samples; it knows how many.  The same header carries the service's heartbeat, which the loop watches.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

from ..hardware import Measurement
from .control_step import DriveSample, Tick
from .scheduler import TickTiming

FIELDS = ("k", "t", "phi", "phi_dot", "theta", "theta_dot", "true_phi", "true_phi_dot", "true_theta",
          "true_theta_dot", "gyro_raw", "tacho_deg", "round_trip", "gyro_offset", "battery_mv", "u", "saturated",
          "compute", "volts", "excitation", "lateness", "period", "missed", "written_at", "tacho_right", "tacho_left",
          "heading", "x", "y", "true_x", "true_y", "true_yaw", "steer", "cmd_speed", "cmd_turn", "cmd_fresh",
          "cmd_age", "ref_speed", "ref_turn", "ref_theta", "ref_heading")
DRIVE_FIELDS = ("cmd_speed", "cmd_turn", "cmd_fresh", "cmd_age", "ref_speed", "ref_turn", "ref_theta", "ref_heading")
F = {name: i for i, name in enumerate(FIELDS)}
SLOTS = 1 << 16                 # 131 s at T0 = 2 ms: how far the service may fall behind before losing samples
HEADER = 4                      # [written, heartbeat (monotonic s), -, -]
WRITTEN, HEARTBEAT = 0, 1


def _nan(v: float | int | None) -> float:
    return math.nan if v is None else float(v)


def _opt(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


@dataclass
class Slot:
    tick: Tick
    timing: TickTiming
    written_at: float             # time.monotonic() when the loop wrote it (the clock both processes share)


class SampleRing:
    def __init__(self, shm: shared_memory.SharedMemory, owner: bool) -> None:
        self.shm, self.owner = shm, owner
        self.header = np.ndarray((HEADER,), dtype=np.float64, buffer=shm.buf)
        self.count = np.ndarray((1,), dtype=np.int64, buffer=shm.buf)           # header word 0, as int64
        self.slots = np.ndarray((SLOTS, len(FIELDS)), dtype=np.float64, buffer=shm.buf, offset=HEADER * 8)
        self.read_at = 0

    @classmethod
    def create(cls) -> SampleRing:
        shm = shared_memory.SharedMemory(create=True, size=(HEADER + SLOTS * len(FIELDS)) * 8)
        ring = cls(shm, owner=True)
        ring.count[0] = 0
        ring.beat()
        return ring

    @classmethod
    def attach(cls, name: str) -> SampleRing:
        # (Python 3.11 registers an attach with the resource tracker too; the loop's process shares the service's
        # tracker, so that is the same entry, removed when the service unlinks the block)
        return cls(shared_memory.SharedMemory(name=name), owner=False)

    @property
    def name(self) -> str:
        return self.shm.name

    # -- the service's heartbeat -------------------------------------------------------------------
    def beat(self) -> None:
        self.header[HEARTBEAT] = time.monotonic()

    def heartbeat_age(self) -> float:
        return time.monotonic() - float(self.header[HEARTBEAT])

    # -- the loop's side: write, never wait --------------------------------------------------------
    def write(self, tick: Tick, timing: TickTiming) -> None:
        seq = int(self.count[0])
        row = self.slots[seq % SLOTS]
        m = tick.measurement
        given: list[float | None] = list(m.true_state or [])
        true = given + [None] * (7 - len(given))
        tachos = m.tachos or (None, None)
        d = tick.drive
        drive = (math.nan,) * len(DRIVE_FIELDS) if d is None else (
            d.command_speed, d.command_turn, float(d.fresh), d.age, d.speed, d.turn, d.theta, d.heading)
        row[:] = (tick.k, tick.t, m.phi, m.phi_dot, m.theta, m.theta_dot, _nan(true[0]), _nan(true[1]),
                  _nan(true[2]), _nan(true[3]), _nan(m.gyro_raw), _nan(m.tacho_deg), _nan(m.round_trip),
                  _nan(m.gyro_offset), m.battery_mv, tick.u, float(tick.saturated), tick.compute, _nan(tick.volts),
                  _nan(tick.excitation), timing.lateness, timing.period, timing.missed, time.monotonic(),
                  _nan(tachos[0]), _nan(tachos[1]), m.heading, m.x, m.y, _nan(true[4]), _nan(true[5]),
                  _nan(true[6]), tick.steer) + drive
        self.count[0] = seq + 1

    # -- the service's side --------------------------------------------------------------------------
    def written(self) -> int:
        return int(self.count[0])

    def reset_reader(self) -> None:
        """A new run: read from what is written from now on."""
        self.read_at = self.written()

    def read_new(self) -> tuple[list[Slot], int]:
        """Everything written since the last call, in order, and how many samples were lost (overwritten
        before they were read)."""
        end = self.written()
        lost = max(0, end - self.read_at - SLOTS)
        start = self.read_at + lost
        rows = [self.slots[i % SLOTS].copy() for i in range(start, end)]
        self.read_at = end
        return [decode(r) for r in rows], lost

    def close(self) -> None:
        """Once (later calls do nothing): the views first, then the block, unlinked by its owner."""
        if self.slots is None:
            return
        self.header = self.count = self.slots = None   # type: ignore[assignment]
        self.shm.close()
        if self.owner:
            self.shm.unlink()


def decode(r: np.ndarray) -> Slot:
    true = None if math.isnan(r[F["true_phi"]]) else [float(r[F[f]]) for f in
                                                        ("true_phi", "true_phi_dot", "true_theta", "true_theta_dot")]
    if true is not None and not math.isnan(r[F["true_x"]]):
        true += [float(r[F[f]]) for f in ("true_x", "true_y", "true_yaw")]
    gyro_raw, tacho = _opt(r[F["gyro_raw"]]), _opt(r[F["tacho_deg"]])
    right, left = _opt(r[F["tacho_right"]]), _opt(r[F["tacho_left"]])
    m = Measurement(float(r[F["phi"]]), float(r[F["phi_dot"]]), float(r[F["theta"]]), float(r[F["theta_dot"]]),
                    true_state=true, gyro_raw=None if gyro_raw is None else int(gyro_raw),
                    tacho_deg=tacho, round_trip=_opt(r[F["round_trip"]]),
                    gyro_offset=_opt(r[F["gyro_offset"]]), battery_mv=float(r[F["battery_mv"]]),
                    tachos=None if right is None or left is None else (int(right), int(left)),
                    heading=float(r[F["heading"]]), x=float(r[F["x"]]), y=float(r[F["y"]]))
    drive = None if math.isnan(r[F["cmd_speed"]]) else DriveSample(
        float(r[F["cmd_speed"]]), float(r[F["cmd_turn"]]), bool(r[F["cmd_fresh"]]), float(r[F["cmd_age"]]),
        float(r[F["ref_speed"]]),
        float(r[F["ref_turn"]]), float(r[F["ref_theta"]]), float(r[F["ref_heading"]]))
    tick = Tick(int(r[F["k"]]), float(r[F["t"]]), m, float(r[F["u"]]), bool(r[F["saturated"]]),
                float(r[F["compute"]]), _opt(r[F["volts"]]), _opt(r[F["excitation"]]), float(r[F["steer"]]), drive)
    return Slot(tick, TickTiming(float(r[F["lateness"]]), float(r[F["period"]]), int(r[F["missed"]])),
                float(r[F["written_at"]]))
