"""The model-trust figure (sim/studies/model_check/trust.py): its replay is the robot's own physics, it tells a wrong
model from a right one, and the service carries it live and in each run's summary."""
import math
import time

import numpy as np
import pytest

from sim.control.balance import design_lqr
from sim.control.controllers import BalanceController
from sim.kernels import trust_kernel as tk
from sim.physics.drivetrain import GAP, robot_constants
from sim.physics.nxt_host import offset_tracking_alpha
from sim.physics.nxt_io import TICK, max_motor_voltage, power_for_volts
from sim.physics.plants import NxtConfig, NxtPlant
from sim.physics.profile import Provenance, RobotProfile, rehearsal_robot
from sim.physics.yaw import turning_constants, yaw_constants
from sim.studies.model_check.trust import ModelTrust, TrustSample, floor_counts, play_from_windows

SAMPLE = 0.01


def balancing_run(truth: RobotProfile, model: RobotProfile, samples: int, seed: int = 2, steer: float = 0.05):
    """A run of the balancer designed on ``model`` on the robot ``truth`` (the simulated `nxt` plant, which reads
    and writes at once: ModelTrust's "simulated" link), the yaw loop's steering stood in for by a random steer
    (V, an AR(1) of this step).  Per sample: the trust's sample, and the robot's state and yaw at the read."""
    p = truth.params()
    controller = BalanceController(design_lqr(model.params()), None)
    controller.reset(SAMPLE)
    plant = NxtPlant(p, config=NxtConfig(gyro=truth.gyro(), gyro_drift_alpha=offset_tracking_alpha(SAMPLE),
                                         seed=seed))
    plant.reset(0.01, 0.0)
    rng = np.random.default_rng(seed)
    out, states, s = [], [], 0.0
    for k in range(samples):
        r = plant.read()
        states.append((plant.robot.state.copy(), plant.robot.yaw_state.copy(), plant.robot.battery_mv))
        v = controller.step(r.phi, r.phi_dot, r.theta, r.battery_mv)
        s = 0.9 * s + steer * rng.normal()
        plant.write(v, steer=s)
        v_max = max_motor_voltage(r.battery_mv)
        right, left = r.tachos
        out.append(TrustSample(k, float(r.gyro_raw), float(right), float(left), float(power_for_volts(v + s, v_max)),
                               float(power_for_volts(v - s, v_max)), float(r.battery_mv), k * SAMPLE))
        plant.advance(SAMPLE)
    return out, states


def trust_of(model: RobotProfile, samples: list[TrustSample]) -> ModelTrust:
    g = model.gyro()
    trust = ModelTrust(model.params(), g.counts_per_deg_s * g.sign, SAMPLE, floor_counts(g.noise_counts),
                       phases=(0.0,), link="simulated")
    for sample in samples:
        trust.add(sample)
    return trust


def test_the_replay_from_the_true_state_is_the_robot_itself():
    # the fit's drivetrain, yaw and telegram timing are the robot's: from its true state at a read, driven by the
    # PWM it got, the replay reads what the robot's gyro and tachos read, to rounding
    truth = rehearsal_robot(4)
    samples, states = balancing_run(truth, truth, 300)
    p = truth.params()
    c = robot_constants(p)
    robot = (c, turning_constants(c), yaw_constants(p), np.array([p.right_motor_strength, p.left_motor_strength]))
    trust = ModelTrust(p, 1.0, SAMPLE, link="simulated", phases=(0.0,))
    for k0 in (120, 200):
        window = samples[k0:k0 + 40]
        x, y, battery = states[k0]
        measured = np.array([[s.tacho_right, s.tacho_left] for s in window])
        right = np.array([samples[k0 - 1].right_power] + [s.right_power for s in window])
        left = np.array([samples[k0 - 1].left_power] + [s.left_power for s in window])
        inputs = (right, left, trust._ticks(window, 0.0), np.zeros(40), measured, battery, TICK, 1.0)
        psi0 = math.radians(measured[0].mean())
        turn0 = math.radians(0.5 * (measured[0, 0] - measured[0, 1]))
        start = tk.start_from_state(x, y, psi0, turn0, c[GAP], robot[2], 0.0)
        work = (np.empty((40, 8)), np.empty((40, 2)), np.empty((40, 2)))
        tk.window_path(robot, inputs, start[:tk.N_START], start[tk.N_START], psi0, turn0, work)
        true_rates = np.array([states[k0 + i][0][1] for i in range(40)])
        assert np.abs(work[0][:, 1] - true_rates).max() < 1e-9
        # the tachos floor what the replay's motor sides turned
        assert np.array_equal(np.floor(work[2] + 1e-9), measured)


