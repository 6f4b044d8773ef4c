"""MCAP recording of a run, on its own thread, never on the loop's.

Facts used (../shared/reference/mcap-and-foxglove.md): JSON channels with a
JSON Schema each (PlotJuggler breaks on schemaless), 64 KiB chunks and a
flush every 0.5 s so a killed process loses at most ~0.5 s, and the writer
does no validation: a bad record is half-written before it raises and
silently corrupts the rest.  Records arrive already serialized by the record
contract (service/records.py), the same bytes the WebSocket sends; any writer
exception ends the file at once (no more writes; the file is salvaged into a
complete one by ``repair``).
"""
from __future__ import annotations

import json
import os
import queue
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO

from mcap.writer import Writer

from . import foxglove
from .mcap_files import CHUNK_SIZE, LIBRARY, repair, str_map
from .records import CHANNELS, mcap_schema

FLUSH_INTERVAL = 0.5


class RecordError(Exception):
    """A record refused before it reached the writer."""


def _check_time(ns: int) -> int:
    if not isinstance(ns, int) or isinstance(ns, bool) or not 0 <= ns < 2**64:
        raise RecordError(f"log time must be an integer in [0, 2^64); got {ns!r}")
    return ns


class McapRecorder:
    """Owns one file and one writer thread.

    ``put`` never blocks a live run: when the queue is full, records are dropped
    (counted).  An offline run (simulated time, no deadline to keep) passes
    ``block_when_full`` so that its file holds every record.
    """

    def __init__(self, path: Path, metadata: dict[str, dict[str, Any]], t0_unix_ns: int, max_queue: int = 20000,
                 fsync: bool = False, geometry: tuple[float, float] | None = None,
                 block_when_full: bool = False) -> None:
        self.path = Path(path)
        self.t0 = t0_unix_ns
        self.queue: queue.Queue[tuple[str, float, str, tuple[float, float] | None] | None] = queue.Queue(max_queue)
        self.block_when_full = block_when_full
        self.dropped = 0
        self.written = 0
        self.failed: str | None = None
        self.fsync = fsync
        self._metadata = metadata
        self._seq: dict[str, int] = {}
        self._thread = threading.Thread(target=self._run, name=f"mcap-{self.path.stem}", daemon=True)
        self._started = threading.Event()
        self._final_metadata: dict[str, dict[str, Any]] = {}
        self.geometry = geometry              # (R, L): also write Foxglove's /tf and /scene
        self._last_viz_t: float | None = None

    def start(self) -> None:
        self._thread.start()
        self._started.wait(5)

    def put(self, topic: str, t: float, text: str, pose: tuple[float, float] | None = None) -> None:
        """One serialized record at run time ``t`` s; ``pose`` = (phi, theta) drives /tf."""
        item = (topic, t, text, pose)
        if self.block_when_full:
            self.queue.put(item)
            return
        try:
            self.queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def finish(self, metadata: dict[str, dict[str, Any]] | None = None, timeout: float = 10.0) -> None:
        self._final_metadata = metadata or {}
        self.queue.put(None)
        self._thread.join(timeout)

    # -- writer thread ---------------------------------------------------------------
    def _run(self) -> None:
        channels: dict[str, int] = {}
        stream: BinaryIO | None = None
        writer: Writer | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            stream = open(self.path, "wb")
            writer = Writer(stream, chunk_size=CHUNK_SIZE)
            writer.start(profile="", library=LIBRARY)
            schemas = {topic: (name, mcap_schema(name, model)) for topic, (name, model) in CHANNELS.items()}
            if self.geometry:
                schemas.update(foxglove.SCHEMAS)
            for topic, (name, schema) in schemas.items():
                sid = writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
                channels[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            for name, data in self._metadata.items():
                writer.add_metadata(name, str_map(data))
            self._flush(writer, stream)
        except Exception as exc:  # noqa: BLE001
            self.failed = f"could not start the recording: {exc}"
        self._started.set()
        last_flush = time.monotonic()
        while True:
            try:
                item = self.queue.get(timeout=FLUSH_INTERVAL / 2)
            except queue.Empty:
                item = ...          # type: ignore[assignment]  # a tick of the flush clock
            if item is None:
                break
            if item is not ... and self.failed is None and writer is not None:
                topic, t, text, pose = item
                self._write(writer, channels, topic, t, text)
                if pose is not None and self.geometry and self.failed is None:
                    self._visualize(writer, channels, t, pose)
            if self.failed is None and writer is not None and stream is not None \
                    and time.monotonic() - last_flush >= FLUSH_INTERVAL:
                try:
                    self._flush(writer, stream)
                except Exception as exc:  # noqa: BLE001
                    self.failed = f"flush failed: {exc}"
                last_flush = time.monotonic()
        try:
            if self.failed is None and writer is not None and stream is not None:
                writer.flush()                 # the last messages first: the end record comes after all of them
                for name, data in self._final_metadata.items():
                    writer.add_metadata(name, str_map(data))
                writer.finish()
                stream.flush()
                if self.fsync:
                    os.fsync(stream.fileno())
        except Exception as exc:  # noqa: BLE001
            self.failed = f"finish failed: {exc}"
        finally:
            if stream is not None:
                try:
                    stream.close()
                except OSError:
                    pass
        if self.failed is not None and self.path.exists():
            repair(self.path, extra_metadata=self._final_metadata)

    def _write(self, writer: Writer, channels: dict[str, int], topic: str, t: float, text: str) -> None:
        try:
            ns = _check_time(self.t0 + max(0, int(round(t * 1e9))))
            seq = self._seq.get(topic, 0)
            self._seq[topic] = (seq + 1) & 0xFFFFFFFF
            writer.add_message(channel_id=channels[topic], log_time=ns, data=text.encode(), publish_time=ns,
                               sequence=seq)
            self.written += 1
        except (RecordError, ValueError, KeyError):
            self.dropped += 1          # refused before the writer saw it: the file is intact
        except Exception as exc:  # noqa: BLE001 - a disk error: end this file, never the loop
            self.failed = f"write failed: {exc}"

    def _visualize(self, writer: Writer, channels: dict[str, int], t: float, pose: tuple[float, float]) -> None:
        if self._last_viz_t is not None and t - self._last_viz_t < 1.0 / foxglove.VIZ_RATE:
            return
        assert self.geometry is not None
        R, L = self.geometry
        ns = self.t0 + max(0, int(round(t * 1e9)))
        if self._last_viz_t is None:
            self._write(writer, channels, "/scene", t, json.dumps(foxglove.scene(ns, R, L)))
        self._last_viz_t = t
        phi, theta = pose
        self._write(writer, channels, "/tf", t, json.dumps(foxglove.transforms(ns, phi, theta, R)))

    def _flush(self, writer: Writer, stream: BinaryIO) -> None:
        writer.flush()
        stream.flush()
        if self.fsync:
            os.fsync(stream.fileno())
