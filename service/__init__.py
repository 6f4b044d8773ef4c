"""nxt-balance service: the FastAPI application, the control loop, telemetry and recording."""
__version__ = "0.1.0"
