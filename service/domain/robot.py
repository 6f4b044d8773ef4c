"""The live robot profile (sim/physics/profile.py): what the robot is, its file, and a journal of every change.

Designs, the shadow, simulations and the robustness estimate take the plant's physical parameters, which
are the profile's (ServiceCore keeps them one).  A change is checked whole before anything moves; with a
profile file (``serve --robot FILE``) it is written there first (a temporary file renamed over it: the
file is always either the old or the new profile), then made live, then journaled for undo.
"""
from __future__ import annotations

import os
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sim.physics.profile import RobotProfile

from ..errors import Conflict, StorageFailure


@dataclass
class ProfileChange:
    id: int
    source: str                      # put | identified | bring_up | plant | undo
    note: str
    changed: list[str]               # parameter names (and "wiring", "bring_up") whose value changed
    at: float
    before: RobotProfile = field(repr=False)
    after: RobotProfile = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "source": self.source, "note": self.note, "changed": self.changed, "at": self.at,
                "values_before": {k: self.before.values[k] for k in self.changed if k in self.before.values},
                "values_after": {k: self.after.values[k] for k in self.changed if k in self.after.values}}


def differences(a: RobotProfile, b: RobotProfile) -> list[str]:
    out = [k for k in a.values if a.values[k] != b.values[k] or a.source(k) != b.source(k)]
    if a.wiring != b.wiring:
        out.append("wiring")
    if a.bring_up != b.bring_up:
        out.append("bring_up")
    if a.name != b.name:
        out.append("name")
    return out


class RobotOwner:
    def __init__(self, profile: RobotProfile, path: Path | None = None) -> None:
        self.profile = profile
        self.path = path
        self.journal: list[ProfileChange] = []
        self._undo: list[ProfileChange] = []
        self.lock = threading.Lock()

    def info(self) -> dict[str, Any]:
        return {**self.profile.as_dict(), "file": str(self.path) if self.path else None,
                "history": [c.as_dict() for c in self.journal[-20:]]}

    def save(self, profile: RobotProfile) -> None:
        """Write ``profile`` to the profile file, if there is one (StorageFailure: nothing written)."""
        if self.path is None:
            return
        text = profile.to_toml()
        try:
            fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.")
            with os.fdopen(fd, "w") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except OSError as exc:
            try:
                os.unlink(tmp)
            except (OSError, UnboundLocalError):
                pass
            raise StorageFailure(f"the robot profile could not be saved to {self.path}: {exc.strerror}") from None

    def record(self, before: RobotProfile, after: RobotProfile, source: str, note: str) -> ProfileChange | None:
        """Journal a change made live (None: nothing changed)."""
        changed = differences(before, after)
        if not changed:
            return None
        entry = ProfileChange(len(self.journal) + 1, source, note, changed, time.time(), before, after)
        self.journal.append(entry)
        if source != "undo":
            self._undo.append(entry)
        self.profile = after
        return entry

    def last_undoable(self) -> ProfileChange:
        if not self._undo:
            raise Conflict("no change of the robot profile to undo")
        return self._undo[-1]

    def undone(self) -> None:
        self._undo.pop()
