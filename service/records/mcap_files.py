"""Reading recorded runs back, and repairing the file a crash left (MCAP)."""
from __future__ import annotations

import contextlib
import io
import json
import os
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from mcap.writer import Writer

CHUNK_SIZE = 64 * 1024
MAGIC = b"\x89MCAP0\r\n"
LIBRARY = "nxt-balance"


def str_map(data: dict[str, Any]) -> dict[str, str]:
    """MCAP metadata values are strings: JSON-encode whatever is not one already."""
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in data.items()}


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


def damage(path: Path) -> str | None:
    """Why a complete-looking file cannot be trusted (a flipped bit in a chunk or the data section),
    or None.  Chunk CRCs are checked by decompressing each chunk (C code: ~0.3 s per 100 MB), the
    records are not parsed."""
    try:
        with open(path, "rb") as f:
            for record in StreamReader(f, emit_chunks=True, validate_crcs=True).records:
                if isinstance(record, Chunk):
                    get_chunk_data_stream(record, validate_crc=True)
    except (OSError, McapError, struct.error, ValueError, UnicodeDecodeError, EOFError) as exc:
        return f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # noqa: BLE001 - a decompressor's own error on a damaged chunk
        return f"{type(exc).__name__}: {exc}"
    return None


class RepairFailed(Exception):
    """The file could not be rewritten (disk full, read-only): the original is left as it was."""


def repair(path: Path, extra_metadata: dict[str, dict] | None = None) -> int:
    """Rewrite the readable prefix of an unfinished file as a complete, indexed one. Returns messages kept.

    Written to a temporary file and moved over the original only when complete: a failure (ENOSPC)
    removes the temporary file, leaves the original untouched and raises ``RepairFailed``."""
    path = Path(path)
    tmp = path.with_suffix(".repair.tmp")
    try:
        kept = _rewrite(path, tmp, extra_metadata)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise RepairFailed(f"could not repair {path.name}: {exc}") from exc
    return kept


def _rewrite(path: Path, tmp: Path, extra_metadata: dict[str, dict] | None) -> int:
    with open(tmp, "wb") as out:
        kept = rewrite_into(path, out, extra_metadata)
        out.flush()
        os.fsync(out.fileno())          # on disk before it replaces the original
    return kept


def readable_copy(path: Path, extra_metadata: dict[str, dict] | None = None) -> bytes:
    """What ``repair`` would make of a file, in memory: for a download when the disk has no room for it."""
    out = io.BytesIO()
    rewrite_into(path, out, extra_metadata)
    return out.getvalue()


def rewrite_into(path: Path, out: BinaryIO, extra_metadata: dict[str, dict] | None) -> int:
    """The readable prefix of ``path`` as a complete, indexed MCAP written to ``out``; returns messages kept."""
    kept = 0
    smap, cmap = {0: 0}, {}
    with open(path, "rb") as src:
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
            w.add_metadata(name, str_map(data))
        w.finish()
    return kept


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def read_messages(path: Path | bytes, topics: list[str] | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, decoded dict) in log-time order, from a file or a file's bytes."""
    with (io.BytesIO(path) if isinstance(path, bytes) else open(path, "rb")) as f:
        reader = make_reader(f, validate_crcs=True)          # a flipped bit raises, never reads as data
        for _schema, channel, message in reader.iter_messages(topics=topics):
            yield channel.topic, message.log_time, json.loads(message.data)
