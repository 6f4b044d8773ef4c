"""Every channel a run publishes, with its schema: one definition for every sink (MCAP file, Foxglove live).

The pendulum channels' schemas come from the record contract (contract.py), the 3D and log
channels' from visual.py.  The messages themselves are produced once, by the run
(service/runs/session.py), and handed to each sink as the same text.
"""
from __future__ import annotations

import json
from typing import Any

from . import visual
from .contract import CHANNELS, mcap_schema

ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"


def channel_schemas(with_visual: bool = True) -> dict[str, tuple[str, dict[str, Any]]]:
    """topic -> (schema name, JSON Schema); with ``with_visual``, Foxglove's /tf, /scene and /log too."""
    out = {topic: (name, mcap_schema(name, model)) for topic, (name, model) in CHANNELS.items()}
    if with_visual:
        out.update(visual.SCHEMAS)
    return out


def log_time_ns(t0_ns: int, t: float) -> int:
    """The log time of a record at run time ``t`` s in a run that started at ``t0_ns`` (unix ns): every
    sink stamps the same record with the same time."""
    return t0_ns + max(0, int(round(t * 1e9)))


def schema_bytes(schema: dict[str, Any]) -> bytes:
    """The schema as both sinks store it (the same bytes in the file and on the wire)."""
    return json.dumps(schema).encode()
