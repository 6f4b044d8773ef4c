"""Fault injection for the emulated brick, so users rehearse on the emulator what the robot will do to them.

The same faults nxt_link/emulator.py's ``Faults`` injects in tests, from the API (PUT /api/plant/faults)
and the CLI (serve --fault NAME=VALUE).  Times and counts are the user's: ``unplug_at`` is seconds
after the faults are applied to a brick (at the next run start, or at once during a run), and
``unplug_after`` counts telegrams from then; the brick's own clock and counter start when it is made.
"""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from nxt_link.emulator import EmulatedBrick


class FaultSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, json_schema_extra={"examples": [
        {"latency": 0.004}, {"unplug_at": 5.0}, {"drop_next_replies": 3}, {}]})

    latency: float = Field(0.0, ge=0, le=0.5, description="s added before every reply")
    drop_reply_every: int | None = Field(None, ge=2, le=1_000_000, description="drop every Nth reply")
    drop_next_replies: int = Field(0, ge=0, le=1000, description="drop the next N replies")
    corrupt_next_replies: int = Field(0, ge=0, le=1000, description="corrupt the next N replies (opcode echo)")
    wrong_status_next: int | None = Field(None, ge=1, le=255, description="the next reply carries this status")
    unplug_after: int | None = Field(None, ge=0, le=10_000_000, description="unplug after N more telegrams")
    unplug_at: float | None = Field(None, ge=0, le=86_400, description="unplug this many s after applying")

    def active(self) -> bool:
        return self != FaultSpec()

    @classmethod
    def parse(cls, items: list[str]) -> FaultSpec:
        """From ``serve --fault NAME=VALUE`` items."""
        return parse_cli(items)


def apply(spec: FaultSpec, brick: EmulatedBrick) -> None:
    """Set the brick's faults to ``spec`` (replacing earlier ones); an empty spec also plugs it back in."""
    with brick.lock:
        f = brick.faults
        f.latency = spec.latency
        f.drop_reply_every = spec.drop_reply_every
        f.drop_next_replies = spec.drop_next_replies
        f.corrupt_next_replies = spec.corrupt_next_replies
        f.wrong_status_next = spec.wrong_status_next
        f.unplug_after_commands = None if spec.unplug_after is None else brick.handled + spec.unplug_after
        f.unplug_at = None if spec.unplug_at is None else brick.now() + spec.unplug_at
        if not spec.active() and brick.unplugged:
            brick.unplugged, brick.claimed_by = False, None


def parse_cli(items: list[str]) -> FaultSpec:
    """``["latency=0.004", "unplug_at=5"]`` -> FaultSpec; ValueError naming the item otherwise."""
    values: dict[str, float | int] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        field = FaultSpec.model_fields.get(name)
        if not sep or field is None:
            raise ValueError(f"--fault {item!r}: expected NAME=VALUE with NAME one of "
                             f"{', '.join(FaultSpec.model_fields)}")
        try:
            values[name] = float(text) if field.annotation in (float, float | None) else int(text)
        except ValueError:
            raise ValueError(f"--fault {item!r}: {text!r} is not a number") from None
    return FaultSpec.model_validate(values)
