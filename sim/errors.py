"""Errors raised by sim/: each names the offending field and the limit it broke."""
from __future__ import annotations


class SimError(ValueError):
    """Base class: a request the numerics refuse, with the field it concerns."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")

    def __reduce__(self) -> tuple[type[SimError], tuple[str, str]]:
        # rebuilt from both fields (a design computed in another process raises it in this one)
        return type(self), (self.field, self.message)


class ParameterError(SimError):
    """A physical or model parameter is out of range."""


class DesignError(SimError):
    """A pole-placement request that cannot or must not be satisfied."""
