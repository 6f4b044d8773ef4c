"""The record contract (every record a run produces, its schemas and serialized forms) and the channels
that carry them: a leaf, imported by every floor that produces or forwards records."""
from .channels import ENCODING, SCHEMA_ENCODING, channel_schemas, log_time_ns, schema_bytes
from .contract import (
    CHANNELS,
    RUN_ID,
    RUN_ID_PATTERN,
    ControllerRecord,
    EventRecord,
    ModelTrustRecord,
    Record,
    RunInfo,
    RunRequest,
    ShadowRecord,
    StateRecord,
    TimingRecord,
    csv_columns,
    mcap_schema,
    to_json,
)

__all__ = ["CHANNELS", "ENCODING", "RUN_ID", "RUN_ID_PATTERN", "SCHEMA_ENCODING", "ControllerRecord", "EventRecord",
           "ModelTrustRecord", "Record", "RunInfo", "RunRequest", "ShadowRecord", "StateRecord", "TimingRecord",
           "channel_schemas", "csv_columns", "log_time_ns", "mcap_schema", "schema_bytes", "to_json"]
