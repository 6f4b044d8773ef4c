"""The reproduction's figures (matplotlib, the `reproduce` extra): figures 4-6 and the region of attraction."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sim.control.design import PoleSpec, design_discrete
from sim.physics.plants import make_plant
from sim.studies.batch import region_of_attraction
from sim.studies.simulate import simulate_sampled

from .numbers import PHI0, T0, U_LIMIT, Report

MISSING = ("the figures need matplotlib: install the `reproduce` extra "
           "(pip install 'nxt-balance[reproduce]'), or pass --no-figures")


def available() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def render_figures(rep: Report, out: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = rep.figures_data
    c, d = data["cont"], data["disc"]
    t1, p = data["t1"], data["p"]
    zoh_gains = design_discrete(t1, PoleSpec(zeta=0.707, wn=5.0)).gains
    nl = simulate_sampled(make_plant("full", params=p), zoh_gains, T0, 5.0, phi0=PHI0)
    names = []
    for fig_no, (key, ylabel, scale) in enumerate(
            (("phi", "phi (deg)", 180 / math.pi), ("phi_dot", "phi_dot (deg/s)", 180 / math.pi), ("u", "u", 1.0)),
            start=4):
        fig, ax = plt.subplots(figsize=(7, 3.6))
        ax.plot(c.t, getattr(c, key) * scale, label="continuous PID on (29)")
        ax.step(d.t, getattr(d, key) * scale, where="post", label="discrete (68) on (37), paper's gains")
        nl_y = {"phi": nl.phi, "phi_dot": nl.phi_dot, "u": nl.u}[key]
        ax.plot(nl.t, nl_y * scale, alpha=0.7, label="discrete, exact-ZOH design, full nonlinear (Table 1)")
        if key == "u":
            for lim in (-U_LIMIT, U_LIMIT):
                ax.axhline(lim, color="red", lw=0.8, ls="--")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"Figure {fig_no}: continuous and discrete, phi0 = 0.6 deg")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        name = f"figure{fig_no}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
    # region of attraction map
    phis = np.linspace(-0.6, 0.6, 121)
    dots = np.linspace(-3.0, 3.0, 61)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    limits: tuple[float | None, ...] = (None, U_LIMIT)
    for ax, limit in zip(axes, limits, strict=True):
        roa = region_of_attraction("full", zoh_gains, phis, dots, params=p, u_limit=limit, sample_time=T0)
        ax.pcolormesh(np.degrees(phis), np.degrees(dots), roa["caught"], shading="auto", cmap="Greens")
        ax.set_title("no limit on u" if limit is None else "|u| <= 9")
        ax.set_xlabel("phi0 (deg)")
    axes[0].set_ylabel("phi_dot0 (deg/s)")
    fig.suptitle("Region of attraction: exact-ZOH design (zeta 0.707, wn 5), full model, T0 = 0.1 s")
    fig.tight_layout()
    fig.savefig(out / "region_of_attraction.png", dpi=110)
    plt.close(fig)
    names.append("region_of_attraction.png")
    # the robot: 60 s on the nxt physics, a push at 30 s
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for label, tr in data["robot"].items():
        axes[0].plot(tr.t, np.degrees(tr.phi), lw=0.8, label=label + (f" (falls at {tr.fell_at:.1f} s)"
                                                                      if tr.fell else ""))
        axes[1].plot(tr.t, tr.theta * p.R, lw=0.8, label=label)
    axes[0].set_ylabel("phi (deg)")
    axes[0].set_ylim(-10, 10)
    axes[1].set_ylabel("wheel travel R theta (m)")
    axes[1].set_xlabel("t (s)")
    for ax in axes:
        ax.axvline(30.0, color="grey", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("On the robot (nxt physics, T0 = 10 ms; ideal gearbox and as it is): 2 deg start, "
                 "0.3 rad/s push at 30 s")
    fig.tight_layout()
    fig.savefig(out / "on_the_robot.png", dpi=110)
    plt.close(fig)
    names.append("on_the_robot.png")
    return names


