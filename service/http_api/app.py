"""App factory, middleware and `nxt-balance serve`."""
from __future__ import annotations

import atexit
import contextlib
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles

from .. import __version__
from ..domain import ServiceCore
from ..hardware import FaultSpec
from ..hardware.realtime import CPU_WAKE_SETTING, cpu_wake_limit
from ..settings import Settings
from .handlers import FiniteJSONResponse, install_handlers
from .routes import router, telemetry
from .security import BrowserGuard

GIL_SWITCH_INTERVAL = 0.0002     # s; see service/loop/scheduler.py


class BodySizeLimit:
    """Refuse request bodies over ``limit`` bytes with 413, declared or chunked.

    The body is read here (it is small by definition) and replayed to the app, so an oversized
    chunked body is answered 413 before any route sees it (raising mid-read gave FastAPI's 400).
    """

    def __init__(self, app, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            return await self._refuse(scope, receive, send)
        chunks: list[bytes] = []
        seen = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":          # the client went away
                return None
            chunk = message.get("body", b"")
            seen += len(chunk)
            if seen > self.limit:
                return await self._refuse(scope, receive, send)
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()                        # after the body: wait for a disconnect
        return await self.app(scope, replay, send)

    async def _refuse(self, scope, receive, send):
        await FiniteJSONResponse({"detail": f"request body over {self.limit} bytes"}, 413)(scope, receive, send)


class FrontEnd(Protocol):
    """Another front end served beside HTTP for the app's lifetime (the Foxglove live server)."""

    def stop(self) -> None: ...


# given the facade and the settings, a started front end, or None when it is off or could not start
FrontEndFactory = Callable[[ServiceCore, Settings], FrontEnd | None]


def create_app(settings: Settings | None = None, front_ends: Sequence[FrontEndFactory] = ()) -> FastAPI:
    settings = settings or Settings.from_env()
    settings.validate()
    core = ServiceCore(settings)
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    atexit.register(core.shutdown)           # motors off even if the server dies without its lifespan

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        core.hub.start()
        started = [f for f in (factory(core, settings) for factory in front_ends) if f is not None]
        try:
            yield
        finally:
            core.shutdown()
            for front_end in started:
                front_end.stop()
            await core.hub.stop()

    app = FastAPI(title="nxt-balance", version=__version__, lifespan=lifespan,
                  default_response_class=FiniteJSONResponse,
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
    app.add_middleware(BrowserGuard, settings=settings)       # outermost: before CORS, limits and routes
    web = Path(settings.web_dir)
    if web.is_dir():
        app.mount("/", StaticFiles(directory=web, html=True), name="web")
    return app


SIGNAL_STOP_TIMEOUT = 1.2       # s a signal waits for the run to finish its file before uvicorn goes on
GRACEFUL_CLOSE_TIMEOUT = 0.5    # s uvicorn then waits for clients before cancelling their tasks


def _server_class():
    import uvicorn

    class SafeServer(uvicorn.Server):
        """uvicorn's server, except that a signal stops the run and the motors first, and SIGHUP is one of them.

        uvicorn's own order is: stop accepting, wait for every connection to close, then the lifespan
        shutdown; a client that never finishes a request would keep the loop driving the plant with
        REST already closed.  Here the run ends (motors off, file complete) before anything waits on
        a client, and the wait for clients is bounded (``timeout_graceful_shutdown``).

        uvicorn handles SIGINT and SIGTERM; a closed terminal or a lost SSH session sends SIGHUP, whose default
        ends the process at once, the motors as they were.  So SIGHUP shuts down as SIGTERM does (and, as
        uvicorn does for its own, is raised again once the service is down, so the process ends by it).
        """

        core: ServiceCore

        @contextlib.contextmanager
        def capture_signals(self):
            if threading.current_thread() is not threading.main_thread():
                with super().capture_signals():
                    yield
                return
            hangup = signal.signal(signal.SIGHUP, self.handle_exit)
            with super().capture_signals():
                try:
                    yield
                finally:                         # restored before uvicorn raises the captured signals again
                    signal.signal(signal.SIGHUP, hangup)

        def handle_exit(self, sig, frame) -> None:
            if sig == signal.SIGHUP:
                _leave_dead_terminal()
            if not self.should_exit:
                # in a thread: the signal may interrupt the main thread while it holds a lock the run needs
                stopper = threading.Thread(target=self.core.shutdown, name="stop-on-signal", daemon=True)
                stopper.start()
                stopper.join(SIGNAL_STOP_TIMEOUT)
            super().handle_exit(sig, frame)

    return SafeServer


def _leave_dead_terminal() -> None:
    """After a hang-up the terminal is gone: its output to /dev/null, so that no log line of the shutdown fails on
    it (a pipe or a file, a service manager's journal, is kept)."""
    import stat
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in (1, 2):
            try:
                st = os.fstat(fd)
            except OSError:
                continue
            if stat.S_ISCHR(st.st_mode) and (st.st_rdev != os.stat(os.devnull).st_rdev):
                os.dup2(devnull, fd)
    finally:
        os.close(devnull)


def _log_to_the_console() -> None:
    """The service's own log (the brick found, lost, what is wrong with it) beside uvicorn's, in its format."""
    from uvicorn.logging import DefaultFormatter
    logger = logging.getLogger("nxt_balance")
    if not logger.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(DefaultFormatter("%(levelprefix)s %(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)


def run_server(args, front_ends: Sequence[FrontEndFactory] = ()) -> int:
    import uvicorn
    try:
        settings = Settings.from_env(plant=args.plant, host=args.host, port=args.port,
                                     runs_dir=getattr(args, "runs_dir", None), faults=getattr(args, "fault", []),
                                     foxglove_port=getattr(args, "foxglove_port", None),
                                     foxglove_host=getattr(args, "foxglove_host", None),
                                     foxglove_control=getattr(args, "foxglove_control", None),
                                     shadow=getattr(args, "shadow", None), robot=getattr(args, "robot", []),
                                     emulated_robot=getattr(args, "emulated_robot", None),
                                     loop=getattr(args, "loop", None),
                                     drive_deadman=getattr(args, "drive_deadman", None),
                                     dask=getattr(args, "dask", None), brick=getattr(args, "brick", None))
        FaultSpec.parse(settings.faults)
        cpu_wake_limit(os.environ.get(CPU_WAKE_SETTING, "0"))
    except ValueError as exc:
        print(f"nxt-balance serve: {exc}", file=sys.stderr)
        return 2
    _log_to_the_console()
    log = logging.getLogger("nxt_balance")
    log.info("loading the compiled control loop (numba: compiled on this machine's first start or after a change "
             "of the code, ~20 s; `nxt-balance compile` does it up front)")
    started = time.perf_counter()
    app = create_app(settings, front_ends)
    log.info("the service is ready in %.1f s", time.perf_counter() - started)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level="info",
                            ws_per_message_deflate=False,
                            timeout_graceful_shutdown=GRACEFUL_CLOSE_TIMEOUT)  # type: ignore[arg-type]  # a float works (asyncio.timeout); typed int
    server = _server_class()(config)
    server.core = app.state.core
    # the process that isolates previews during runs: started now, not on the first preview mid-run
    threading.Thread(target=server.core.modeling.pool.prestart, name="compute-prestart", daemon=True).start()
    try:
        server.run()
    except KeyboardInterrupt:      # Ctrl-C: uvicorn shut down (motors off, the run's file finished), then raised it
        return 130
    return 0
