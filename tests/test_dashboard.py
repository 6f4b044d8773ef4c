"""Browser tests: Python Playwright driving Debian's chromium against a real server."""
import contextlib
import json
import re
import shutil
import time
from pathlib import Path

import httpx
import pytest

from tests.helpers import ROOT, Server, finished_run, open_dashboard, wait_ended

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
    # the page has loaded the live design (what a user sees before touching the designer)
    pg.wait_for_function("document.getElementById('designer-source').textContent.includes('live design')")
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
    url = page.server.url
    httpx.post(url + "/api/design", json={"zeta": 0.707, "wn": 5, "sample_time": 0.01, "apply": True})
    httpx.put(url + "/api/controller/limit", json={"u_limit": None})
    page.reload()
    page.wait_for_selector("#conn.on")
    before = {r["id"] for r in httpx.get(url + "/api/runs").json()}
    page.fill("#duration", "1")
    page.click("#start")
    deadline = time.time() + 10
    while time.time() < deadline:
        run = httpx.get(url + "/api/runs").json()[0]
        if run["id"] not in before and run["status"] == "ended":
            break
        time.sleep(0.1)
    assert run["id"] not in before and run["end_reason"] == "duration"
    # every sample the run produced reached the page, none lost on the way (a deadline the loop missed on this
    # shared machine skips a sample at the source: the run's own count says how many there were)
    page.wait_for_function(f"document.getElementById('sample-count').textContent === '{run['samples']}'",
                           timeout=2000)
    assert run["samples"] + run["summary"]["measured"]["timing"]["missed"] == 100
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


def test_the_robot_panel_shows_the_profile_with_provenance_and_saves_an_edit(page):
    row = page.locator('#robot-table tr[data-param="R"]')
    row.wait_for()
    assert "default" in row.inner_text() and "m" in row.inner_text()
    row.locator("input").fill("0.028")
    page.fill("#robot-note", "56 mm tyres")
    page.click("#robot-save")
    page.wait_for_selector('#robot-table tr[data-param="R"] td.source-user')
    assert "entered: 56 mm tyres" in row.inner_text()
    r = httpx.get(page.server.url + "/api/robot").json()["parameters"]["R"]
    assert r["value"] == 0.028 and r["note"] == "56 mm tyres"
    page.screenshot(path=str(OUTPUT / "dashboard-robot.png"), full_page=True)
    page.click("#robot-undo")
    page.wait_for_selector('#robot-table tr[data-param="R"] td.source-default')
    assert httpx.get(page.server.url + "/api/robot").json()["parameters"]["R"]["value"] == 0.04
    assert page.errors == []


def test_a_replay_with_q0_plus_3_is_overlaid_on_the_recorded_run(page):
    run = httpx.post(page.server.url + "/api/runs", json={"duration": 3, "realtime": False}).json()
    wait_ended(lambda p: httpx.get(page.server.url + p), run["id"])
    page.click(f'button.details[data-run="{run["id"]}"]')
    page.select_option("#adjust-gain", "q0")
    page.fill("#adjust-percent", "3")
    page.click("#replay-adjust")
    page.wait_for_function("document.getElementById('chart-runs').dataset.runs === '2'")
    page.wait_for_selector(f'text=replay of {run["id"]}')
    replay = httpx.get(page.server.url + "/api/runs").json()[0]
    assert replay["request"]["replay_of"] == run["id"] and replay["gains"]["q0"] == pytest.approx(
        httpx.get(f'{page.server.url}/api/runs/{run["id"]}').json()["gains"]["q0"] * 1.03)
    assert replay["id"] in page.inner_text("#legend-runs") and run["id"] in page.inner_text("#legend-runs")
    page.screenshot(path=str(OUTPUT / "dashboard-replay-overlay.png"), full_page=True)
    assert page.errors == []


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


