"""The recorded runs on disk: one MCAP file per run, the index of them, repair, and exports.

A run's file carries its ``RunInfo`` (service/records/) twice as MCAP
metadata: ``run`` when it starts (status running) and ``summary`` when it ends.
The index is rebuilt from those at start-up; a file without ``summary`` is a
run a crash interrupted: it is repaired into a complete file and listed as
``crashed``.
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import secrets
import threading
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

from ..errors import Conflict, NotFound, StorageFailure, Unprocessable
from ..records import RUN_ID, RunInfo, StateRecord, csv_columns
from ..records.mcap_files import RepairFailed, damage, is_complete, read_messages, read_metadata, readable_copy, repair

START_RECORD, END_RECORD, CRASH_RECORD, CUT_RECORD = "run", "summary", "crash", "recording_cut"
CRASH_MESSAGE = "the service stopped without finishing this run; the file was repaired at start-up"
CUT_MESSAGE = "the recording stopped mid-run (the disk failed); this file holds what was recorded until then"
MAX_MEMORY_COPY = 512 * 1024 * 1024     # bytes of a cut-off file repaired in memory for a download
T = TypeVar("T")
_TEXT_FIELDS = {"id", "status", "end_reason", "end_message"}   # stored raw, not as JSON


def info_metadata(info: RunInfo) -> dict[str, Any]:
    """RunInfo as MCAP metadata: one key per field (Foxglove lists them), values JSON where not text."""
    return info.model_dump(mode="json", exclude_none=True)


def info_from_metadata(run_id: str, meta: dict[str, dict[str, str]]) -> RunInfo:
    def load(record: dict[str, str]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in record.items():
            if key in _TEXT_FIELDS:
                out[key] = value
                continue
            try:
                out[key] = json.loads(value)
            except (ValueError, TypeError):
                out[key] = value
        return out
    fields = load(meta.get(START_RECORD, {}))
    if END_RECORD in meta:
        fields.update(load(meta[END_RECORD]))
    if CRASH_RECORD in meta or END_RECORD not in meta:
        fields.update(end_reason="crashed", end_message=meta.get(CRASH_RECORD, {}).get("message", CRASH_MESSAGE))
    fields.update(id=run_id, status="ended")
    known = {k: v for k, v in fields.items() if k in RunInfo.model_fields}
    return RunInfo.model_validate(known)


def _start_time(info: RunInfo) -> tuple[float, str]:
    """When a run started (unix s; an unreadable file's from its id, to the second), then its id."""
    if info.started_at is not None:
        return (info.started_at, info.id)
    return (datetime.strptime(info.id[:15], "%Y%m%d-%H%M%S").replace(tzinfo=UTC).timestamp(), info.id)


class RunStore:
    def __init__(self, runs_dir: Path) -> None:
        self.dir = Path(runs_dir)
        # a directory that cannot be made is not fatal: the service serves, and each start says why
        # it cannot record (507) until the directory is fixed
        with contextlib.suppress(OSError):
            self.dir.mkdir(parents=True, exist_ok=True)
        self._runs: dict[str, RunInfo] = {}
        self._lock = threading.Lock()
        self._repair_lock = threading.Lock()
        self.active_info: Callable[[], RunInfo | None] = lambda: None     # the run now recording (RunManager)

    # -- identity and paths -------------------------------------------------------------------
    @staticmethod
    def new_id() -> str:
        return datetime.now(UTC).strftime("%Y%m%d-%H%M%S-") + secrets.token_hex(3)

    def path(self, run_id: str) -> Path:
        return self.dir / f"{check_run_id(run_id)}.mcap"

    # -- the index ------------------------------------------------------------------------------
    def put(self, info: RunInfo) -> None:
        with self._lock:
            self._runs[info.id] = info

    def get(self, run_id: str) -> RunInfo:
        with self._lock:
            info = self._runs.get(check_run_id(run_id))
        if info is None:
            raise NotFound(run_id)
        return info

    def all(self) -> list[RunInfo]:
        with self._lock:
            return list(self._runs.values())

    def rebuild_index(self) -> None:
        """Runs from the files; an unfinished file (a crash) is repaired and marked."""
        for path in sorted(self.dir.glob("*.mcap")):
            run_id = path.stem
            if not RUN_ID.match(run_id):
                continue
            try:
                if not is_complete(path):
                    repair(path, {CRASH_RECORD: {"message": CRASH_MESSAGE}})
                damaged = damage(path)
                if damaged is not None:
                    raise ValueError(f"the file fails its checksums ({damaged})")
                info = info_from_metadata(run_id, read_metadata(path))
            except Exception as exc:  # noqa: BLE001 - one bad file must not stop the service
                info = self._unreadable(run_id, str(exc))
            self.put(info)

    @staticmethod
    def _unreadable(run_id: str, message: str) -> RunInfo:
        return RunInfo(id=run_id, status="unreadable", end_reason="unreadable", end_message=message)

    # -- run queries (the active run, which the index does not hold yet, included) ----------------------
    def info(self, run_id: str) -> RunInfo:
        active = self.active_info()
        if active is not None and active.id == run_id:
            return active
        return self.get(run_id)

    def listing(self) -> list[RunInfo]:
        """Every run, newest first: by when it started (ids only tell the second; within one, a random suffix
        put a replay behind the run it replays half the time)."""
        known = {r.id: r for r in self.all()}
        active = self.active_info()
        if active is not None:
            known[active.id] = active
        return sorted(known.values(), key=_start_time, reverse=True)

    def finished_path(self, run_id: str) -> Path:
        """The file of a finished run: Conflict while it is still recording or when it is damaged,
        NotFound when there is none (the recording failed before writing it)."""
        info = self.info(run_id)
        if info.status in ("running", "ending"):
            raise Conflict("the run is still recording; stop it to download its file")
        path = self.path(run_id)
        if not path.exists():
            raise NotFound(run_id, f"run {run_id} has no file: {info.recording_error or 'it was removed'}")
        if info.status == "unreadable":
            raise Conflict(f"the file of run {run_id} is damaged: {info.end_message}")
        return path

    def mcap_download(self, run_id: str) -> Path | bytes:
        """The run's file to download: always a readable MCAP.  A file the recording left cut off (a disk that
        filled mid-run, and no room to repair it then) is repaired now; if the disk still has no room, the
        repaired copy is made in memory (up to MAX_MEMORY_COPY bytes of original; beyond, a clear refusal)."""
        path = self.finished_path(run_id)
        if is_complete(path):
            return path
        extra = {END_RECORD: info_metadata(self.info(run_id)), CUT_RECORD: {"message": CUT_MESSAGE}}
        try:
            with self._repair_lock:                  # two downloads at once must not write one temporary file
                if not is_complete(path):
                    repair(path, extra)
            return path
        except RepairFailed as exc:
            if path.stat().st_size > MAX_MEMORY_COPY:
                raise StorageFailure(f"the file of run {run_id} was cut off and cannot be repaired now ({exc}); "
                                     "free space in the runs directory and download it again") from exc
            try:
                return readable_copy(path, extra)
            except Exception as copy_exc:  # noqa: BLE001 - the file, not the service
                raise Conflict(f"the file of run {run_id} is damaged: {copy_exc}") from copy_exc

    def csv_export(self, run_id: str) -> str:
        source = self.mcap_download(run_id)
        return self.read(run_id, lambda rid: self.csv(rid, source))

    def series_export(self, run_id: str, fields: list[str], max_points: int) -> dict[str, list[Any]]:
        source = self.mcap_download(run_id)
        return self.read(run_id, lambda rid: self.series(rid, fields, max_points, source))

    def topic_export(self, run_id: str, topic: str) -> list[dict[str, Any]]:
        """A finished run's messages on ``topic``, in order: from a repaired copy if the file was cut off, 409
        if it is damaged (what the fits and replays read)."""
        source = self.mcap_download(run_id)
        return self.read(run_id, lambda _rid: [m for _t, _ns, m in read_messages(source, [topic])])

    def read(self, run_id: str, export: Callable[[str], T]) -> T:
        """An export of a finished run's file; a file that turns out damaged is listed unreadable and
        answered 409 (its index entry said ended until this read found the damage)."""
        try:
            return export(run_id)
        except Unprocessable:
            raise
        except Exception as exc:  # noqa: BLE001 - bit flips, truncation: the file, not the service
            message = f"{type(exc).__name__}: {exc}"
            with self._lock:
                known = self._runs.get(run_id)
                self._runs[run_id] = known.model_copy(update={"status": "unreadable", "end_message": message}) \
                    if known is not None else self._unreadable(run_id, message)
            raise Conflict(f"the file of run {run_id} is damaged: {message}") from exc

    # -- exports --------------------------------------------------------------------------------
    def csv(self, run_id: str, source: Path | bytes | None = None) -> str:
        """The state samples, one row each, columns from the record contract (from ``source``: the run's file
        or a repaired copy of it)."""
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=csv_columns(), extrasaction="ignore")
        writer.writeheader()
        for _topic, _ns, msg in read_messages(source or self.path(run_id), ["/pendulum/state"]):
            writer.writerow(msg)
        return out.getvalue()

    def series(self, run_id: str, fields: list[str], max_points: int,
               source: Path | bytes | None = None) -> dict[str, list[Any]]:
        """Columns of the state samples (decimated to at most ``max_points``), for charts."""
        unknown = [f for f in fields if f not in StateRecord.model_fields]
        if unknown:
            raise Unprocessable("fields", f"{', '.join(unknown)} not in the state record; "
                                          f"fields are {', '.join(StateRecord.model_fields)}")
        rows = [msg for _t, _ns, msg in read_messages(source or self.path(run_id), ["/pendulum/state"])]
        step = max(1, -(-len(rows) // max_points))
        kept = rows[::step]
        return {f: [row.get(f) for row in kept] for f in fields}


def check_run_id(run_id: str) -> str:
    if not RUN_ID.match(run_id):
        raise Unprocessable("run_id", "must look like 20261213-101500-a1b2c3")
    return run_id
