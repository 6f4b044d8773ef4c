"""Every way of leaving the service, on the emulated brick (issue 27's "Must show"): SIGHUP, SIGTERM and SIGINT to
the service alone and to its whole process group, mid-run; the brick's duties 100 ms and 1.3 s after, and how
the run ended (from its file).

    .venv/bin/python -m benchmarks.leave_signals [TREE]

TREE: another checkout to measure the same way (its own .venv), e.g. today's main beside this change.  The brick's
process must be out of the service's session for the group's signal to spare it, as a real brick is outside the
host: this checkout's is; an older one needs `os.setsid()` at the top of its brick process for the comparison.
"""
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

root = Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent
sys.path.insert(0, str(root))

import httpx  # noqa: E402

from service.hardware.brick_process import RemoteBrick  # noqa: E402
from service.records.mcap_files import is_complete, read_metadata  # noqa: E402
from tests.helpers import free_port  # noqa: E402

py = str(root / ".venv/bin/python")



def scenario(sig: signal.Signals, target: str) -> None:
    tmp = Path(tempfile.mkdtemp())
    runs = tmp / "runs"
    runs.mkdir()
    port = free_port()
    log = open(tmp / "log", "w")
    proc = subprocess.Popen([py, "-m", "service.cli", "serve", "--plant", "emulated", "--port", str(port), "--runs-dir",
                             str(runs), "--foxglove-port", "0"], cwd=root, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    for _ in range(300):
        try:
            if httpx.get(url + "/api/status", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.1)
    run_id = httpx.post(url + "/api/runs", json={"phi0_deg": 0.6}, timeout=30).json()["id"]
    time.sleep(1.0)
    b = httpx.get(url + "/api/status").json()["loop"]["emulated_brick"]
    brick = RemoteBrick(b["socket"], bytes.fromhex(Path(b["key_file"]).read_text()))
    before = brick.motor_duties()
    if target == "group":
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    time.sleep(0.1)
    after = duties(brick)
    time.sleep(1.2)
    later = duties(brick)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
    path = runs / f"{run_id}.mcap"
    time.sleep(0.5)
    if not is_complete(path):
        reason = "file left unfinished"
    else:
        meta = read_metadata(path)
        reason = meta["summary"]["end_reason"] if "summary" in meta else f"finished by the loop: {meta.get('crash')}"
    print(f"{sig.name:7s} to the {target:7s}: duties before {before}, 100 ms after {after}, 1.3 s after {later}; "
          f"run: {reason}", flush=True)


def duties(brick: RemoteBrick) -> object:
    try:
        return brick.motor_duties()
    except Exception as exc:  # noqa: BLE001 - an older service stops its emulated brick when it shuts down
        return f"brick gone ({type(exc).__name__})"


if __name__ == "__main__":
    for sig in (signal.SIGHUP, signal.SIGTERM, signal.SIGINT):
        for target in ("service", "group"):
            scenario(sig, target)