def _link_says(page, text: str, timeout: float = 20000) -> None:
    page.wait_for_function("(t) => (document.querySelector('#link .link-summary') || {}).textContent?.includes(t)",
                           arg=text, timeout=timeout)


def test_the_plant_card_says_what_the_link_to_the_nxt_is_and_why_a_start_is_refused(page):
    """Issue 27: the same diagnosis as GET /api/plant and `doctor`, updated without a reload."""
    from service.hardware.brick_process import RemoteBrick
    _link_says(page, "No real NXT to drive")                     # a simulated plant: none on this machine's USB
    assert "Fix: plug the brick in with its USB cable" in page.text_content("#link")
    page.select_option("#plant", "emulated:nxt")
    _link_says(page, "NXT ready: 'NXT'")
    assert page.locator("#link li.check.ok").count() == 7 and "battery" in page.text_content("#link")
    b = httpx.get(page.server.url + "/api/status").json()["loop"]["emulated_brick"]
    brick = RemoteBrick(b["socket"], bytes.fromhex(Path(b["key_file"]).read_text()))
    try:
        brick.unplug()                                          # the person pulls the cable
        _link_says(page, "NXT not ready: no NXT on USB", 10000)
        assert "Fix: plug the brick in" in page.text_content("#link")
        page.click("#start")
        page.wait_for_selector("#error:not([hidden])")
        assert "the NXT is not ready: no NXT on USB" in page.text_content("#error")
        page.screenshot(path=str(OUTPUT / "dashboard-link-unplugged.png"), full_page=True)
        brick.plug_in()
        _link_says(page, "NXT ready", 10000)
    finally:
        brick.plug_in()
        brick.close()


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


@contextlib.contextmanager
def _page_on_a_copy_of_web(browser, tmp_path, ignore=(), broken=None):
    """A server serving a copy of web/ (without ``ignore``d folders, ``broken`` files made invalid) and a page
    on it that collects its errors."""
    web = tmp_path / "web"
    shutil.copytree(ROOT / "web", web, ignore=shutil.ignore_patterns("node_modules", *ignore))
    for name in broken or ():
        (web / name).write_text("this is not javascript (\n")
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, env={"NXT_BALANCE_WEB_DIR": str(web)})
    try:
        pg = browser.new_page()
        pg.errors = []
        pg.on("pageerror", lambda e: pg.errors.append(str(e)))
        pg.goto(s.url + "/")
        yield s, pg
        pg.close()
    finally:
        s.stop()


def _estop_ends_runs(s, pg):
    """EMERGENCY STOP, by the button and by Escape, each ends a run."""
    for press in (lambda: pg.click("#estop"), lambda: pg.keyboard.press("Escape")):
        run_id = httpx.post(s.url + "/api/runs", json={}).json()["id"]
        time.sleep(0.3)
        press()
        assert wait_ended(lambda path: httpx.get(s.url + path), run_id, 10)["end_reason"] == "emergency_stop"


def test_emergency_stop_works_when_the_rest_of_the_page_fails_to_load(browser, tmp_path):
    """estop.js is a plain script of its own: with the page's modules broken, the button and Escape still
    end a run."""
    with _page_on_a_copy_of_web(browser, tmp_path, broken=["js/main.js"]) as (s, pg):
        pg.wait_for_function("document.readyState === 'complete'")
        assert pg.errors and pg.text_content("#conn") == "connecting"       # the page itself never started
        _estop_ends_runs(s, pg)


def test_without_the_chart_library_the_page_says_what_is_wrong_and_still_stops(browser, tmp_path):
    """An installation that lost web/vendor (the chart library): no charts, a plain message, and EMERGENCY
    STOP (button and Escape) still ends a run."""
    with _page_on_a_copy_of_web(browser, tmp_path, ignore=["vendor"]) as (s, pg):
        pg.wait_for_selector("#no-charts:not([hidden])", timeout=10000)
        assert "web/vendor/uplot" in pg.text_content("#no-charts")
        assert pg.evaluate("typeof uPlot") == "undefined" and pg.errors == []
        pg.wait_for_selector("#conn.on", timeout=10000)
        _estop_ends_runs(s, pg)


