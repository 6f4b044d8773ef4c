"""App factory, middleware and `nxt-balance serve`."""
from __future__ import annotations

import atexit
import contextlib
import sys
from pathlib import Path

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from . import __version__
from .api import router, telemetry
from .core import ServiceCore
from .errors import install_handlers
from .settings import Settings

GIL_SWITCH_INTERVAL = 0.0002     # s; see service/scheduler.py


class BodySizeLimit:
    """Refuse request bodies over ``limit`` bytes (413), counted as they arrive."""

    def __init__(self, app, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            return await JSONResponse({"detail": f"request body over {self.limit} bytes"}, 413)(scope, receive, send)
        seen = 0

        async def counted():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise _TooLarge()
            return message
        try:
            await self.app(scope, counted, send)
        except _TooLarge:
            await JSONResponse({"detail": f"request body over {self.limit} bytes"}, 413)(scope, receive, send)


class _TooLarge(Exception):
    pass


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings.from_env()
    settings.validate()
    core = ServiceCore(settings)
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    atexit.register(core.shutdown)           # motors off even if the server dies without its lifespan

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        core.hub.start()
        try:
            yield
        finally:
            core.shutdown()
            await core.hub.stop()

    app = FastAPI(title="nxt-balance", version=__version__, lifespan=lifespan,
                  description="Telemetry and tuning for a two-wheeled inverted pendulum (LEGO NXT or simulation). "
                              "Live samples on the WebSocket /ws/telemetry.")
    app.state.core = core
    install_handlers(app)
    app.include_router(router)
    app.add_api_websocket_route("/ws/telemetry", telemetry)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
                           allow_headers=["*"])
    app.add_middleware(BodySizeLimit, limit=settings.max_body_bytes)
    web = Path(settings.web_dir)
    if web.is_dir():
        app.mount("/", StaticFiles(directory=web, html=True), name="web")
    return app


def run_server(args) -> int:
    import uvicorn
    try:
        settings = Settings.from_env(plant=args.plant, host=args.host, port=args.port,
                                     runs_dir=getattr(args, "runs_dir", None))
    except ValueError as exc:
        print(f"nxt-balance serve: {exc}", file=sys.stderr)
        return 2
    app = create_app(settings)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info", ws_per_message_deflate=False)
    return 0
