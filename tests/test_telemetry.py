"""The WebSocket hub: a slow client loses messages or is dropped; nobody waits for it."""
import asyncio
import json
import time

from service.telemetry import Client, TelemetryHub
from service.telemetry import hub as telemetry


class FakeSocket:
    def __init__(self, stuck: bool) -> None:
        self.stuck = stuck
        self.sent: list[str] = []
        self.closed_with = None

    async def send_text(self, text: str) -> None:
        if self.stuck:
            await asyncio.Event().wait()        # never returns: a client that stopped reading
        self.sent.append(text)

    async def close(self, code: int = 1000, reason: str = "") -> None:
        self.closed_with = code


def test_slow_client_is_decimated_then_dropped_and_never_waited_for(monkeypatch):
    monkeypatch.setattr(telemetry, "DROP_LIMIT", 20)
    monkeypatch.setattr(telemetry, "CLIENT_QUEUE", 8)

    async def scenario():
        hub = TelemetryHub()
        fast, slow = Client(FakeSocket(False), None), Client(FakeSocket(True), None)
        hub.clients |= {fast, slow}
        senders = [asyncio.create_task(hub._send(c)) for c in (fast, slow)]
        hub.start()
        for k in range(300):
            hub.publish_sample(k * 0.01, json.dumps({"k": k, "t": k * 0.01}))
            if k % 5 == 0:
                await asyncio.sleep(0.021)          # let the pump run between bursts
        await asyncio.sleep(0.1)
        await hub.stop()
        for s in senders:
            s.cancel()
        return hub, fast, slow

    hub, fast, slow = asyncio.run(scenario())
    ks = [s["k"] for text in fast.ws.sent for s in json.loads(text)["samples"]]
    assert ks == list(range(300))                    # the reading client got everything, in order
    assert slow.dropped > 0 and slow.queue.qsize() <= telemetry.CLIENT_QUEUE
    assert slow.ws.closed_with == 1008               # and the stuck one was cut off


def test_rate_decimates_samples():
    c = Client(FakeSocket(False), rate=10)
    kept = [k for k in range(100) if c.wants(k * 0.01)]
    assert kept == list(range(0, 100, 10))
    assert c.wants(0.0)            # the next run starts its clock at 0 again


class StuckSocket(FakeSocket):
    """A client that stopped reading: neither a send nor a close ever completes."""

    def __init__(self) -> None:
        super().__init__(stuck=True)

    async def close(self, code: int = 1000, reason: str = "") -> None:
        await asyncio.Event().wait()


def test_cutting_off_a_stuck_client_never_delays_the_others(monkeypatch):
    """The pump used to await close() on the stuck socket inline: telemetry froze for every client."""
    monkeypatch.setattr(telemetry, "DROP_LIMIT", 20)
    monkeypatch.setattr(telemetry, "CLIENT_QUEUE", 8)
    loop_time = time.monotonic

    async def scenario():
        hub = TelemetryHub()
        good, stuck = FakeSocket(False), StuckSocket()
        arrivals: list[float] = []
        good_send = good.send_text

        async def timed(text: str) -> None:
            arrivals.append(loop_time())
            await good_send(text)
        good.send_text = timed
        clients = [Client(good, None), Client(stuck, None)]
        hub.clients |= set(clients)
        for c in clients:
            c.sender = asyncio.create_task(hub._send(c))
        hub.start()
        for k in range(400):                        # 4 s of samples at 100 Hz, in 20 ms bursts
            hub.publish_sample(k * 0.01, json.dumps({"k": k}))
            if k % 2 == 1:
                await asyncio.sleep(0.02)
        await asyncio.sleep(0.1)
        stopped = loop_time()
        await hub.stop()                            # bounded although the stuck client never closes
        return good, clients[1], arrivals, loop_time() - stopped

    good, stuck_client, arrivals, stop_took = asyncio.run(scenario())
    assert stuck_client.closed                      # it was cut off ...
    samples = [s["k"] for text in good.sent for s in json.loads(text).get("samples", [])]
    assert samples == list(range(400))              # ... and the good client lost nothing
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:], strict=False)]
    assert max(gaps) < 0.5, f"the good client waited {max(gaps):.2f} s"
    assert stop_took < 1.0
