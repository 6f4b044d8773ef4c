"""Fuzzing the OpenAPI schema (schemathesis): no request the schema admits, nor any it refuses, gets a 5xx.

Runs the app in-process (ASGI), with the browser guard in front as in production: the generated
requests carry JSON bodies, and a custom header for the routes without one.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, settings

from service.http_api.app import create_app
from service.settings import Settings

RUNS = Path(tempfile.mkdtemp(prefix="nxt-balance-fuzz-"))
app = create_app(Settings(runs_dir=RUNS, allowed_hosts=["testserver", "localhost"]))
# the robustness estimate takes both cores for seconds per call: its validation is tested in test_balance;
# the bring-up check drives the (emulated, once the fuzzer switched the plant) motors and reads the gyro for up
# to 20 s per call, past the client's 10 s: its validation is tested in test_identification; an auto-tune job
# starts a Dask cluster and takes every core for as long as it asks (up to hours): tested in test_tune_api
schema = schemathesis.openapi.from_asgi("/openapi.json", app).exclude(path="/api/robustness").exclude(
    path="/api/robot/bring-up").exclude(path="/api/tune", method="POST")
# valid requests and invalid ones (wrong types, values out of their limits, missing fields)
schema.config.generation.update(modes=list(schemathesis.GenerationMode))


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_request_gets_a_server_error(case):
    response = case.call(headers={"x-nxt-balance": "fuzz"})
    assert response.status_code < 500, f"{case.method} {case.formatted_path} {case.body!r}: {response.text[:300]}"
