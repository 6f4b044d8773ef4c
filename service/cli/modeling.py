"""`nxt-balance design`, `simulate` and `robustness`: the service's own modeling code (sim's law registry
and service/domain/modeling.py), on the simulated plant the options name."""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from sim.control.poles import parse_poles
from sim.errors import SimError
from sim.kinds.control_law import DesignSpec, LoopContext
from sim.kinds.law_registry import default_kind, kind_of
from sim.kinds.law_registry import design as design_law
from sim.physics.params import parse_robot
from sim.physics.profile import RobotProfile
from sim.studies.robustness import SPREAD_FIELDS, Spread
from sim.studies.simulate import Disturbance, simulate_continuous

from ..domain.modeling import robustness as robustness_estimate
from ..hardware import PlantConfig


def add_design_args(p: argparse.ArgumentParser) -> None:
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
    p.add_argument("--robot", action="append", default=[], metavar="NAME=VALUE",
                   help="a physical parameter of the robot that differs from the defaults (Table 1 and the measured "
                        "gearbox), e.g. gap_deg=0, coulomb=0.02 (repeatable)")
    b = p.add_argument_group("balance controller (--kind balance)")
    b.add_argument("--delay", type=float, default=0.003, help="s from reading the sensors to the motors (0.003)")
    b.add_argument("--weight", action="append", default=[], metavar="STATE=VALUE",
                   help="LQR weight of a state: phi, phi_dot, theta, theta_dot, theta_integral (repeatable)")
    b.add_argument("--r", type=float, default=None,
                   help="LQR weight of u^2, 1/V^2 (default: the default design's, 890 under the gearbox part, 2000 "
                        "without it)")
    b.add_argument("--no-gearbox", dest="gearbox", action="store_false",
                   help="the linear law alone, without the part for gear play and dry friction")


def _kind(args: argparse.Namespace) -> str:
    """The kind asked for, or the default kind of the plant simulated (the registry's policy)."""
    if args.kind is not None:
        return str(args.kind)
    fidelity = getattr(args, "fidelity", None) or "full"
    return default_kind(PlantConfig(kind="sim", fidelity=fidelity, model="table1").loop_context()).kind


def _weights(items: list[str]) -> dict[str, float]:
    weights = {}
    for item in items:
        name, _, value = item.partition("=")
        try:
            weights[name.strip()] = float(value)
        except ValueError:
            raise SimError("weight", f"{item!r} is not STATE=NUMBER") from None
    return weights


def spec_of(args: argparse.Namespace) -> DesignSpec:
    return DesignSpec(kind=_kind(args), domain=args.domain, model=args.model, sample_time=args.sample_time,
                      discretization=args.discretization,
                      poles=tuple(parse_poles(args.poles)) if args.poles else None, zeta=args.zeta, wn=args.wn,
                      extra=tuple(args.extra) if args.extra else None, allow_unstable=args.allow_unstable,
                      delay=args.delay, weights=_weights(args.weight), r=args.r, gearbox=args.gearbox)


def context_of(args: argparse.Namespace, fidelity: str | None = None) -> LoopContext:
    """The simulated plant the command runs on (the fidelity given, or the options')."""
    fid = fidelity or getattr(args, "fidelity", None) or "full"
    robot = PlantConfig.profile_for(RobotProfile(), parse_robot(getattr(args, "robot", [])), args.model)
    plant = PlantConfig(kind="sim", fidelity=fid, model=args.model, input_mode=getattr(args, "input_mode", None),
                        profile=robot)
    plant.validate()
    return plant.loop_context()


