"""Runs in simulated time: the same loop, clock injected; whole runs in milliseconds, files as a live run's."""
import io
import json
import math
import time

import pytest
from mcap.reader import make_reader

from service.hardware import EmulatedNxtHardware, Hardware, NxtHardware, PlantConfig, SimulatedHardware
from service.loop import ControlStep, Scheduler, SimulatedClock, StepConfig
from sim.control.design import PoleSpec, design_discrete
from sim.kinds.pid_law import PidLaw
from sim.physics.params import model_preset
from tests.helpers import wait_ended


def messages(data: bytes) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for _schema, channel, message in make_reader(io.BytesIO(data)).iter_messages():
        out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


def schemas(data: bytes) -> dict[str, str]:
    summary = make_reader(io.BytesIO(data)).get_summary()
    return {ch.topic: summary.schemas[ch.schema_id].data.decode() for ch in summary.channels.values()}


def test_a_30_s_offline_run_takes_a_fraction_of_its_duration(client):
    t0 = time.perf_counter()
    run = client.post("/api/runs", json={"duration": 30, "realtime": False, "phi0_deg": 0.8}).json()
    info = wait_ended(client.get, run["id"], timeout=30)
    wall = time.perf_counter() - t0
    print(f"30 s simulated run: {wall:.3f} s of wall time")
    assert info["end_reason"] == "duration" and info["samples"] == 300 and info["duration"] == pytest.approx(30)
    assert wall < 5.0             # a wall-clock run would take 30 s; measured ~0.1 s (README, issue note)
    states = messages(client.get(f"/api/runs/{run['id']}/mcap").content)["/pendulum/state"]
    assert [s["k"] for s in states] == list(range(300))          # every record kept, none dropped


def test_offline_run_records_the_same_file_as_a_live_run(client, machine_stalls):
    body = {"duration": 1.5, "phi0_deg": 0.9}
    live = client.post("/api/runs", json=body).json()["id"]
    info = wait_ended(client.get, live)
    if info["summary"]["measured"]["timing"]["missed"] and machine_stalls.proven():
        pytest.skip(f"the live run missed a deadline while the machine stalled ({machine_stalls.describe()}): "
                    f"there is no sample-for-sample comparison to make")
    offline = client.post("/api/runs", json={**body, "realtime": False}).json()["id"]
    wait_ended(client.get, offline)
    a, b = (client.get(f"/api/runs/{r}/mcap").content for r in (live, offline))
    ma, mb = messages(a), messages(b)
    assert ma["/pendulum/state"] == mb["/pendulum/state"]          # sample for sample, bit for bit
    assert len(ma["/pendulum/state"]) == 15
    assert [e["type"] for e in ma["/pendulum/events"]] == [e["type"] for e in mb["/pendulum/events"]]
    def poses(tf):          # the frames without their (absolute) time stamps
        return [[{k: v for k, v in f.items() if k != "timestamp"} for f in m["transforms"]] for m in tf]
    assert poses(ma["/tf"]) == poses(mb["/tf"]) and len(ma["/tf"]) == 15
    assert len(ma["/scene"]) == len(mb["/scene"]) == 2             # at the start, then every second
    assert [t["k"] for t in ma["/pendulum/timing"]] == [t["k"] for t in mb["/pendulum/timing"]]
    assert all(t["lateness"] == 0 and t["period"] == pytest.approx(0.1) for t in mb["/pendulum/timing"])
    assert schemas(a) == schemas(b)
    ia, ib = (client.get(f"/api/runs/{r}").json() for r in (live, offline))
    assert ia["summary"]["measured"]["iae"] == ib["summary"]["measured"]["iae"]
    assert ib["request"]["realtime"] is False and ia["request"]["realtime"] is True


@pytest.mark.parametrize("body,field", [({"realtime": False}, "duration"),
                                        ({"realtime": False, "duration": 1, "plant": {"kind": "emulated"}},
                                         "realtime")])
def test_offline_runs_need_a_duration_and_a_simulated_plant(client, body, field):
    plant_before = client.get("/api/plant").json()
    r = client.post("/api/runs", json=body)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"][-1] == field
    assert client.get("/api/plant").json() == plant_before          # refused: nothing changed
    assert client.get("/api/status").json()["run"] is None


