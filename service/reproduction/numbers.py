"""Every number the paper prints, recomputed from first principles, each mismatch explained.

``build_report()`` is pure computation over sim/; report.py writes it out and
figures.py draws it.
"""
from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.control.design import (
    PoleSpec,
    closed_loop_poles_continuous,
    closed_loop_poles_discrete,
    design_continuous,
    design_discrete,
    solve_discrete_gains,
)
from sim.control.gains import ContinuousGains, DiscreteGains
from sim.control.poles import is_stable, s_to_z
from sim.models.chain import controllability_determinant, controllability_determinant_no_jphi
from sim.models.discretize import discretize, zoh_scipy
from sim.physics.params import linear_model_from_params, model_preset, table1
from sim.physics.plants import make_plant
from sim.studies.batch import region_of_attraction, simulate_batch
from sim.studies.linear import continuous_response, discrete_response, predicted_metrics
from sim.studies.simulate import simulate_sampled

T0 = 0.1
PHI0 = math.radians(0.6)            # the paper's initial lean, 0.6 deg
PAPER_CONT = ContinuousGains(kp=-740.884, ki=-80.6705, kd=-1490.04)          # (52)-(54) as printed
PAPER_CONT_SWAPPED = ContinuousGains(kp=-740.884, ki=-1490.04, kd=-80.6705)  # ki/kd exchanged
PAPER_DISC = DiscreteGains(q0=-486.915, q1=649.912, q2=-178.832, gamma=-0.040042)  # (64)-(67)
PAPER_Z_POLES = [0.6588 + 0.2432j, 0.6588 - 0.2432j, 0.13534, 0.6]          # (63)
PAPER_S_POLES = [-3.54 + 3.536j, -3.54 - 3.536j]                             # (44)
U_LIMIT = 9.0


@dataclass
class Row:
    quantity: str
    equation: str
    paper: object
    computed: object
    agrees: bool
    explanation: str = ""

    def as_dict(self) -> dict:
        return {"quantity": self.quantity, "equation": self.equation, "paper": jsonable(self.paper),
                "computed": jsonable(self.computed), "agrees": bool(self.agrees), "explanation": self.explanation}


@dataclass
class Report:
    rows: list[Row] = field(default_factory=list)
    stability: list[dict] = field(default_factory=list)
    sweeps: dict = field(default_factory=dict)
    figures: list[str] = field(default_factory=list)
    input_modes: list[dict] = field(default_factory=list)
    on_the_robot: list[dict] = field(default_factory=list)
    figures_data: dict[str, Any] = field(default_factory=dict)

    def add(self, *args, **kwargs) -> None:
        self.rows.append(Row(*args, **kwargs))


def _close(a: float, b: float, rel: float = 5e-3, abs_: float = 0.0) -> bool:
    return abs(a - b) <= max(rel * max(abs(a), abs(b)), abs_)


def jsonable(v):
    if isinstance(v, complex):
        return [v.real, v.imag]
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    return v


def fmt(v) -> str:
    if isinstance(v, complex):
        return f"{v.real:.4g}{v.imag:+.4g}j"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(fmt(x) for x in v) + "]"
    return str(v)


