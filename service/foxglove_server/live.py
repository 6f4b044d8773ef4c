"""Foxglove live: the run's channels, the live controller's parameters and the service's commands on a
Foxglove WebSocket server, from Foxglove's own SDK (foxglove-sdk; its server runs in Rust threads).

- Channels: exactly the MCAP file's (service/channels.py), fed the very texts the run writes to the
  file (``LiveSink``), stamped with the same log times.
- Parameters: every gain of the live controller, ``sample_time``, ``u_limit`` (0 = none), the
  read-only ``controller.kind``, and ``force``.  A set goes through the facade as PUT
  /api/controller does (validation, stability check, journal, undo); ``force`` set to true in the
  same request (or before) lets one unstable change through, then falls back to false.  A refused
  set changes nothing, is answered with the unchanged values and reported as an error status.
- Services (JSON in and out, the REST bodies): start_run, stop, emergency_stop, adjust, design
  (``"apply": true`` to make it live), through service/commands.py as the routes do.
- Client publish: a client (Foxglove's Teleop panel) that advertises a JSON ``geometry_msgs/Twist`` channel
  drives the robot with it (teleop.py): linear.x m/s, angular.z rad/s, the dead-man rule as for REST.

The server has no authentication: it listens on loopback unless the user names another host.
``control`` decides whether it may change anything (parameters, start, adjust, design, drive); stop and
emergency_stop are always offered.  By default control is on for simulated and emulated plants
and off for the real robot (``--foxglove-control`` turns it on): a web page the user visits can
open a WebSocket to localhost, and this server cannot check its Origin.
"""
from __future__ import annotations

import json
import logging
import math
import threading
from collections.abc import Callable
from typing import Any

import foxglove
from foxglove import Channel, Context, MessageSchema, Parameter, ParameterType, Schema, Service, ServiceSchema
from foxglove.websocket import Capability, Client, ClientChannel, ServerListener, ServiceRequest, StatusLevel
from pydantic import BaseModel, ValidationError

from sim.errors import SimError

from ..domain import ServiceCore
from ..errors import Conflict, NotFound, StorageFailure, Unprocessable, UnstableChange, finite_json
from ..records import ENCODING, SCHEMA_ENCODING, channel_schemas, log_time_ns, schema_bytes
from ..requests import commands
from ..requests.schemas import AdjustRequest, DesignRequest, RunStartRequest
from ..runs import RecordSink
from ..settings import Settings
from .teleop import Teleop

log = logging.getLogger("nxt_balance.foxglove")

READ_ONLY = ("controller.kind",)


class LiveSink:
    """One run's records to the live channels (the loop thread calls ``put``: the SDK copies and queues)."""

    def __init__(self, channels: dict[str, Channel], t0_ns: int) -> None:
        self.channels, self.t0_ns = channels, t0_ns

    def put(self, topic: str, t: float, text: str) -> None:
        channel = self.channels.get(topic)
        if channel is not None:
            channel.log(text, log_time=log_time_ns(self.t0_ns, t))


class _Empty(BaseModel):
    pass


class Refused(Exception):
    """A service call the service refuses; the SDK answers serviceCallFailure "Refused: <why>"."""


class _Listener(ServerListener):
    """The server's callbacks (the SDK's Protocol gives the ones we do not need a default)."""

    def __init__(self, live: FoxgloveLive) -> None:
        self.live = live

    def on_get_parameters(self, client: Client, param_names: list[str],
                          request_id: str | None = None) -> list[Parameter]:
        return self.live.get_parameters(param_names)

    def on_set_parameters(self, client: Client, parameters: list[Parameter],
                          request_id: str | None = None) -> list[Parameter]:
        return self.live.set_parameters(parameters)

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        self.live.teleop.advertise(client, channel)

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        self.live.teleop.unadvertise(client, client_channel_id)

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        self.live.teleop.message(client, client_channel_id, data)


