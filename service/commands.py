"""What a request body asks of the service, once for every front end (REST routes, Foxglove services).

Each function takes a validated request body (service/schemas.py) and calls the facade, so a start,
an adjust or a design means the same whether it comes over HTTP or from Foxglove.
"""
from __future__ import annotations

import math
from typing import Any

from sim.gains import DiscreteGains

from .core import ServiceCore
from .hardware import PlantConfig
from .records import RunInfo, RunRequest
from .schemas import AdjustRequest, DesignRequest, PlantRequest, RunStartRequest


def plant_config(body: PlantRequest) -> PlantConfig:
    return PlantConfig(kind=body.kind, fidelity=body.fidelity if body.kind == "sim" else "nxt", model=body.model,
                       input_mode=body.input_mode)


def start_run(c: ServiceCore, body: RunStartRequest) -> RunInfo:
    gains = None
    if body.controller is not None:
        g = body.controller
        gains = (DiscreteGains(g.q0, g.q1, g.q2, g.gamma), g.sample_time or c.controller.sample_time, g.force)
    request = RunRequest(phi0=math.radians(body.phi0_deg), phi_dot0=body.phi_dot0, duration=body.duration,
                         fall_limit=math.radians(body.fall_limit_deg), realtime=body.realtime)
    return c.start_run(request, plant_config(body.plant) if body.plant is not None else None, gains)


def with_entry(c: ServiceCore, entry: Any) -> dict[str, Any]:
    """The live controller and the journal entry a change made."""
    return {**c.controller.as_dict(), "applied": entry.as_dict()}


def adjust(c: ServiceCore, body: AdjustRequest, source: str = "adjust") -> dict[str, Any]:
    return with_entry(c, c.adjust(body.gain, body.percent, body.force, source))


def design(c: ServiceCore, body: DesignRequest) -> dict[str, Any]:
    return c.design(body)