# --------------------------------------------------------------------------- the numbers
def build_report() -> Report:
    rep = Report()
    p = table1()
    pub = model_preset("published")
    t1 = linear_model_from_params(p)
    d = p.derived()

    # Table 1 -----------------------------------------------------------------
    rep.add("L = H/2 (m)", "Table 1", "H/2", d["L"], True)
    rep.add("Jphi = M L^2/3 (kg m^2)", "Table 1", "M L^2/3", d["Jphi"], True)
    rep.add("wheel inertia (kg m^2)", "Table 1", f"M R^2/2 = {d['Jw_as_printed_M_R2_over_2']:.3g}", d["Jw"], False,
            "Table 1 writes M R^2/2 with the body mass M; a wheel's inertia is m R^2/2 with its own mass "
            "m = 0.03 kg (as in NXTway-GS). It only enters the full model's wheel term.")

    # Linearization -----------------------------------------------------------
    implied_ratio = pub.a21 / -pub.b2
    implied_g = implied_ratio * p.R
    implied_L = 0.75 / (-pub.b2 / p.R)            # with Jphi = M L^2/3: M L/(4/3 M L^2) = 3/(4L)
    why_lin = (f"Table 1 gives A21 = {t1.a21:.4f}, B2 = {t1.b2:.6f}. The printed pair has A21/|B2| = "
               f"{implied_ratio:.3f} = g/R, i.e. g = {implied_g:.4f} m/s^2 (9.8, not Table 1's 9.81), and "
               f"M L/(M L^2 + Jphi) = {-pub.b2 / p.R:.4f} 1/m instead of {-t1.b2 / p.R:.4f}: with Jphi = M L^2/3 "
               f"that is L = {implied_L:.4f} m, not H/2 = {p.L:.3f} m. The printed model was not computed from "
               "Table 1 as printed; the `published` preset keeps it for reproducing the design steps.")
    rep.add("A21 (1/s^2)", "(30), (42)", pub.a21, t1.a21, _close(pub.a21, t1.a21), why_lin)
    rep.add("B2", "(30), (42)", pub.b2, t1.b2, _close(pub.b2, t1.b2), "see A21")
    rep.add("G(s) (published model)", "(41)-(42)", "-0.335562/(s^2 - 82.2128)",
            f"{pub.b2:g}/(s^2 - {pub.a21:g})", True, "C (sI - A)^-1 B of (30) with the printed A21, B2")

    # Discretization ------------------------------------------------------------
    z = discretize(pub, T0, "zoh")
    zs = zoh_scipy(pub, T0)
    pg = discretize(pub, T0, "paper")
    assert np.allclose(z.Phi, zs.Phi) and np.allclose(z.Gamma, zs.Gamma)
    for (i, j), val in {(0, 0): 1.440, (0, 1): 0.114, (1, 0): 9.395, (1, 1): 1.440}.items():
        rep.add(f"Phi[{i + 1},{j + 1}]", "(34), (37)", val, float(z.Phi[i, j]), _close(val, z.Phi[i, j], 3e-3),
                "exact e^(A T0) of the published model; closed form (34) equals scipy's expm")
    why_gamma = ("The printed Gamma is not the ZOH integral (33)/(35): it equals Phi B T0 "
                 f"= [{pg.Gamma[0, 0]:.5f}, {pg.Gamma[1, 0]:.5f}] (the integral replaced by its right-end "
                 "rectangle). The exact (35) gives the computed value. Everything the paper designs "
                 "after (37) uses the printed Gamma.")
    rep.add("Gamma[1]", "(35), (37)", -0.0038, float(z.Gamma[0, 0]), False, why_gamma)
    rep.add("Gamma[2]", "(35), (37)", -0.0483, float(z.Gamma[1, 0]), False, why_gamma)
    rep.add("Gamma (as the paper computed it: Phi B T0)", "(37)", [-0.0038, -0.0483],
            [float(pg.Gamma[0, 0]), float(pg.Gamma[1, 0])], True, "reproduces the printed Gamma")
    zn, zd = z.transfer_function()
    pn, _ = pg.transfer_function()
    rep.add("G(z) numerator [z^1, z^0]", "(57)-(58)", [-0.0038, 8.674e-19], [float(zn[0]), float(zn[1])], False,
            "Exact ZOH gives -0.001796 (z + 1). With Gamma = Phi B T0 the z^0 term is exactly zero "
            f"(computed {pn[1]:.3g}); the printed 8.674e-19 is that zero plus float round-off.")
    rep.add("G(z) denominator [z^2, z^1, z^0]", "(58)", [1, -2.88, 1], [float(c) for c in zd],
            _close(-2.88, zd[1], 1e-3), "det Phi = 1 (no damping); trace = 2 cosh(sqrt(A21) T0)")

    # Controllability -------------------------------------------------------------
    rep.add("det Psi (published model)", "(39)", "-(MLR/(ML^2+Jphi))^2", controllability_determinant(pub), True,
            "= -B2^2; the paper prints only the formula")
    rep.add("det Psi (Table 1)", "(39)", "-(MLR/(ML^2+Jphi))^2", controllability_determinant(t1), True, "= -B2^2")
    rep.add("det Psi with Jphi neglected (Table 1)", "(40)", "-(R/L)^2", controllability_determinant_no_jphi(p), True,
            "Neglecting Jphi = M L^2/3 is not small: it is a third of M L^2, so (40) overstates |det| by "
            "(4/3)^2 = 1.78; the trend with R and L is the same, since det = -(3R/(4L))^2 exactly.")

    # Continuous design -------------------------------------------------------------
    cont = design_continuous(pub, PoleSpec(zeta=0.707, wn=5.0))
    s_pair = cont.desired_poles[0]
    rep.add("s1,2", "(44)", PAPER_S_POLES[0], s_pair, _close(abs(PAPER_S_POLES[0]), abs(s_pair), 2e-3),
            "-zeta wn +- j wn sqrt(1 - zeta^2) with zeta = 0.707, wn = 5; the paper rounds 3.535 to 3.54")
    wn_back = abs(PAPER_S_POLES[0])
    rep.add("zeta, wn from (44)", "(45)-(46)", [0.707, 5.0], [-PAPER_S_POLES[0].real / wn_back, wn_back], True)
    ts_formula = 4 / (0.707 * 5)
    cont_predicted = predicted_metrics(cont, pub, PHI0)       # from the paper's phi0, not 0.01 rad
    rep.add("Ts (s)", "(47)", 1.41, ts_formula, False,
            f"The 2 % rule 4/(zeta wn) gives {ts_formula:.3f} s; the simulated 3rd-order loop settles (2 %) in "
            f"{cont_predicted['settling_time']:.3f} s. 1.41 s equals 5/(zeta wn) (= sqrt 2 here); no standard "
            "settling rule gives it.")
    sd = math.exp(-math.pi * 0.707 / math.sqrt(1 - 0.707**2))
    rep.add("SD", "(48)", "<= 0.05", sd, sd <= 0.05,
            f"2nd-order formula. The real loop is 3rd order with the PID's zeros: from phi0 it overshoots past "
            f"zero by {cont_predicted['overshoot'] * 100:.1f} % of phi0 (simulated), far above 5 %.")
    rep.add("Pc(s) constant in the s term", "(50)", 81.213, pub.a21, False,
            "s D(s) contributes -A21 s = -82.2128 s; 81.213 is a typo (the printed kp only follows from 82.2128)")
    rep.add("Pd(s)", "(51)", "(s+3.535-3.536j)(s+3.535+3.536j)(s+20)",
            [float(c) for c in cont.characteristic_polynomial], True, "s^3 + 27.07 s^2 + 166.4 s + 500")
    g = cont.gains
    rep.add("kp", "(52)", PAPER_CONT.kp, g.kp, _close(PAPER_CONT.kp, g.kp, 1e-4))
    rep.add("ki", "(53)", PAPER_CONT.ki, g.ki, False,
            "ki and kd are exchanged in the paper: b2 ki = 500 gives ki = -1490.04 and b2 kd = 27.07 gives "
            "kd = -80.67; (53)-(54) print them the other way round")
    rep.add("kd", "(54)", PAPER_CONT.kd, g.kd, False, "see ki")

    # Discrete design ----------------------------------------------------------------
    zp = s_to_z(PAPER_S_POLES, T0)
    literal_z = cmath.cos(PAPER_S_POLES[0] * T0) + 1j * cmath.sin(PAPER_S_POLES[0] * T0)
    rep.add("z1,2", "(60)", 0.659 + 0.243j, zp[0], _close(abs(0.659 + 0.243j), abs(zp[0]), 2e-3),
            "exp(s T0). The formula as printed, cos(s T0) + j sin(s T0), drops the factor exp(Re(s) T0) "
            f"(evaluated literally it gives {literal_z:.4f}); "
            "the printed number is the correct exp(s T0)")
    rep.add("extra z-pole", "(63)", 0.13534, math.exp(-20 * T0), _close(0.13534, math.exp(-20 * T0), 1e-4),
            "exp(-20 T0): the continuous design's extra pole mapped; the 4th pole 0.6 is a free choice")
    rep.add("pc(z) coefficient of q0 z^3", "(62)", -0.00384, float(pn[0]), _close(-0.00384, pn[0], 3e-3),
            "from the printed Gamma (Phi B T0); the paper writes it once as 0.00384 and once as 0.00385")
    rep.add("pc(z) constant 3.88", "(62)", 3.88, float(1 - zd[1]), _close(3.88, 1 - zd[1], 1e-3),
            "(z - 1)(z + gamma)(z^2 - 2.88 z + 1) gives z^3: gamma - 3.88, z^2: 3.88 - 3.88 gamma, z: 3.88 gamma - 1, "
            "z^0: -gamma, exactly the structure printed in (62)")
    paper_disc = solve_discrete_gains(pg, PAPER_Z_POLES)
    for name in ("q0", "q1", "q2", "gamma"):
        paper_v, ours = getattr(PAPER_DISC, name), getattr(paper_disc, name)
        rep.add(f"{name} (on the paper's discrete model)", "(64)-(67)", paper_v, ours, _close(paper_v, ours, 1e-3),
                "solving pc(z) = pd(z) with the printed Gamma and the printed poles (63) reproduces it")
    zoh_disc = solve_discrete_gains(z, PAPER_Z_POLES)
    for name in ("q0", "q1", "q2", "gamma"):
        paper_v, ours = getattr(PAPER_DISC, name), getattr(zoh_disc, name)
        rep.add(f"{name} (on the exact ZOH model)", "(64)-(67)", paper_v, ours, False,
                "the same poles placed on the exact ZOH discretization need these gains")

    # Simulated responses ------------------------------------------------------------
    resp_c = continuous_response(pub, g, PHI0, 5.0)
    resp_d = discrete_response(pg, PAPER_DISC, PHI0, 5.0)
    peak_u = max(float(np.max(np.abs(resp_c.u))), float(np.max(np.abs(resp_d.u))))
    rep.add("phi0", "section 4", "0.6 deg ~ 0.01 rad", PHI0, True)
    rep.add("range of u in figs 4-6 (V)", "fig. 6", "within [-9, 9]", peak_u, peak_u <= 9,
            f"peak |u| from phi0 = 0.6 deg: continuous {np.max(np.abs(resp_c.u)):.2f}, discrete "
            f"{np.max(np.abs(resp_d.u)):.2f} (paper's gains on its own discrete model)")
    zoh_gains = design_discrete(t1, PoleSpec(zeta=0.707, wn=5.0)).gains
    fine = np.linspace(-0.6, 0.6, 2401)     # 0.03 deg steps
    roa = region_of_attraction("full", zoh_gains, fine, params=p, u_limit=U_LIMIT, sample_time=T0)
    roa_free = region_of_attraction("full", zoh_gains, fine, params=p, sample_time=T0)
    rep.sweeps["roa_max_abs_phi0_deg_9V"] = math.degrees(roa["max_abs_phi0"])
    rep.sweeps["roa_max_abs_phi0_deg_nolimit"] = math.degrees(roa_free["max_abs_phi0"])
    rep.add("range of good performance", "section 4", "+-1.2 deg ~ +-0.1 rad",
            f"+-{math.degrees(roa['max_abs_phi0']):.2f} deg", False,
            f"The paper's own conversion is off: 1.2 deg = {math.radians(1.2):.4f} rad and 0.1 rad = "
            f"{math.degrees(0.1):.2f} deg. Computed: the exact-ZOH design on the full nonlinear model with "
            f"|u| <= 9 catches starts up to +-{math.degrees(roa['max_abs_phi0']):.2f} deg "
            "(see the region-of-attraction section).")

    _stability_checks(rep, pub, t1, z, pg, p)
    _sweeps(rep, p)
    _input_modes(rep, p, t1)
    robot = _on_the_robot(rep, p, t1)
    rep.figures_data = {"cont": resp_c, "disc": resp_d, "pub": pub, "t1": t1, "p": p, "robot": robot}
    return rep