# ------------------------------------------------------------------ dashboard v2 (issue 11)
@pytest.fixture(params=[(1280, 800), (390, 844)], ids=["1280", "390"])
def sized(request, browser, server):
    width, height = request.param
    ctx = browser.new_context(viewport={"width": width, "height": height})
    pg = ctx.new_page()
    pg.errors = []
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.goto(server.url + "/")
    pg.wait_for_selector("#conn.on", timeout=10000)
    pg.server, pg.size = server, (width, height)
    yield pg
    ctx.close()


def _start(pg, samples: int, duration: str | None = None) -> None:
    """Start a run from the page and wait until it has drawn ``samples`` samples."""
    if duration is not None:
        pg.fill("#duration", duration)
    pg.click("#start")
    pg.wait_for_function(f"Number(document.getElementById('sample-count').textContent) > {samples}", timeout=10000)


def _on_screen(pg, selector):
    box = pg.locator(selector).bounding_box()
    return box is not None and box["y"] >= 0 and box["y"] + box["height"] <= pg.size[1]


def test_emergency_stop_is_on_screen_at_the_bottom_of_the_page(sized):
    sized.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    sized.wait_for_timeout(200)
    assert sized.evaluate("window.scrollY") > 0
    assert _on_screen(sized, "#estop")
    overflow = sized.evaluate("document.documentElement.scrollWidth - document.documentElement.clientWidth")
    assert overflow <= 1


def test_a_run_at_both_widths_with_screenshots(sized):
    sized.fill("#duration", "3")
    sized.click("#start")
    sized.wait_for_function("Number(document.getElementById('sample-count').textContent) > 15", timeout=10000)
    sized.wait_for_function("Number(document.getElementById('chart-phi').dataset.shadowPoints || 0) > 10")
    OUTPUT.mkdir(exist_ok=True)
    w = sized.size[0]
    sized.screenshot(path=str(OUTPUT / f"dashboard-{w}.png"))                       # what the user sees
    sized.evaluate("document.getElementById('designer').scrollIntoView()")
    sized.wait_for_timeout(200)
    sized.screenshot(path=str(OUTPUT / f"dashboard-{w}-designer.png"))              # the bar is still there
    sized.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    sized.wait_for_timeout(200)
    sized.screenshot(path=str(OUTPUT / f"dashboard-{w}-runs.png"))
    assert sized.errors == []


def test_start_during_a_run_is_disabled_and_a_refused_start_clears_nothing(page):
    _start(page, 10, "4")
    assert page.is_disabled("#start") and page.is_enabled("#stop") and page.is_disabled("#plant")
    before = int(page.text_content("#sample-count"))
    # enabled and clicked in one step: between two steps the page's next status render (every second during a
    # run) disabled it again, and Playwright's click then waited for it until the run had ended, so the start it
    # finally sent was accepted (seen in make test, 1 in 3 runs alone)
    page.evaluate("(() => { const b = document.getElementById('start'); b.disabled = false; b.click(); })()")
    # the server refuses (409): nothing clears
    page.wait_for_selector("#error:not([hidden])")
    assert "active" in page.text_content("#error")
    page.wait_for_timeout(300)
    assert int(page.text_content("#sample-count")) > before


def test_axis_labels_are_never_clipped_and_keep_their_minus_sign(page):
    _start(page, 3, "2")                 # (the bar may still show the previous run's end until this one starts)
    page.wait_for_function("document.getElementById('run-status').textContent.startsWith('ended')", timeout=15000)
    page.wait_for_timeout(300)
    ticks = json.loads(page.get_attribute("#chart-phi", "data-yticks"))
    assert any(t.startswith("-") for t in ticks), ticks                  # phi swings past upright
    assert len(set(ticks)) == len(ticks)                                  # never "0, 0, 0"
    assert int(page.get_attribute("#chart-phi", "data-ysize")) >= int(page.get_attribute("#chart-phi",
                                                                                       "data-ylabel-width"))


