"""WebSocket fan-out of samples, events and status.

Messages: {"type": "samples", "samples": [...], "shadow": [...]} ("shadow" only when there is one; the
design model beside the run, service/shadow.py), {"type": "event", "event": {...}},
{"type": "status", "status": {...}}, {"type": "controller", "controller": {...}}.

Samples arrive already serialized by the record contract (service/records/):
the WebSocket sends the very bytes the MCAP file records.
The loop thread calls ``publish_sample``/``publish`` (a deque append: never blocks).  A pump task
on the event loop drains it every 20 ms and hands each client a batch.  Each
client has a bounded queue: when it is full the oldest message is dropped
(counted); a client that keeps falling behind is disconnected.  A per-client
``rate`` (samples per second) decimates samples; events and status are never
decimated.

Framework-free: a client is anything with the ASGI WebSocket's ``receive``/``send_text``/``close``
(Starlette's, in service/http_api/routes.py); a client that fails in any way only loses itself.
"""
from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import threading
from collections.abc import Callable
from typing import Any, Protocol

PUMP_INTERVAL = 0.02
CLIENT_QUEUE = 64
DROP_LIMIT = 500          # messages dropped in a row before the client is cut off
CLOSE_TIMEOUT = 0.5       # s a close may wait on a client
BATCHED = {"sample": "samples", "shadow_sample": "shadow"}     # published one by one, sent in batches


class WebSocketLike(Protocol):
    async def receive(self) -> Any: ...

    async def send_text(self, data: str) -> None: ...

    async def close(self, code: int = 1000, reason: str | None = None) -> None: ...


class Client:
    def __init__(self, ws: WebSocketLike, rate: float | None) -> None:
        self.ws = ws
        self.rate = rate
        self.queue: asyncio.Queue[str] = asyncio.Queue(CLIENT_QUEUE)
        self.last_t: dict[str, float] = {}        # per batched kind: the time of the last one sent
        self.dropped = 0
        self.dropped_in_a_row = 0
        self.closed = False
        self.sender: asyncio.Task | None = None

    def wants(self, t: float, kind: str = "samples") -> bool:
        if self.rate is None:
            return True
        last = self.last_t.get(kind)
        if last is None or t < last or t - last >= 1.0 / self.rate - 1e-9:
            # (t < last: a new run restarted the clock)
            self.last_t[kind] = t
            return True
        return False

    def offer(self, text: str) -> None:
        if self.queue.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                self.queue.get_nowait()
            self.dropped += 1
            self.dropped_in_a_row += 1
        else:
            self.dropped_in_a_row = 0
        self.queue.put_nowait(text)