def _stability_checks(rep: Report, pub, t1, z, pg, p) -> None:
    """Every published gain set against the exact model it is meant for."""
    def add(gains_name, gains, model_name, poles, domain):
        rep.stability.append({"gains": gains_name, "model": model_name,
                              "closed_loop_poles": [[c.real, c.imag] for c in poles],
                              "max_pole_magnitude" if domain == "discrete" else "max_real_part":
                                  max(abs(c) for c in poles) if domain == "discrete" else max(c.real for c in poles),
                              "stable": is_stable(poles, domain)})

    add("continuous (52)-(54) as printed", vars(PAPER_CONT), "published continuous (42)",
        closed_loop_poles_continuous(pub, PAPER_CONT), "continuous")
    add("continuous, ki/kd exchanged", vars(PAPER_CONT_SWAPPED), "published continuous (42)",
        closed_loop_poles_continuous(pub, PAPER_CONT_SWAPPED), "continuous")
    add("continuous, ki/kd exchanged", vars(PAPER_CONT_SWAPPED), "table1 continuous",
        closed_loop_poles_continuous(t1, PAPER_CONT_SWAPPED), "continuous")
    q03 = DiscreteGains(PAPER_DISC.q0 * 1.03, PAPER_DISC.q1, PAPER_DISC.q2, PAPER_DISC.gamma)
    for label, gains in (("discrete (64)-(67)", PAPER_DISC), ("discrete, q0 x 1.03 (section 4)", q03)):
        add(label, vars(gains), "published, paper's discretization (37)",
            closed_loop_poles_discrete(pub, gains, T0, "paper"), "discrete")
        add(label, vars(gains), "published, exact ZOH (what (37) claims to be)",
            closed_loop_poles_discrete(pub, gains, T0, "zoh"), "discrete")
        add(label, vars(gains), "table1, exact ZOH", closed_loop_poles_discrete(t1, gains, T0, "zoh"), "discrete")
    for label, gains in (("discrete (64)-(67)", PAPER_DISC), ("discrete, q0 x 1.03", q03)):
        for fid in ("reduced", "full"):
            plant = make_plant(fid, model=pub if fid == "reduced" else None, params=None if fid == "reduced" else p)
            tr = simulate_sampled(plant, gains, T0, 5.0, phi0=PHI0)
            rep.stability.append({"gains": label, "model": f"{fid} nonlinear plant, sampled at T0 (simulation)",
                                  "stable": not tr.fell, "fell_at": tr.fell_at, "metrics": tr.metrics})


