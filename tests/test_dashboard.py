"""Browser tests: Python Playwright driving Debian's chromium against a real server."""
import time
from pathlib import Path

import httpx
import pytest
from conftest import Server

OUTPUT = Path(__file__).resolve().parent.parent / "test-output"
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dashboard_server(tmp_path_factory):
    """One real server for the module; each test starts from the default controller (``server``)."""
    runs = tmp_path_factory.mktemp("dashboard") / "runs"
    runs.mkdir()
    s = Server(runs)
    yield s
    s.stop()


@pytest.fixture
def server(dashboard_server):
    url = dashboard_server.url
    status = httpx.get(url + "/api/status").json()
    if status["run"] is not None:
        httpx.post(f"{url}/api/runs/{status['run']['id']}/stop", json={})
    httpx.put(url + "/api/plant", json={"kind": "sim", "fidelity": "full"}).raise_for_status()
    httpx.post(url + "/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": 0.1, "apply": True,
                                          "force": True}).raise_for_status()
    httpx.put(url + "/api/controller/limit", json={"u_limit": 9.0}).raise_for_status()
    return dashboard_server


@pytest.fixture
def page(browser, server):
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, accept_downloads=True)
    pg = ctx.new_page()
    pg.errors = []
    pg.on("console", lambda m: pg.errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.goto(server.url + "/")
    pg.wait_for_selector("#conn.on", timeout=10000)
    pg.server = server
    yield pg
    ctx.close()


def test_page_loads_without_console_errors_and_works_offline(page):
    page.wait_for_timeout(500)
    assert page.errors == []
    assert page.evaluate("typeof uPlot") == "function"       # served by the service from npm, no CDN
    html = httpx.get(page.server.url + "/").text
    assert "http://" not in html and "https://" not in html


def test_run_fills_the_chart_and_moves_the_mimic(page):
    page.fill("#phi0", "0.8")
    page.fill("#duration", "1.5")
    page.click("#start")
    page.wait_for_function("Number(document.getElementById('sample-count').textContent) > 10", timeout=10000)
    phi_a = page.get_attribute("#mimic", "data-phi")
    page.wait_for_timeout(600)
    phi_b = page.get_attribute("#mimic", "data-phi")
    assert phi_a != phi_b
    OUTPUT.mkdir(exist_ok=True)
    page.screenshot(path=str(OUTPUT / "dashboard-mid-run.png"), full_page=True)
    # the phi chart holds the samples received so far, drawn in degrees
    shown = int(page.get_attribute("#chart-phi", "data-points"))
    assert shown > 10 and shown <= int(page.text_content("#sample-count"))
    assert page.errors == []


def test_live_view_keeps_up_with_100_samples_per_second(page):
    httpx.post(page.server.url + "/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": 0.01, "apply": True})
    httpx.put(page.server.url + "/api/controller/limit", json={"u_limit": None})
    page.reload()
    page.wait_for_selector("#conn.on")
    page.fill("#duration", "1")
    page.click("#start")
    page.wait_for_function("Number(document.getElementById('sample-count').textContent) >= 100", timeout=10000)
    page.wait_for_timeout(300)
    assert page.text_content("#sample-count") == "100"      # every sample of the 1 s run, none lost
    assert page.errors == []


def test_preview_then_apply_shows_in_the_controller(page):
    page.fill("#zeta", "0.8")
    page.fill("#wn", "6")
    page.click("#preview")
    page.wait_for_function("Number(document.getElementById('chart-preview').dataset.points || 0) > 10")
    assert page.get_attribute("#pzmap", "data-poles") == "4"
    before = httpx.get(page.server.url + "/api/controller").json()
    page.click("#apply")
    page.wait_for_function("document.getElementById('gains-out').textContent.startsWith('applied')")
    after = httpx.get(page.server.url + "/api/controller").json()
    assert after["q0"] != before["q0"] and after["design"]["zeta"] == 0.8


