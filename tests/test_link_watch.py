"""The service and the brick between runs (issue 27): the same diagnosis as `doctor` in GET /api/plant, a refused
run and the log; a brick plugged in, unplugged, asleep or woken seen without a restart; KEEPALIVE while idle and
during a run.  In-process services with the loop on a thread (the brick's link is this process's)."""
from __future__ import annotations

import logging
import time

import pytest
from fastapi.testclient import TestClient

from nxt_link import usb_host
from service.hardware.emulated import LocalBrick
from service.hardware.usb_rehearsals import rehearse
from service.http_api.app import create_app
from service.settings import Settings
from tests.helpers import LOOPBACK, wait_ended


def _until(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"{what} within {timeout} s")


@pytest.fixture
def emulated(tmp_path, monkeypatch):
    """An emulated plant whose brick's sleep timer is 3 s (its menu set short, so that its KEEPALIVEs are seen)."""
    made: list[LocalBrick] = []
    original = LocalBrick.__init__

    def short_sleep(self, profile, **brick):
        original(self, profile, **{"sleep_limit_ms": 3000, **brick})
        made.append(self)
    monkeypatch.setattr(LocalBrick, "__init__", short_sleep)
    with TestClient(create_app(Settings(plant="emulated", runs_dir=tmp_path / "runs")), base_url=LOOPBACK) as c:
        c.bricks = made
        yield c


def _link(c) -> dict:
    """The link's diagnosis ({} before the service's first look)."""
    return c.get("/api/plant").json()["link"] or {}


def _ready(c) -> bool:
    return bool(_link(c).get("ready"))


def _problem(c) -> dict | None:
    return _link(c).get("problem")


def test_get_plant_carries_the_diagnosis_of_the_link_and_the_battery_between_runs(emulated):
    link = _until(lambda: (lk := _link(emulated)) and lk["ready"] and lk, 10, "the brick was not found ready")
    assert [(c["name"], c["state"]) for c in link["checks"]] == [
        ("backend", "ok"), ("bus", "ok"), ("open", "ok"), ("claim", "ok"), ("firmware", "ok"), ("battery", "ok"),
        ("gyro", "ok"), ("motors", "skipped")]
    assert link["brick"]["firmware"] == "1.31" and 7000 < link["battery_mv"] < 8500
    assert emulated.get("/api/status").json()["plant"]["link"]["ready"]          # the status carries it too


def test_a_brick_unplugged_asleep_or_woken_is_seen_without_a_restart(emulated):
    _until(lambda: _ready(emulated), 10, "the brick was not found ready")
    brick = emulated.bricks[-1]
    brick.unplug()
    gone = _until(lambda: _problem(emulated), 5, "the unplug was not seen")
    assert gone["name"] == "bus" and "no NXT on USB" in gone["found"]
    brick.plug_in()
    _until(lambda: _ready(emulated), 5, "the brick plugged back in was not seen")
    brick.device.asleep = True                           # turned off (its sleep timer, or its button)
    _until(lambda: (p := _problem(emulated)) and p["name"] == "bus", 5, "the brick turned off was not seen")
    brick.wake()                                         # the orange button
    _until(lambda: _ready(emulated), 5, "the woken brick was not seen")


def test_the_idle_brick_is_kept_awake(emulated):
    _until(lambda: _ready(emulated), 10, "the brick was not found ready")
    brick = emulated.bricks[-1]
    handled = brick.device.handled
    time.sleep(4.5)                                      # past its 3 s sleep timer
    assert brick.device.present() and _ready(emulated)
    keepalives = [t for t in list(brick.device.log)[-(brick.device.handled - handled):] if t[1] == 0x0D]
    assert len(keepalives) >= 3                          # a third of its sleep limit apart


# a wall-clock run as long as it says: one ended early on deadline misses (four workers beside it) had sent one
# keep-alive, and was no longer a run longer than the sleep timer
@pytest.mark.realtime
def test_a_run_longer_than_the_sleep_timer_keeps_the_brick_awake(emulated):
    _until(lambda: _ready(emulated), 10, "the brick was not found ready")
    run_id = emulated.post("/api/runs", json={"phi0_deg": 0.3, "duration": 4.5}).json()["id"]
    info = wait_ended(emulated.get, run_id, timeout=30)
    brick = emulated.bricks[-1]
    assert info["end_reason"] == "duration", info                       # not link_lost: it stayed awake
    assert brick.device.present()
    sent = [t for t in brick.device.log if t[:2] == bytes([0x80, 0x0D])]    # reply-less, after a motor command
    assert len(sent) >= 3


def test_under_the_permission_failure_the_api_a_refused_run_and_the_log_say_what_to_do(tmp_path, monkeypatch,
                                                                                          caplog):
    host = rehearse("permission")
    monkeypatch.setattr(usb_host, "system_backend", lambda: host.backend)     # the host's libusb: a denying one
    caplog.set_level(logging.INFO, logger="nxt_balance")
    with TestClient(create_app(Settings(plant="nxt", runs_dir=tmp_path / "runs")), base_url=LOOPBACK) as c:
        link = _until(lambda: _link(c), 5, "no diagnosis")
        plant = c.get("/api/plant").json()
        print("GET /api/plant:", plant)
        assert link["ready"] is False and link["problem"]["name"] == "open"
        assert "no udev rule" in link["problem"]["cause"] and "nxt-balance nxt udev-rule" in link["problem"]["fix"]
        assert link["problem"]["detail"] == "[Errno 13] Access denied (insufficient permissions)"
        r = c.post("/api/runs", json={})
        print("POST /api/runs:", r.status_code, r.json())
        assert r.status_code == 409
        assert r.json()["detail"].startswith("the NXT is not ready: not allowed to open the NXT")
        assert "install the udev rule" in r.json()["detail"]
        assert c.get("/api/status").json()["run"] is None and c.get("/api/runs").json() == []
        r = c.post("/api/robot/bring-up", json={"step": "motors", "robot_lying": True})
        assert r.status_code == 409 and "udev rule" in r.json()["detail"]
    logged = [r.getMessage() for r in caplog.records if r.name == "nxt_balance.link"]
    assert any("not allowed to open the NXT" in m and "udev rule" in m for m in logged), logged


def test_a_simulated_plant_says_whether_a_real_nxt_is_there(client):
    plant = client.get("/api/plant").json()
    assert plant["link"] is None
    assert plant["available"]["nxt_found"] is False                    # (no NXT on this machine's bus)
    problem = plant["available"]["nxt"]["problem"]
    assert problem["name"] in ("bus", "backend") and problem["fix"]
