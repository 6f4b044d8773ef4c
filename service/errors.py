"""The service's domain errors, framework-free: the front ends decide how each is shown (HTTP status codes
in service/http_api/handlers.py, error statuses in the Foxglove server).

- ``SimError`` (sim/) and ``Unprocessable``: a field out of its limits.
- ``UnstableChange``: gains whose loop would be unstable; refused unless forced.
- ``Conflict``: the request is valid but the service's state forbids it now.
- ``NotFound``: no such run, or no file for it.
- ``StorageFailure``: the runs directory cannot take a recording.
- ``Busy``: too many computations in flight.
"""
from __future__ import annotations

import math
from typing import Any


class Conflict(Exception):
    """The request is valid but the service's state forbids it now (409)."""


class NotFound(Exception):
    """No such run, or no file for it (404)."""

    def __init__(self, run_id: str, message: str | None = None) -> None:
        self.message = message or f"no run {run_id}"
        super().__init__(run_id)


class StorageFailure(Exception):
    """The runs directory cannot take a recording (507): read-only, full, missing."""


class Busy(Exception):
    """Too many computations in flight (429)."""


class Unprocessable(Exception):
    """A request the service refuses for one field (422)."""

    def __init__(self, field: str, message: str) -> None:
        self.field, self.message = field, message
        super().__init__(f"{field}: {message}")

    def __reduce__(self) -> tuple[type[Unprocessable], tuple[str, str]]:
        return type(self), (self.field, self.message)     # raised in the compute process, re-raised here


class UnstableChange(Exception):
    """Gains whose closed loop on the running plant's model is unstable; refused unless forced."""

    def __init__(self, poles: list[complex]) -> None:
        self.poles = poles
        worst = max(abs(p) for p in poles) if poles else 0.0
        super().__init__(f"the loop would be unstable on the current plant's model: largest |z| = {worst:.4f} "
                         "(pass force to apply anyway)")

    def __reduce__(self) -> tuple[type[UnstableChange], tuple[list[complex]]]:
        return type(self), (self.poles,)


def finite_json(value: Any) -> Any:
    """``value`` with every non-finite float as null: JSON has no NaN or infinity, and a strict encoder
    raises on them."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value
