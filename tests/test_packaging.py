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
import zipfile
from pathlib import Path

import pytest

from tests.helpers import ROOT, answers, free_port

pytestmark = pytest.mark.slow


def clean_checkout(dest: Path) -> Path:
    """The files git tracks (what a clone has: no node_modules, no build/), the working tree's versions."""
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in tracked.decode().split("\0"):
        if name and (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """Plain `pip wheel .` on a clean checkout (only our wheel: --no-deps; with the venv's setuptools)."""
    src = clean_checkout(tmp_path_factory.mktemp("checkout"))
    assert not (src / "web" / "node_modules").exists()
    out = tmp_path_factory.mktemp("wheelhouse")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                           ".", "-w", str(out)], cwd=src, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (path,) = out.glob("nxt_balance-*.whl")
    return path


def test_the_vendored_chart_library_is_the_npm_package_byte_for_byte():
    """web/vendor/uplot holds uPlot's built file and licence as the npm registry publishes them (the version
    web/package.json pins; `make test` installs it), not an edited copy."""
    npm = ROOT / "web" / "node_modules" / "uplot"
    for vendored, published in (("uPlot.iife.min.js", "dist/uPlot.iife.min.js"),
                                ("uPlot.min.css", "dist/uPlot.min.css"), ("LICENSE", "LICENSE")):
        assert (ROOT / "web" / "vendor" / "uplot" / vendored).read_bytes() == (npm / published).read_bytes()


def test_the_wheel_carries_the_dashboard_and_its_chart_library(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"web/index.html", "web/js/main.js", "web/js/estop.js", "web/style.css",
            "web/vendor/uplot/uPlot.iife.min.js", "web/vendor/uplot/uPlot.min.css", "web/vendor/uplot/LICENSE",
            "service/reproduction/report.py", "service/hardware/nxt.py", "service/cli/__main__.py",
            "sim/physics/dynamics.py", "nxt_link/brick.py"} <= names
    js = {n.rsplit("/", 1)[1] for n in names if n.startswith("web/js/")}
    assert js == {p.name for p in (ROOT / "web" / "js").glob("*.js")}        # every module of the page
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
        # the wheel's code sits at another path than the checkout's, so its first start compiles the loop into
        # numba's cache (~20 s alone, past 60 s beside two busy loops): the wait is for an answer or an exit,
        # and how quickly it answers is a figure for the README (measured on an empty cache), not this test's
        if not answers(url, server, 600):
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
        # the charts draw: the phi chart holds points and uPlot made its canvas
        page.wait_for_function("Number(document.getElementById('chart-phi').dataset.points || 0) >= 10")
        assert page.evaluate("document.querySelectorAll('#chart-phi canvas').length") >= 1
        assert errors == []
    finally:
        server.terminate()
        server.wait(10)
        log.close()
    shutil.rmtree(venv, ignore_errors=True)
