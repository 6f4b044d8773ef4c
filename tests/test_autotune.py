"""Auto-tune (sim/studies/autotune.py) and the Monte Carlo on Dask (service/domain/cluster.py, a real LocalCluster)."""
from __future__ import annotations

import math
import os
import signal
import threading
import time

import numpy as np
import pytest

from sim.control.balance import design_lqr
from sim.control.balance.gains import default_weights
from sim.control.balance.gearbox import needs_gearbox
from sim.errors import SimError
from sim.physics.params import table1
from sim.physics.profile import Provenance, RobotProfile
from sim.studies import autotune, robustness

P = table1()
SMALL = autotune.TuneSettings(candidates=6, runs=24, duration=3.0, batch=3, seed=4)


def local(settings: autotune.TuneSettings):
    return lambda designs: [robustness.estimate(d, settings.runs, settings.duration, settings.spread, settings.seed,
                                                P) for d in designs]


def test_a_tune_starts_from_the_design_in_use_finds_no_worse_and_is_reproducible():
    seen = []
    result = autotune.tune(P, SMALL, local(SMALL), seen.append)
    assert [p.done for p in seen] == [3, 6] and all(p.total == 6 for p in seen)
    base = result.baseline
    weights, r = default_weights(needs_gearbox(P))             # the design in use: the gearbox balancer's weights
    assert base.number == 0 and base.r == pytest.approx(r) and base.weights["phi"] == pytest.approx(weights["phi"])
    assert base.sample_time == 0.01
    default = robustness.estimate(design_lqr(P), SMALL.runs, SMALL.duration, SMALL.spread, SMALL.seed, P)
    assert base.figures["p95_abs_phi_deg"] == default.p95_abs_phi_deg        # the same robots, the same figures
    best = result.best(1)[0]
    assert best.cost <= base.cost
    assert best.cost == pytest.approx(autotune.cost_of(best.figures, SMALL.cost))
    # the front: nobody evaluated is better on every axis than a front member
    front = [c for c in result.candidates if c.pareto]
    assert front and best in front or best.cost <= min(c.cost for c in front)
    for c in front:
        for o in result.evaluated:
            assert not all(o.figures[a] <= c.figures[a] for a in autotune.PARETO_AXES) or \
                all(o.figures[a] == c.figures[a] for a in autotune.PARETO_AXES)
    again = autotune.tune(P, SMALL, local(SMALL))
    assert [c.cost for c in again.candidates] == [c.cost for c in result.candidates]


def test_a_cancelled_tune_keeps_what_it_evaluated():
    batches = []
    result = autotune.tune(P, SMALL, local(SMALL), batches.append, cancelled=lambda: len(batches) >= 1)
    assert result.cancelled and len(result.candidates) == 3 and result.as_dict()["evaluated"] == 3
    # cancelled part way through a batch (a Dask job's chunks): that batch is dropped, the one before it kept
    calls = []

    def evaluate(designs):
        calls.append(len(designs))
        if len(calls) == 2:
            raise autotune.Cancelled()
        return local(SMALL)(designs)
    partial = autotune.tune(P, SMALL, evaluate)
    assert partial.cancelled and [c.number for c in partial.candidates] == [0, 1, 2]


@pytest.mark.parametrize("change, field, words", [
    ({"candidates": 0}, "candidates", "[1, 2000]"),
    ({"duration": 2.0}, "duration", "more than 2 s"),
    ({"runs": 0}, "runs", "[1, 100000]"),
    ({"space": autotune.SearchSpace(sample_times=(0.004,))}, "space.sample_times", "[0.006, 0.03]"),
    ({"space": autotune.SearchSpace(weights={"psi": (0.0, 1.0)})}, "space.weights", "unknown state"),
    ({"cost": autotune.CostWeights(fell=-1)}, "cost.fell", "[0, 1e6]"),
    ({"cost": autotune.CostWeights(0, 0, 0, 0)}, "cost", "at least one weight"),
])
def test_bad_settings_name_the_field_and_the_limit(change, field, words):
    with pytest.raises(SimError) as exc:
        autotune.TuneSettings(**{**SMALL.__dict__, **change}).checked()
    assert exc.value.field == field and words in exc.value.message