class CountingHardware(SimulatedHardware):
    """The simulated plant, counting what the loop did to it."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.reads = self.writes = self.motors_off_calls = 0

    def read(self):
        self.reads += 1
        return super().read()

    def write(self, u, volts=False, steer=0.0):
        self.writes += 1
        super().write(u, volts, steer)

    def motors_off(self):
        self.motors_off_calls += 1
        super().motors_off()


def test_scheduler_and_step_in_simulated_time_without_a_thread():
    model = model_preset("table1")
    gains = design_discrete(model, PoleSpec(zeta=0.707, wn=5.0), 0.1).gains
    hw = CountingHardware(PlantConfig(kind="sim", fidelity="full"), 0.1)
    hw.start(0.02, 0.0)
    events, ticks, ends = [], [], []
    law = PidLaw(gains, 0.1)
    step = ControlStep(hw, law, StepConfig(0.1, 2.0, None, math.radians(45)), on_event=events.append)
    step.request_law(law, {"type": "gains_changed", "entry": None})
    step.request_law(law, {"type": "gains_changed", "entry": None})
    scheduler = Scheduler(step, SimulatedClock(), 0.1, on_sample=lambda t, timing: ticks.append((t, timing)),
                          on_end=ends.append)
    scheduler.run()                                     # inline: no thread, no sleeping
    assert [t.k for t, _ in ticks] == list(range(20)) and hw.reads == hw.writes == 20
    assert ends[0].reason == "duration" and ends[0].t == pytest.approx(2.0)
    assert hw.motors_off_calls == 1 and hw.plant.command == 0.0       # motors off before the end is told
    assert [e["k"] for e in events] == [0, 1]           # two queued changes: one per sample, in order
    assert all(timing.lateness == 0 and timing.missed == 0 for _, timing in ticks)
    assert abs(ticks[-1][0].measurement.phi) < abs(ticks[0][0].measurement.phi)


@pytest.mark.parametrize("clock_start", [0.0, 37192.804814167])
def test_a_runs_length_in_samples_does_not_depend_on_where_the_clock_started(clock_start):
    """A 6 s run at 10 ms is 600 samples whatever the clock read at its start: deadlines summed 0.01 at a time
    from 37,192.8 s (this machine's uptime once) drifted 1.2e-9 s by the 600th, past the duration's tolerance,
    and a realtime run ended after 601 samples where its replay ended after 600."""
    model = model_preset("table1")
    gains = design_discrete(model, PoleSpec(zeta=0.707, wn=5.0), 0.01).gains
    hw = CountingHardware(PlantConfig(kind="sim", fidelity="full"), 0.01)
    hw.start(0.02, 0.0)
    ticks, ends = [], []
    step = ControlStep(hw, PidLaw(gains, 0.01), StepConfig(0.01, 6.0, None, math.radians(45)), on_event=lambda e: None)
    Scheduler(step, SimulatedClock(clock_start), 0.01, on_sample=lambda t, timing: ticks.append(t),
              on_end=ends.append).run()
    assert len(ticks) == 600 and ends[0].reason == "duration"
    assert [t.t for t in ticks] == [k * 0.01 for k in range(600)]


def test_every_plant_keeps_the_interfaces_promises():
    """Simulated and emulated plants: a push moves the true state, writes reach the motors until motors_off and
    none after it; faults only on the emulated brick.  A real NXT that is not there: a clear refusal."""
    from service.hardware import FaultSpec, HardwareError
    for hw in (SimulatedHardware(PlantConfig(kind="sim", fidelity="nxt"), 0.01),
               EmulatedNxtHardware(PlantConfig(kind="emulated"), 0.01)):
        checked: Hardware = hw
        try:
            checked.start(0.0, 0.0)
            before = checked.read().true_state
            checked.disturb(0.5)
            assert checked.read().true_state[1] > before[1] + 0.3          # the push, then 10 ms of physics
            checked.write(2.0, volts=True)
            assert checked.last_volts == pytest.approx(2.0, abs=0.1)
            checked.motors_off()
            checked.write(2.0, volts=True)                                  # dropped: the stop is final
            assert checked.last_volts == 0.0
            if checked.kind == "emulated":
                assert hw.emulated.motors_off()
                checked.apply_faults(FaultSpec(latency=0.001))
                assert hw.emulated.faults.latency == 0.001
            else:
                assert hw.plant.power == 0
                with pytest.raises(HardwareError):
                    checked.apply_faults(FaultSpec(latency=0.001))
        finally:
            checked.close()
    real = NxtHardware(PlantConfig(kind="nxt"), 0.01)
    with pytest.raises(HardwareError) as exc:
        real.start(0.0, 0.0)
    assert exc.value.reason == "nxt_not_ready" and "no NXT on USB" in str(exc.value)     # (no brick on this host)
    with pytest.raises(HardwareError) as exc:
        real.disturb(0.1)
    assert exc.value.reason == "not_supported"


def test_the_emulated_robot_is_held_until_the_loop_reads_it_and_held_again_at_the_stop():
    """The person holding the robot lets go when the loop runs: between the calibration and the first reading
    (the recording and the loop's thread start there, ~0.25 s) the robot stays at its lean; it used to fall
    freely from 0.6 deg to 2 deg in that time, because the physics caught up with it only after the release."""
    hw = EmulatedNxtHardware(PlantConfig(kind="emulated"), 0.01)
    try:
        hw.start(math.radians(0.6), 0.0)
        time.sleep(0.25)
        assert hw.read().true_state[0] == pytest.approx(math.radians(0.6), abs=1e-4)
        time.sleep(0.1)                                   # released: it leans on, no motor yet
        assert hw.read().true_state[0] > math.radians(0.7)
        hw.motors_off()
        held = hw.read().true_state[0]
        time.sleep(0.1)
        assert hw.read().true_state[0] == held           # held again from the stop on
    finally:
        hw.close()


def test_nxt_plants_track_the_gyro_offset_and_report_it():
    """The offset wanders; NXT plants follow it with the balancers' slow low-pass, sample by sample."""
    hw = EmulatedNxtHardware(PlantConfig(kind="emulated"), 0.01)
    try:
        hw.start(0.0, 0.0)
        hw.robot.hold()                                  # someone holds the robot still
        calibrated = hw.read().gyro_offset
        assert calibrated == pytest.approx(600, abs=3)
        hw.robot.gyro_offset += 6.0                   # the sensor warms up: +6 counts at rest
        for _ in range(150):
            m = hw.read()
            hw.write(0.0)
        moved = m.gyro_offset - calibrated
        expected = 6.0 * (1 - 0.999 ** (0.01 / 0.004 * 151))     # a first-order step response
        assert moved == pytest.approx(expected, abs=1.0) and 1.0 < moved < 6.0
    finally:
        hw.close()


def test_offset_estimate_is_in_the_state_records(client):
    client.put("/api/plant", json={"kind": "sim", "fidelity": "nxt"})
    run = client.post("/api/runs", json={"duration": 0.5, "realtime": False, "phi0_deg": 0}).json()
    wait_ended(client.get, run["id"])
    states = messages(client.get(f"/api/runs/{run['id']}/mcap").content)["/pendulum/state"]
    assert all(abs(s["gyro_offset"] - 600) < 3 for s in states) and all("gyro_raw" in s for s in states)


def test_the_run_list_is_newest_first_by_start_time_even_within_one_second(tmp_path):
    from service.records import RunInfo
    from service.runs import RunStore
    store = RunStore(tmp_path)
    # two runs in one second: the later one's random id suffix sorts first half the time
    store.put(RunInfo(id="20261215-175252-ffffff", status="ended", started_at=1_797_357_172.1))
    store.put(RunInfo(id="20261215-175252-000000", status="ended", started_at=1_797_357_172.7))
    store.put(RunInfo(id="20261215-175253-aaaaaa", status="unreadable"))          # no start time: its id's second
    assert [r.id for r in store.listing()] == ["20261215-175253-aaaaaa", "20261215-175252-000000",
                                               "20261215-175252-ffffff"]
