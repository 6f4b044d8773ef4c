"""The model-trust figure (sim/studies/model_check/trust.py) over the rehearsal robots random:0-9, two ways:

- ``sim`` (default): the simulated `nxt` plant, the balancer designed on the profile, a random steer standing in
  for the yaw loop's (tests/test_model_trust.py's run), 15 s each; fast, no link.
- ``server``: a real server per robot and profile (`nxt-balance serve --plant emulated --emulated-robot
  random:N`, the profile Table 1's or, with --robot, the truth's), one 20 s balancing run over REST; the figure
  from the run's summary.  What the issue's targets are measured on.

For each robot: the figure / floor with the profile equal to the truth (target <= 1.2) and with Table 1's
(target >= 2), the windows' median beside it, and the fit's CPU per window (sim).

Run (from the project root): .venv/bin/python -m benchmarks.bench_model_trust [sim|server] [SEED ...]
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from sim.physics.profile import RobotProfile, rehearsal_robot
from tests.helpers import free_port
from tests.test_model_trust import balancing_run, trust_of


def on_the_simulated_plant(seed: int) -> tuple[dict, dict, float]:
    truth, table1 = rehearsal_robot(seed), RobotProfile()
    right_samples, _ = balancing_run(truth, truth, 1500)
    wrong_samples, _ = balancing_run(truth, table1, 1500)
    t0 = time.process_time()
    right = trust_of(truth, right_samples)
    wrong = trust_of(table1, wrong_samples)
    per_window = (time.process_time() - t0) / (len(right.windows) + len(wrong.windows))
    return right.summary(), wrong.summary(), per_window


def over_a_server(seed: int, profile: RobotProfile | None, work: Path, duration: float = 20.0) -> dict:
    """One run on a fresh server: random:SEED in the brick, ``profile`` (None: Table 1's) as the service's."""
    port = free_port()
    args = [sys.executable, "-m", "service.cli", "serve", "--plant", "emulated", "--emulated-robot",
            f"random:{seed}", "--port", str(port), "--runs-dir", str(work / f"runs{seed}{profile is not None}"),
            "--foxglove-port", "0"]
    if profile is not None:
        path = work / f"truth{seed}.toml"
        path.write_text(profile.to_toml())
        args += ["--robot", str(path)]
    server = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(120):
            try:
                httpx.get(url + "/api/status", timeout=1).raise_for_status()
                break
            except httpx.HTTPError:
                time.sleep(0.5)
        run = httpx.post(url + "/api/runs", json={"duration": duration}).json()
        time.sleep(duration)
        for _ in range(60):
            info = httpx.get(f"{url}/api/runs/{run['id']}").json()
            if info["status"] == "ended":
                return {"end": info["end_reason"], **(info["summary"].get("model_trust") or {})}
            time.sleep(0.5)
        raise RuntimeError(f"run {run['id']} did not end")
    finally:
        server.send_signal(2)
        server.wait(30)


def main() -> None:
    mode = sys.argv[1] if len(sys.argv) > 1 else "sim"
    seeds = [int(a) for a in sys.argv[2:]] or list(range(10))
    print(f"{mode}: figure / floor (windows' median / floor); target truth <= 1.2, Table 1 >= 2")
    worst_right, worst_wrong = 0.0, float("inf")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            if mode == "sim":
                right, wrong, per_window = on_the_simulated_plant(seed)
                extra = f"  {per_window * 1000:.0f} ms CPU per window"
            else:
                right = over_a_server(seed, rehearsal_robot(seed), Path(tmp))
                wrong = over_a_server(seed, None, Path(tmp))
                extra = f"  (ended: {right.get('end')}, {wrong.get('end')})"
            worst_right, worst_wrong = max(worst_right, right["ratio"]), min(worst_wrong, wrong["ratio"])
            floor = right["floor_counts"]
            print(f"random:{seed}  truth {right['ratio']:.2f} ({right['median_counts'] / floor:.2f})  "
                  f"Table 1 {wrong['ratio']:.2f} ({wrong['median_counts'] / floor:.2f})  "
                  f"windows {right['windows']}/{wrong['windows']}{extra}", flush=True)
    print(json.dumps({"worst_truth_ratio": round(worst_right, 3), "least_table1_ratio": round(worst_wrong, 3)}))


if __name__ == "__main__":
    main()