def test_q0_plus_3_button(page):
    q0 = httpx.get(page.server.url + "/api/controller").json()["q0"]
    page.click("#q0plus3")
    page.wait_for_function("document.querySelector('#history tbody').children.length > 0")
    assert httpx.get(page.server.url + "/api/controller").json()["q0"] == q0 * 1.03


def test_emergency_stop_on_escape(page):
    page.click("#start")
    page.wait_for_function("Number(document.getElementById('sample-count').textContent) > 3", timeout=10000)
    page.keyboard.press("Escape")
    deadline = time.time() + 10
    while time.time() < deadline:
        runs = httpx.get(page.server.url + "/api/runs").json()
        if runs and runs[0]["status"] == "ended":
            break
        time.sleep(0.1)
    assert runs[0]["end_reason"] == "emergency_stop"


def test_errors_are_shown_in_plain_words(page):
    page.fill("#zeta", "-1")
    page.click("#preview")
    page.wait_for_selector("#error:not([hidden])")
    text = page.text_content("#error")
    assert "zeta" in text and "greater than 0" in text


def test_download_mcap_and_overlay_two_runs(page):
    url = page.server.url
    ids = []
    for phi0 in (0.6, 1.0):
        rid = httpx.post(url + "/api/runs", json={"phi0_deg": phi0, "duration": 1, "realtime": False}).json()["id"]
        while httpx.get(f"{url}/api/runs/{rid}").json()["status"] != "ended":
            time.sleep(0.1)
        ids.append(rid)
    page.reload()
    page.wait_for_selector(f"tr[data-run='{ids[0]}'] a")
    with page.expect_download() as info:
        page.click(f"tr[data-run='{ids[0]}'] a:text('MCAP')")
    path = info.value.path()
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        reader = make_reader(f)
        n = sum(1 for _ in reader.iter_messages(topics=["/pendulum/state"]))
    assert n == 10
    for rid in ids:
        page.check(f"input.overlay[value='{rid}']")
        page.wait_for_timeout(300)
    page.wait_for_function("document.getElementById('chart-runs').dataset.runs === '2'")


def test_layout_at_390px(browser, server):
    ctx = browser.new_context(viewport={"width": 390, "height": 844})
    pg = ctx.new_page()
    pg.goto(server.url + "/")
    pg.wait_for_selector("#conn.on", timeout=10000)
    overflow = pg.evaluate("document.documentElement.scrollWidth - document.documentElement.clientWidth")
    assert overflow <= 1
    assert pg.is_visible("#estop") and pg.is_visible("#start")
    OUTPUT.mkdir(exist_ok=True)
    pg.screenshot(path=str(OUTPUT / "dashboard-390px.png"), full_page=True)
    ctx.close()


def test_without_the_npm_step_the_page_says_what_to_run_and_still_stops(browser, tmp_path):
    """A checkout where `npm ci --prefix web` never ran: no chart library, a plain message, and
    EMERGENCY STOP (button and Escape) still ends a run."""
    import shutil
    web = tmp_path / "web"
    shutil.copytree(Path(__file__).resolve().parent.parent / "web", web, ignore=shutil.ignore_patterns("node_modules"))
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, env={"NXT_BALANCE_WEB_DIR": str(web)})
    try:
        pg = browser.new_page()
        errors = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(s.url + "/")
        pg.wait_for_selector("#no-charts:not([hidden])", timeout=10000)
        assert "npm ci --prefix web" in pg.text_content("#no-charts")
        assert pg.evaluate("typeof uPlot") == "undefined" and errors == []
        pg.wait_for_selector("#conn.on", timeout=10000)
        for press in (lambda: pg.click("#estop"), lambda: pg.keyboard.press("Escape")):
            run_id = httpx.post(s.url + "/api/runs", json={}).json()["id"]
            time.sleep(0.3)
            press()
            deadline = time.time() + 10
            while httpx.get(f"{s.url}/api/runs/{run_id}").json()["status"] != "ended" and time.time() < deadline:
                time.sleep(0.1)
            assert httpx.get(f"{s.url}/api/runs/{run_id}").json()["end_reason"] == "emergency_stop"
        pg.close()
    finally:
        s.stop()