def test_the_spread_follows_the_profiles_identified_intervals():
    profile = RobotProfile().with_values({"gap_deg": 2.5}, Provenance("identified", interval=(2.0, 3.1)))
    profile = profile.with_values({"M": 0.6}, Provenance("identified", interval=(0.57, 0.66)))
    s = autotune.spread_for(profile)
    assert s.gap_deg == (2.0, 3.1) and s.mass_and_length == pytest.approx(0.1)
    assert s.coulomb == robustness.Spread().coulomb              # not identified: the default spread
    assert autotune.spread_for(RobotProfile()) == robustness.Spread()


def test_estimates_chunked_by_seed_are_the_same_however_the_chunks_are_run():
    d = design_lqr(P)
    whole = robustness.estimate(d, 600, 3.0, seed=9, p=P)
    parts = robustness.chunks(600, 9)
    assert [c.runs for c in parts] == [250, 250, 100]
    reversed_runner = lambda cs: list(reversed([robustness.run_chunk(d, c, 3.0, robustness.Spread(), P)
                                               for c in reversed(cs)]))
    assert robustness.estimate(d, 600, 3.0, seed=9, p=P, runner=reversed_runner).as_dict() == whole.as_dict()
    assert robustness.estimate(d, 600, 3.0, seed=10, p=P).as_dict() != whole.as_dict()


@pytest.mark.slow
def test_a_local_dask_cluster_gives_the_same_estimate_and_tune_and_survives_a_lost_worker():
    from service.domain.cluster import Cluster
    d = design_lqr(P)
    spread = robustness.Spread()
    here = robustness.estimate(d, 1250, 2.5, spread, 5, P)
    with Cluster.local(2) as cluster:
        pids = cluster.warm()
        assert len(set(pids)) == 2 and cluster.workers() == 2
        dask = robustness.estimate(d, 1250, 2.5, spread, 5, P, runner=cluster.runner(d, 2.5, spread, P))
        assert dask.as_dict() == here.as_dict()                  # bit for bit, chunk seeds and all
        # a worker killed mid-job: its chunks run again elsewhere; the answer does not change
        done, at_kill = [], []

        def kill_one() -> None:
            _wait_for(lambda: len(done) >= 1)
            at_kill.append(len(done))
            os.kill(pids[0], signal.SIGKILL)
        killer = threading.Thread(target=kill_one)
        killer.start()
        lost = robustness.estimate(d, 1250, 2.5, spread, 5, P,
                                   runner=cluster.runner(d, 2.5, spread, P, lambda n, total: done.append(n)))
        killer.join()
        assert at_kill[0] < 4                                    # killed with chunks still to run
        assert lost.as_dict() == here.as_dict()
        assert len(done) == 5 and max(done) == 5                 # every chunk once: none dropped, none counted twice
        _wait_for(lambda: cluster.workers() == 2, 30)            # the nanny started another
        assert pids[0] not in cluster.warm()
        # the tuner through the workers: the same candidates and costs as on this process
        tuned = autotune.tune(P, SMALL, cluster.estimator(SMALL.runs, SMALL.duration, SMALL.spread, SMALL.seed, P))
    assert [c.cost for c in tuned.candidates] == [c.cost for c in autotune.tune(P, SMALL, local(SMALL)).candidates]
    assert all(math.isfinite(c.cost) for c in tuned.candidates)


def _wait_for(condition, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_chunk_seeds_do_not_depend_on_how_many_chunks_there_are():
    a = robustness.chunks(1000, 3)[1].rng().uniform(size=3)
    b = robustness.chunks(300, 3)[1].rng().uniform(size=3)
    np.testing.assert_array_equal(a, b)
