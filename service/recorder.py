"""MCAP recording of a run, on its own thread, never on the loop's.

Facts used (../shared/reference/mcap-and-foxglove.md): JSON channels with a
JSON Schema each (PlotJuggler breaks on schemaless), 64 KiB chunks and a
flush every 0.5 s so a killed process loses at most ~0.5 s, and the writer
does no validation: a bad record is half-written before it raises and
silently corrupts the rest.  So every record is validated before it reaches
the writer, and any writer exception ends the file at once (no more writes;
the file is salvaged into a complete one by ``repair``).
"""
from __future__ import annotations

import json
import os
import queue
import struct
import threading
import time
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from . import foxglove

FLUSH_INTERVAL = 0.5
CHUNK_SIZE = 64 * 1024
MAGIC = b"\x89MCAP0\r\n"
LIBRARY = "nxt-balance"

_NUM = {"type": "number"}
SCHEMAS = {
    "/pendulum/state": ("pendulum.State", {
        "type": "object", "title": "pendulum.State",
        "properties": {"k": {"type": "integer"}, "t": _NUM, "phi": _NUM, "phi_dot": _NUM, "theta": _NUM,
                       "theta_dot": _NUM, "u": _NUM, "saturated": {"type": "boolean"},
                       "gyro_raw": {"type": "integer"}, "tacho_deg": {"type": "integer"},
                       "true_phi": _NUM, "true_phi_dot": _NUM, "true_theta": _NUM, "true_theta_dot": _NUM}}),
    "/pendulum/controller": ("pendulum.Controller", {
        "type": "object", "title": "pendulum.Controller",
        "properties": {"k": {"type": "integer"}, "t": _NUM, "q0": _NUM, "q1": _NUM, "q2": _NUM, "gamma": _NUM,
                       "source": {"type": "string"}}}),
    "/pendulum/events": ("pendulum.Event", {
        "type": "object", "title": "pendulum.Event",
        "properties": {"k": {"type": "integer"}, "t": _NUM, "type": {"type": "string"},
                       "message": {"type": "string"}}}),
    "/pendulum/timing": ("pendulum.Timing", {
        "type": "object", "title": "pendulum.Timing",
        "properties": {"k": {"type": "integer"}, "t": _NUM, "lateness": _NUM, "period": _NUM, "compute": _NUM,
                       "missed": {"type": "integer"}, "round_trip": _NUM}}),
}


class RecordError(Exception):
    """A record failed validation before it reached the writer."""


def _check_time(ns: int) -> int:
    if not isinstance(ns, int) or isinstance(ns, bool) or not 0 <= ns < 2**64:
        raise RecordError(f"log time must be an integer in [0, 2^64); got {ns!r}")
    return ns