def _sweeps(rep: Report, p) -> None:
    """The controllability experiments: smaller wheels, a body three times longer."""
    base = linear_model_from_params(p)
    gains = design_discrete(base, PoleSpec(zeta=0.707, wn=5.0)).gains
    rows = []
    for label, params in (("nominal (Table 1)", p),
                          ("smaller wheels R = 0.028 m", p.with_changes(R=0.028)),
                          ("smaller wheels R = 0.021 m", p.with_changes(R=0.021)),
                          ("body 3x longer (H = 0.432 m)", p.with_changes(H=3 * p.H))):
        m = linear_model_from_params(params)
        poles = closed_loop_poles_discrete(m, gains, T0, "zoh")
        roa = region_of_attraction("full", gains, np.linspace(-0.4, 0.4, 161), params=params,
                                   u_limit=U_LIMIT, sample_time=T0)
        rows.append({"case": label, "R": params.R, "L": params.L, "A21": m.a21, "B2": m.b2,
                     "det_psi": controllability_determinant(m),
                     "max_pole_magnitude_nominal_gains": max(abs(c) for c in poles),
                     "stable_nominal_gains": is_stable(poles, "discrete"),
                     "caught_up_to_deg_9V": math.degrees(roa["max_abs_phi0"])})
    rep.sweeps["controllability_cases"] = rows
    # det Psi over a grid of R and L
    Rs = np.linspace(0.01, 0.08, 15)
    Ls = np.linspace(0.03, 0.25, 12)
    rep.sweeps["det_psi_grid"] = {"R": Rs.tolist(), "L": Ls.tolist(), "det": [
        [controllability_determinant(linear_model_from_params(p.with_changes(R=r, L=length, Jphi=p.M * length**2 / 3)))
         for r in Rs] for length in Ls]}
    # batch: nominal gains on plants with R, L varied (full model, 9 V limit)
    RR, LL = np.meshgrid(np.linspace(0.02, 0.06, 21), np.linspace(0.04, 0.22, 19))
    Jphi = p.M * LL**2 / 3
    terms = {"a": ((2 * p.m + p.M) * RR**2 + 2 * (p.m * RR**2 / 2)).ravel(),
             "b": (p.M * LL**2 + Jphi).ravel(), "c": (p.M * LL * RR).ravel(), "mgl": (p.M * p.g * LL).ravel()}
    res = simulate_batch("full", gains, phi0=PHI0, full_terms=terms, u_limit=U_LIMIT, sample_time=T0)
    rep.sweeps["R_L_sweep_nominal_gains"] = {"R": RR[0].tolist(), "L": LL[:, 0].tolist(),
                                             "stays_up": (~res.fell).reshape(RR.shape).tolist()}