def test_the_header_keeps_why_the_run_ended(page):
    _start(page, 3)
    page.click("#estop")
    page.wait_for_function("document.getElementById('run-status').textContent === 'ended: emergency_stop'")
    page.wait_for_timeout(2000)
    assert page.text_content("#run-status") == "ended: emergency_stop"
    assert page.is_enabled("#start") and page.is_disabled("#stop")


def test_after_an_emergency_stop_the_runs_row_shows_ended_and_its_files_without_a_reload(page):
    """run_ended comes when the motors are off, while the run still finishes its file (status "ending": on
    the emulated brick after a long run, several tenths of a second of summary and shadow), so the table the
    page fetches on it may show the run unfinished.  The race, made certain: the page hears run_ended
    (delivered through Playwright's WebSocket route) before the service has ended the run; every answer the
    page gets is the real service's (the real run_ended, which the early one stands for, is not passed on).
    The row must still turn ended, with its files, without a reload."""
    routes = []

    def through(ws):
        server = ws.connect_to_server()

        def to_page(message):
            if not (isinstance(message, str) and '"run_ended"' in message):
                ws.send(message)
        server.on_message(to_page)
        routes.append(ws)
    page.route_web_socket(re.compile(r".*/ws/telemetry.*"), through)
    page.reload()
    page.wait_for_selector("#conn.on", timeout=10000)
    _start(page, 30)
    run_id = httpx.get(page.server.url + "/api/status").json()["run"]["id"]
    routes[-1].send(json.dumps({"type": "event", "event": {"run": run_id, "type": "run_ended", "k": 30, "t": 0.3,
                                                           "reason": "emergency_stop",
                                                           "message": "emergency_stop: emergency stop"}}))
    row = "#runs-table tbody tr:first-child"
    page.wait_for_function(f"document.querySelector('{row} td[data-label=status]').textContent === 'running'")
    assert httpx.post(page.server.url + "/api/estop").status_code == 200
    page.wait_for_function(f"document.querySelector('{row} td[data-label=status]').textContent === 'ended'",
                           timeout=10000)
    assert page.text_content(f"{row} td[data-label=end]") == "emergency_stop"
    links = page.eval_on_selector_all(f"{row} td[data-label=files] a", "els => els.map(e => e.textContent)")
    assert links == ["MCAP", "CSV"]


def test_the_designer_shows_the_live_design_on_load(page):
    page.wait_for_function("Number(document.getElementById('chart-preview').dataset.points || 0) > 10")
    assert page.get_attribute("#pzmap", "data-poles") == "4"
    assert "live" in page.text_content("#designer-source")
    live = httpx.get(page.server.url + "/api/controller").json()
    assert float(page.input_value("#zeta")) == live["design"]["zeta"]
    text = page.text_content("#preview-metrics")
    # each metric defined where it is shown, and the live design's (zeta, wn) estimate beside them
    assert "fraction of phi0" in text and "dominant pair estimate" in text


