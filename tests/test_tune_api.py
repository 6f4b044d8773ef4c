"""POST /api/tune and friends through the service (a real local Dask cluster behind it)."""
import time

import pytest
from fastapi.testclient import TestClient

from service.http_api.app import create_app
from service.settings import Settings
from tests.helpers import LOOPBACK

pytestmark = pytest.mark.slow


def _wait_state(c, job_id, states, timeout=120):
    deadline = time.monotonic() + timeout
    while True:
        j = c.get(f"/api/tune/{job_id}").json()
        if j["state"] in states:
            return j
        assert time.monotonic() < deadline, j
        time.sleep(0.05)


def test_tune_jobs_refuse_bad_input_exclude_runs_cancel_and_apply_a_journaled_candidate(tmp_path):
    app = create_app(Settings(plant="sim", fidelity="nxt", runs_dir=tmp_path / "runs", allowed_hosts=["testserver"]))
    with TestClient(app, base_url=LOOPBACK) as c:
        for body, field, words in (({"candidates": 0}, "candidates", "greater than or equal to 1"),
                                   ({"duration": 2}, "duration", "greater than 2"),
                                   ({"sample_times": [0.004]}, "space.sample_times", "[0.006, 0.03]"),
                                   ({"cost": {"fell": -1}}, "fell", "greater than or equal to 0"),
                                   ({"runs": 10, "colour": "red"}, "colour", "Extra inputs")):
            r = c.post("/api/tune", json=body)
            assert r.status_code == 422, body
            detail = r.json()["detail"][0]
            assert detail["loc"][-1] == field and words in detail["msg"], detail
        assert c.get("/api/tune").json() == []                      # nothing started by a refused request
        # during a run: refused, the run goes on
        run = c.post("/api/runs", json={"duration": 30}).json()
        r = c.post("/api/tune", json={"candidates": 3, "runs": 10, "duration": 3})
        assert r.status_code == 409 and "stop the run first" in r.json()["detail"]
        c.post(f"/api/runs/{run['id']}/stop", json={})
        # started, then cancelled: it stops within a chunk and keeps what it evaluated
        big = c.post("/api/tune", json={"candidates": 400, "runs": 250, "duration": 10, "batch": 2})
        assert big.status_code == 202
        job = big.json()["id"]
        assert c.post("/api/tune", json={"candidates": 3, "runs": 10, "duration": 3}).status_code == 409
        assert c.post("/api/runs", json={}).status_code == 409
        assert c.post(f"/api/tune/{job}/apply", json={"candidate": 0}).status_code == 409     # no result yet
        assert c.request("DELETE", f"/api/tune/{job}", json={}).status_code == 200
        cancelled = _wait_state(c, job, ("cancelled",), 60)
        assert cancelled["candidates_done"] < 400
        kept = cancelled["result"]
        assert kept["cancelled"] and kept["evaluated"] == len(kept["candidates"]) == cancelled["candidates_done"]
        # a small one to the end, over the WebSocket's messages
        small = c.post("/api/tune", json={"candidates": 4, "runs": 30, "duration": 3, "batch": 2}).json()["id"]
        events = []
        with c.websocket_connect("/ws/telemetry") as ws:
            while not events or events[-1]["event"] != "finished":
                m = ws.receive_json()
                if m["type"] == "tune" and m["tune"]["job"] == small:
                    events.append(m["tune"])
        kinds = [e["event"] for e in events]
        assert "candidates" in kinds and events[-1]["state"] == "done"
        assert events[-1]["result"]["evaluated"] == 4
        done = c.get(f"/api/tune/{small}").json()
        assert len(done["result"]["candidates"]) == 4 and done["result"]["pareto"]
        r = c.post(f"/api/tune/{small}/apply", json={"candidate": 9})
        assert r.status_code == 422 and "candidates 0 to 3" in r.json()["detail"][0]["msg"]
        assert c.get("/api/tune/tune-99").status_code == 404
        assert c.get("/api/tune/../etc").status_code == 404
        before = c.get("/api/controller").json()
        best = done["best"]
        applied = c.post(f"/api/tune/{small}/apply", json={"candidate": best["number"]}).json()
        assert applied["applied"]["source"] == "tune" and applied["sample_time"] == best["sample_time"]
        assert c.get("/api/controller/history").json()[-1]["source"] == "tune"
        c.post("/api/controller/undo", json={})
        assert c.get("/api/controller").json()["k_phi"] == before["k_phi"]