@pytest.mark.parametrize("seed", [3, 7])
def test_the_figure_tells_a_wrong_model_from_a_right_one(seed):
    # the target on the simulated robot: the profile equal to the truth within 1.2x the floor (the
    # gyro's noise), Table 1's at least 2x; measured over random:0-9 in benchmarks/bench_model_trust.py
    truth, table1 = rehearsal_robot(seed), RobotProfile()
    right = trust_of(truth, balancing_run(truth, truth, 1000)[0]).summary()
    wrong = trust_of(table1, balancing_run(truth, table1, 1000)[0]).summary()
    assert right["floor_counts"] == pytest.approx(math.sqrt(0.25 + 1 / 12))
    assert right["windows"] >= 45 and wrong["windows"] >= 45
    assert right["ratio"] <= 1.2, right
    assert wrong["ratio"] >= 2.0, wrong


def test_the_play_is_the_one_whose_physics_explains_the_balancing_run_best():
    # random:8 is where the one-sample-ahead replay (fit_gear_play) found 3.3 x the play over the emulated brick
    # and the first balance on it fell; the windows' figure has its least at the truth
    truth = rehearsal_robot(8)
    guess = truth.with_values({"gap_deg": 4.0}, Provenance("user", "the default"))
    samples = balancing_run(truth, guess, 1200)[0]
    gap, (low, high), figures = play_from_windows(samples, truth.params(), truth.gyro().counts_per_deg_s,
                                                  link="simulated", seconds=10.0)
    assert gap == pytest.approx(truth.values["gap_deg"], rel=0.06), figures
    assert low < gap < high and len(figures) == 13


def test_windows_with_a_push_or_a_missed_sample_are_not_fitted():
    truth = rehearsal_robot(1)
    samples = balancing_run(truth, truth, 240)[0]
    g = truth.gyro()
    trust = ModelTrust(truth.params(), g.counts_per_deg_s, SAMPLE, phases=(0.0,), link="simulated")
    trust.mark_push(100)
    for s in samples[:170] + samples[171:]:          # sample 170 missed
        trust.add(s)
    firsts = [w.k for w in trust.windows]
    assert firsts, "no window fitted"
    for k in firsts:                                 # (a window: its first sample and 39 more, the one before too)
        assert not k - 1 <= 100 < k + 40, firsts
        assert not k - 1 <= 170 < k + 40, firsts
    assert trust.figure() == pytest.approx(np.percentile([w.rms_counts for w in trust.windows[-25:]], 10))


@pytest.mark.realtime          # the emulated brick's timing: a quiet machine (the figure replays each telegram's tick)
@pytest.mark.parametrize("profile_is_truth", [False, True])
def test_an_emulated_run_carries_the_figure_live_in_its_file_and_in_its_summary(tmp_path, profile_is_truth):
    # over the emulated brick's USB, random:3 inside: Table 1's profile shows the model wrong, the truth's right
    from fastapi.testclient import TestClient

    from service.http_api.app import create_app
    from service.settings import Settings
    from tests.helpers import LOOPBACK, mcap_topic, wait_ended
    robot = []
    if profile_is_truth:
        (tmp_path / "truth.toml").write_text(rehearsal_robot(3).to_toml())
        robot = [str(tmp_path / "truth.toml")]
    app = create_app(Settings(plant="emulated", runs_dir=tmp_path / "runs", emulated_robot="random:3", robot=robot))
    with TestClient(app, base_url=LOOPBACK) as client, client.websocket_connect("ws://127.0.0.1/ws/telemetry") as ws:
        run = client.post("/api/runs", json={"duration": 12}).json()
        live, deadline = [], time.monotonic() + 15
        while len(live) < 3:
            assert time.monotonic() < deadline, "no model_trust message on the WebSocket"
            msg = ws.receive_json()             # (the samples come ten times a second)
            if msg["type"] == "model_trust":
                live.append(msg["model_trust"])
        info = wait_ended(client.get, run["id"], timeout=40)
        records = mcap_topic(client.get(f"/api/runs/{run['id']}/mcap").content, "/pendulum/model_trust")
    trust = info["summary"]["model_trust"]
    assert live[0]["run"] == run["id"] and live[-1]["floor_counts"] == pytest.approx(floor_counts(0.5))
    assert trust["windows"] == len(records) >= 50 and trust["dropped_samples"] == 0 and trust["stopped"] is None
    assert records[-1]["figure_counts"] == pytest.approx(
        np.percentile([r["window_counts"] for r in records[-25:]], 10))
    if profile_is_truth:
        assert trust["ratio"] <= 1.2, trust
    else:
        assert trust["ratio"] >= 2.0, trust
