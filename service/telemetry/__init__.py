"""Live telemetry to WebSocket clients: the fan-out of samples, events and status (framework-free)."""
from .hub import Client, TelemetryHub

__all__ = ["Client", "TelemetryHub"]