def test_the_designer_knows_the_balancing_controller_and_estimates_robustness(page):
    page.select_option("#plant", "sim:nxt")
    page.wait_for_function("document.getElementById('kind').value === 'balance'", timeout=10000)
    page.wait_for_function("document.getElementById('robustness').dataset.stayedUp !== undefined", timeout=20000)
    assert page.is_visible("#balance-fields") and not page.is_visible("#pid-fields")
    # the estimate per region of play x friction, over the extended spread: 6 rows of play, 5 of friction
    assert page.is_visible("#robustness-map")
    assert page.locator("#robustness-map tr").count() == 7
    assert page.locator("#robustness-map td[data-stayed-up]").count() > 20
    assert "0-1 deg" in page.text_content("#robustness-map") and "5-6 deg" in page.text_content("#robustness-map")
    assert "k_phi" in page.text_content("#controller-out")
    assert page.get_attribute("#pzmap", "data-poles") not in (None, "0")
    page.fill("#w-phi", "1000000")
    page.click("#preview")
    page.wait_for_function("document.getElementById('designer-source').textContent.includes('candidate')")
    text = page.text_content("#preview-metrics")
    assert "V" in text                                                    # the balancer's u is volts
    # before Apply: the limit cycle the gear play keeps, simulated and by describing function side by side
    assert "limit cycle (simulated)" in text and "Hz" in text and "limit cycle (describing function)" in text
    assert "does not apply" in text                                       # the gearbox part crosses the play
    page.uncheck("#b-gearbox")
    page.click("#preview")
    page.wait_for_function("JSON.parse(document.getElementById('preview-metrics').dataset.limitCycle || 'null')"
                           "?.describing_function?.applies === true", timeout=20000)
    lc = json.loads(page.get_attribute("#preview-metrics", "data-limit-cycle"))
    assert lc["describing_function"]["limit_cycle"] and lc["simulated"]["measured"]


def test_gain_changes_and_pushes_are_marked_on_the_live_charts(page):
    _start(page, 5, "5")
    page.click("#q0plus3")
    page.click("#push")
    page.wait_for_function("Number(document.getElementById('chart-phi').dataset.markers || 0) >= 2", timeout=5000)


def test_the_runs_table_ticks_during_a_run_and_has_an_empty_state(browser, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs)
    try:
        pg = browser.new_page()
        pg.goto(s.url + "/")
        pg.wait_for_selector("#conn.on", timeout=10000)
        pg.wait_for_selector("#runs-table tr.empty")
        assert "No runs yet" in pg.text_content("#runs-table")
        pg.click("#start")
        pg.wait_for_selector("#runs-table td.live-duration")
        first = pg.text_content("#runs-table td.live-duration")
        # the row's duration ticks (the page asks the service once a second during a run)
        pg.wait_for_function(f"document.querySelector('#runs-table td.live-duration').textContent !== '{first}'",
                             timeout=5000)
        pg.click("#stop")
        pg.wait_for_function("document.getElementById('run-status').textContent === 'ended: stopped'")
        pg.click("#runs-table button.details")
        pg.wait_for_selector("#run-details:not([hidden])")
        assert "measured" in pg.text_content("#run-details") and "model gap" in pg.text_content("#run-details")
        s.proc.kill()                                                   # the service dies: the page says so
        pg.wait_for_function("document.getElementById('run-status').textContent.includes('unreachable')",
                             timeout=10000)
        pg.close()
    finally:
        s.stop()


def test_with_a_token_the_page_asks_once_refuses_a_wrong_one_and_then_works(browser, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, env={"NXT_BALANCE_TOKEN": "sekrit"})
    try:
        pg = browser.new_page()
        pg.goto(s.url + "/")
        pg.wait_for_selector("#token-form:not([hidden])", timeout=10000)
        pg.fill("#token", "wrong")
        pg.click("#token-submit")
        pg.wait_for_function("document.getElementById('token-message').textContent.includes('not accepted')",
                             timeout=10000)
        pg.fill("#token", "sekrit")
        pg.click("#token-submit")
        pg.wait_for_selector("#conn.on", timeout=10000)
        pg.wait_for_function("document.getElementById('plant-status').textContent.startsWith('plant sim')")
        _start(pg, 3)
        assert pg.is_hidden("#token-form")
        pg.close()
    finally:
        s.stop()


