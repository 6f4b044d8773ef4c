"""What a browser page, a foreign host name or a client without the token may not do.

A page on any origin can send "simple" requests to a loopback service without a CORS preflight
(text/plain or form bodies, no custom headers), and DNS rebinding gives it a host name that
resolves to 127.0.0.1.  So, in front of every route:

- Host allow-list: loopback names by default, plus the bound address and
  ``NXT_BALANCE_ALLOWED_HOSTS`` (``*`` allows any).  Other Host headers get 400.
- Origin allow-list for state-changing requests and the WebSocket: the service's own origin
  (its Host) and the configured CORS origins.  Requests without Origin (curl, scripts) pass.
- State-changing requests must be ``application/json`` or carry ``X-NXT-Balance``: both make a
  browser ask first (preflight), which a foreign origin fails.
- Stopping only makes the robot safer: ``POST /api/estop``, ``POST /api/runs/{id}/stop`` and the setup's cancel
  (``DELETE /api/robot/setup``: the running step ends, motors off) pass the Host, Origin and Content-Type
  rules (a bare ``curl -X POST``, any page, any host name that reaches the service may stop it); the token
  still applies to them beyond loopback.
- Beyond loopback, every /api route needs ``Authorization: Bearer <token>`` (the WebSocket checks
  it itself: header or first message, service/api.py); the token never travels in a URL, so the
  access log never prints it.
"""
from __future__ import annotations

import re
import secrets
from typing import Any

from starlette.datastructures import Headers
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from ..settings import Settings

SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}
LOOPBACK_HOSTS = {"localhost", "127.0.0.1", "::1"}
CUSTOM_HEADER = "x-nxt-balance"
STOP_PATHS = re.compile(r"^/api/(estop|runs/[^/]+/stop)/?$")
CANCEL_PATHS = re.compile(r"^/api/robot/setup/?$")


def is_stop(scope: Scope) -> bool:
    """A stop, an emergency stop or the setup's cancel: never refused for a missing header or body, nor for its
    origin."""
    if scope["type"] != "http":
        return False
    method, path = scope.get("method"), scope.get("path", "")
    return ((method == "POST" and bool(STOP_PATHS.match(path)))
            or (method == "DELETE" and bool(CANCEL_PATHS.match(path))))


def host_name(host: str) -> str:
    """The name in a Host header, without its port (IPv6 without brackets)."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1:host.find("]")] if "]" in host else host[1:]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def token_matches(given: str | None, token: str) -> bool:
    """Constant-time compare of any text (compare_digest refuses non-ASCII str)."""
    return given is not None and secrets.compare_digest(given.encode("utf-8", "replace"), token.encode("utf-8"))


def bearer(headers: Headers) -> str | None:
    value = headers.get("authorization", "")
    return value[7:].strip() if value[:7].lower() == "bearer " else None


class BrowserGuard:
    """ASGI middleware enforcing the rules above, before any route or static file is reached."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app, self.settings = app, settings
        self.hosts = LOOPBACK_HOSTS | {host_name(h) for h in settings.allowed_hosts}
        if settings.host not in ("0.0.0.0", "::"):
            self.hosts.add(host_name(settings.host))
        self.any_host = "*" in settings.allowed_hosts
        self.origins = {o.rstrip("/").lower() for o in settings.cors_origins}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = Headers(scope=scope)
        host = headers.get("host", "")
        refusal = self._refusal(scope, headers, host)
        if refusal is None:
            return await self.app(scope, receive, send)
        status, message = refusal
        if scope["type"] == "websocket":
            # before accept: the handshake is answered 403 (Starlette turns a close into that)
            return await send({"type": "websocket.close", "code": 1008, "reason": message[:120]})
        return await JSONResponse({"detail": message}, status)(scope, receive, send)

    def _refusal(self, scope: Scope, headers: Headers, host: str) -> tuple[int, str] | None:
        if is_stop(scope):
            return self._token_refusal(scope, headers)
        if not self.any_host and host_name(host) not in self.hosts:
            return 400, (f"Host {host!r} is not served; allowed: {', '.join(sorted(self.hosts))} "
                         "(add names with NXT_BALANCE_ALLOWED_HOSTS)")
        method = scope.get("method", "GET")
        changes_state = scope["type"] == "websocket" or method not in SAFE_METHODS
        origin = headers.get("origin")
        if changes_state and origin is not None and not self._origin_allowed(origin, host):
            return 403, (f"Origin {origin!r} may not change this service or stream from it; allowed: its own "
                         "origin and NXT_BALANCE_CORS_ORIGINS")
        path: str = scope.get("path", "")
        if scope["type"] == "http" and method not in SAFE_METHODS and path.startswith("/api"):
            content_type = headers.get("content-type", "").split(";")[0].strip().lower()
            if content_type != "application/json" and CUSTOM_HEADER not in headers:
                return 415, ("a request that changes state must have Content-Type: application/json "
                             "(or an X-NXT-Balance header)")
        return self._token_refusal(scope, headers)

    def _token_refusal(self, scope: Scope, headers: Headers) -> tuple[int, str] | None:
        token = self.settings.token
        if token is not None and scope["type"] == "http" and scope.get("path", "").startswith("/api") \
                and scope.get("method") != "OPTIONS" and not token_matches(bearer(headers), token):
            return 401, "a valid token is required: Authorization: Bearer <token>"
        return None

    def _origin_allowed(self, origin: str, host: str) -> bool:
        origin = origin.rstrip("/").lower()
        return origin in self.origins or origin in (f"http://{host.lower()}", f"https://{host.lower()}")


def openapi_responses() -> dict[int | str, dict[str, Any]]:
    """What every route may answer besides its own result (documented in the OpenAPI schema)."""
    def detail(description: str) -> dict[str, Any]:
        return {"description": description, "content": {"application/json": {"schema": {
            "type": "object", "properties": {"detail": {}}}}}}
    return {400: detail("Host header not in the allow-list"),
            401: detail("token missing or wrong (service bound beyond loopback)"),
            403: detail("Origin not allowed"),
            404: detail("no such run"),
            409: detail("the service's state forbids it now (a run is active, or not)"),
            413: detail("request body over the limit"),
            415: detail("a state-changing request that is not application/json"),
            422: detail("a field out of its limits; the message names it"),
            429: detail("too many computations in flight; retry"),
            507: detail("the runs directory cannot take a recording (read-only, full)")}
