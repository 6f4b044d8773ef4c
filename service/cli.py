"""The `nxt-balance` command: design, simulate, reproduce (and serve, nxt)."""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence

from sim.errors import SimError


def _add_design_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--kind", choices=("pid", "balance"),
                   help="pid: the paper's PID on the reduced model; balance: state feedback on body and wheels, "
                        "designed on the nxt model with motors and link delay (docs/balance.md). Default: pid "
                        "(balance for simulate --fidelity nxt)")
    p.add_argument("--domain", choices=("continuous", "discrete"), default="discrete")
    p.add_argument("--model", choices=("table1", "published"), default="table1",
                   help="table1: physics of Table 1; published: the reduced model printed in (42)")
    p.add_argument("--sample-time", type=float, help="T0 in s, within [0.001, 1] (default 0.1; balance 0.01)")
    p.add_argument("--discretization", choices=("zoh", "paper"), default="zoh",
                   help="zoh: exact; paper: Gamma = Phi B T0, what the paper's (37) actually used")
    p.add_argument("--poles", help='explicit poles, e.g. "-3.5+3.5j,-3.5-3.5j,-20" (s-plane) '
                                   'or four z-plane values (discrete)')
    p.add_argument("--zeta", type=float, help="damping of the dominant pair")
    p.add_argument("--wn", type=float, help="natural frequency of the dominant pair, rad/s")
    p.add_argument("--extra", type=complex, nargs="+",
                   help="extra poles: one s-plane value (continuous, default -20) or two z-plane "
                        "values (discrete, default exp(-20 T0) and 0.6)")
    p.add_argument("--allow-unstable", action="store_true", help="place poles outside the stable region anyway")
    b = p.add_argument_group("balance controller (--kind balance)")
    b.add_argument("--delay", type=float, default=0.003, help="s from reading the sensors to the motors (0.003)")
    b.add_argument("--weight", action="append", default=[], metavar="STATE=VALUE",
                   help="LQR weight of a state: phi, phi_dot, theta, theta_dot, theta_integral (repeatable)")
    b.add_argument("--r", type=float, default=2e3, help="LQR weight of u^2, 1/V^2 (2000)")


def _kind(args) -> str:
    if args.kind is not None:
        return args.kind
    return "balance" if getattr(args, "fidelity", None) == "nxt" else "pid"


def _balance_design(args):
    from sim.balance import design_lqr, design_poles
    from sim.params import table1
    from sim.poles import parse_poles
    T = 0.01 if args.sample_time is None else args.sample_time
    if args.poles:
        return design_poles(table1(), parse_poles(args.poles), T, args.delay, allow_unstable=args.allow_unstable)
    weights = {}
    for item in args.weight:
        name, _, value = item.partition("=")
        try:
            weights[name.strip()] = float(value)
        except ValueError:
            raise SimError("weight", f"{item!r} is not STATE=NUMBER") from None
    return design_lqr(table1(), T, args.delay, weights, args.r)


def _print_balance(d) -> None:
    out = d.as_dict()
    print(f"balance controller ({d.method}) on the nxt model, T0 = {d.gains.sample_time} s, "
          f"delay {d.gains.delay * 1e3:g} ms")
    for k, v in d.gains.as_dict().items():
        print(f"  {k:12s} = {v:.6g}")
    print(f"  closed-loop |z| max {out['max_pole_magnitude']:.5f} (controller and estimator); stable: {d.stable}")


def _spec(args):
    from sim.design import PoleSpec
    from sim.poles import parse_poles
    if args.poles is None and (args.zeta is None or args.wn is None):
        raise SimError("poles", "give --poles, or both --zeta and --wn")
    return PoleSpec(poles=tuple(parse_poles(args.poles)) if args.poles else None, zeta=args.zeta, wn=args.wn,
                    extra=tuple(args.extra) if args.extra else None, allow_unstable=args.allow_unstable)


def _design(args):
    from sim.design import design_continuous, design_discrete
    from sim.params import model_preset
    model = model_preset(args.model)
    spec = _spec(args)
    if args.domain == "continuous":
        result = design_continuous(model, spec)
    else:
        result = design_discrete(model, spec, 0.1 if args.sample_time is None else args.sample_time,
                                 args.discretization)
    return result


def cmd_design(args) -> int:
    from sim.linear import predicted_metrics
    from sim.params import model_preset
    if _kind(args) == "balance":
        d = _balance_design(args)
        if args.json:
            print(json.dumps(d.as_dict()))
        else:
            _print_balance(d)
        return 0
    result = _design(args)
    out = result.as_dict()
    out["predicted"] = predicted_metrics(result, model_preset(args.model))
    if args.json:
        print(json.dumps(out))
        return 0
    gains = {k: out[k] for k in (("kp", "ki", "kd") if result.domain == "continuous" else ("q0", "q1", "q2", "gamma"))}
    print(f"{result.domain} PID on the {result.model} model"
          + (f", T0 = {result.sample_time} s ({result.discretization})" if result.sample_time else ""))
    for k, v in gains.items():
        print(f"  {k:6s} = {v:.6g}")
    print("  closed-loop poles: " + ", ".join(f"{p.real:.5g}{p.imag:+.5g}j" for p in result.closed_loop_poles))
    print(f"  stable: {result.stable}")
    for k, v in out["predicted"].items():
        print(f"  predicted {k}: {v}")
    return 0


