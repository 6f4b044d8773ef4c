"""Fixtures; what tests and benchmarks share beyond them is in tests/helpers.py."""
import warnings

import pytest
from hypothesis import settings

from tests.helpers import CHROMIUM, CHROMIUM_ARGS, LOOPBACK, MachineStalls, Server

warnings.filterwarnings("ignore", message=".*httpx2.*")

# no deadline on hypothesis' examples: a deadline is a timed assertion, and on this shared 2-core machine an
# example of scipy's zoh (3.6 ms alone) took 250 ms once under the suite's load, failing the 200 ms default
settings.register_profile("suite", deadline=None)
settings.load_profile("suite")


@pytest.fixture
def machine_stalls():
    """The machine's own stalls during a wall-clock test (tests/helpers.py, MachineStalls)."""
    with MachineStalls() as stalls:
        yield stalls


@pytest.fixture
def server(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs)
    yield s
    s.stop()


@pytest.fixture(scope="module")
def browser():
    """One chromium per test module (a session-wide one would keep Playwright's event loop
    installed in the main thread, where later tests call asyncio.run)."""
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def client(tmp_path):
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    from service.settings import Settings
    # TestClient's WebSocket Host is always "testserver"
    app = create_app(Settings(runs_dir=tmp_path / "runs", allowed_hosts=["testserver"]))
    with TestClient(app, base_url=LOOPBACK) as c:
        yield c

