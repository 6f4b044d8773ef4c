"""The Foxglove front end: the live server (foxglove-sdk: the run's channels, the live controller's
parameters, the service's commands as services) and the shipped layout."""
from .live import FoxgloveLive, start_live

__all__ = ["FoxgloveLive", "start_live"]