class TelemetryHub:
    def __init__(self) -> None:
        self._pending: collections.deque = collections.deque(maxlen=20000)
        self.clients: set[Client] = set()
        self._lock = threading.Lock()
        self._task: asyncio.Task | None = None
        self._closing: set[asyncio.Task] = set()
        self.status_provider: Callable[[], dict[str, Any]] | None = None

    # -- producer side (any thread) ----------------------------------------------
    def publish_sample(self, t: float, text: str) -> None:
        """One state record (its JSON) at run time ``t``."""
        self._pending.append(("sample", (t, text)))

    def publish_shadow(self, t: float, text: str) -> None:
        """One shadow record (its JSON) at run time ``t``; batched like the samples."""
        self._pending.append(("shadow_sample", (t, text)))

    def publish(self, kind: str, payload: dict) -> None:
        """An event, status or controller message (a dict, serialized once for all clients)."""
        self._pending.append((kind, payload))

    # -- event loop side -----------------------------------------------------------
    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._pump())

    async def stop(self) -> None:
        """Close every client, all at once and for at most CLOSE_TIMEOUT: a client that does not read
        cannot hold the shutdown."""
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        closing = [self._cut_off(c, 1001, "the service is shutting down") for c in list(self.clients)]
        if closing:
            await asyncio.gather(*closing)

    async def _cut_off(self, client: Client, code: int, reason: str) -> None:
        """Disconnect a client without waiting on it for more than CLOSE_TIMEOUT."""
        client.closed = True
        self.clients.discard(client)
        if client.sender is not None:
            client.sender.cancel()
        with contextlib.suppress(Exception):
            await asyncio.wait_for(client.ws.close(code=code, reason=reason), CLOSE_TIMEOUT)

    async def _pump(self) -> None:
        while True:
            await asyncio.sleep(PUMP_INTERVAL)
            if not self._pending:
                continue
            items = []
            while self._pending:
                items.append(self._pending.popleft())
            # keep publication order (a run_started event must not overtake the run's first
            # samples); consecutive samples travel as one batch, serialized once for all
            # clients that picked the same ones (the GIL is shared with the control loop)
            # samples and shadow records that arrive together share one message (half the frames)
            segments: list[tuple[str, Any]] = []
            for kind, payload in items:
                batch = BATCHED.get(kind)
                if batch is None:
                    segments.append((kind, payload))
                    continue
                if not segments or segments[-1][0] != "batch":
                    segments.append(("batch", {"samples": [], "shadow": []}))
                segments[-1][1][batch].append(payload)
            texts: dict[tuple[object, ...], str] = {}
            for client in list(self.clients):
                for n, (kind, payload) in enumerate(segments):
                    if kind != "batch":
                        key: tuple[object, ...] = (n,)
                        if key not in texts:
                            texts[key] = json.dumps({"type": kind, kind: payload})
                        client.offer(texts[key])
                        continue
                    picked = {name: tuple(i for i, (t, _text) in enumerate(records) if client.wants(t, name))
                              for name, records in payload.items()}
                    if not any(picked.values()):
                        continue
                    key = (n, picked["samples"], picked["shadow"])
                    if key not in texts:
                        # "samples" always present (clients read it on every samples message)
                        parts = [f'"{name}": [' + ",".join(payload[name][i][1] for i in chosen) + "]"
                                 for name, chosen in picked.items() if chosen or name == "samples"]
                        texts[key] = '{"type": "samples", ' + ", ".join(parts) + "}"
                    client.offer(texts[key])
                if client.dropped_in_a_row > DROP_LIMIT:
                    # never awaited here: closing a client that does not read can take as long as it likes,
                    # and the pump serves everyone else
                    task = asyncio.get_running_loop().create_task(self._cut_off(client, 1008, "too slow: dropped"))
                    self._closing.add(task)
                    task.add_done_callback(self._closing.discard)

    async def serve(self, ws: WebSocketLike, rate: float | None) -> None:
        client = Client(ws, rate)
        self.clients.add(client)
        sender = client.sender = asyncio.create_task(self._send(client))
        try:
            if self.status_provider is not None:
                await ws.send_text(json.dumps({"type": "status", "status": self.status_provider()}))
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                text = message.get("text")
                if text is None:                        # a binary frame: nothing we read comes as bytes
                    continue
                with contextlib.suppress(ValueError, TypeError, KeyError, AttributeError):
                    msg = json.loads(text)              # clients may change their rate
                    if "rate" in msg:
                        client.rate = _check_rate(msg["rate"])
        except Exception:  # noqa: BLE001 - a disconnect (any framework's) or a broken client ends its own serve
            pass
        finally:
            self.clients.discard(client)
            sender.cancel()

    async def _send(self, client: Client) -> None:
        try:
            while not client.closed:
                text = await client.queue.get()
                await client.ws.send_text(text)
        except (asyncio.CancelledError, Exception):  # noqa: BLE001 - a broken client only loses itself
            pass


def _check_rate(value) -> float | None:
    if value is None:
        return None
    rate = float(value)
    if not 0.1 <= rate <= 1000:
        raise ValueError("rate must be within [0.1, 1000] samples/s")
    return rate