def cmd_simulate(args) -> int:
    from sim.params import model_preset, table1
    from sim.plants import make_plant
    from sim.simulate import Disturbance, simulate_continuous, simulate_sampled
    if _kind(args) == "balance":
        return _simulate_balance(args)
    result = _design(args)
    model = model_preset(args.model)
    params = table1() if args.model == "table1" else None
    phi0 = math.radians(args.phi0_deg)
    if result.domain == "continuous":
        if args.fidelity == "nxt":
            raise SimError("fidelity", "the nxt plant is sampled: use --domain discrete")
        traj = simulate_continuous(args.fidelity, result.gains, args.duration, model=model, params=params,
                                   input_mode=args.input_mode or "v", phi0=phi0, u_limit=args.u_limit)
    else:
        plant = make_plant(args.fidelity, model=model, params=params, input_mode=args.input_mode)
        dist = Disturbance(args.push_at, args.push) if args.push else None
        traj = simulate_sampled(plant, result.gains, result.sample_time, args.duration, phi0=phi0,
                                u_limit=args.u_limit, disturbance=dist)
    if args.csv:
        import numpy as np
        np.savetxt(args.csv, np.column_stack([traj.t, traj.phi, traj.phi_dot, traj.theta, traj.theta_dot, traj.u]),
                   delimiter=",", header="t,phi,phi_dot,theta,theta_dot,u", comments="")
    if args.json:
        print(json.dumps({"design": result.as_dict(), "metrics": traj.metrics, "fell": traj.fell,
                          "fell_at": traj.fell_at}))
    else:
        print(f"{args.fidelity} plant, {result.domain} PID, phi0 = {args.phi0_deg} deg, {args.duration} s")
        for k, v in traj.metrics.items():
            print(f"  {k}: {v}")
    return 0


def _simulate_balance(args) -> int:
    import numpy as np

    from sim.balance import offset_tracking_alpha
    from sim.params import table1
    from sim.plants import NxtConfig, make_plant
    from sim.simulate import Disturbance, simulate_balance
    if args.fidelity != "nxt":
        raise SimError("fidelity", "the balancing controller drives motors in volts: use --fidelity nxt")
    if args.input_mode not in (None, "volts"):
        raise SimError("input_mode", "the balancing controller outputs volts")
    d = _balance_design(args)
    plant = make_plant("nxt", params=table1(), input_mode="volts",
                       nxt_config=NxtConfig(gyro_drift_alpha=offset_tracking_alpha(d.gains.sample_time)))
    dist = Disturbance(args.push_at, args.push) if args.push else None
    traj = simulate_balance(plant, d, args.duration, phi0=math.radians(args.phi0_deg), u_limit=args.u_limit,
                            disturbance=dist)
    settled = traj.t >= min(2.0, traj.t[-1])
    summary = {"fell": traj.fell, "fell_at": traj.fell_at,
               "max_abs_phi_deg_after_2s": float(np.degrees(np.max(np.abs(traj.phi[settled])))),
               "max_wheel_travel_m": float(np.max(np.abs(traj.theta)) * table1().R),
               "peak_abs_u_volts": float(np.max(np.abs(traj.sample_u))) if traj.sample_u is not None else None}
    if args.json:
        print(json.dumps({"design": d.as_dict(), "metrics": traj.metrics, **summary}))
        return 0
    _print_balance(d)
    print(f"nxt plant (volts), phi0 = {args.phi0_deg} deg, {args.duration} s"
          + (f", push {args.push:+g} rad/s at {args.push_at:g} s" if args.push else ""))
    for k, v in summary.items():
        print(f"  {k}: {v}")
    return 0


def cmd_robustness(args) -> int:
    from sim import robustness
    if args.kind != "balance":
        raise SimError("kind", "the robustness estimate runs the balancing controller (--kind balance)")
    d = _balance_design(args)
    r = robustness.estimate(d, runs=args.runs, duration=args.duration, seed=args.seed)
    if args.json:
        print(json.dumps({"design": d.as_dict(), "robustness": r.as_dict()}))
        return 0
    _print_balance(d)
    s = r.spread
    print(f"{r.runs} Monte Carlo runs x {r.duration:g} s on the nxt physics (battery {s.battery_mv[0]:g}-"
          f"{s.battery_mv[1]:g} mV, M and L +-{s.mass_and_length:.0%}, delay {s.delay_factor[0]:g}-"
          f"{s.delay_factor[1]:g} x, gyro offset +-{s.offset_error_counts:g} count, noise {s.noise_counts[0]:g}-"
          f"{s.noise_counts[1]:g} counts, start within +-{s.phi0_deg:g} deg):")
    print(f"  stayed up: {r.stayed_up:.1%}")
    print(f"  p95 max |phi| after 2 s: {r.p95_abs_phi_deg:.3f} deg;  p95 wheel travel: {r.p95_travel_m:.3f} m")
    return 0


