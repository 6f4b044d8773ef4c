"""Simulation benchmarks (not part of the test suite).

1. A 3 s closed-loop nonlinear simulation (continuous PID on the full model,
   input v through (24)) at a 1 ms step: ours (fixed-step RK4) against
   python-control's input_output_response on the same closed loop, final
   states compared, speed ratio printed (target: ours >= 20x faster).
2. 10,000 closed-loop runs (discrete PID, full model, 5 s, T0 = 0.1 s, 1 ms
   inner step): the lane kernel (sim/kernels/batch_lanes.py, what simulate_batch runs)
   against the scalar kernel it replaced (sim/kernels/batch_kernel.py run_batch) on the
   same inputs, in the same run (issue 21's target: <= 0.4 s).

Run (from the project root): .venv/bin/python -m benchmarks.bench_sim
"""
from __future__ import annotations

import statistics
import time

import control
import numpy as np

from sim.control.design import PoleSpec, design_continuous, design_discrete
from sim.kernels.batch_kernel import run_batch
from sim.physics.dynamics import FULL_V, REDUCED, full_constants
from sim.physics.params import model_preset, table1
from sim.studies.batch import simulate_batch
from sim.studies.simulate import DEFAULT_FALL_LIMIT, continuous_closed_loop, simulate_continuous


def timed(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times), min(times)


def bench_single() -> None:
    p, m = table1(), model_preset("table1")
    gains = design_continuous(m, PoleSpec(zeta=0.707, wn=5.0)).gains
    phi0 = 0.05
    rhs = continuous_closed_loop("full", gains, params=p).rhs
    sys = control.nlsys(lambda t, x, u, params: rhs(x), None, states=5, inputs=0,
                        outputs=5, name="closed_loop")
    t = np.arange(3001) * 1e-3

    ours, ours_med, ours_min = timed(lambda: simulate_continuous("full", gains, 3.0, params=p, phi0=phi0), 7)

    def reference():
        return control.input_output_response(sys, t, 0, [phi0, 0, 0, 0, 0], solve_ivp_method="RK45",
                                             solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    ref, ref_med, ref_min = timed(reference, 3)
    ours_final = np.array([ours.phi[-1], ours.phi_dot[-1], ours.theta[-1], ours.theta_dot[-1]])
    ref_final = ref.states[:4, -1]
    err = float(np.max(np.abs(ours_final - ref_final)))
    print("== 3 s closed loop, full nonlinear model + continuous PID, 1 ms step")
    print(f"ours (RK4, fixed 1 ms):            median {ours_med * 1e3:8.2f} ms   min {ours_min * 1e3:8.2f} ms")
    print(f"python-control input_output_response: median {ref_med * 1e3:8.2f} ms   min {ref_min * 1e3:8.2f} ms")
    print(f"speed ratio (median):              {ref_med / ours_med:8.1f} x   (target >= 20 x)")
    print(f"max |final state difference|:      {err:.2e}   (target <= 1e-6) -> {'OK' if err <= 1e-6 else 'FAIL'}")


def bench_batch() -> None:
    p, m = table1(), model_preset("table1")
    gains = design_discrete(m, PoleSpec(zeta=0.707, wn=5.0)).gains
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    simulate_batch("full", gains, phi0=np.array([0.01]), params=p, duration=0.2)
    simulate_continuous("full", design_continuous(m, PoleSpec(zeta=0.707, wn=5.0)).gains, 0.01, params=p)
    compile_s = time.perf_counter() - t0
    phi0 = rng.uniform(-0.15, 0.15, 10_000)
    phi_dot0 = rng.uniform(-0.3, 0.3, 10_000)
    for fidelity, kw in (("full", {"params": p}), ("reduced", {"model": m})):
        res, med, mn = timed(lambda f=fidelity, kw=kw: simulate_batch(f, gains, phi0=phi0, phi_dot0=phi_dot0,
                                                                      duration=5.0, sample_time=0.1,
                                                                      inner_step=1e-3, **kw), 5)
        kind, plant = (FULL_V, np.tile(full_constants(p), (10_000, 1))) if fidelity == "full" else \
            (REDUCED, np.tile([m.a21, m.b2, 0.0, 0.0], (10_000, 1)))
        args = (kind, plant, np.tile([gains.q0, gains.q1, gains.q2, gains.gamma], (10_000, 1)),
                np.column_stack([phi0, phi_dot0]), 0.1, 100, -1.0, DEFAULT_FALL_LIMIT, 50)
        ref, ref_med, ref_min = timed(lambda a=args: run_batch(*a), 3)
        err = float(np.max(np.abs(ref[0] - res.final_state)))
        steps = 10_000 * 5000
        print(f"== 10,000 runs x 5 s, T0 = 0.1 s, 1 ms inner step, {fidelity} model, no output limit")
        print(f"lane kernel (simulate_batch): median {med:6.3f} s  min {mn:6.3f} s  "
              f"{steps / med / 1e6:6.1f} M RK4 steps/s; {int(res.fell.sum())} of 10,000 fell")
        print(f"scalar kernel (run_batch):    median {ref_med:6.3f} s  min {ref_min:6.3f} s")
        print(f"lanes vs scalar: {ref_med / med:4.1f} x; max |final state difference| {err:.1e}; "
              f"target <= 0.4 s -> {'met' if med <= 0.4 else 'NOT met'}")
    print(f"(one-off JIT compile/cache load: {compile_s:.2f} s)")


if __name__ == "__main__":
    bench_single()
    bench_batch()
