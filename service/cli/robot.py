"""`nxt-balance robot ...`: the robot profile, the bring-up check, the experiments and the fit, through a
running service's REST API (the robot belongs to the service that owns the brick; this talks to it)."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import urllib.error
import urllib.request
from typing import Any

BRING_UP_STEPS = ("motors", "gyro_sign", "directions", "gyro_scale")
REQUIRED_STEPS = BRING_UP_STEPS[:3]          # gyro_scale calibrates; it is made when asked for


class ServiceError(Exception):
    pass


def _call(args: argparse.Namespace, method: str, path: str, body: dict[str, Any] | None = None,
          timeout: float = 120.0, raw: bool = False) -> Any:
    headers = {"content-type": "application/json"}
    token = args.token or os.environ.get("NXT_BALANCE_TOKEN")
    if token:
        headers["authorization"] = f"Bearer {token}"
    data = json.dumps(body or {}).encode() if method != "GET" else None
    req = urllib.request.Request(args.url.rstrip("/") + path, data=data, method=method, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as res:
            text = res.read().decode()
    except urllib.error.HTTPError as exc:
        detail = exc.read().decode()
        try:
            parsed = json.loads(detail)["detail"]
            detail = "; ".join(f"{'.'.join(str(x) for x in d['loc'] if x != 'body')}: {d['msg']}"
                               for d in parsed) if isinstance(parsed, list) else str(parsed)
        except (ValueError, KeyError, TypeError):
            pass
        raise ServiceError(f"{method} {path}: {exc.code} {detail}") from None
    except urllib.error.URLError as exc:
        raise ServiceError(f"cannot reach the service at {args.url} ({exc.reason}): is `nxt-balance serve` "
                           f"running?") from None
    if raw:
        return text
    return json.loads(text) if text else None


def _wait(args: argparse.Namespace, run_id: str) -> dict[str, Any]:
    while True:
        info = _call(args, "GET", f"/api/runs/{run_id}")
        if info["status"] == "ended":
            return info
        print(f"\r  {run_id}: {info.get('duration') or 0:.0f} s", end="", file=sys.stderr, flush=True)
        time.sleep(0.5)


def cmd_show(args: argparse.Namespace) -> int:
    if args.toml:
        print(_call(args, "GET", "/api/robot/profile.toml", raw=True), end="")
        return 0
    robot = _call(args, "GET", "/api/robot")
    print(f"{robot['name']}" + (f" ({robot['file']})" if robot["file"] else ""))
    for name, p in robot["parameters"].items():
        where = p["source"] + (f" {p['run']}" if p.get("run") else "") + (
            f" [{p['interval'][0]:.4g}, {p['interval'][1]:.4g}]" if p.get("interval") else "")
        print(f"  {name:18} {p['value']:<12.6g} {p['unit']:15} {where}")
    print(f"  wiring: {robot['wiring']}")
    print(f"  bring-up: {robot['bring_up']}")
    return 0


def cmd_set(args: argparse.Namespace) -> int:
    parameters = {}
    for item in args.values:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            parameters[name] = float(value)
        except ValueError:
            print(f"nxt-balance robot set: {item!r} is not NAME=NUMBER (e.g. R=0.028)", file=sys.stderr)
            return 2
    out = _call(args, "PUT", "/api/robot", {"parameters": parameters, "note": args.note or "nxt-balance robot set"})
    print(f"changed: {', '.join(out['change']['changed']) if out['change'] else 'nothing'}")
    return 0


def cmd_bring_up(args: argparse.Namespace) -> int:
    steps = args.steps or REQUIRED_STEPS
    wrong = [s for s in steps if s not in BRING_UP_STEPS]
    if wrong:
        raise ServiceError(f"bring-up: unknown step {wrong[0]!r}; the steps are {', '.join(BRING_UP_STEPS)}")
    for step in steps:
        if step == "gyro_sign":
            print("tilt the robot forward (nose down) now ...", file=sys.stderr)
        if step == "gyro_scale":
            print("hold the robot still, then turn it one full turn about its axle, slowly, and hold it as it was ...",
                  file=sys.stderr)
        out = _call(args, "POST", "/api/robot/bring-up", {"step": step, "robot_lying": args.robot_lying})
        print(f"{step}: {json.dumps(out['found'])}")
    b = _call(args, "GET", "/api/robot")["bring_up"]
    print("passed" if b["passed"] else f"not passed: {'; '.join(b['reasons']) or 'steps left'}")
    return 0 if b["passed"] else 1


def cmd_experiment(args: argparse.Namespace) -> int:
    body: dict[str, Any] = {"kind": args.kind, "robot_lying": args.robot_lying, "seed": args.seed}
    for key in ("amplitude", "duration", "bit_time"):
        if getattr(args, key) is not None:
            body[key] = getattr(args, key)
    run = _call(args, "POST", "/api/robot/experiments", body)
    info = _wait(args, run["id"])
    print(f"\n{info['id']}: ended {info['end_reason']} after {info['duration']:.1f} s")
    return 0 if info["end_reason"] == "duration" else 1


def cmd_fit(args: argparse.Namespace) -> int:
    fit = _call(args, "POST", "/api/robot/fit", {"runs": args.runs})
    for f in fit["fits"]:
        print(f"{f['kind']} ({f.get('run')}): nrmse {f.get('nrmse')}, held out {f.get('held_out_nrmse')}")
        for name, p in f["parameters"].items():
            low_high = (f"[{p['interval'][0]:.4g}, {p['interval'][1]:.4g}]" if p["interval"]
                        else "(not pinned by the run)")
            print(f"  {name:10} {p['value']:.5g}  {low_high}  (was {p.get('start', float('nan')):.4g})")
        if f["fixed"].get("not_pinned"):
            print(f"  {f['fixed']['not_pinned']}")
    if args.apply:
        out = _call(args, "POST", f"/api/robot/fit/{fit['id']}/apply", {"redesign": args.redesign})
        print(f"applied fit {fit['id']}: {', '.join(out['change']['changed']) if out['change'] else 'nothing new'}"
              + ("; controller redesigned" if args.redesign else ""))
    else:
        print(f"apply with: nxt-balance robot apply {fit['id']}")
    return 0


def cmd_apply(args: argparse.Namespace) -> int:
    out = _call(args, "POST", f"/api/robot/fit/{args.fit}/apply", {"redesign": args.redesign})
    print(f"applied: {', '.join(out['change']['changed']) if out['change'] else 'nothing new'}")
    return 0


def _found_lines(step: dict[str, Any]) -> list[str]:
    f = step.get("found") or {}
    if step["name"] == "fit" and f.get("values"):
        out = []
        for r in f["values"]:
            iv = f" [{r['interval'][0]:.4g}, {r['interval'][1]:.4g}]" if r.get("interval") else ""
            truth = f", hidden truth {r['truth']:.4g}" if r.get("truth") is not None else ""
            out.append(f"    {r['name']:>12} = {r['value']:.4g}{iv} (default {r['default']:.4g}{truth}) "
                       f"from {r['from']}")
        return out
    return [f"    {k}: {v}" for k, v in f.items() if k != "checks"]


def cmd_setup(args: argparse.Namespace) -> int:
    """The guided setup (POST /api/robot/setup ...): each step's instructions, then Enter when done (s: skip, q:
    cancel); ``--yes``: go on without asking (the emulated brick's person does what each step asks).  Ctrl-C
    cancels the job (the running step ends, motors off)."""
    inputs = dict(item.split("=", 1) for item in args.input)
    job = _call(args, "GET", "/api/robot/setup")
    if job["state"] != "running":
        job = _call(args, "POST", "/api/robot/setup")
    shown: set[tuple[str, str]] = set()
    try:
        while job["state"] == "running":
            cur = job["current"]
            key = (cur["name"], cur["state"])
            if cur["state"] == "waiting" and key not in shown:
                print(f"\n== {cur['title']} ==\n{cur['instructions']}", file=sys.stderr)
                shown.add(key)
                values = {}
                for name, what in cur["inputs"].items():
                    raw = inputs.get(name)
                    if raw is None and not args.yes:
                        raw = input(f"  {what}: ").strip() or None
                    if raw is not None:
                        values[name] = float(raw)
                answer = "" if args.yes else input("  Enter when done (s: skip, q: cancel) ").strip().lower()
                if answer == "q":
                    _call(args, "DELETE", "/api/robot/setup")
                    print("cancelled", file=sys.stderr)
                    return 1
                if answer == "s":
                    job = _call(args, "POST", "/api/robot/setup/skip")
                    continue
                job = _call(args, "POST", "/api/robot/setup/continue", {"inputs": values} if values else {})
                continue
            if cur["state"] == "failed" and key not in shown:
                shown.add(key)
                shown.discard((cur["name"], "waiting"))
                print(f"  failed: {cur['message']}", file=sys.stderr)
                answer = "s" if args.yes else input("  Enter to try again (s: skip, q: cancel) ").strip().lower()
                if answer == "q":
                    _call(args, "DELETE", "/api/robot/setup")
                    return 1
                try:
                    job = _call(args, "POST", "/api/robot/setup/skip" if answer == "s" else
                                "/api/robot/setup/continue")
                except ServiceError as exc:
                    print(f"  {exc}", file=sys.stderr)
                    if args.yes:
                        _call(args, "DELETE", "/api/robot/setup")
                        return 1
                continue
            if cur["state"] == "running":
                prompt = f"  {cur['prompt']}" if cur.get("prompt") else ""
                print(f"\r  {cur['name']}: {cur['progress'] * 100:3.0f} %{prompt}   ", end="", file=sys.stderr,
                      flush=True)
            time.sleep(0.3)
            before = {s["name"]: s["state"] for s in job["steps"]}
            job = _call(args, "GET", "/api/robot/setup")
            for step in job["steps"]:
                if step["state"] == "passed" and before.get(step["name"]) != "passed":
                    print(f"\n  {step['title']}: passed", file=sys.stderr)
                    for line in _found_lines(step):
                        print(line)
    except KeyboardInterrupt:
        _call(args, "DELETE", "/api/robot/setup")
        print("\ncancelled: the step ended, motors off", file=sys.stderr)
        return 130
    print(f"\nsetup {job['state']}: {job['message']} (robot busy {job['robot_seconds']} s)", file=sys.stderr)
    return 0 if job["state"] == "done" else 1


def add_parser(sub: Any) -> None:
    robot = sub.add_parser("robot", help="the robot profile, bring-up check, experiments and fit (of a running "
                                         "service, over its REST API)")
    robot.add_argument("--url", default=os.environ.get("NXT_BALANCE_URL", "http://127.0.0.1:8000"))
    robot.add_argument("--token", default=None, help="the service's token (default: NXT_BALANCE_TOKEN)")
    rs = robot.add_subparsers(dest="robot_command", required=True)
    show = rs.add_parser("show", help="every parameter with its source")
    show.add_argument("--toml", action="store_true", help="print the profile file")
    show.set_defaults(func=cmd_show)
    st = rs.add_parser("set", help="enter parameters, e.g. R=0.028")
    st.add_argument("values", nargs="+", metavar="NAME=VALUE")
    st.add_argument("--note", help="why (kept as the provenance)")
    st.set_defaults(func=cmd_set)
    bu = rs.add_parser("bring-up", help="the bring-up check (motors: robot on its back; gyro_sign: tilt it "
                                        "forward when asked; directions: robot on the floor, held lightly; "
                                        "gyro_scale: turn it one full turn when asked)")
    bu.add_argument("steps", nargs="*", metavar="STEP",
                    help="motors, gyro_sign, directions, gyro_scale: the steps to make (default: the first three, "
                         "in order; gyro_scale calibrates the gyro for identification)")
    bu.add_argument("--robot-lying", action="store_true", help="a real NXT: the robot is on its back, wheels free")
    bu.set_defaults(func=cmd_bring_up)
    ex = rs.add_parser("experiment", help="an identification experiment, recorded as a run")
    ex.add_argument("kind", choices=["motor_test", "balance_prbs"])
    ex.add_argument("--amplitude", type=float)
    ex.add_argument("--duration", type=float)
    ex.add_argument("--bit-time", type=float)
    ex.add_argument("--seed", type=int, default=1)
    ex.add_argument("--robot-lying", action="store_true")
    ex.set_defaults(func=cmd_experiment)
    su = rs.add_parser("setup", help="the guided setup of a new robot: each step's instructions, Enter when done")
    su.add_argument("--yes", action="store_true", help="go on without asking (the emulated brick's person does "
                                                       "what each step asks; a failed step is skipped)")
    su.add_argument("--input", action="append", default=[], metavar="NAME=VALUE",
                    help="a reading a step asks for: robot_mass_kg, wheel_mass_kg, added_mass_kg, added_height_m")
    su.set_defaults(func=cmd_setup)
    fit = rs.add_parser("fit", help="fit the profile to recorded experiments (none given: the latest of each kind)")
    fit.add_argument("runs", nargs="*")
    fit.add_argument("--apply", action="store_true")
    fit.add_argument("--redesign", action="store_true")
    fit.set_defaults(func=cmd_fit)
    ap = rs.add_parser("apply", help="apply a fit")
    ap.add_argument("fit")
    ap.add_argument("--redesign", action="store_true")
    ap.set_defaults(func=cmd_apply)


def run(args: argparse.Namespace) -> int:
    try:
        return int(args.func(args))
    except ServiceError as exc:
        print(f"nxt-balance robot: {exc}", file=sys.stderr)
        return 2
