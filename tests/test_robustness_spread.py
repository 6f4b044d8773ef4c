"""The robustness spread, settable per estimate (issue 28): `--spread NAME=LO,HI`, the REST body's `spread`, the
tuner's; every entry checked (the refusal names it and its limits); the estimate shown per region of play and
friction, so a user sees where a design is weak before applying it."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.control.balance import design_lqr
from sim.errors import ParameterError
from sim.physics.params import table1
from sim.studies import robustness


def test_the_default_spread_reaches_the_edges_of_the_gearboxes_people_own():
    s = robustness.Spread()
    assert s.gap_deg == (0.0, 6.0) and s.coulomb == (0.0, 0.025) and s.static == (1.0, 2.0)


def test_a_spread_is_changed_by_name_from_the_cli_or_the_api_and_nothing_else_moves():
    cli = robustness.Spread.parse(["gap_deg=0,2", "coulomb=0.01", "mass_and_length=0.05"])
    api = robustness.Spread.parse({"gap_deg": [0, 2], "coulomb": 0.01, "mass_and_length": 0.05})
    assert cli == api
    assert cli.gap_deg == (0.0, 2.0) and cli.coulomb == (0.01, 0.01) and cli.mass_and_length == 0.05
    assert cli.battery_mv == robustness.Spread().battery_mv                      # the rest as default
    assert robustness.Spread.parse([]) == robustness.Spread()


@pytest.mark.parametrize("items,field,words", [
    (["gap_deg=0,20"], "spread.gap_deg", "within [0, 12] deg"),
    (["gap_deg=3,1"], "spread.gap_deg", "LO <= HI"),
    (["wind=0,1"], "spread.wind", "is not a spread entry"),
    (["coulomb=x"], "spread.coulomb", "must be numbers"),
    (["gap_deg"], "spread", "NAME=LO,HI"),
    ({"mass_and_length": [0, 0.1]}, "spread.mass_and_length", "is one number"),
    ({"battery_mv": [7000, float("nan")]}, "spread.battery_mv", "finite"),
    ({"static": [0.5, 2]}, "spread.static", "within [1, 4]"),
])
def test_a_wrong_entry_is_refused_naming_it_and_its_limits(items, field, words):
    with pytest.raises(ParameterError) as exc:
        robustness.Spread.parse(items)
    assert exc.value.field == field and words in exc.value.message


def test_the_estimate_per_region_covers_every_robot_once():
    design = design_lqr(table1())
    est = robustness.estimate(design, runs=120, duration=3.0, seed=4)
    cells = est.regions
    assert len(cells) == 6 * 5                                          # 1 deg of play by a fifth of the friction
    assert sum(c["runs"] for c in cells) == 120
    assert {tuple(c["gap_deg"]) for c in cells} == {(float(i), float(i + 1)) for i in range(6)}
    for c in cells:
        assert c["runs"] == 0 or 0.0 <= c["stayed_up"] <= 1.0
        assert c["runs"] > 0 or c["p95_abs_phi_deg"] is None
    assert math.isfinite(est.median_p99_volts)


def test_a_narrower_spread_draws_only_those_robots():
    design = design_lqr(table1())
    s = robustness.Spread.parse(["gap_deg=0,0", "coulomb=0.02,0.025"])
    conditions = robustness.draw(200, s, design, np.random.default_rng(1))
    from sim.physics import drivetrain
    assert np.all(conditions["robot"][:, drivetrain.GAP] == 0.0)
    c = conditions["robot"][:, drivetrain.COULOMB]
    assert c.min() >= 0.02 and c.max() <= 0.025
    corners = robustness.corners(robustness.Spread())
    assert set(corners) == {"play 0 deg", "play 6 deg", "Coulomb 0.025 N m", "battery 7000 mV"}
    assert corners["play 6 deg"].gap_deg == (6.0, 6.0) and corners["battery 7000 mV"].battery_mv == (7000.0, 7000.0)


def test_the_api_takes_a_spread_and_refuses_a_wrong_one_by_name(tmp_path):
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    from service.settings import Settings
    from tests.helpers import LOOPBACK
    with TestClient(create_app(Settings(runs_dir=tmp_path / "runs", fidelity="nxt")), base_url=LOOPBACK) as c:
        r = c.post("/api/robustness", json={"runs": 30, "duration": 3, "spread": {"gap_deg": [0, 1],
                                                                                 "coulomb": [0, 0.005]}})
        assert r.status_code == 200, r.text
        est = r.json()["robustness"]
        assert est["spread"]["gap_deg"] == [0.0, 1.0] and est["spread"]["coulomb"] == [0.0, 0.005]
        assert len(est["regions"]) == 5 and sum(cell["runs"] for cell in est["regions"]) == 30
        bad = c.post("/api/robustness", json={"runs": 30, "spread": {"gap_deg": [0, 30]}})
        assert bad.status_code == 422
        assert bad.json()["detail"][0]["loc"] == ["body", "spread.gap_deg"] and "12" in bad.json()["detail"][0]["msg"]
        job = c.post("/api/tune", json={"candidates": 1, "runs": 4, "duration": 3, "spread": {"gap_deg": 9}})
        assert job.status_code == 202, job.text
        assert job.json()["settings"]["spread"]["gap_deg"] == [9.0, 9.0]
        c.delete(f"/api/tune/{job.json()['id']}")


def test_the_cli_prints_the_estimate_by_region(capsys):
    from service.cli import main
    assert main(["robustness", "--runs", "40", "--duration", "3", "--spread", "gap_deg=0,2",
                 "--spread", "coulomb=0,0.01"]) == 0
    out = capsys.readouterr().out
    assert "gear play 0-2 deg, Coulomb 0-0.01 N m" in out and "by region" in out
    assert "0-1 deg" in out and "1-2 deg" in out and "0.008-0.01" in out
    assert main(["robustness", "--runs", "4", "--spread", "gap_deg=0,99"]) == 2
    assert "spread.gap_deg" in capsys.readouterr().err