class McapRecorder:
    """Owns one file and one writer thread.  ``put`` never blocks; when full, records are dropped (counted)."""

    def __init__(self, path: Path, metadata: dict[str, dict], t0_unix_ns: int, max_queue: int = 20000,
                 fsync: bool = False, geometry: tuple[float, float] | None = None) -> None:
        self.path = Path(path)
        self.t0 = t0_unix_ns
        self.queue: queue.Queue = queue.Queue(max_queue)
        self.dropped = 0
        self.written = 0
        self.failed: str | None = None
        self.fsync = fsync
        self._metadata = metadata
        self._seq: dict[str, int] = {}
        self._thread = threading.Thread(target=self._run, name=f"mcap-{self.path.stem}", daemon=True)
        self._started = threading.Event()
        self._final_metadata: dict[str, dict] = {}
        self.geometry = geometry              # (R, L): also write Foxglove's /tf and /scene
        self._last_viz_t: float | None = None

    def start(self) -> None:
        self._thread.start()
        self._started.wait(5)

    def put(self, topic: str, t: float, payload: dict) -> None:
        try:
            self.queue.put_nowait((topic, t, payload))
        except queue.Full:
            self.dropped += 1

    def finish(self, metadata: dict[str, dict] | None = None, timeout: float = 10.0) -> None:
        self._final_metadata = metadata or {}
        self.queue.put(None)
        self._thread.join(timeout)

    # -- writer thread ---------------------------------------------------------------
    def _run(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        stream = open(self.path, "wb")
        writer = Writer(stream, chunk_size=CHUNK_SIZE)
        channels: dict[str, int] = {}
        try:
            writer.start(profile="", library=LIBRARY)
            schemas = {**SCHEMAS, **(foxglove.SCHEMAS if self.geometry else {})}
            for topic, (name, schema) in schemas.items():
                sid = writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
                channels[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            for name, data in self._metadata.items():
                writer.add_metadata(name, _str_map(data))
            self._flush(writer, stream)
        except Exception as exc:  # noqa: BLE001
            self.failed = f"could not start the recording: {exc}"
        self._started.set()
        last_flush = time.monotonic()
        while True:
            try:
                item = self.queue.get(timeout=FLUSH_INTERVAL / 2)
            except queue.Empty:
                item = ...
            if item is None:
                break
            if item is not ... and self.failed is None:
                topic, t, payload = item
                self._write(writer, channels, topic, t, payload)
                if topic == "/pendulum/state" and self.geometry and self.failed is None:
                    self._visualize(writer, channels, t, payload)
            if self.failed is None and time.monotonic() - last_flush >= FLUSH_INTERVAL:
                try:
                    self._flush(writer, stream)
                except Exception as exc:  # noqa: BLE001
                    self.failed = f"flush failed: {exc}"
                last_flush = time.monotonic()
        try:
            if self.failed is None:
                for name, data in self._final_metadata.items():
                    writer.add_metadata(name, _str_map(data))
                writer.finish()
                stream.flush()
                if self.fsync:
                    os.fsync(stream.fileno())
        except Exception as exc:  # noqa: BLE001
            self.failed = f"finish failed: {exc}"
        finally:
            try:
                stream.close()
            except OSError:
                pass
        if self.failed is not None:
            repair(self.path, extra_metadata=self._final_metadata)

    def _write(self, writer: Writer, channels: dict[str, int], topic: str, t: float, payload: dict) -> None:
        try:
            data = json.dumps(payload, allow_nan=False).encode()
            ns = _check_time(self.t0 + max(0, int(round(t * 1e9))))
            seq = self._seq.get(topic, 0)
            self._seq[topic] = (seq + 1) & 0xFFFFFFFF
            writer.add_message(channel_id=channels[topic], log_time=ns, data=data, publish_time=ns, sequence=seq)
            self.written += 1
        except (RecordError, ValueError, TypeError, KeyError):
            self.dropped += 1          # refused before the writer saw it: the file is intact
        except Exception as exc:  # noqa: BLE001 - a disk error: end this file, never the loop
            self.failed = f"write failed: {exc}"

    def _visualize(self, writer: Writer, channels: dict[str, int], t: float, state: dict) -> None:
        if self._last_viz_t is not None and t - self._last_viz_t < 1.0 / foxglove.VIZ_RATE:
            return
        R, L = self.geometry
        ns = self.t0 + max(0, int(round(t * 1e9)))
        if self._last_viz_t is None:
            self._write(writer, channels, "/scene", t, foxglove.scene(ns, R, L))
        self._last_viz_t = t
        phi, theta = state.get("true_phi", state["phi"]), state.get("true_theta", state["theta"])
        self._write(writer, channels, "/tf", t, foxglove.transforms(ns, phi, theta, R))

    def _flush(self, writer: Writer, stream) -> None:
        writer.flush()
        stream.flush()
        if self.fsync:
            os.fsync(stream.fileno())


def _str_map(data: dict) -> dict[str, str]:
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}


# --------------------------------------------------------------------------- reading and repair
def is_complete(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            f.seek(-8, os.SEEK_END)
            if f.read(8) != MAGIC:
                return False
            f.seek(0)
            return make_reader(f).get_summary() is not None
    except (OSError, McapError, struct.error, ValueError, UnicodeDecodeError):
        return False


def repair(path: Path, extra_metadata: dict[str, dict] | None = None) -> int:
    """Rewrite the readable prefix of an unfinished file as a complete, indexed one. Returns messages kept."""
    path = Path(path)
    tmp = path.with_suffix(".repair.tmp")
    kept = 0
    smap, cmap = {0: 0}, {}
    with open(path, "rb") as src, open(tmp, "wb") as out:
        w = Writer(out, chunk_size=CHUNK_SIZE)
        w.start(profile="", library=LIBRARY + " (repaired)")
        try:
            for r in StreamReader(src).records:
                if isinstance(r, Schema) and r.id not in smap:
                    smap[r.id] = w.register_schema(r.name, r.encoding, r.data)
                elif isinstance(r, Channel) and r.id not in cmap:
                    cmap[r.id] = w.register_channel(r.topic, r.message_encoding, smap[r.schema_id], r.metadata)
                elif isinstance(r, Message) and r.channel_id in cmap:
                    w.add_message(cmap[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
                    kept += 1
                elif isinstance(r, Metadata):
                    w.add_metadata(r.name, r.metadata)
                elif isinstance(r, Attachment):
                    w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
        except (McapError, struct.error, ValueError, UnicodeDecodeError):
            pass                                   # the end of the readable prefix
        for name, data in (extra_metadata or {}).items():
            w.add_metadata(name, _str_map(data))
        w.finish()
    os.replace(tmp, path)
    return kept


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def read_messages(path: Path, topics: list[str] | None = None):
    """(topic, log_time_ns, decoded dict) in log-time order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(topics=topics):
            yield channel.topic, message.log_time, json.loads(message.data)