def _print_law(out: dict[str, Any]) -> None:
    if out.get("domain") in ("continuous", "discrete"):
        names = ("kp", "ki", "kd") if out["domain"] == "continuous" else ("q0", "q1", "q2", "gamma")
        print(f"{out['domain']} PID on the {out['model']} model"
              + (f", T0 = {out['sample_time']} s ({out['discretization']})" if out.get("sample_time") else ""))
        for k in names:
            print(f"  {k:6s} = {out[k]:.6g}")
        print("  closed-loop poles: " + ", ".join(f"{re:.5g}{im:+.5g}j" for re, im in out["closed_loop_poles"]))
        print(f"  stable: {out['stable']}")
        for k, v in (out.get("predicted") or {}).items():
            print(f"  predicted {k}: {v}")
        return
    print(f"{out['kind']} controller ({out.get('method')}) on the nxt model, T0 = {out['sample_time']} s, "
          f"delay {out['delay'] * 1e3:g} ms")
    for k in ("k_phi", "k_phi_dot", "k_theta", "k_theta_dot", "k_i", "k_u1", "k_u2"):
        if k in out:
            print(f"  {k:12s} = {out[k]:.6g}")
    print(f"  closed-loop |z| max {out['max_pole_magnitude']:.5f} (controller and estimator); stable: {out['stable']}")
    gb = out.get("gearbox")
    if gb:
        print(f"  gearbox part: play and Coulomb friction searched from {gb['search_start']['gap_deg']:g} deg and "
              f"{gb['search_start']['coulomb']:g} N m; gap crossings at most {gb['catch_up_volts']:g} V")


def cmd_design(args: argparse.Namespace) -> int:
    # a law is designed on the model the options name (the PID's reduced model needs no more; the balancer
    # reads the physical parameters)
    out, _law = design_law(spec_of(args), context_of(args, "reduced"))
    if args.json:
        print(json.dumps(out))
    else:
        _print_law(out)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    spec = spec_of(args)
    ctx = context_of(args)
    out, law = design_law(spec, ctx)
    if law is not None:
        law.check_plant(ctx)                       # the balancer needs motors: --fidelity nxt
        if law.outputs_volts and args.input_mode not in (None, "volts"):
            raise SimError("input_mode", f"the {law.kind} controller outputs volts")
    phi0 = math.radians(args.phi0_deg)
    if law is None:                                # a continuous PID on the continuous plant
        if args.fidelity == "nxt":
            raise SimError("fidelity", "the nxt plant is sampled: use --domain discrete")
        from sim.control.design import PoleSpec, design_continuous
        gains = design_continuous(ctx.model, PoleSpec(poles=spec.poles, zeta=spec.zeta, wn=spec.wn,
                                                      extra=spec.extra, allow_unstable=spec.allow_unstable)).gains
        traj = simulate_continuous(args.fidelity, gains, args.duration, model=ctx.model, params=ctx.params,
                                   input_mode=args.input_mode or "v", phi0=phi0, u_limit=args.u_limit)
    else:
        dist = Disturbance(args.push_at, args.push) if args.push else None
        traj = law.predict(ctx, args.duration, phi0=phi0, u_limit=args.u_limit, disturbance=dist)
    if args.csv:
        np.savetxt(args.csv, np.column_stack([traj.t, traj.phi, traj.phi_dot, traj.theta, traj.theta_dot, traj.u]),
                   delimiter=",", header="t,phi,phi_dot,theta,theta_dot,u", comments="")
    settled = traj.t >= min(2.0, traj.t[-1])
    summary = {"fell": traj.fell, "fell_at": traj.fell_at,
               "max_abs_phi_deg_after_2s": float(np.degrees(np.max(np.abs(traj.phi[settled])))),
               "max_wheel_travel_m": float(np.max(np.abs(traj.theta)) * (ctx.params.R if ctx.params else math.nan)),
               "peak_abs_u": float(np.max(np.abs(traj.u)))}
    if args.json:
        print(json.dumps({"design": out, "metrics": traj.metrics, **summary}))
        return 0
    _print_law(out)
    print(f"{args.fidelity} plant, phi0 = {args.phi0_deg} deg, {args.duration} s"
          + (f", push {args.push:+g} rad/s at {args.push_at:g} s" if args.push else ""))
    for k, v in {**traj.metrics, **summary}.items():
        print(f"  {k}: {v}")
    return 0


def cmd_robustness(args: argparse.Namespace) -> int:
    if not kind_of(_kind(args)).estimates_robustness:
        raise SimError("kind", f"the robustness estimate runs the balancing controller (--kind balance), "
                               f"not the {_kind(args)}")
    ctx = context_of(args, "nxt")
    _out, law = design_law(spec_of(args), ctx)
    assert law is not None
    cluster = _cluster(args)
    t0 = time.perf_counter()
    spread = Spread.parse(args.spread)
    if cluster is None:
        result = robustness_estimate(law, ctx, args.runs, args.duration, args.seed, spread)
        where = "here (numba's threads, every core)"
    else:
        from sim.studies import robustness as mc
        with cluster:
            cluster.warm()
            t0 = time.perf_counter()
            design = law.balance                          # type: ignore[attr-defined]
            estimated = mc.estimate(design, args.runs, args.duration, spread, args.seed, ctx.params,
                                    runner=cluster.runner(design, args.duration, spread, ctx.params))
            where = f"on {cluster.workers()} Dask worker(s) of {cluster.address}"
        result = {"design": law.describe(), "robustness": estimated.as_dict()}
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({**result, "seconds": seconds}))
        return 0
    _print_law(result["design"])
    _print_robustness(result["robustness"])
    print(f"  computed in {seconds:.2f} s {where}")
    return 0


