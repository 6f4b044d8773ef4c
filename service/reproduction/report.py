"""Write the reproduction: report.md, report.json and the figures."""
from __future__ import annotations

import json
from pathlib import Path

from . import figures
from .numbers import Report, build_report, fmt, jsonable


def write_markdown(rep: Report, path: Path) -> None:
    lines = ["# nxt-balance: reproduction of Patete, Aguirre & Sanchez", "",
             "Every printed number, recomputed from first principles. `published` = the reduced model as "
             "printed in (42); `table1` = the physics of Table 1 (g = 9.81). T0 = 0.1 s.", "",
             "## Numbers", "", "| quantity | eq. | paper | computed | agrees | explanation |",
             "|---|---|---|---|---|---|"]
    for r in rep.rows:
        lines.append(f"| {r.quantity} | {r.equation} | {fmt(r.paper)} | {fmt(r.computed)} | "
                     f"{'yes' if r.agrees else 'NO'} | {r.explanation} |")
    lines += ["", "## Published gains against the models they are meant for", "",
              "| gains | model | stable | worst pole |", "|---|---|---|---|"]
    for s in rep.stability:
        worst = s.get("max_pole_magnitude", s.get("max_real_part"))
        worst_s = "" if worst is None else (f"|z| = {worst:.4f}" if "max_pole_magnitude" in s else f"Re = {worst:.4f}")
        if "fell_at" in s:
            worst_s = f"fell at {s['fell_at']:.2f} s" if s["fell_at"] is not None else "stays up"
        lines.append(f"| {s['gains']} | {s['model']} | {'yes' if s['stable'] else 'NO'} | {worst_s} |")
    lines += ["", "The paper's discrete gains place the intended poles only on its own discretization "
              "(Gamma = Phi B T0). On the exact ZOH model that (37) claims to be, and on the sampled "
              "nonlinear plant, the same gains are unstable: the robot result of section 4 cannot come "
              "from this model and these gains as printed.", "",
              "## Controllability experiments (section 4: smaller wheels, longer body)", "",
              "| case | R | L | det Psi | nominal gains stable | caught up to (deg, |u|<=9) |",
              "|---|---|---|---|---|---|"]
    for c in rep.sweeps["controllability_cases"]:
        lines.append(f"| {c['case']} | {c['R']:.3f} | {c['L']:.3f} | {c['det_psi']:.4f} | "
                     f"{'yes' if c['stable_nominal_gains'] else 'NO'} | {c['caught_up_to_deg_9V']:.2f} |")
    lines += ["", "## How the controller output reaches the plant", "",
              "The design treats the output as v, the wheel acceleration (rad/s^2). `full`/`v` maps it "
              "through (24) (what the paper simulates); `full`/`u` applies it as the force of (15) "
              "(1 V = 1 N m, the paper's equation read literally); `nxt`/`volts` sends it to the motors as "
              "volts (what the paper did on the robot); `nxt`/`v` turns v into volts through the motor model.", "",
              "| T0 | fidelity | input | limit | fell | settling (s) | peak abs u | max abs phi (deg) |",
              "|---|---|---|---|---|---|---|---|"]
    for m in rep.input_modes:
        st = "-" if m["settling_time"] is None else f"{m['settling_time']:.2f}"
        fell = f"yes at {m['fell_at']:.2f} s" if m["fell"] else "no"
        lines.append(f"| {m['sample_time']} | {m['fidelity']} | {m['input_mode']} | {m['u_limit'] or '-'} | "
                     f"{fell} | {st} | "
                     f"{m['peak_abs_u']:.2f} | {m['max_abs_phi_deg']:.2f} |")
    lines += ["", "Reading: v mapped through (24) behaves like the reduced model (the decoupling is exact). "
              "Sent as a force or as volts, the output has the wrong units and scale for the plant: the "
              "loop the poles were placed for does not exist, and at T0 = 0.1 s the robot falls. The NXT "
              "motor is close to a velocity source (mechanical time constant ~25 ms), so a voltage held for "
              "0.1 s does not hold an acceleration; at T0 = 0.01 s the v-through-motor-model mode balances.", "",
              "## The paper's controller on the robot", "",
              "The `nxt` physics (two DC motors, quantized gyro and tacho, 3 ms link delay, T0 = 10 ms), 60 s from "
              "a 2 deg lean with a 0.3 rad/s push at 30 s. The paper's PID acts on phi alone: the wheels run away "
              "until the motors saturate. The balancing controller (docs/balance.md) feeds back the wheels too. "
              "Each on the ideal gearbox the design model assumes and on the robot as it is (4 deg of gear play, "
              "dry friction, battery sag: docs/physics.md): there the linear law keeps a limit cycle (the gears "
              "cross the play blind and without torque), which the balancer's gearbox part (docs/balance.md, "
              "section 6) removes.", "",
              "| controller | gearbox | falls at | p95 abs(phi) 2-30 s (deg) | p99 abs(volts) | max wheel travel (m) "
              "| stays up 30 s | over |",
              "|---|---|---|---|---|---|---|---|",
              *[_robot_row(r) for r in rep.on_the_robot],
              "",
              "## Region of attraction", "",
              f"Exact-ZOH design on the full model, phi_dot0 = 0: caught up to "
              f"{rep.sweeps.get('roa_max_abs_phi0_deg_nolimit', float('nan')):.2f} deg without a limit, "
              f"{rep.sweeps.get('roa_max_abs_phi0_deg_9V', float('nan')):.2f} deg with |u| <= 9.", "",
              "## Figures", ""]
    lines += [f"![{f}]({f})" for f in rep.figures]
    path.write_text("\n".join(lines) + "\n")


def _robot_row(r: dict) -> str:
    fell = "-" if r["fell_at"] is None else f"{r['fell_at']:.2f} s"
    phi = "-" if r["p95_abs_phi_deg"] is None else f"{r['p95_abs_phi_deg']:.3f}"
    volts = "-" if r["p99_abs_volts"] is None else f"{r['p99_abs_volts']:.2f} V"
    up = "not run" if r["stayed_up_30s"] is None else f"{r['stayed_up_30s']:.0%}"
    return (f"| {r['controller']} | {r['gearbox']} | {fell} | {phi} | {volts} | {r['max_wheel_travel_m']:.3f} | "
            f"{up} | {r['over'] or '-'} |")


def reproduce(out_dir: str | Path, with_figures: bool = True) -> Report:
    """Recompute everything and write it to ``out_dir``; figures need matplotlib (the `reproduce` extra)."""
    if with_figures and not figures.available():
        raise RuntimeError(figures.MISSING)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rep = build_report()
    rep.figures = figures.render_figures(rep, out) if with_figures else []
    write_markdown(rep, out / "report.md")
    (out / "report.json").write_text(json.dumps({
        "rows": [r.as_dict() for r in rep.rows],
        "stability": jsonable(rep.stability),
        "sweeps": jsonable(rep.sweeps),
        "input_modes": jsonable(rep.input_modes),
        "on_the_robot": jsonable(rep.on_the_robot),
        "figures": rep.figures,
    }, indent=2))
    return rep
