"""The recorded files as Foxglove's own reader (@mcap/core, TypeScript) sees them."""
import json
import subprocess
from pathlib import Path

from tests.helpers import wait_ended

SCRIPT = Path(__file__).resolve().parent / "js" / "read_mcap.mjs"


def read_with_mcap_core(path: Path) -> dict:
    proc = subprocess.run(["node", str(SCRIPT), str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_finished_run_is_an_indexed_file_with_json_schema_channels(client, tmp_path):
    run_id = client.post("/api/runs", json={"duration": 1}).json()["id"]
    client.post("/api/controller/adjust", json={"gain": "q0", "percent": 3})
    wait_ended(client.get, run_id)
    path = tmp_path / "run.mcap"
    path.write_bytes(client.get(f"/api/runs/{run_id}/mcap").content)
    seen = read_with_mcap_core(path)
    idx = seen["indexed"]
    assert "error" not in idx, idx
    assert idx["topics"]["/pendulum/state"] == 10 and idx["topics"]["/pendulum/timing"] == 10
    assert idx["topics"]["/pendulum/controller"] == 1
    assert all(enc == "jsonschema" for _, enc in idx["schemas"])
    assert {"pendulum.State", "pendulum.Controller", "pendulum.Event", "pendulum.Timing", "pendulum.Shadow",
            "pendulum.ModelTrust", "foxglove.FrameTransforms", "foxglove.SceneUpdate",
            "foxglove.Log"} == {n for n, _ in idx["schemas"]}
    assert idx["topics"]["/scene"] == 1 and idx["topics"]["/tf"] == 10     # 10 Hz loop: every sample
    assert idx["topics"]["/log"] == idx["topics"]["/pendulum/events"]       # each event, for the Log panel
    assert {"run", "controller", "model", "parameters", "summary"} <= set(idx["metadata"])
    assert seen["complete"] and seen["stream"] == idx["messageCount"]


def test_repaired_crash_file_reads_indexed(client, tmp_path):
    from service.records.mcap_files import repair
    run_id = client.post("/api/runs", json={"duration": 1}).json()["id"]
    wait_ended(client.get, run_id)
    data = client.get(f"/api/runs/{run_id}/mcap").content
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert "error" in read_with_mcap_core(cut)["indexed"]       # what a viewer makes of a killed writer's file
    repair(cut)
    again = read_with_mcap_core(cut)
    assert "error" not in again["indexed"] and again["complete"]
