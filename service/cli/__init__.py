"""The `nxt-balance` command: serve, compile, design, simulate, robustness, reproduce, nxt, robot, foxglove-layout."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from sim.errors import SimError

from ..errors import Conflict, Unprocessable
from . import robot

# `nxt-balance robot ...` is a client of a running service (argparse and urllib): it is parsed apart, and the
# numerics, USB and service code the other commands need are imported only for them (the command answered
# after 1.6 s of imports before, 0.10-0.11 s now)


def cmd_reproduce(args) -> int:
    import time

    from ..reproduction import reproduce
    t0 = time.perf_counter()
    try:
        rep = reproduce(args.out, with_figures=not args.no_figures)
    except RuntimeError as exc:
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
        return 2
    bad = sum(not r.agrees for r in rep.rows)
    print(f"wrote {args.out}/report.md, report.json and {len(rep.figures)} figures in "
          f"{time.perf_counter() - t0:.1f} s; {len(rep.rows)} numbers checked, {bad} differ from the paper "
          "(each explained in the report)")
    return 0


def cmd_foxglove_layout(args) -> int:
    from ..foxglove_server.layout import layout_json
    text = layout_json()
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
        print(f"wrote {args.out}: import it in Foxglove (Layouts > Import from file)")
    else:
        sys.stdout.write(text)
    return 0


def cmd_serve(args) -> int:
    """The HTTP front end, with the Foxglove live server beside it."""
    from ..foxglove_server import start_live
    from ..http_api.app import run_server
    return run_server(args, front_ends=[start_live])


def build_parser() -> argparse.ArgumentParser:
    from . import nxt
    from .compile_step import add_compile_parser
    from .modeling import add_design_args, add_spread_args, cmd_design, cmd_robustness, cmd_simulate, cmd_tune
    parser = argparse.ArgumentParser(prog="nxt-balance", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    serve = sub.add_parser("serve", help="run the control service and dashboard")
    serve.add_argument("--plant", choices=("sim", "emulated", "nxt"), default="sim")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--runs-dir", default=None, help="where runs are kept (default ./runs)")
    serve.add_argument("--foxglove-port", type=int, default=None,
                       help="Foxglove live server port (default 8765; 0 = off); see README 'Open in Foxglove'")
    serve.add_argument("--foxglove-host", default=None,
                       help="where the Foxglove server listens (default 127.0.0.1 even when --host is not "
                            "loopback: it has no authentication)")
    serve.add_argument("--foxglove-control", action=argparse.BooleanOptionalAction, default=None,
                       help="let Foxglove set parameters and start runs (default: yes on sim and emulated "
                            "plants, no on the real robot); stop and emergency stop are always offered")
    serve.add_argument("--robot", action="append", default=[], metavar="FILE|NAME=VALUE",
                       help="the robot profile (a TOML file: every physical parameter with its provenance; "
                            "changes through PUT /api/robot are saved back to it), and/or a parameter that "
                            "differs, e.g. gap_deg=0 coulomb=0 static=0 for an ideal gearbox: the simulated or "
                            "emulated robot's physics, and the model of a real one (repeatable)")
    serve.add_argument("--emulated-robot", default=None, metavar="FILE|random:SEED[,KEY=VALUE...]",
                       help="--plant emulated: the robot inside the brick, when it is not the profile (hidden "
                            "from the API: a truth to rehearse bring-up and identification on); random:SEED "
                            "draws one within +-25%% of Table 1 with a 2-4 deg gap; ,gyro=S2 ,gyro_sign=-1 "
                            ",left_sign=-1 ,right_motor=A wire it wrongly on purpose")
    serve.add_argument("--dask", default=None, metavar="tcp://HOST:8786",
                       help="run auto-tune jobs on this Dask scheduler (README 'Tuning at scale'); default: a local "
                            "cluster of one worker process per core, started at the first job")
    serve.add_argument("--loop", choices=("process", "thread"), default=None,
                       help="where the control loop runs: its own process (default; nothing the service does "
                            "can move a deadline, and either side dying leaves the motors off) or a thread of the "
                            "service's (NXT_BALANCE_LOOP)")
    serve.add_argument("--no-shadow", dest="shadow", action="store_false", default=None,
                       help="do not step the design model beside each run (the dashboard's dashed series)")
    serve.add_argument("--fault", action="append", default=[], metavar="NAME=VALUE",
                       help="emulated plant: inject a fault into the brick, e.g. latency=0.004, unplug_at=5 (s after "
                            "the run starts), unplug_after=2000 (telegrams), drop_next_replies=3, "
                            "corrupt_next_replies=1, wrong_status_next=32, drop_reply_every=50 (repeatable; also "
                            "PUT /api/plant/faults)")
    serve.add_argument("--brick", default=None, metavar="NAME|SERIAL",
                       help="--plant nxt with several bricks plugged in: the one to drive, by its name or serial (its "
                            "Bluetooth address; `nxt-balance doctor` lists them); NXT_BALANCE_BRICK")
    serve.add_argument("--drive-deadman", type=float, default=None, metavar="S",
                       help="s a drive command stays in force without a fresh one (default 0.5; longer than the "
                            "Foxglove Teleop panel's publish period when it drives; also PUT /api/drive/settings)")
    serve.set_defaults(func=cmd_serve)

    add_compile_parser(sub)

    fl = sub.add_parser("foxglove-layout", help="print (or --out write) the Foxglove layout for live and recorded runs")
    fl.add_argument("--out", help="file to write (default: standard output)")
    fl.set_defaults(func=cmd_foxglove_layout)

    design = sub.add_parser("design", help="PID by pole placement, or the balancing controller")
    add_design_args(design)
    design.add_argument("--json", action="store_true", help="print one JSON object")
    design.set_defaults(func=cmd_design)

    simulate = sub.add_parser("simulate", help="design, then simulate the closed loop")
    add_design_args(simulate)
    simulate.add_argument("--fidelity", choices=("reduced", "full", "nxt"), default="full")
    simulate.add_argument("--input-mode", choices=("v", "u", "volts"),
                          help="how the output reaches the plant (default: v; volts on nxt)")
    simulate.add_argument("--phi0-deg", type=float, default=0.6, help="initial lean, degrees")
    simulate.add_argument("--duration", type=float, default=5.0, help="s")
    simulate.add_argument("--u-limit", type=float, help="saturation of the controller output, e.g. 9")
    simulate.add_argument("--push", type=float, help="disturbance: body-rate jump, rad/s")
    simulate.add_argument("--push-at", type=float, default=1.0, help="time of the push, s")
    simulate.add_argument("--csv", help="write the trajectory to this CSV file")
    simulate.add_argument("--json", action="store_true")
    simulate.set_defaults(func=cmd_simulate)

    robust = sub.add_parser("robustness", help="Monte Carlo estimate of a balancing design on the nxt physics")
    add_design_args(robust)
    robust.add_argument("--runs", type=int, default=1000)
    robust.add_argument("--duration", type=float, default=30.0, help="s per run")
    robust.add_argument("--seed", type=int, default=0)
    robust.add_argument("--json", action="store_true")
    robust.add_argument("--dask", default=None, metavar="tcp://HOST:8786|local",
                        help="run the chunks on Dask: a scheduler's workers, or local worker processes (default: "
                             "here, on every core)")
    robust.add_argument("--workers", type=int, default=None, help="--dask local: worker processes (one per core)")
    add_spread_args(robust)
    robust.set_defaults(func=cmd_robustness, kind="balance")

    tuner = sub.add_parser("tune", help="auto-tune the balancer: LQR weights and T0 for the lowest robust cost")
    tuner.add_argument("--robot", action="append", default=[], metavar="FILE|NAME=VALUE",
                       help="the robot profile (TOML; its identified intervals widen the spread) and/or parameters")
    tuner.add_argument("--candidates", type=int, default=60)
    tuner.add_argument("--runs", type=int, default=200, help="Monte Carlo robots per candidate")
    tuner.add_argument("--duration", type=float, default=10.0, help="s per robot (> 2)")
    tuner.add_argument("--seed", type=int, default=0)
    tuner.add_argument("--batch", type=int, default=8, help="candidates evaluated at once")
    tuner.add_argument("--delay", type=float, default=0.003, help="s of link delay to design for")
    tuner.add_argument("--sample-times", default=None, help="T0 choices, s, comma-separated (default "
                                                            "0.008,0.01,0.012,0.015)")
    tuner.add_argument("--cost", action="append", default=[], metavar="NAME=WEIGHT",
                       help="a weight of the cost: fell (100), p95_phi_deg (1), p99_volts (0.25), travel_m (5)")
    tuner.add_argument("--dask", default="local", metavar="tcp://HOST:8786|local|none",
                       help="where the chunks run: a Dask scheduler, local worker processes (default), or none "
                            "(here, numba's threads)")
    tuner.add_argument("--workers", type=int, default=None, help="--dask local: worker processes (one per core)")
    tuner.add_argument("--best", type=int, default=5, help="candidates to list")
    tuner.add_argument("--out", help="write the whole result (every candidate) to this JSON file")
    tuner.add_argument("--json", action="store_true")
    add_spread_args(tuner)
    tuner.set_defaults(func=cmd_tune)

    doctor = sub.add_parser("doctor", help="check the chain from this computer to the NXT, link by link: each ok, or "
                                           "its cause and fix (exit 0 only when a run could start)")
    doctor.add_argument("--brick", default=None, metavar="NAME|SERIAL",
                        help="the brick to check when several are plugged in (its name, or serial: its Bluetooth "
                             "address)")
    doctor.add_argument("--motors", action="store_true",
                        help="also turn each motor for a moment (the robot on its back, wheels free)")
    doctor.add_argument("--robot", action="append", default=[], metavar="FILE|NAME=VALUE",
                        help="the robot profile whose wiring is checked (default NXTway-GS's: gyro S4, wheels B, C)")
    doctor.add_argument("--emulated", action="store_true", help="the emulated brick behind the emulated pyusb backend")
    doctor.add_argument("--rehearse", default=None, choices=sorted(nxt.REHEARSALS), metavar="FAILURE",
                        help="with --emulated, play a failure a real host gives: "
                             + "; ".join(f"{k} ({v})" for k, v in nxt.REHEARSALS.items()))
    doctor.add_argument("--json", action="store_true", help="print the diagnosis as one JSON object")
    doctor.set_defaults(func=nxt.cmd_doctor)

    brick = sub.add_parser("nxt", help="talk to an NXT brick over USB")
    nxt_sub = brick.add_subparsers(dest="nxt_command", required=True)
    rule = nxt_sub.add_parser("udev-rule", help="print the udev rule that lets you open the NXT on Linux (install: "
                                                "nxt-balance nxt udev-rule | sudo tee " + nxt.UDEV_RULE_FILE + ")")
    rule.set_defaults(func=nxt.cmd_udev_rule)
    for name, func, text in (("info", nxt.cmd_info, "bricks found, firmware, battery"),
                             ("gyro", nxt.cmd_gyro, "calibrate, then stream gyro readings")):
        sp = nxt_sub.add_parser(name, help=text)
        sp.add_argument("--emulated", action="store_true", help="use an emulated brick behind the pyusb backend")
        sp.add_argument("--serial", help="choose a brick by its Bluetooth address")
        if name == "gyro":
            sp.add_argument("--count", type=int, default=20)
            sp.add_argument("--interval", type=float, default=0.05, help="s between readings")
        sp.set_defaults(func=func)

    robot.add_parser(sub)

    rep = sub.add_parser("reproduce", help="recompute every number of the paper; write a report")
    rep.add_argument("--out", required=True, help="output directory")
    rep.add_argument("--no-figures", action="store_true", help="skip the PNG figures (they need matplotlib)")
    rep.set_defaults(func=cmd_reproduce)
    return parser


def _join_pole_values(argv: list[str]) -> list[str]:
    """`--poles -3.5+3.5j,...` starts with '-', which argparse takes for an option."""
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg == "--poles":
            value = next(it, None)
            out.append(arg if value is None else f"--poles={value}")
        else:
            out.append(arg)
    return out


def robot_parser() -> argparse.ArgumentParser:
    """`nxt-balance robot ...` alone: the same subcommand ``build_parser`` holds, without the others' imports."""
    parser = argparse.ArgumentParser(prog="nxt-balance", description=__doc__)
    robot.add_parser(parser.add_subparsers(dest="command", required=True))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    words = _join_pole_values(list(sys.argv[1:] if argv is None else argv))
    if words[:1] == ["robot"]:
        return robot.run(robot_parser().parse_args(words))
    parser = build_parser()
    args = parser.parse_args(words)
    try:
        return int(args.func(args))
    except (SimError, Unprocessable, Conflict) as exc:
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
        return 2
