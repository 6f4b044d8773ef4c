"""The identification experiments recorded on this robot: the runs (motor test, balancing test) in the run store,
and the body tests (service/hardware/body_test.py), which are not runs, as JSON files beside them.  The fit
takes the latest of each kind; the dashboard lists them to choose from."""
from __future__ import annotations

import contextlib
import json
import threading
from pathlib import Path
from typing import Any

from sim.studies.body.swings import SwingRecording

from ..runs import RunStore

RUN_KINDS = ("motor_test", "balance_prbs")
KEPT_SWINGS = 20


class Experiments:
    def __init__(self, store: RunStore) -> None:
        self.store = store
        self.dir = Path(store.dir) / "body-tests"
        self._lock = threading.Lock()

    # -- the runs ----------------------------------------------------------------------------------------
    def runs(self) -> dict[str, list[dict[str, Any]]]:
        """Each kind's ended experiment runs on an NXT plant, newest first: id, when, how long, how it ended."""
        out: dict[str, list[dict[str, Any]]] = {k: [] for k in RUN_KINDS}
        for info in self.store.listing():
            excitation = info.request.excitation if info.request is not None else None
            kind = (info.plant or {}).get("kind")
            if excitation is None or info.status != "ended" or kind not in ("emulated", "nxt") \
                    or excitation.kind not in out:
                continue
            out[excitation.kind].append({"id": info.id, "started_at": info.started_at, "duration": info.duration,
                                         "end_reason": info.end_reason})
        return out

    def latest_runs(self) -> dict[str, str]:
        """kind -> the id of the latest run of that kind that ran to its end (a fallen balancing test is no fit's)."""
        return {kind: next(r["id"] for r in runs if r["end_reason"] == "duration")
                for kind, runs in self.runs().items() if any(r["end_reason"] == "duration" for r in runs)}

    # -- the body tests ----------------------------------------------------------------------------------
    def save_swing(self, rec: SwingRecording) -> str:
        """Kept as body-tests/<when>-<plain|taped>.json (the oldest beyond KEPT_SWINGS removed); a disk that
        fails loses only the file (the step says so), never the step's result."""
        with self._lock:
            self.dir.mkdir(parents=True, exist_ok=True)
            stamp = rec.at.replace(":", "").replace("-", "").replace("+0000", "")
            kind = "taped" if rec.added_mass > 0 else "plain"
            name = f"{stamp}-{kind}.json"
            n = 1
            while (self.dir / name).exists():
                n += 1
                name = f"{stamp}-{kind}-{n}.json"
            (self.dir / name).write_text(json.dumps(rec.as_dict()))
            for old in sorted(self.dir.glob("*.json"))[:-KEPT_SWINGS]:
                with contextlib.suppress(OSError):
                    old.unlink()
            return name

    def swings(self) -> list[dict[str, Any]]:
        """The body tests kept, newest first: file, when, the taped mass and its distance."""
        out = []
        for path in sorted(self.dir.glob("*.json"), reverse=True) if self.dir.is_dir() else []:
            try:
                d = json.loads(path.read_text())
            except (OSError, ValueError):
                continue
            out.append({"file": path.name, "at": d.get("at"), "added_mass_kg": d.get("added_mass", 0.0),
                        "added_height_m": d.get("added_height", 0.0), "readings": len(d.get("t", []))})
        return out

    def latest_swings(self) -> dict[str, SwingRecording]:
        """"plain" and "taped": the latest body test of each, if any."""
        out: dict[str, SwingRecording] = {}
        for item in self.swings():
            kind = "taped" if item["added_mass_kg"] else "plain"
            if kind not in out:
                out[kind] = SwingRecording.from_dict(json.loads((self.dir / item["file"]).read_text()))
        return out

    def listing(self) -> dict[str, Any]:
        return {"runs": self.runs(), "body_tests": self.swings(), "latest": self.latest_runs()}