@pytest.mark.realtime            # an emulated motor test in wall-clock time
def test_a_fit_from_the_robot_card_shows_its_values_and_residuals_and_applies(browser, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, plant="emulated", args=["--emulated-robot", "random:7"])
    try:
        run = httpx.post(s.url + "/api/robot/experiments", json={"kind": "motor_test", "duration": 8}).json()
        wait_ended(lambda p: httpx.get(s.url + p), run["id"], timeout=30)
        pg = browser.new_page(viewport={"width": 1280, "height": 800})
        pg.goto(s.url + "/")
        pg.wait_for_selector('#robot-table tr[data-param="Kb"]')
        # no id typed: the experiments recorded on this robot are listed, the latest of each kind chosen
        pg.wait_for_function("document.getElementById('fit-runs').selectedOptions.length > 0")
        assert pg.eval_on_selector("#fit-runs", "s => [...s.selectedOptions].map(o => o.value)") == [run["id"]]
        pg.click("#fit")
        pg.wait_for_function("Number(document.getElementById('chart-fit').dataset.points || 0) > 500", timeout=30000)
        assert "Kb = " in pg.inner_text("#fit-out") and "held out" in pg.inner_text("#fit-out")
        pg.click("#fit-apply")
        pg.wait_for_selector('#robot-table tr[data-param="Kb"] td.source-identified')
        assert run["id"] in pg.inner_text('#robot-table tr[data-param="Kb"]')
        assert httpx.get(s.url + "/api/robot").json()["parameters"]["Kb"]["source"] == "identified"
        pg.locator("#robot").screenshot(path=str(OUTPUT / "dashboard-robot-fit.png"))
        pg.close()
    finally:
        s.stop()


@pytest.mark.realtime            # the emulated robot balancing in wall-clock time (the figure replays its ticks)
def test_the_live_view_shows_the_model_error_against_its_floor(browser, tmp_path):
    # random:3 in the brick, Table 1's profile in the service: the model is wrong, and the page says so in words
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, plant="emulated", args=["--emulated-robot", "random:3"])
    try:
        pg, errors = open_dashboard(browser, s.url)
        # the designer's robustness estimate on load takes both cores for seconds: the run after it
        pg.wait_for_function("document.getElementById('robustness').dataset.stayedUp !== undefined", timeout=30000)
        run = httpx.post(s.url + "/api/runs", json={"duration": 8}).json()
        pg.wait_for_function("document.getElementById('trust').dataset.ratio", timeout=10000)
        text = pg.text_content("#trust")
        assert "x its floor" in text and "exact model: 1x" in text, text
        # the live figure (the 10th percentile of the recent windows) dips now and then even on a wrong model, so
        # no one instant is the test: before the run's end the page must show it at 2x its floor or more, warned.
        # Measured, 17 emulated runs of six random robots against Table 1: each one's lowest after 2 s 1.74-6.51,
        # its summary 2.47-7.29 (a right model's stays <= 1.2: tests/test_model_trust.py)
        pg.wait_for_function("Number(document.getElementById('trust').dataset.ratio) >= 2.0 && "
                             "document.getElementById('trust').classList.contains('warn')", timeout=8000)
        OUTPUT.mkdir(exist_ok=True)
        pg.locator("#live").screenshot(path=str(OUTPUT / "dashboard-model-trust.png"))
        info = finished_run(s.url, run["id"])[0]
        pg.close()
    finally:
        s.stop()
    assert errors == []
    assert info["summary"]["model_trust"]["ratio"] >= 2.0


