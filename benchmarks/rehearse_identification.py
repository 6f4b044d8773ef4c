"""Know your robot, rehearsed end to end on a real server (issue 19's "must show"; not part of the suite).

Starts `nxt-balance serve --plant emulated --emulated-robot random:SEED`: the brick holds a robot drawn
within +-25 % of Table 1 with a 2-4 deg gap, which the service never shows.  Then, over REST only:
balancing runs on the Table 1 profile (their shadow gap: how wrong the model is), the gyro-scale step of
the bring-up check, the wheels-free motor test and the balancing experiment, the fit (each value with its
interval beside the hidden truth), apply with redesign, and the same runs again.  Prints the shadow gap and
p95 |phi| before and after, and the robot time the experiments took.  ``--floor``: the same runs on a
second server whose profile *is* the hidden truth (what a perfect identification would give).

Run (from the project root): .venv/bin/python -m benchmarks.rehearse_identification [--seed 7] [--seconds 30]
[--runs 3] [--floor]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from sim.physics.profile import rehearsal_robot
from tests.helpers import Server, finished_run, mcap_topic

JSON = {"content-type": "application/json"}


def balancing_runs(url: str, seconds: float, count: int) -> dict:
    """``count`` runs: the shadow gap and p95 |phi| vary from run to run of one robot (1.5-2.4 deg seen), so one
    run before and one after is not a comparison."""
    runs = [balancing_run(url, seconds) for _ in range(count)]
    gaps = [r["gap"] for r in runs if r["gap"] is not None]
    return {"end": ", ".join(r["end"] for r in runs), "gap": float(np.median(gaps)) if gaps else float("nan"),
            "gaps": gaps, "p95": float(np.median([r["p95"] for r in runs]))}


def balancing_run(url: str, seconds: float) -> dict:
    run = httpx.post(url + "/api/runs", json={"phi0_deg": 0.6, "duration": seconds}).json()
    info, data = finished_run(url, run["id"])
    states = mcap_topic(data, "/pendulum/state")
    phi = np.degrees([abs(s["true_phi"]) for s in states if s["t"] > 2])
    return {"end": info["end_reason"], "gap": (info["summary"].get("shadow") or {}).get("gap_rms_deg_max"),
            "p95": float(np.percentile(phi, 95)) if phi.size else float("nan"), "id": run["id"]}


def experiment(url: str, kind: str) -> tuple[str, float]:
    r = httpx.post(url + "/api/robot/experiments", json={"kind": kind})
    r.raise_for_status()
    info, _ = finished_run(url, r.json()["id"])
    if info["end_reason"] != "duration":
        raise SystemExit(f"the {kind} experiment ended {info['end_reason']}: {info.get('end_message')}")
    return info["id"], float(info["duration"])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--runs", type=int, default=3, help="balancing runs before and after (medians)")
    ap.add_argument("--floor", action="store_true", help="also the runs with the hidden truth as the profile")
    a = ap.parse_args()
    truth = rehearsal_robot(a.seed)
    if a.floor:
        floor_dir = Path(tempfile.mkdtemp())
        (floor_dir / "runs").mkdir()
        (floor_dir / "truth.toml").write_text(truth.to_toml())
        floor = Server(floor_dir / "runs", plant="emulated", args=["--emulated-robot", f"random:{a.seed}",
                                                                   "--robot", str(floor_dir / "truth.toml")])
        try:
            best = balancing_runs(floor.url, a.seconds, a.runs)
        finally:
            floor.stop()
        print(f"== the floor, the profile = the hidden truth: runs ended {best['end']}; shadow gap median "
              f"{best['gap']:.3f} deg rms (each: {', '.join(f'{g:.2f}' for g in best['gaps'])}), p95 |phi| median "
              f"{best['p95']:.3f} deg")
    runs = Path(tempfile.mkdtemp()) / "runs"
    runs.mkdir()
    server = Server(runs, plant="emulated", args=["--emulated-robot", f"random:{a.seed}"])
    url = server.url
    try:
        before = balancing_runs(url, a.seconds, a.runs)
        print(f"== random:{a.seed}, on the Table 1 profile: {a.runs} x {a.seconds:g} s runs ended {before['end']}; "
              f"shadow gap median {before['gap']:.3f} deg rms (each: "
              f"{', '.join(f'{g:.2f}' for g in before['gaps'])}), p95 |phi| median {before['p95']:.3f} deg")
        r = httpx.post(url + "/api/robot/bring-up", json={"step": "gyro_scale", "seconds": 5}, timeout=30)
        r.raise_for_status()
        scale = r.json()["found"]
        print(f"bring-up, one full turn: gyro_scale {scale['gyro_scale']:.4f} [{scale['interval'][0]:.4f}, "
              f"{scale['interval'][1]:.4f}], truth {truth.values['gyro_scale']:.4f} "
              f"({100 * (scale['gyro_scale'] / truth.values['gyro_scale'] - 1):+.2f} %)")
        motor, t_motor = experiment(url, "motor_test")
        balance, t_balance = experiment(url, "balance_prbs")
        print(f"experiments: motor test {t_motor:.0f} s + balancing with PRBS {t_balance:.0f} s = "
              f"{t_motor + t_balance:.0f} s of robot time")
        started = time.perf_counter()
        r = httpx.post(url + "/api/robot/fit", json={"runs": [motor, balance]}, timeout=120)
        r.raise_for_status()
        fit = r.json()
        print(f"fit {fit['id']} in {time.perf_counter() - started:.1f} s (request to answer):")
        for f in fit["fits"]:
            print(f"  {f['kind']}: nrmse {f['nrmse']}, held-out {f['held_out_nrmse']}")
            for name, p in f["parameters"].items():
                lo, hi = p["interval"] or (float("nan"), float("nan"))
                true = truth.values[name]
                print(f"    {name:8} {p['value']:.5g} [{lo:.4g}, {hi:.4g}]  truth {true:.5g} "
                      f"({100 * (p['value'] / true - 1):+.1f} %), start {p['start']:.4g} "
                      f"({100 * (p['start'] / true - 1):+.1f} %)")
        r = httpx.post(f"{url}/api/robot/fit/{fit['id']}/apply", json={"redesign": True})
        r.raise_for_status()
        after = balancing_runs(url, a.seconds, a.runs)
        print(f"after apply + redesign: runs ended {after['end']}; shadow gap median {after['gap']:.3f} deg rms "
              f"(each: {', '.join(f'{g:.2f}' for g in after['gaps'])}; {after['gap'] / before['gap']:.2f} x "
              f"before), p95 |phi| median {after['p95']:.3f} deg ({after['p95'] / before['p95']:.2f} x before)")
    finally:
        server.stop()


if __name__ == "__main__":
    main()