def _input_modes(rep: Report, p, t1) -> None:
    """How the controller output reaches the plant, and what that does to stability."""
    for T in (0.1, 0.01):
        gains = design_discrete(t1, PoleSpec(zeta=0.707, wn=5.0), sample_time=T).gains
        for fid, mode, lim in (("reduced", "v", None), ("full", "v", None), ("full", "v", U_LIMIT),
                               ("full", "u", U_LIMIT), ("nxt", "v", None), ("nxt", "volts", U_LIMIT),
                               ("nxt", "volts", None)):
            plant = make_plant(fid, model=t1 if fid == "reduced" else None, params=p, input_mode=mode)
            tr = simulate_sampled(plant, gains, T, 5.0, phi0=PHI0, u_limit=lim)
            rep.input_modes.append({"sample_time": T, "fidelity": fid, "input_mode": mode, "u_limit": lim,
                                    "fell": tr.fell, "fell_at": tr.fell_at,
                                    "settling_time": tr.metrics["settling_time"],
                                    "peak_abs_u": tr.metrics["peak_abs_u"],
                                    "max_abs_phi_deg": math.degrees(float(np.max(np.abs(tr.phi))))})




# --------------------------------------------------------------------------- on the robot
ROBOT_T0 = 0.01
ROBOT_PUSH = (30.0, 0.3)            # s, rad/s