@pytest.mark.realtime            # the emulated robot balancing in wall-clock time while the keys drive it
def test_arrow_keys_drive_the_emulated_robot_and_letting_go_stops_it(browser, tmp_path):
    from tests.helpers import mcap_topic
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, plant="emulated")
    try:
        pg, errors = open_dashboard(browser, s.url)
        run = httpx.post(s.url + "/api/runs", json={"duration": 20}).json()
        pg.wait_for_function("document.getElementById('drive-limits').textContent.includes('m/s')", timeout=10000)
        pg.wait_for_function("Number(document.getElementById('sample-count').textContent) > 100", timeout=10000)
        pg.keyboard.down("ArrowUp")
        pg.wait_for_timeout(3000)
        assert float(pg.get_attribute("#drive-card", "data-speed")) == pytest.approx(0.3)
        pg.keyboard.up("ArrowUp")
        pg.wait_for_function("document.getElementById('drive-card').dataset.speed === '0'", timeout=2000)
        pg.keyboard.down("KeyA")                                   # WASD too: a turn to the left
        pg.wait_for_timeout(1500)
        pg.keyboard.up("KeyA")
        pg.wait_for_timeout(2500)
        x = float(pg.get_attribute("#mimic-top", "data-x"))
        assert x > 0.4 and int(pg.get_attribute("#mimic-top", "data-points")) > 50      # the path from above
        OUTPUT.mkdir(exist_ok=True)
        pg.locator("#mimic-card").screenshot(path=str(OUTPUT / "dashboard-drive-path.png"))
        last = httpx.get(s.url + "/api/drive").json()["last_command"]
        assert (last["speed"], last["turn"], last["source"]) == (0.0, 0.0, "dashboard")      # let go: a stop
        httpx.post(s.url + f"/api/runs/{run['id']}/stop")
        info, data = finished_run(s.url, run["id"])
        pg.close()
    finally:
        s.stop()
    if info["end_reason"] != "stopped":                  # the run's file kept for a look (a fall seen once)
        OUTPUT.mkdir(exist_ok=True)
        (OUTPUT / "dashboard-drive-ended-early.mcap").write_bytes(data)
    assert errors == [] and info["end_reason"] == "stopped", info["end_message"]
    states = mcap_topic(data, "/pendulum/state")
    assert max(st["ref_speed"] for st in states) == pytest.approx(0.3, rel=0.01)
    assert max(st["ref_turn"] for st in states) > 1.5                     # A held 1.5 s: up to 2 rad/s
    released = [st for st in states if st["drive_fresh"] and st["drive_speed"] == 0 and st["drive_turn"] == 0]
    assert released, "letting go sent a stop"
    end = states[-1]
    assert abs(end["ref_speed"]) < 0.01 and end["heading"] > 1.0 and end["x"] > 0.4
    assert max(abs(st["true_phi"]) for st in states) < 0.14            # 8 deg


@pytest.mark.realtime            # a wall-clock run on the simulated NXT physics while the pad and a gamepad drive it
def test_the_on_screen_pad_and_a_gamepad_drive_too(browser, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs)
    try:
        httpx.put(s.url + "/api/plant", json={"kind": "sim", "fidelity": "nxt"}).raise_for_status()
        pg = browser.new_page(viewport={"width": 1280, "height": 900})
        # a gamepad as the browser's Gamepad API shows one: the left stick pushed fully forward when asked
        pg.add_init_script("window.__stick = [0, 0]; navigator.getGamepads = () => [{ axes: window.__stick, "
                           "buttons: [], connected: true, id: 'test pad', mapping: 'standard' }];")
        pg.goto(s.url + "/")
        pg.wait_for_selector("#conn.on", timeout=10000)
        run = httpx.post(s.url + "/api/runs", json={"duration": 15}).json()
        pg.wait_for_function("document.getElementById('drive-limits').textContent.includes('m/s')", timeout=10000)
        pg.locator("#drive-pad").scroll_into_view_if_needed()
        box = pg.locator("#drive-pad").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        pg.mouse.move(cx, cy)
        pg.mouse.down()
        pg.mouse.move(cx + box["width"] / 4, cy - box["height"] / 4)     # half forward, half to the right
        pg.wait_for_timeout(800)
        speed, turn = (float(pg.get_attribute("#drive-card", a)) for a in ("data-speed", "data-turn"))
        assert speed == pytest.approx(0.15, rel=0.05) and turn == pytest.approx(-1.0, rel=0.05)
        pg.mouse.up()
        pg.wait_for_function("document.getElementById('drive-card').dataset.speed === '0'", timeout=2000)
        pg.evaluate("window.__stick = [0, -1]")
        pg.wait_for_timeout(800)
        assert float(pg.get_attribute("#drive-card", "data-speed")) == pytest.approx(0.3)
        assert httpx.get(s.url + "/api/drive").json()["last_command"]["source"] == "gamepad"
        pg.evaluate("window.__stick = [0.05, 0.08]")                       # back within the dead zone: let go
        pg.wait_for_function("document.getElementById('drive-card').dataset.speed === '0'", timeout=2000)
        httpx.post(s.url + f"/api/runs/{run['id']}/stop")
        pg.close()
    finally:
        s.stop()


