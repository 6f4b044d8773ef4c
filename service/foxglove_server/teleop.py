"""Driving from Foxglove: the Teleop panel (or any client) publishing Twist messages on a channel it advertises.

Foxglove's Teleop panel publishes ``geometry_msgs/Twist`` at its publish rate (5 Hz by default); on a JSON
server that is ``{"linear": {"x": .., "y": .., "z": ..}, "angular": {"x": .., "y": .., "z": ..}}``.  linear.x
is the forward speed (m/s), angular.z the turn rate (rad/s, > 0 left: ROS's convention and ours).  Each
message is one drive command through the service's one check (service/domain/driving.py); a refused one is
reported as an error status (at most once a second) and changes nothing.  A client that stops publishing,
unadvertises or disconnects sends nothing more, so its last command lapses by the dead-man rule.
"""
from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

from foxglove.websocket import Client, ClientChannel, StatusLevel

from sim.errors import SimError

from ..domain import ServiceCore
from ..errors import Conflict

log = logging.getLogger("nxt_balance.foxglove")

TWIST_SCHEMAS = ("geometry_msgs/Twist", "geometry_msgs/msg/Twist", "ros.geometry_msgs.Twist")
STATUS_EVERY = 1.0            # s between two error statuses about refused drive messages
STATUS_ID = "teleop"


class Teleop:
    def __init__(self, core: ServiceCore, allowed: Callable[[], bool],
                 publish_status: Callable[[str, StatusLevel, str], None]) -> None:
        self.core, self.allowed, self.publish_status = core, allowed, publish_status
        self.channels: dict[tuple[int, int], str] = {}      # (client, channel) -> topic, the Twist ones
        self.received = self.refused = 0
        self._last_status = -math.inf
        self._lock = threading.Lock()

    def advertise(self, client: Client, channel: ClientChannel) -> None:
        if channel.schema_name not in TWIST_SCHEMAS or channel.encoding != "json":
            log.info("client %s advertised %s (%s, %s): not a JSON Twist, ignored", client.id, channel.topic,
                     channel.schema_name, channel.encoding)
            return
        with self._lock:
            self.channels[(client.id, channel.id)] = channel.topic

    def unadvertise(self, client: Client, channel_id: int) -> None:
        with self._lock:
            self.channels.pop((client.id, channel_id), None)

    def message(self, client: Client, channel_id: int, data: bytes) -> None:
        with self._lock:
            known = (client.id, channel_id) in self.channels
        if not known:
            return
        self.received += 1
        try:
            if not self.allowed():
                raise Conflict("this Foxglove server may not drive the robot (start with --foxglove-control)")
            speed, turn = twist(data)
            self.core.driving.command(speed, turn, "foxglove")
        except (SimError, Conflict) as exc:
            self.refused += 1
            self._status(f"drive refused: {exc.field}: {exc.message}" if isinstance(exc, SimError) else
                         f"drive refused: {exc}")
        except Exception:  # noqa: BLE001 - the SDK's thread must not die of it; the dead-man stops the robot
            self.refused += 1
            log.exception("a drive message failed")

    def info(self) -> dict[str, Any]:
        with self._lock:
            topics = sorted(set(self.channels.values()))
        return {"twist_channels": topics, "received": self.received, "refused": self.refused}

    def _status(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_status < STATUS_EVERY:
            return
        self._last_status = now
        try:
            self.publish_status(text, StatusLevel.Error, STATUS_ID)
        except Exception:  # noqa: BLE001 - a viewer's trouble is not the service's
            log.exception("publishing a status failed")


def twist(data: bytes) -> tuple[object, object]:
    """(linear.x, angular.z) of a JSON Twist (missing parts are 0); SimError naming the field otherwise."""
    try:
        body = json.loads(data)
    except ValueError:
        raise SimError("twist", "is not JSON") from None
    if not isinstance(body, dict):
        raise SimError("twist", f"must be an object with linear and angular; got {type(body).__name__}")
    values = []
    for part, axis in (("linear", "x"), ("angular", "z")):
        vector = body.get(part, {})
        if not isinstance(vector, dict):
            raise SimError(f"twist.{part}", "must be an object with x, y, z")
        values.append(vector.get(axis, 0.0))
    return values[0], values[1]
