"""The dashboard's Auto-tune card on a real `serve --plant emulated` (its local Dask cluster included): start a
tune, see its progress and the Pareto front, apply a candidate (journaled), undo it."""
import httpx
import pytest

from tests.helpers import ROOT, Server, open_dashboard

pytestmark = pytest.mark.slow


def test_a_tune_from_the_dashboard_shows_progress_and_the_front_and_applies_a_candidate(browser, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated")
    try:
        pg, errors = open_dashboard(browser, server.url)
        for field, value in (("#tune-candidates", "6"), ("#tune-runs", "40"), ("#tune-duration", "3"),
                             ("#tune-batch", "3"), ("#tune-w-travel", "8")):
            pg.fill(field, value)
        pg.click("#tune-start")
        # the first message: running, the cancel button offered
        pg.wait_for_function("document.getElementById('tune-card').dataset.state === 'running'", timeout=10000)
        assert pg.is_enabled("#tune-cancel") and not pg.is_enabled("#tune-start")
        # a run cannot start meanwhile (the tune has every core)
        r = httpx.post(server.url + "/api/runs", json={})
        assert r.status_code == 409 and "auto-tune" in r.json()["detail"]
        pg.wait_for_function("document.getElementById('tune-card').dataset.state === 'done'", timeout=120000)
        assert pg.eval_on_selector("#tune-progress", "b => b.value === b.max && b.max > 0")
        assert pg.get_attribute("#tune-front", "data-points") == "6"
        front = int(pg.get_attribute("#tune-front", "data-front"))
        assert 1 <= front <= 6
        assert "6 / 6 candidates" in pg.text_content("#tune-status")
        rows = pg.query_selector_all("#tune-best tbody tr")
        assert len(rows) >= 2 and rows[0].get_attribute("data-candidate") == "0"      # the default design first
        job = httpx.get(server.url + "/api/tune").json()[0]
        assert job["settings"]["cost"]["travel_m"] == 8 and job["settings"]["runs"] == 40     # what the form said
        best = httpx.get(server.url + f"/api/tune/{job['id']}").json()["best"]
        pg.click(f"#tune-best tr[data-candidate='{best['number']}'] button")
        pg.wait_for_function(f"document.getElementById('tune-card').dataset.applied === '{best['number']}'",
                             timeout=10000)
        history = httpx.get(server.url + "/api/controller/history").json()
        assert history[-1]["source"] == "tune" and history[-1]["kind_after"] == "balance"
        live = httpx.get(server.url + "/api/controller").json()
        assert live["sample_time"] == pytest.approx(best["sample_time"])
        assert live["design"]["weights"]["r"] == pytest.approx(best["r"])
        (ROOT / "test-output").mkdir(exist_ok=True)
        pg.screenshot(path=str(ROOT / "test-output" / "dashboard-tune.png"), full_page=True)
        undo = httpx.post(server.url + "/api/controller/undo", json={})
        assert undo.status_code == 200 and undo.json()["applied"]["source"] == "undo"
        assert errors == []
    finally:
        server.stop()