def test_the_setup_panel_shows_every_step_in_words_runs_them_and_an_emergency_stop_ends_it(browser, tmp_path):
    """Issue 31 from the dashboard on random:2: before starting, every step's instructions are on the page as
    text (no hover: a touch screen has none); a step waits for Continue, shows its drawing, runs, and shows what
    it found; EMERGENCY STOP during the body test ends the setup, motors off, the profile unchanged."""
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs, plant="emulated", args=["--emulated-robot", "random:2"])
    try:
        pg = browser.new_page(viewport={"width": 1280, "height": 900})
        pg.goto(s.url + "/")
        pg.wait_for_selector("#setup-steps li[data-step='first_balance']")
        steps = pg.locator("#setup-steps li")
        assert steps.count() == 12
        for i in range(steps.count()):
            text = steps.nth(i).inner_text()
            assert steps.nth(i).is_visible() and len(text) > 60, text        # the words themselves, not a title
        assert "hold the robot up by both wheels" in pg.inner_text("#setup-steps li[data-step='body_swing']")
        pg.click("#setup-start")
        pg.wait_for_selector("#setup-current:not([hidden])")
        assert "USB" in pg.inner_text("#setup-instructions") and pg.is_visible("#setup-drawing svg")
        for name in ("connection", "motors", "gyro_sign", "directions"):
            pg.wait_for_function(f"document.querySelector(\"#setup-steps li[data-step='{name}']\")"
                                 ".className === 'step-waiting'", timeout=20000)
            if name == "motors":
                assert "on its back" in pg.inner_text("#setup-instructions")
                pg.locator("#setup").screenshot(path=str(OUTPUT / "dashboard-setup-step.png"))
            pg.click("#setup-continue")
            pg.wait_for_function(f"document.querySelector(\"#setup-steps li[data-step='{name}']\")"
                                 ".className === 'step-passed'", timeout=30000)
        assert "gyro_sign: 1" in pg.inner_text("#setup-steps li[data-step='gyro_sign']")
        for name in ("gyro_scale", "motor_test"):
            pg.wait_for_function(f"document.querySelector(\"#setup-steps li[data-step='{name}']\")"
                                 ".className === 'step-waiting'", timeout=20000)
            pg.click("#setup-skip")
        pg.wait_for_function("document.querySelector(\"#setup-steps li[data-step='body_swing']\")"
                             ".className === 'step-waiting'", timeout=20000)
        assert pg.is_visible("#setup-input-robot_mass_kg")           # the scale's reading asked for
        before = httpx.get(s.url + "/api/robot").json()
        pg.click("#setup-continue")
        pg.wait_for_function("document.getElementById('setup-prompt').textContent.includes('LET GO')",
                             timeout=20000)
        pg.locator("#setup").screenshot(path=str(OUTPUT / "dashboard-setup-running.png"))
        pg.click("#estop")
        pg.wait_for_function("document.getElementById('setup-status').textContent.startsWith('cancelled')",
                             timeout=10000)
        assert "emergency stop" in pg.inner_text("#setup-status")
        assert httpx.get(s.url + "/api/robot").json() == before
        pg.locator("#setup").screenshot(path=str(OUTPUT / "dashboard-setup-stopped.png"))
        pg.close()
    finally:
        s.stop()
