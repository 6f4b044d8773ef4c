"""Reading recorded runs back, and repairing the file a crash left (MCAP)."""
from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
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
            w.add_metadata(name, str_map(data))
        w.finish()
    os.replace(tmp, path)
    return kept


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def read_messages(path: Path, topics: list[str] | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, decoded dict) in log-time order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(topics=topics):
            yield channel.topic, message.log_time, json.loads(message.data)
