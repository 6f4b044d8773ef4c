import json
import re

import pytest

from service.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_design_json_continuous(capsys):
    code, out, _ = run(capsys, "design", "--domain", "continuous", "--model", "published",
                       "--poles", "-3.535+3.536j,-3.535-3.536j,-20", "--json")
    data = json.loads(out)
    assert code == 0
    assert data["kp"] == pytest.approx(-740.88, rel=1e-4)
    assert {"kp", "ki", "kd", "closed_loop_poles"} <= data.keys()
    assert all(len(p) == 2 for p in data["closed_loop_poles"])


def test_design_json_discrete(capsys):
    code, out, _ = run(capsys, "design", "--domain", "discrete", "--model", "published", "--zeta", "0.707",
                       "--wn", "5", "--discretization", "paper", "--json")
    data = json.loads(out)
    assert data["q0"] == pytest.approx(-486.915, rel=1e-3) and "gamma" in data


def test_design_error_names_field(capsys):
    code, _, err = run(capsys, "design", "--zeta", "0.7", "--wn", "5", "--sample-time", "3")
    assert code == 2 and "sample_time" in err and "[0.001, 1.0]" in err


def test_simulate_json(capsys):
    code, out, _ = run(capsys, "simulate", "--fidelity", "full", "--zeta", "0.707", "--wn", "5", "--json")
    data = json.loads(out)
    assert code == 0 and data["fell"] is False and data["metrics"]["settling_time"] < 3


def test_reproduce_writes_report(tmp_path, capsys):
    code, out, err = run(capsys, "reproduce", "--out", str(tmp_path))
    assert code == 0, err
    assert "numbers checked" in out
    report = json.loads((tmp_path / "report.json").read_text())
    rows = {r["quantity"]: r for r in report["rows"]}
    assert rows["kp"]["agrees"] and not rows["ki"]["agrees"]
    assert rows["Gamma (as the paper computed it: Phi B T0)"]["agrees"]
    assert all(r["explanation"] for r in report["rows"] if not r["agrees"])
    zoh = [s for s in report["stability"] if s["gains"] == "discrete (64)-(67)" and "exact ZOH" in s["model"]]
    assert zoh and not any(s["stable"] for s in zoh)
    pid_ideal, pid, linear_ideal, linear, quiet = report["on_the_robot"]
    for row in (pid_ideal, pid):                                           # the paper's PID on the robot
        assert row["fell_at"] is not None and row["stayed_up_30s"] < 0.5
    assert linear_ideal["fell_at"] is None and linear_ideal["p95_abs_phi_deg"] < 0.3
    # on the gearbox as it is the linear law keeps a limit cycle its gearbox part removes
    assert linear["fell_at"] is None and linear["p95_abs_phi_deg"] > 1.0 and linear["p99_abs_volts"] > 3.0
    assert quiet["fell_at"] is None and quiet["stayed_up_30s"] >= 0.95 and quiet["max_wheel_travel_m"] < 0.3
    assert quiet["p95_abs_phi_deg"] < linear["p95_abs_phi_deg"] / 2 and quiet["p99_abs_volts"] < 2.5
    for name in ("figure4.png", "figure5.png", "figure6.png", "region_of_attraction.png", "on_the_robot.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| quantity |" in (tmp_path / "report.md").read_text()


def test_nxt_info_and_gyro_emulated(capsys):
    code, out, _ = run(capsys, "nxt", "info", "--emulated")
    assert code == 0 and "1 brick(s) found" in out and "firmware 1.31" in out and "00:16:53" in out
    code, out, _ = run(capsys, "nxt", "gyro", "--emulated", "--count", "3", "--interval", "0")
    offset = float(re.search(r"calibrated: offset ([0-9.]+) counts", out).group(1))
    assert code == 0 and out.count("raw ") == 3 and abs(offset - 600) < 3      # the robot's gyro, held still


def test_reproduce_without_matplotlib_names_the_extra(tmp_path, capsys, monkeypatch):
    from service.reproduction import figures
    monkeypatch.setattr(figures, "available", lambda: False)
    code, _out, err = run(capsys, "reproduce", "--out", str(tmp_path / "r"))
    assert code == 2 and "nxt-balance[reproduce]" in err and "--no-figures" in err
    assert not (tmp_path / "r").exists()              # refused before anything was written


def test_design_and_simulate_the_balancing_controller(capsys):
    code, out, _ = run(capsys, "design", "--kind", "balance", "--json")
    d = json.loads(out)
    assert code == 0 and d["kind"] == "balance" and d["stable"] and d["sample_time"] == 0.01
    assert {"k_phi", "k_phi_dot", "k_theta", "k_theta_dot", "k_i", "k_u1"} <= d.keys()
    # on the nxt fidelity the balancing controller is the default
    code, out, _ = run(capsys, "simulate", "--fidelity", "nxt", "--duration", "10", "--phi0-deg", "2", "--json")
    s = json.loads(out)
    assert code == 0 and not s["fell"] and s["max_abs_phi_deg_after_2s"] < 2 and s["max_wheel_travel_m"] < 0.3
    code, _, err = run(capsys, "simulate", "--kind", "balance", "--fidelity", "full", "--duration", "1")
    assert code == 2 and "fidelity" in err
    code, _, err = run(capsys, "design", "--kind", "balance", "--weight", "phi=-1")
    assert code == 2 and "weights.phi" in err


def test_robustness_command(capsys):
    code, out, _ = run(capsys, "robustness", "--runs", "20", "--duration", "5", "--json")
    r = json.loads(out)["robustness"]
    assert code == 0 and r["runs"] == 20 and r["stayed_up"] >= 0.95 and r["spread"]["battery_mv"] == [7000, 8400]
    code, _, err = run(capsys, "robustness", "--kind", "pid", "--runs", "2")
    assert code == 2 and "kind" in err


def test_the_robot_client_imports_none_of_the_numerics_and_says_where_the_service_is_missing():
    """`nxt-balance robot ...` talks to a running service over REST: in a fresh interpreter it loads neither numba,
    scipy, python-control nor the service's own code, and with no service there it says so and how to start it."""
    import subprocess
    import sys
    probe = ("import sys\nfrom service.cli import main\ncode = main(['robot', '--url', 'http://127.0.0.1:9', 'show'])\n"
             "heavy = sorted(m for m in ('numba', 'scipy', 'control', 'fastapi', 'usb', 'service.domain', "
             "'service.cli.modeling') if m in sys.modules)\nprint(code, heavy)\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert out.stdout.split("\n")[0] == "2 []", out.stdout + out.stderr
    assert "cannot reach the service at http://127.0.0.1:9" in out.stderr and "nxt-balance serve" in out.stderr
