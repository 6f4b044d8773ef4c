"""How HTTP shows the domain's errors (service/errors.py): registered exception handlers, Starlette's way.

Routes raise or let these propagate; they never wrap calls themselves.
- ``SimError`` (sim/) and ``Unprocessable``: 422 naming the field, in FastAPI's own shape.
- ``UnstableChange``: 422 on ``force``, with the closed-loop poles that make it unstable.
- ``Conflict``: 409; ``NotFound``: 404; ``Busy``: 429; ``StorageFailure``: 507.
"""
from __future__ import annotations

import json
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from sim.errors import SimError

from ..errors import Busy, Conflict, NotFound, StorageFailure, Unprocessable, UnstableChange, finite_json


class FiniteJSONResponse(JSONResponse):
    """The service's JSON: NaN and infinities (a diverging prediction, a 1e308 gain) become null."""

    def render(self, content: Any) -> bytes:
        try:
            return json.dumps(content, ensure_ascii=False, allow_nan=False, separators=(",", ":")).encode()
        except ValueError:                     # only when something is not finite: sanitize, then encode
            return json.dumps(finite_json(content), ensure_ascii=False, allow_nan=False,
                              separators=(",", ":")).encode()


def _detail(field: str, message: str, kind: str = "value_error", **extra: Any) -> list[dict[str, Any]]:
    return [{"loc": ["body", field], "msg": message, "type": kind, **extra}]


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # FastAPI's own handler echoes the input, and a NaN or 1e999 in it made that echo a 500
        return FiniteJSONResponse({"detail": jsonable_encoder(exc.errors())}, 422)

    @app.exception_handler(SimError)
    async def sim_error(_request: Request, exc: SimError) -> JSONResponse:
        return JSONResponse({"detail": _detail(exc.field, exc.message)}, 422)

    @app.exception_handler(Unprocessable)
    async def unprocessable(_request: Request, exc: Unprocessable) -> JSONResponse:
        return JSONResponse({"detail": _detail(exc.field, exc.message)}, 422)

    @app.exception_handler(UnstableChange)
    async def unstable(_request: Request, exc: UnstableChange) -> JSONResponse:
        poles = [[p.real, p.imag] for p in exc.poles]
        return JSONResponse({"detail": _detail("force", str(exc), "unstable", closed_loop_poles=poles)}, 422)

    @app.exception_handler(Conflict)
    async def conflict(_request: Request, exc: Conflict) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, 409)

    @app.exception_handler(NotFound)
    async def not_found(_request: Request, exc: NotFound) -> JSONResponse:
        return JSONResponse({"detail": exc.message}, 404)

    @app.exception_handler(Busy)
    async def busy(_request: Request, exc: Busy) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, 429, headers={"retry-after": "1"})

    @app.exception_handler(StorageFailure)
    async def storage(_request: Request, exc: StorageFailure) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, 507)