def cmd_reproduce(args) -> int:
    import time

    from service.reproduction import reproduce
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
    from service.foxglove_layout import layout_json
    text = layout_json()
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
        print(f"wrote {args.out}: import it in Foxglove (Layouts > Import from file)")
    else:
        sys.stdout.write(text)
    return 0


def cmd_serve(args) -> int:
    from service.app import run_server
    return run_server(args)


def _open_backend(args):
    if args.emulated:
        from nxt_link.emulator import EmulatedBrick
        from nxt_link.usb_backend import EmulatedUsbBackend
        return EmulatedUsbBackend([EmulatedBrick()])
    return None


def cmd_nxt_info(args) -> int:
    from nxt_link.brick import Brick
    from nxt_link.errors import NxtError
    from nxt_link.transport import UsbTransport, find_bricks
    backend = _open_backend(args)
    try:
        devices = find_bricks(backend)
    except (NxtError, OSError) as exc:  # no libusb on this machine, permissions
        print(f"nxt-balance: error: USB unavailable: {exc}", file=sys.stderr)
        return 2
    print(f"{len(devices)} brick(s) found" + (" (emulated)" if args.emulated else ""))
    if not devices:
        return 1
    try:
        with Brick(UsbTransport(backend, serial=args.serial)) as brick:
            info = brick.handshake()
    except NxtError as exc:
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
        return 2
    print(f"  name {info.device.name}, address {info.device.address}")
    print(f"  firmware {info.firmware.firmware[0]}.{info.firmware.firmware[1]:02d}, "
          f"protocol {info.firmware.protocol[0]}.{info.firmware.protocol[1]}")
    print(f"  battery {info.battery_mv} mV, sleep limit {info.sleep_limit_ms} ms")
    return 0


def cmd_nxt_gyro(args) -> int:
    import time

    from nxt_link.brick import Brick
    from nxt_link.errors import NxtError
    from nxt_link.gyro import GyroRate, calibrate
    from nxt_link.transport import UsbTransport
    try:
        with Brick(UsbTransport(_open_backend(args), serial=args.serial)) as brick:
            time.sleep(0.1)
            cal = calibrate(brick.gyro_raw, samples=25)
            print(f"calibrated: offset {cal.offset:.2f} counts, noise {cal.noise:.2f} counts")
            rate = GyroRate(cal)
            for _ in range(args.count):
                raw = brick.gyro_raw()
                print(f"raw {raw:4d}  rate {math.degrees(rate(raw)):8.2f} deg/s", flush=True)
                time.sleep(args.interval)
    except NxtError as exc:
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
        return 2
    return 0


def build_parser() -> argparse.ArgumentParser:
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
    serve.add_argument("--no-shadow", dest="shadow", action="store_false", default=None,
                       help="do not step the design model beside each run (the dashboard's dashed series)")
    serve.add_argument("--fault", action="append", default=[], metavar="NAME=VALUE",
                       help="emulated plant: inject a fault into the brick, e.g. latency=0.004, unplug_at=5 (s after "
                            "the run starts), unplug_after=2000 (telegrams), drop_next_replies=3, "
                            "corrupt_next_replies=1, wrong_status_next=32, drop_reply_every=50 (repeatable; also "
                            "PUT /api/plant/faults)")
    serve.set_defaults(func=cmd_serve)

    fl = sub.add_parser("foxglove-layout", help="print (or --out write) the Foxglove layout for live and recorded runs")
    fl.add_argument("--out", help="file to write (default: standard output)")
    fl.set_defaults(func=cmd_foxglove_layout)

    design = sub.add_parser("design", help="PID by pole placement")
    _add_design_args(design)
    design.add_argument("--json", action="store_true", help="print one JSON object")
    design.set_defaults(func=cmd_design)

    simulate = sub.add_parser("simulate", help="design, then simulate the closed loop")
    _add_design_args(simulate)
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
    _add_design_args(robust)
    robust.add_argument("--runs", type=int, default=1000)
    robust.add_argument("--duration", type=float, default=30.0, help="s per run")
    robust.add_argument("--seed", type=int, default=0)
    robust.add_argument("--json", action="store_true")
    robust.set_defaults(func=cmd_robustness, kind="balance")

    nxt = sub.add_parser("nxt", help="talk to an NXT brick over USB")
    nxt_sub = nxt.add_subparsers(dest="nxt_command", required=True)
    for name, func, text in (("info", cmd_nxt_info, "bricks found, firmware, battery"),
                             ("gyro", cmd_nxt_gyro, "calibrate, then stream gyro readings")):
        sp = nxt_sub.add_parser(name, help=text)
        sp.add_argument("--emulated", action="store_true", help="use an emulated brick behind the pyusb backend")
        sp.add_argument("--serial", help="choose a brick by its Bluetooth address")
        if name == "gyro":
            sp.add_argument("--count", type=int, default=20)
            sp.add_argument("--interval", type=float, default=0.05, help="s between readings")
        sp.set_defaults(func=func)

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


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_pole_values(list(sys.argv[1:] if argv is None else argv)))
    try:
        return args.func(args)
    except SimError as exc:
        print(f"nxt-balance: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
