"""The product as pip installs it: the wheel, in a fresh virtual environment, serves a working dashboard.

The fresh venv gets only our wheel; the third-party packages it depends on are made visible
from the project's .venv through a path file (installing numpy, scipy and numba anew would
cost minutes of downloads).  Our own code comes from the wheel alone: the server runs outside
the checkout, and the checkout's editable install is not on the fresh venv's path.
"""
import os
import shutil
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import httpx
import pytest

from tests.helpers import ROOT, free_port

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(out), str(ROOT)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (path,) = out.glob("nxt_balance-*.whl")
    return path


def test_the_wheel_carries_the_dashboard_and_its_chart_library(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"web/index.html", "web/app.js", "web/style.css", "web/node_modules/uplot/dist/uPlot.iife.min.js",
            "web/node_modules/uplot/dist/uPlot.min.css", "service/reproduction/report.py",
            "service/hardware/nxt.py", "sim/dynamics.py", "nxt_link/brick.py"} <= names
    assert not any(n.startswith("tests/") for n in names)
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("METADATA"))).decode()
    from service import __version__
    assert f"Version: {__version__}" in meta                         # one version, from service/__init__.py
    assert "Provides-Extra: reproduce" in meta and 'matplotlib>=3.8; extra == "reproduce"' in meta


def test_installed_wheel_serves_a_working_dashboard(wheel, tmp_path, browser):
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    # the project's pip installs into the fresh venv (pip itself need not be in there)
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet", "--no-deps", "--no-index",
                    str(wheel)], check=True, timeout=120)
    fresh_site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                capture_output=True, text=True, check=True).stdout.strip()
    (Path(fresh_site) / "project_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    where = subprocess.run([str(py), "-c", "import service, web; print(service.__file__); print(web.__file__)"],
                           capture_output=True, text=True, check=True, cwd=tmp_path).stdout.split()
    assert all(p.startswith(fresh_site) for p in where), where          # our code from the wheel, not the checkout
    port = free_port()
    log = open(tmp_path / "server.log", "w")
    server = subprocess.Popen([str(venv / "bin" / "nxt-balance"), "serve", "--port", str(port), "--runs-dir",
                               str(tmp_path / "runs")], cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT,
                              env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                if httpx.get(url + "/api/status", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        else:
            pytest.fail("the installed service did not start: " + (tmp_path / "server.log").read_text())
        page = browser.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "/")
        page.wait_for_selector("#conn.on", timeout=10000)
        assert page.evaluate("typeof uPlot") == "function" and page.is_hidden("#no-charts")
        page.fill("#duration", "1")
        page.click("#start")
        page.wait_for_function("Number(document.getElementById('sample-count').textContent) >= 10", timeout=10000)
        assert errors == []
    finally:
        server.terminate()
        server.wait(10)
        log.close()
    shutil.rmtree(venv, ignore_errors=True)