def _print_robustness(r: dict[str, Any]) -> None:
    s = r["spread"]
    print(f"{r['runs']} Monte Carlo runs x {r['duration']:g} s on the nxt physics (battery {s['battery_mv'][0]:g}-"
          f"{s['battery_mv'][1]:g} mV, M and L +-{s['mass_and_length']:.0%}, gear play {s['gap_deg'][0]:g}-"
          f"{s['gap_deg'][1]:g} deg, Coulomb {s['coulomb'][0]:g}-{s['coulomb'][1]:g} N m, static "
          f"{s['static'][0]:g}-{s['static'][1]:g} x Coulomb, delay {s['delay_factor'][0]:g}-"
          f"{s['delay_factor'][1]:g} x, gyro offset +-{s['offset_error_counts']:g} count, noise "
          f"{s['noise_counts'][0]:g}-{s['noise_counts'][1]:g} counts, start within +-{s['phi0_deg']:g} deg):")
    print(f"  stayed up: {r['stayed_up']:.1%}")
    print(f"  of those, 95 % keep (after 2 s): p95 |phi| <= {r['p95_abs_phi_deg']:.3f} deg (median robot "
          f"{r['median_abs_phi_deg']:.3f}), max |phi| <= {r['p95_max_abs_phi_deg']:.3f} deg, wheel travel <= "
          f"{r['p95_travel_m']:.3f} m, p99 |volts| <= {r['p99_abs_volts']:.2f} V (median robot "
          f"{r['median_p99_volts']:.2f} V)")
    if r.get("regions"):
        print(region_table(r["regions"]))
    found = r.get("gearbox_found")
    if found:
        print(f"  the balancer's search for the play and friction: off by {found['gap_error_deg_median']:.2f} deg "
              f"(median; p95 {found['gap_error_deg_p95']:.2f}) and {found['coulomb_error_median'] * 1e3:.1f} mN m "
              f"(p95 {found['coulomb_error_p95'] * 1e3:.1f})")


def region_table(regions: list[dict[str, Any]]) -> str:
    """The estimate per region of play (rows) x Coulomb friction (columns): % up, the 95th percentile robot's p95
    |phi| (deg) and the median robot's p99 |V|, each cell over its own robots."""
    gaps = sorted({tuple(c["gap_deg"]) for c in regions})
    frictions = sorted({tuple(c["coulomb"]) for c in regions})
    cells = {(tuple(c["gap_deg"]), tuple(c["coulomb"])): c for c in regions}
    width = 22
    lines = ["  by region: % up / p95 |phi| deg (95th percentile robot) / p99 |V| (median robot), robots",
             "  play \\ Coulomb N m".ljust(16) + "".join(f"{lo:.4g}-{hi:.4g}".rjust(width) for lo, hi in frictions)]
    for g in gaps:
        row = f"  {g[0]:g}-{g[1]:g} deg".ljust(16)
        for f in frictions:
            c = cells.get((g, f))
            if c is None or not c["runs"]:
                row += "-".rjust(width)
            else:
                p95 = "-" if c["p95_abs_phi_deg"] is None or not math.isfinite(c["p95_abs_phi_deg"]) \
                    else f"{c['p95_abs_phi_deg']:.2f}"
                v = "-" if c["median_p99_volts"] is None or not math.isfinite(c["median_p99_volts"]) \
                    else f"{c['median_p99_volts']:.2f}"
                row += f"{100 * c['stayed_up']:.0f}% {p95} {v} ({c['runs']})".rjust(width)
        lines.append(row)
    return "\n".join(lines)


def add_spread_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spread", action="append", default=[], metavar="NAME=LO,HI",
                        help="a spread entry that differs from the default (repeatable): " + ", ".join(
                            f"{name} ({unit})" for name, (_what, unit, *_rest) in SPREAD_FIELDS.items())
                        + "; e.g. --spread gap_deg=0,6 --spread coulomb=0,0.025")