class FoxgloveLive:
    def __init__(self, core: ServiceCore, host: str, port: int, control: bool | None = None) -> None:
        self.core, self.host, self.requested_port = core, host, port
        self.control_setting = control
        self.context = Context()
        self.channels = {topic: Channel(topic, schema=Schema(name=name, encoding=SCHEMA_ENCODING,
                                                             data=schema_bytes(schema)),
                                        message_encoding=ENCODING, context=self.context)
                         for topic, (name, schema) in channel_schemas().items()}
        self.server: Any = None
        self.force_next = False
        self._changed = threading.Event()
        self._stopping = threading.Event()
        self._publisher: threading.Thread | None = None
        self.teleop = Teleop(core, lambda: self.control, self._publish_status)

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> int:
        """Start the server; returns the port it listens on (OSError-like RuntimeError if taken)."""
        self.server = foxglove.start_server(
            name="nxt-balance", host=self.host, port=self.requested_port, context=self.context,
            capabilities=[Capability.Parameters, Capability.Services, Capability.ClientPublish],
            supported_encodings=[ENCODING],
            server_listener=_Listener(self), services=self._services())
        self.core.runs.sink_factories.append(self.sinks_for_run)
        self.core.tuner.listeners.append(self._changed.set)
        # parameter updates go out from a thread of their own: never under the core's lock, never from
        # inside one of the server's callbacks
        self._publisher = threading.Thread(target=self._publish_changes, name="foxglove-params", daemon=True)
        self._publisher.start()
        return self.port

    @property
    def port(self) -> int:
        return int(self.server.port) if self.server is not None else 0

    def stop(self) -> None:
        self._stopping.set()
        self._changed.set()
        if self.sinks_for_run in self.core.runs.sink_factories:
            self.core.runs.sink_factories.remove(self.sinks_for_run)
        if self._changed.set in self.core.tuner.listeners:
            self.core.tuner.listeners.remove(self._changed.set)
        if self.server is not None:
            self.server.stop()
            self.server = None
        for channel in self.channels.values():
            channel.close()

    def sinks_for_run(self, t0_ns: int) -> list[RecordSink]:
        return [LiveSink(self.channels, t0_ns)]

    def _publish_status(self, message: str, level: StatusLevel, status_id: str) -> None:
        if self.server is not None:
            self.server.publish_status(message, level, id=status_id)

    def info(self) -> dict[str, Any]:
        return {"port": self.port, "host": self.host, "control": self.control,
                "url": f"ws://{self.host}:{self.port}" if self.port else None, "teleop": self.teleop.info()}

    @property
    def control(self) -> bool:
        if self.control_setting is not None:
            return self.control_setting
        return self.core.plant.config.kind != "nxt"

    # -- parameters -----------------------------------------------------------------------------
    def parameters(self) -> list[Parameter]:
        c = self.core.tuner
        out = [Parameter("controller.kind", value=c.law.kind)]
        out += [Parameter(name, value=float(v), type=ParameterType.Float64) for name, v in c.law.gains().items()]
        out += [Parameter("sample_time", value=float(c.law.sample_time), type=ParameterType.Float64),
                Parameter("u_limit", value=float(c.u_limit or 0.0), type=ParameterType.Float64),
                Parameter("force", value=self.force_next)]
        return out

    def get_parameters(self, param_names: list[str]) -> list[Parameter]:
        params = self.parameters()
        return [p for p in params if not param_names or p.name in param_names]

    def set_parameters(self, parameters: list[Parameter]) -> list[Parameter]:
        """Each parameter through the facade; the answer is every parameter's value after."""
        refused: list[str] = []
        for p in parameters:
            if p.name == "force":
                self.force_next = bool(p.get_value())
        for p in parameters:
            if p.name == "force":
                continue
            try:
                self._set(p.name, p.get_value())
            except (Conflict, Unprocessable, UnstableChange, SimError, NotFound) as exc:
                refused.append(f"{p.name}: {_message(exc)}")
        if refused and self.server is not None:
            self.server.publish_status("refused: " + "; ".join(refused), StatusLevel.Error, id="parameters")
        return self.parameters()

    def _set(self, name: str, value: Any) -> None:
        if name in READ_ONLY:
            raise Unprocessable(name, "is read-only: change the kind with the design service")
        if not self.control:
            raise Conflict("this Foxglove server may not change the robot (start with --foxglove-control)")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise Unprocessable(name, f"must be a finite number; got {value!r}")
        tuner, force = self.core.tuner, self.force_next
        if name == "u_limit":
            if not 0 <= value <= 1000:
                raise Unprocessable(name, "must be within [0, 1000] (0 = no limit)")
            tuner.set_u_limit(float(value) if value > 0 else None)
        elif name == "sample_time":
            if not 0.001 <= value <= 1.0:
                raise Unprocessable(name, "must be within [0.001, 1] s")
            tuner.set_sample_time(float(value), force, "foxglove")
        else:
            tuner.set_gain(name, float(value), force, "foxglove")
        self.force_next = False                       # a force is good for one change

    def _publish_changes(self) -> None:
        while True:
            self._changed.wait()
            self._changed.clear()
            if self._stopping.is_set():
                return
            server = self.server
            if server is not None:
                try:
                    server.publish_parameter_values(self.parameters())
                except Exception:  # noqa: BLE001 - a viewer's trouble is not the service's
                    log.exception("publishing parameter values failed")

    # -- services ---------------------------------------------------------------------------------
    def _services(self) -> list[Service]:
        c = self.core

        def stop(_body: _Empty) -> Any:
            run = c.runs.active
            if run is None:
                raise Conflict("no run is active")
            return c.stop_run(run.id).model_dump(mode="json")

        offered: list[tuple[str, type[BaseModel], Callable[[Any], Any], bool]] = [
            ("start_run", RunStartRequest, lambda body: commands.start_run(c, body).model_dump(mode="json"), True),
            ("stop", _Empty, stop, False),
            ("emergency_stop", _Empty, lambda _body: c.emergency_stop(), False),
            ("adjust", AdjustRequest, lambda body: commands.adjust(c, body, "foxglove"), True),
            ("design", DesignRequest, lambda body: commands.design(c, body), True),
        ]
        return [self._service(name, model, handler, changes) for name, model, handler, changes in offered]

    def _service(self, name: str, model: type[BaseModel], handler: Callable[[Any], Any], changes: bool) -> Service:
        def call(request: ServiceRequest) -> bytes:
            if changes and not self.control and (name != "design" or _applies(request.payload)):
                raise Refused("this Foxglove server may not change the robot (start with --foxglove-control)")
            try:
                body = model.model_validate_json(request.payload or b"{}")
                result = handler(body)
            except ValidationError as exc:
                raise Refused("; ".join(f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}"
                                        for e in exc.errors())) from None
            except (Conflict, Unprocessable, UnstableChange, SimError, NotFound, StorageFailure) as exc:
                raise Refused(_message(exc)) from None
            return json.dumps(finite_json(result)).encode()
        schema = MessageSchema(encoding=ENCODING, schema=Schema(name=f"nxt_balance.{name}", encoding=SCHEMA_ENCODING,
                                                               data=json.dumps(model.model_json_schema()).encode()))
        return Service(name, schema=ServiceSchema(f"nxt_balance.{name}", request=schema), handler=call)


def _applies(payload: bytes) -> bool:
    try:
        return bool(json.loads(payload or b"{}").get("apply"))
    except (ValueError, AttributeError):
        return True


def _message(exc: Exception) -> str:
    if isinstance(exc, Unprocessable | SimError):
        return f"{exc.field}: {exc.message}"
    if isinstance(exc, NotFound):
        return exc.message
    return str(exc)


def start_live(core: ServiceCore, settings: Settings) -> FoxgloveLive | None:
    """The Foxglove live server, or None when off or when it cannot start (the service serves on)."""
    if not settings.foxglove_port:
        return None
    live = FoxgloveLive(core, settings.foxglove_host, settings.foxglove_port, settings.foxglove_control)
    try:
        port = live.start()
    except Exception as exc:  # noqa: BLE001 - a viewer's port must not keep the robot's service down
        log.error("Foxglove live server not started on %s:%s: %s", settings.foxglove_host, settings.foxglove_port,
                  exc)
        error = {"error": str(exc)}
        core.extras["foxglove"] = lambda: error
        return None
    core.extras["foxglove"] = live.info
    log.info("Foxglove live on ws://%s:%s (open it in Foxglove: README 'Open in Foxglove')",
             settings.foxglove_host, port)
    return live
