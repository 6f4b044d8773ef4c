"""MCAP recording of a run, on its own thread, never on the loop's.

Facts used (../shared/reference/mcap-and-foxglove.md): JSON channels with a
JSON Schema each (PlotJuggler breaks on schemaless), 64 KiB chunks and a
flush every 0.5 s so a killed process loses at most ~0.5 s, and the writer
does no validation: a bad record is half-written before it raises and
silently corrupts the rest.  Records arrive already serialized by the record
contract (service/records/), the same bytes the WebSocket sends; any writer
exception ends the file at once (no more writes; the file is salvaged into a
complete one by ``repair``).
"""
from __future__ import annotations

import contextlib
import os
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from mcap.writer import Writer

from ..records import ENCODING, SCHEMA_ENCODING, channel_schemas, log_time_ns, schema_bytes
from ..records.mcap_files import CHUNK_SIZE, LIBRARY, RepairFailed, repair, str_map

FLUSH_INTERVAL = 0.5


class RecordError(Exception):
    """A record refused before it reached the writer."""


def _check_time(ns: int) -> int:
    if not isinstance(ns, int) or isinstance(ns, bool) or not 0 <= ns < 2**64:
        raise RecordError(f"log time must be an integer in [0, 2^64); got {ns!r}")
    return ns


class RecordingError(Exception):
    """The run's file could not be opened: the run does not start (nothing would keep its data)."""


class McapRecorder:
    """Owns one file and one writer thread.

    ``start`` opens the file in the caller's thread (a runs dir that cannot be written is an error
    there and then, not a silent empty run).  ``put`` never blocks a live run: when the queue is
    full, records are dropped (counted).  An offline run (simulated time, no deadline to keep) passes
    ``block_when_full`` so that its file holds every record.  A failure later (disk full, I/O error)
    ends the file, calls ``on_failure`` once, and never reaches the loop; ``finish`` waits at most
    ``timeout`` whatever the writer is doing.
    """

    def __init__(self, path: Path, metadata: dict[str, dict[str, Any]], t0_unix_ns: int, max_queue: int = 20000,
                 fsync: bool = False, visual: bool = True,
                 block_when_full: bool = False, on_failure: Callable[[str], None] | None = None) -> None:
        self.path = Path(path)
        self.t0 = t0_unix_ns
        self.queue: queue.Queue[tuple[str, float, str] | None] = queue.Queue(max_queue)
        self.block_when_full = block_when_full
        self.dropped = 0
        self.written = 0
        self.failed: str | None = None
        self.fsync = fsync
        self.on_failure = on_failure
        self._metadata = metadata
        self._seq: dict[str, int] = {}
        self._thread = threading.Thread(target=self._run, name=f"mcap-{self.path.stem}", daemon=True)
        self._finishing = threading.Event()
        self._final_metadata: dict[str, dict[str, Any]] = {}
        self.visual = visual                  # also register Foxglove's /tf and /scene
        self._stream: BinaryIO | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}

    def start(self) -> None:
        """Open the file and write its header, schemas and start metadata; RecordingError if that fails."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path, "wb")
            self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE)
            self._writer.start(profile="", library=LIBRARY)
            for topic, (name, schema) in channel_schemas(self.visual).items():
                sid = self._writer.register_schema(name=name, encoding=SCHEMA_ENCODING, data=schema_bytes(schema))
                self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding=ENCODING,
                                                                      schema_id=sid)
            for name, data in self._metadata.items():
                self._writer.add_metadata(name, str_map(data))
            self._flush(self._writer, self._stream)
        except OSError as exc:
            if self._stream is not None:
                with contextlib.suppress(OSError):
                    self._stream.close()
                with contextlib.suppress(OSError):
                    self.path.unlink()
            raise RecordingError(f"cannot record to {self.path.parent}: {exc.strerror or exc}") from exc
        self._thread.start()

    def put(self, topic: str, t: float, text: str) -> None:
        """One serialized record at run time ``t`` s."""
        if self.failed is not None:
            return                              # the file has ended: nothing more to keep
        item = (topic, t, text)
        if self.block_when_full:
            while self._thread.is_alive():
                try:
                    self.queue.put(item, timeout=0.1)
                    return
                except queue.Full:
                    continue
            return
        try:
            self.queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def finish(self, metadata: dict[str, dict[str, Any]] | None = None, timeout: float = 3.0) -> None:
        """Write the end metadata and close the file; returns within ``timeout`` s whatever happens."""
        self._final_metadata = metadata or {}
        self._finishing.set()
        with contextlib.suppress(queue.Full):
            self.queue.put_nowait(None)         # when full, the writer sees _finishing once it drained
        self._thread.join(timeout)
        if self._thread.is_alive():
            self._fail(f"the writer did not finish within {timeout} s (a stalled disk?)")

    def _fail(self, message: str) -> None:
        if self.failed is None:
            self.failed = message
            if self.on_failure is not None:
                with contextlib.suppress(Exception):
                    self.on_failure(message)

    # -- writer thread ---------------------------------------------------------------
    def _run(self) -> None:
        writer, stream, channels = self._writer, self._stream, self._channels
        assert writer is not None and stream is not None
        last_flush = time.monotonic()
        while True:
            try:
                item = self.queue.get(timeout=FLUSH_INTERVAL / 2)
            except queue.Empty:
                if self._finishing.is_set():
                    break
                item = ...          # type: ignore[assignment]  # a tick of the flush clock
            if item is None:
                break
            if item is not ... and self.failed is None:
                topic, t, text = item
                self._write(writer, channels, topic, t, text)
            if self.failed is None and time.monotonic() - last_flush >= FLUSH_INTERVAL:
                try:
                    self._flush(writer, stream)
                except Exception as exc:  # noqa: BLE001
                    self._fail(f"flush failed: {exc}")
                last_flush = time.monotonic()
        try:
            if self.failed is None:
                writer.flush()                 # the last messages first: the end record comes after all of them
                for name, data in self._final_metadata.items():
                    writer.add_metadata(name, str_map(data))
                writer.finish()
                stream.flush()
                if self.fsync:
                    os.fsync(stream.fileno())
        except Exception as exc:  # noqa: BLE001
            self._fail(f"finish failed: {exc}")
        finally:
            with contextlib.suppress(OSError):
                stream.close()
        if self.failed is not None and self.path.exists():
            try:
                repair(self.path, extra_metadata=self._final_metadata)
            except RepairFailed as exc:
                self.failed += f"; {exc}"

    def _write(self, writer: Writer, channels: dict[str, int], topic: str, t: float, text: str) -> None:
        try:
            ns = _check_time(log_time_ns(self.t0, t))
            seq = self._seq.get(topic, 0)
            self._seq[topic] = (seq + 1) & 0xFFFFFFFF
            writer.add_message(channel_id=channels[topic], log_time=ns, data=text.encode(), publish_time=ns,
                               sequence=seq)
            self.written += 1
        except (RecordError, ValueError, KeyError):
            self.dropped += 1          # refused before the writer saw it: the file is intact
        except Exception as exc:  # noqa: BLE001 - a disk error: end this file, never the loop
            self._fail(f"write failed: {exc}")

    def _flush(self, writer: Writer, stream: BinaryIO) -> None:
        writer.flush()
        stream.flush()
        if self.fsync:
            os.fsync(stream.fileno())
