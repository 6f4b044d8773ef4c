"""Which controller kinds exist: adding one is a class implementing sim/kinds/control_law.py's ``ControlLaw``
(with the class-level ``design``, ``default``, ``is_default_on`` and ``default_u_limit``) and a line here."""
from __future__ import annotations

from typing import Any, Protocol

from sim.errors import ParameterError
from sim.kinds.balance_law import BalanceLaw
from sim.kinds.control_law import ControlLaw, DesignSpec, LoopContext
from sim.kinds.pid_law import PidLaw


class LawKind(Protocol):
    kind: str
    gain_names: tuple[str, ...]
    estimates_robustness: bool

    def is_default_on(self, ctx: LoopContext) -> bool: ...

    def default(self, ctx: LoopContext) -> ControlLaw: ...

    def default_u_limit(self, ctx: LoopContext) -> float | None: ...

    def design(self, spec: DesignSpec, ctx: LoopContext) -> tuple[dict[str, Any], ControlLaw | None]: ...


# in order of preference: the first kind that is the default on a plant is that plant's default
KINDS: dict[str, LawKind] = {PidLaw.kind: PidLaw, BalanceLaw.kind: BalanceLaw}


def kind_of(name: str) -> LawKind:
    try:
        return KINDS[name]
    except KeyError:
        raise ParameterError("kind", f"must be one of {', '.join(KINDS)}; got {name!r}") from None


def default_kind(ctx: LoopContext) -> LawKind:
    """The kind a plant starts with: the balancing controller on the `nxt` physics, the paper's PID elsewhere."""
    return next(k for k in KINDS.values() if k.is_default_on(ctx))


def design(spec: DesignSpec, ctx: LoopContext) -> tuple[dict[str, Any], ControlLaw | None]:
    """A design of the requested kind on the context's plant: (the result as the API shows it, the law)."""
    return kind_of(spec.kind).design(spec, ctx)


def gain_names() -> tuple[str, ...]:
    """Every gain of every kind, in kind order (the adjust request's choices, the controller record's fields)."""
    return tuple(name for k in KINDS.values() for name in k.gain_names)
