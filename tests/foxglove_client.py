"""A minimal Foxglove WebSocket protocol client for tests (subprotocol foxglove.sdk.v1).

Speaks the parts the service's live server offers (../shared/reference/mcap-and-foxglove.md
section 5.2): serverInfo, advertise, subscribe and binary Message Data, getParameters /
setParameters / parameterValues, status, advertiseServices and binary service calls.
"""
from __future__ import annotations

import contextlib
import itertools
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"


@dataclass
class Received:
    subscription: int
    log_time: int
    payload: bytes
    at: float                       # monotonic time of arrival

    def json(self) -> Any:
        return json.loads(self.payload)


@dataclass
class FoxgloveClient:
    url: str
    ws: ClientConnection = field(init=False)
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)      # topic -> advertised channel
    services: dict[str, dict[str, Any]] = field(default_factory=dict)      # name -> advertised service
    subscriptions: dict[int, str] = field(default_factory=dict)           # subscription id -> topic
    messages: list[Received] = field(default_factory=list)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    parameter_values: list[dict[str, Any]] = field(default_factory=list)
    service_responses: dict[int, tuple[str, bytes]] = field(default_factory=dict)   # call id -> (ok|error, data)
    _ids: itertools.count = field(default_factory=itertools.count)

    def __post_init__(self) -> None:
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(connect(self.url, subprotocols=[SUBPROTOCOL], max_size=None,
                                                    open_timeout=10))
        self.pump_until(lambda: bool(self.channels), 10)

    # -- receiving ---------------------------------------------------------------------------
    def pump(self, timeout: float = 0.1) -> bool:
        try:
            frame = self.ws.recv(timeout=timeout)
        except TimeoutError:
            return False
        if isinstance(frame, bytes):
            self._binary(frame)
        else:
            self._text(json.loads(frame))
        return True

    def pump_until(self, done, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                return False
            self.pump(0.05)
        return True

    def pump_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.pump(0.05)

    def _text(self, msg: dict[str, Any]) -> None:
        op = msg.get("op")
        if op == "serverInfo":
            self.server_info = msg
        elif op == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch
        elif op == "status":
            self.statuses.append(msg)
        elif op == "parameterValues":
            self.parameter_values.append(msg)
        elif op == "advertiseServices":
            for s in msg["services"]:
                self.services[s["name"]] = s
        elif op == "serviceCallFailure":
            self.service_responses[msg["callId"]] = ("error", msg.get("message", "").encode())

    def _binary(self, frame: bytes) -> None:
        if frame[0] == 1:
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            self.messages.append(Received(sub, log_time, frame[13:], time.monotonic()))
        elif frame[0] == 3:
            _service, call, n = struct.unpack_from("<III", frame, 1)
            self.service_responses[call] = ("ok", frame[13 + n:])

    # -- requests -----------------------------------------------------------------------------
    def subscribe(self, topic: str) -> int:
        sub = next(self._ids)
        self.subscriptions[sub] = topic
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": sub,
                                                                       "channelId": self.channels[topic]["id"]}]}))
        return sub

    def received(self, topic: str) -> list[Received]:
        return [m for m in self.messages if self.subscriptions.get(m.subscription) == topic]

    def get_parameters(self, names: list[str] | None = None, timeout: float = 5) -> dict[str, Any]:
        rid = f"get-{next(self._ids)}"
        self.ws.send(json.dumps({"op": "getParameters", "parameterNames": names or [], "id": rid}))
        return self._parameters_answer(rid, timeout)

    def set_parameters(self, values: dict[str, Any], timeout: float = 5) -> dict[str, Any]:
        rid = f"set-{next(self._ids)}"
        params = [{"name": k, "value": v, **({"type": "float64"} if isinstance(v, float) else {})}
                  for k, v in values.items()]
        self.ws.send(json.dumps({"op": "setParameters", "parameters": params, "id": rid}))
        return self._parameters_answer(rid, timeout)

    def _parameters_answer(self, rid: str, timeout: float) -> dict[str, Any]:
        def answer():
            return next((m for m in self.parameter_values if m.get("id") == rid), None)
        if not self.pump_until(lambda: answer() is not None, timeout):
            raise TimeoutError(f"no parameterValues for {rid}")
        return {p["name"]: p.get("value") for p in answer()["parameters"]}

    def call(self, service: str, request: dict[str, Any] | None = None, timeout: float = 15) -> tuple[str, Any]:
        """(ok, decoded JSON) or (error, message)."""
        call_id = next(self._ids)
        payload = json.dumps(request or {}).encode()
        encoding = b"json"
        self.ws.send(struct.pack("<BIII", 2, self.services[service]["id"], call_id, len(encoding)) + encoding
                     + payload)
        if not self.pump_until(lambda: call_id in self.service_responses, timeout):
            raise TimeoutError(f"no answer to {service}")
        status, data = self.service_responses[call_id]
        return (status, json.loads(data) if status == "ok" else data.decode())

    def subscribe_parameter_updates(self, names: list[str]) -> None:
        """As Foxglove's Parameters panel does: later changes arrive as parameterValues without an id."""
        self.ws.send(json.dumps({"op": "subscribeParameterUpdates", "parameterNames": names}))

    def parameter_updates(self) -> list[dict[str, Any]]:
        return [{p["name"]: p.get("value") for p in m["parameters"]} for m in self.parameter_values if "id" not in m]

    def close(self) -> None:
        self._stack.close()