def _cluster(args: argparse.Namespace) -> Any:
    """--dask ADDRESS: that scheduler's workers; --dask local (the default for tune): a LocalCluster here."""
    from ..domain.cluster import Cluster
    if args.dask in (None, "none"):
        return None
    if args.dask == "local":
        return Cluster.local(args.workers)
    return Cluster.connect(args.dask)


def cmd_tune(args: argparse.Namespace) -> int:
    """Search the balancer's LQR weights and T0 for the lowest robust cost on the robot profile's spread."""
    from sim.errors import ParameterError
    from sim.physics.profile import profile_from_arguments
    from sim.studies.autotune import CostWeights, SearchSpace, TuneSettings, tune
    from sim.studies.robustness import chunks

    from .tune_progress import TuneProgressBar
    profile = profile_from_arguments(args.robot)
    p = profile.params()
    cost: dict[str, float] = {}
    for item in args.cost:
        name, _, value = item.partition("=")
        if name not in CostWeights.__dataclass_fields__:
            raise ParameterError("cost", f"the cost's weights are {', '.join(CostWeights.__dataclass_fields__)}; "
                                         f"got {name!r}")
        try:
            cost[name] = float(value)
        except ValueError:
            raise ParameterError(f"cost.{name}", f"must be a number; got {value!r}") from None
    space = SearchSpace() if not args.sample_times else SearchSpace(
        sample_times=tuple(float(t) for t in args.sample_times.split(",")))
    settings = TuneSettings(args.candidates, args.runs, args.duration, args.seed, args.batch, args.delay,
                            CostWeights(**cost), space, Spread.parse(args.spread)).checked()
    settings = settings.for_profile(profile)
    n_chunks = len(chunks(settings.runs, settings.seed))
    bar = TuneProgressBar(settings.candidates, n_chunks, disable=args.json)
    cluster = _cluster(args)
    try:
        if cluster is not None:
            cluster.warm()
            evaluate = cluster.estimator(settings.runs, settings.duration, settings.spread, settings.seed, p,
                                         bar.chunk)
        else:
            from sim.studies.robustness import estimate

            def evaluate(designs: list[Any]) -> list[Any]:
                out = []
                for d in designs:
                    out.append(estimate(d, settings.runs, settings.duration, settings.spread, settings.seed, p))
                    bar.chunk(len(out) * n_chunks, 0)
                return out
        result = tune(p, settings, evaluate, bar.batch)
    finally:
        bar.close()
        if cluster is not None:
            cluster.close()
    out = result.as_dict(best=args.best)
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1))
    if args.json:
        print(json.dumps({k: v for k, v in out.items() if k != "candidates"}))
        return 0
    _print_tune(out, args.best)
    return 0


def _print_tune(out: dict[str, Any], best: int) -> None:
    s = out["settings"]
    w = s["cost"]
    print(f"{out['evaluated']} candidates x {s['runs']} robots x {s['duration']:g} s; cost = {w['fell']:g} x fell + "
          f"{w['p95_phi_deg']:g} x p95|phi| (deg) + {w['p99_volts']:g} x p99|V| (V) + {w['travel_m']:g} x travel (m)")

    def line(c: dict[str, Any]) -> str:
        f = c["figures"] or {}
        weights = ", ".join(f"{k} {v:.3g}" for k, v in c["weights"].items())
        return (f"  #{c['number']:<4d} cost {c['cost']:.3f}: fell {f.get('fell', 0):.1%}, p95|phi| "
                f"{f.get('p95_abs_phi_deg', 0):.3f} deg, p99|V| {f.get('p99_abs_volts', 0):.2f} V, travel "
                f"{f.get('p95_travel_m', 0) * 100:.1f} cm | T0 {c['sample_time'] * 1e3:g} ms, r {c['r']:.3g}, {weights}"
                + (" [Pareto]" if c["pareto"] else ""))
    if out["baseline"] is not None:
        print("the default design (candidate 0):")
        print(line(out["baseline"]))
    print(f"the best {min(best, len(out['best']))}:")
    for c in out["best"]:
        print(line(c))
    print(f"Pareto front: {len(out['pareto'])} candidates (fell, p95|phi|, p99|V|, travel)")
