"""The whole guided setup from the dashboard, as a person at a touch screen does it (issue 31's "must show"): a real
`serve --plant emulated --emulated-robot random:N`, headless chromium, Continue pressed on every step when it
waits (the emulated person does what it asks; the kitchen scale's readings typed into the body test's fields),
a screenshot of each step's panel, then the fit's values beside the hidden truth as the page shows them.

Run (from the project root): .venv/bin/python -m benchmarks.setup_from_dashboard [N]   (about 3 minutes)
"""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from sim.physics.profile import rehearsal_robot
from tests.helpers import CHROMIUM, CHROMIUM_ARGS, Server

OUTPUT = Path(__file__).resolve().parent.parent / "test-output" / "setup-from-dashboard"


def main(seed: int) -> None:
    OUTPUT.mkdir(parents=True, exist_ok=True)
    truth = rehearsal_robot(seed).params()
    readings = {"robot_mass_kg": round(truth.M + 2 * truth.m, 3), "wheel_mass_kg": round(truth.m, 3),
                "added_mass_kg": 0.2, "added_height_m": 0.2}
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    s = Server(runs, plant="emulated", args=["--emulated-robot", f"random:{seed}"])
    t0 = time.monotonic()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            pg = browser.new_page(viewport={"width": 1280, "height": 1000})
            pg.goto(s.url + "/")
            pg.wait_for_selector("#setup-steps li[data-step='first_balance']")
            pg.click("#setup-start")
            done: set[str] = set()
            while True:
                status = pg.inner_text("#setup-status")
                if not status.startswith("running"):
                    break
                waiting = pg.locator("#setup-steps li.step-waiting")
                if waiting.count() and pg.is_enabled("#setup-continue"):
                    name = waiting.first.get_attribute("data-step") or "?"
                    if name not in done:
                        done.add(name)
                        for field, value in readings.items():
                            box = pg.locator(f"#setup-input-{field}")
                            if box.count():
                                box.fill(str(value))
                        pg.locator("#setup").screenshot(path=str(OUTPUT / f"{len(done):02d}-{name}.png"))
                        words = pg.inner_text("#setup-instructions")
                        print(f"{time.monotonic() - t0:6.1f} s  {name}: {words[:90]}...", flush=True)
                        pg.click("#setup-continue")
                failed = pg.locator("#setup-steps li.step-failed")
                if failed.count():
                    print("failed:", failed.first.inner_text()[:300])
                    break
                time.sleep(0.3)
            print(f"{time.monotonic() - t0:6.1f} s  {pg.inner_text('#setup-status')}")
            pg.locator("#setup").screenshot(path=str(OUTPUT / "99-done.png"))
            print(pg.inner_text("#setup-steps li[data-step='fit'] pre"))
            browser.close()
    finally:
        s.stop()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
