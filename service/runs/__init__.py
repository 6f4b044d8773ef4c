"""Runs and their recordings: the active run (start, stop, estop, push), one run's session, the MCAP
recorder, the run store (files, index, repair, queries, exports), summaries and the shadow model."""
from .manager import RunManager
from .session import ControllerSnapshot, RecordSink, RunSession, SinkFactory
from .store import RunStore

__all__ = ["ControllerSnapshot", "RecordSink", "RunManager", "RunSession", "RunStore", "SinkFactory"]
