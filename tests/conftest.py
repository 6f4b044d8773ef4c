import os
import shutil
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import httpx
import pytest

warnings.filterwarnings("ignore", message=".*httpx2.*")

ROOT = Path(__file__).resolve().parent.parent
LOOPBACK = "http://127.0.0.1"      # TestClient's base URL: its default Host "testserver" is not served


def wait_ended(get, run_id, timeout=20):
    """Poll GET /api/runs/{id} (``get`` is client.get or httpx.get with a base URL) until it ended."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        info = get(f"/api/runs/{run_id}").json()
        if info["status"] == "ended":
            return info
        time.sleep(0.05)
    raise AssertionError(f"run {run_id} did not end within {timeout} s")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """A real `nxt-balance serve` on loopback, in its own process."""

    def __init__(self, runs_dir: Path, plant: str = "sim", env: dict | None = None, foxglove_port: int = 0) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.runs_dir = runs_dir
        self.log = open(runs_dir.parent / f"server-{self.port}.log", "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--plant", plant, "--port", str(self.port),
             "--runs-dir", str(runs_dir), "--foxglove-port", str(foxglove_port)], cwd=ROOT, stdout=self.log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})})
        deadline = time.time() + 30
        token = (env or {}).get("NXT_BALANCE_TOKEN")
        ready = {"authorization": f"Bearer {token}"} if token else {}
        while time.time() < deadline:
            try:
                if httpx.get(self.url + "/api/status", timeout=1, headers=ready).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        self.stop()
        raise RuntimeError("server did not start: " + (runs_dir.parent / f"server-{self.port}.log").read_text())

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.log.close()


@pytest.fixture
def server(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    s = Server(runs)
    yield s
    s.stop()


CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# `make test` installs Debian's chromium; without it the browser tests fail rather than skip, so a
# missing browser can never pass silently.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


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

    from service.app import create_app
    from service.settings import Settings
    # TestClient's WebSocket Host is always "testserver"
    app = create_app(Settings(runs_dir=tmp_path / "runs", allowed_hosts=["testserver"]))
    with TestClient(app, base_url=LOOPBACK) as c:
        yield c

