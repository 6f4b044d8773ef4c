"""The shadow model (issue 11): the design model beside the run, with the run's changes and pushes."""
import math

import numpy as np
import pytest

from service.records.mcap_files import read_messages
from sim.control.balance import design_lqr
from sim.control.design import PoleSpec, design_discrete
from sim.physics.params import linear_model_from_params, table1
from sim.studies.model_check.shadow import BalanceShadow, PidShadow
from tests.helpers import require_duration_end, wait_ended


def _topic(client, run_id, topic):
    return [m for _t, _ns, m in read_messages(client.app.state.core.store.path(run_id), [topic])]


def test_the_pid_shadow_is_the_reduced_model_in_closed_loop_and_settles():
    model = linear_model_from_params(table1())
    gains = design_discrete(model, PoleSpec(zeta=0.707, wn=5.0), 0.1).gains
    shadow = PidShadow(model, gains, 0.1, None, math.radians(0.6))
    phis = [shadow.step()[0] for _ in range(60)]
    assert phis[0] == pytest.approx(math.radians(0.6)) and abs(phis[-1]) < 1e-6


@pytest.mark.parametrize("robot", ["ideal gearbox", "play and friction"])
def test_the_balance_shadow_settles_and_a_push_moves_it(robot):
    """The shadow is the nxt physics of the plant: still on an ideal gearbox, the small limit cycle of the
    play and friction on the truer robot (quantization and the catch-up through the play).  The limit cycle is
    judged over 10 s, not by its peak in one window: its path moves with any change of the physics' last bits
    (the peak of 3-5 s was 0.67-1.74 deg over five starts, the p95 of 3-13 s 0.43-0.74 deg)."""
    ideal = robot == "ideal gearbox"
    p = table1().ideal_gearbox() if ideal else table1()
    shadow, twin = (BalanceShadow(design_lqr(p), None, math.radians(1), params=p) for _ in range(2))
    for _ in range(300):
        shadow.step(), twin.step()
    settled = np.degrees([abs(shadow.step()[0]) for _ in range(1000)])
    for _ in range(1000):
        twin.step()
    assert np.percentile(settled, 95) < (0.2 if ideal else 1.0) and settled.max() < (0.2 if ideal else 2.0)
    shadow.push(0.3)                                     # the twin, unpushed, goes on as the shadow would have
    pushed, unpushed = (max(abs(s.step()[0]) for _ in range(50)) for s in (shadow, twin))
    assert math.degrees(pushed) > math.degrees(unpushed) + 0.5


def test_on_the_simulated_full_model_the_shadow_tracks_the_run_closely(client):
    run_id = client.post("/api/runs", json={"duration": 10, "realtime": False}).json()["id"]
    info = wait_ended(client.get, run_id)
    shadow, state = _topic(client, run_id, "/pendulum/shadow"), _topic(client, run_id, "/pendulum/state")
    assert [s["k"] for s in shadow] == [s["k"] for s in state]                # one per sample
    assert shadow[0]["phi"] == state[0]["phi"]                                # from the run's initial state
    assert info["summary"]["shadow"]["gap_rms_deg_max"] < 0.01                # linear vs nonlinear model: tiny


@pytest.mark.realtime          # a wall-clock run
def test_on_the_nxt_physics_the_gap_is_larger_and_changes_and_pushes_reach_the_shadow(client, machine_stalls):
    assert client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt"}).status_code == 200
    run_id = client.post("/api/runs", json={"phi0_deg": 1, "duration": 5}).json()["id"]
    import time
    time.sleep(2.5)                      # the balancer's search climbs to the robot's play in its first ~2 s
    assert client.post("/api/plant/disturb", json={"phi_dot_change": 0.3}).status_code == 200
    time.sleep(0.5)
    assert client.post("/api/controller/adjust", json={"gain": "k_phi", "percent": 5}).status_code == 200
    info = wait_ended(client.get, run_id)
    require_duration_end(info, machine_stalls)
    gap = info["summary"]["shadow"]["gap_rms_deg_max"]
    assert 0.02 < gap < 5, gap                                                # motors, noise, quantization
    shadow = _topic(client, run_id, "/pendulum/shadow")
    push_k = next(e["k"] for e in _topic(client, run_id, "/pendulum/events") if e["type"] == "push")
    # the push moved the model too: forward (the push's sign), well beyond the limit cycle's usual lean (its p95
    # over the second before; the peak of a short window moves with the cycle's phase at the push: 0.93 deg once)
    before = np.percentile([abs(s["phi"]) for s in shadow if push_k - 100 <= s["k"] < push_k], 95)
    after = max(s["phi"] for s in shadow if push_k <= s["k"] < push_k + 30)
    assert after > before + math.radians(0.5), (math.degrees(after), math.degrees(before))


@pytest.mark.realtime          # a wall-clock run on the emulated brick
def test_on_the_emulated_nxt_the_gap_is_larger_than_on_the_simulated_full_model(tmp_path, machine_stalls):
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    from service.settings import Settings
    from tests.helpers import LOOPBACK
    with TestClient(create_app(Settings(plant="emulated", runs_dir=tmp_path)), base_url=LOOPBACK) as c:
        run_id = c.post("/api/runs", json={"phi0_deg": 1, "duration": 3}).json()["id"]
        info = wait_ended(c.get, run_id)
    require_duration_end(info, machine_stalls)
    assert info["summary"]["shadow"]["gap_rms_deg_max"] > 0.05      # vs < 0.01 on the simulated full model


def test_a_diverging_design_model_stops_the_shadow_not_the_run():
    from service.hardware import PlantConfig
    from service.runs.shadow import ShadowRunner
    from sim.control.gains import DiscreteGains
    from sim.kinds.pid_law import PidLaw
    texts = []
    runner = ShadowRunner(PidLaw(DiscreteGains(1.0, 1.0, 1.0, 0.0), 0.1), PlantConfig().loop_context(), None,
                          (0.01, 0.0, 0.0, 0.0), lambda t, text: texts.append(text))
    runner.start()
    for k in range(400):
        runner.tick(k, k * 0.1, (0.0, 0.0, 0.0, 0.0))
    runner.close()
    assert runner.stopped is not None and "fell" in runner.stopped
    assert texts and all("null" not in t and "Infinity" not in t for t in texts)
