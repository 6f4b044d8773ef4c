"""The HTTP front end: the FastAPI app (factory, middleware, `serve`), the REST routes and the telemetry
WebSocket, browser-facing safety, and how domain errors become HTTP answers.  The only floor that
imports FastAPI or Starlette (tests/test_architecture.py)."""