def _on_the_robot(rep: Report, p, t1) -> dict[str, Any]:
    """The paper's PID and the balancing controller on the `nxt` physics (motors, sensors, link delay), on the
    ideal gearbox the design model assumes and on the robot as it is (gear play, dry friction, battery sag:
    docs/physics.md): 60 s from a 2 deg lean with a push at 30 s, and how often each stays up for 30 s."""
    from sim.control.balance import design_lqr
    from sim.physics.nxt_host import offset_tracking_alpha
    from sim.physics.plants import NxtConfig
    from sim.studies.robustness import estimate
    from sim.studies.simulate import Disturbance, simulate_balance
    push = Disturbance(*ROBOT_PUSH)
    alpha = offset_tracking_alpha(ROBOT_T0)
    pid = design_discrete(t1, PoleSpec(zeta=0.707, wn=5.0), sample_time=ROBOT_T0).gains
    ideal = p.ideal_gearbox()

    def nxt(robot, mode: str, seed: int = 0):
        return make_plant("nxt", params=robot, input_mode=mode, nxt_config=NxtConfig(seed=seed, gyro_drift_alpha=alpha))

    def pid_up(robot) -> float:
        # step by step over 20 noise seeds (the batch kernel runs the balancer only)
        return sum(not simulate_sampled(nxt(robot, "v", seed), pid, ROBOT_T0, 30.0, phi0=math.radians(1)).fell
                   for seed in range(20)) / 20

    linear_ideal, linear, quiet = design_lqr(ideal), design_lqr(p, gearbox=False), design_lqr(p)
    cases = [  # label, gearbox, run, stays up, over what
        ("paper's PID (v through the motor model)", "ideal",
         simulate_sampled(nxt(ideal, "v"), pid, ROBOT_T0, 60.0, phi0=math.radians(2), disturbance=push),
         pid_up(ideal), "20 noise seeds"),
        ("paper's PID (v through the motor model)", "as it is",
         simulate_sampled(nxt(p, "v"), pid, ROBOT_T0, 60.0, phi0=math.radians(2), disturbance=push),
         pid_up(p), "20 noise seeds"),
        ("balancing controller, linear law (LQR + estimator)", "ideal",
         simulate_balance(nxt(ideal, "volts"), linear_ideal, 60.0, phi0=math.radians(2), disturbance=push),
         None, ""),
        ("balancing controller, linear law (LQR + estimator)", "as it is",
         simulate_balance(nxt(p, "volts"), linear, 60.0, phi0=math.radians(2), disturbance=push),
         estimate(linear, runs=300, duration=30.0).stayed_up, "300 robots over the robustness spread"),
        ("balancing controller with its gearbox part (the default)", "as it is",
         simulate_balance(nxt(p, "volts"), quiet, 60.0, phi0=math.radians(2), disturbance=push),
         estimate(quiet, runs=1000, duration=30.0).stayed_up, "1,000 robots over the robustness spread"),
    ]
    runs = {}
    for label, gearbox, tr, up, over in cases:
        settled = (tr.t > 2.0) & (tr.t < ROBOT_PUSH[0])
        volts = np.abs(np.asarray(tr.sample_u)) if label.startswith("balancing") else None
        rep.on_the_robot.append({
            "controller": label, "gearbox": gearbox, "fell_at": tr.fell_at,
            "p95_abs_phi_deg": float(np.percentile(np.degrees(np.abs(tr.phi[settled])), 95)) if settled.any()
            else None,
            "p99_abs_volts": float(np.percentile(volts, 99)) if volts is not None and volts.size else None,
            "max_wheel_travel_m": float(np.max(np.abs(tr.theta)) * p.R), "stayed_up_30s": up, "over": over})
        runs[f"{label}, {gearbox} gearbox"] = tr
    return runs
