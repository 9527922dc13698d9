"""sbw-sim end to end on a short custom scenario: files, columns, schema, plots and errors."""

from __future__ import annotations

import io
import json

import cantools
import pytest

from ecu.calibration import default_calibration_path
from ecu.fdi.model import FAULT_NAMES
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwsim import cli
from sbwsim.lockstep import STATE_FIELDS, run_lockstep
from sbwsim.traceio import STATE_LABELS, read_trace_csv, trace_columns

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
METRICS_KEYS = {"scenario", "period_s", "duration_s", "faults", "false_alarms", "false_alarms_per_min",
                "false_alarm_events", "not_isolable", "command"}
FAULT_KEYS = {"target", "start", "end", "detected", "detection_delay_s", "isolated", "isolation_delay_s",
              "rmse_rel"}

SCENARIO = """\
name = "cli-test"
description = "5 s, yaw-rate sensor step 3.5-4.5 s (after the ECU's 3 s settling), noise-free"
duration = 5.0
speed = 7.0
seed = 1

[excitation]
kind = "sines"
amplitudes = [1.6, 0.8]
frequencies = [0.5, 0.17]
phases = [0.0, 1.0]

[[fault]]
target = "yaw_rate_sensor"
shape = "step"
start = 3.5
end = 4.5
amplitude = 0.03
"""


@pytest.fixture
def scenario_file(tmp_path):
    path = tmp_path / "cli-test.toml"
    path.write_text(SCENARIO)
    return path


def _one_error_line(capsys) -> str:
    """The one line ``sbw-sim: error: ...`` on stderr (the form of sbw-ecu and sbw-plant)."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("sbw-sim: error: "), err
    return lines[0]


def test_run_writes_trace_metrics_and_plots(scenario_file, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main([str(scenario_file), "--out", str(out), "--seed", "3"]) == 0
    stdout = capsys.readouterr().out.strip().splitlines()
    assert len(stdout) == 1 and "cli-test" in stdout[0] and "yaw_rate_sensor" in stdout[0]
    assert "false alarms" in stdout[0]

    columns = read_trace_csv(out / "trace.csv")
    header = list(columns)
    assert header == trace_columns()
    assert header[0] == "time_s" and header[-1] == "candidates"
    for field in STATE_FIELDS:
        assert f"true_{field}" in header and f"est_{field}" in header
    for name in FAULT_NAMES:
        assert {f"true_{name}", f"est_{name}", f"state_{name}"} <= set(header)
        assert set(columns[f"state_{name}"]) <= set(STATE_LABELS)
    assert len(columns["time_s"]) == 500
    assert float(columns["time_s"][150]) == pytest.approx(1.5)
    assert float(columns["true_yaw_rate_sensor"][400]) == pytest.approx(0.03)
    assert float(columns["true_yaw_rate_sensor"][50]) == 0.0
    assert all(not cell or set(cell.split("+")) <= set(FAULT_NAMES) for cell in columns["candidates"])

    metrics = json.loads((out / "metrics.json").read_text())
    assert METRICS_KEYS <= set(metrics)
    assert metrics["scenario"] == "cli-test" and metrics["period_s"] == 0.01
    assert metrics["command"].startswith("sbw-sim ") and "--seed 3" in metrics["command"]
    assert [f["target"] for f in metrics["faults"]] == ["yaw_rate_sensor"]
    assert FAULT_KEYS <= set(metrics["faults"][0])

    for name in ("states.png", "faults.png"):
        data = (out / name).read_bytes()
        assert data.startswith(PNG_SIGNATURE) and len(data) > 1000


def test_csv_matches_the_trace(scenario_file, tmp_path):
    out = tmp_path / "run"
    assert cli.main([str(scenario_file), "--no-bus", "--out", str(out), "--no-plots"]) == 0
    columns = read_trace_csv(out / "trace.csv")
    trace = run_lockstep(str(scenario_file))
    assert [float(v) for v in columns["est_yaw_rate_rad_per_s"]] == pytest.approx(
        trace.estimated_state[:, 1], rel=1e-8, abs=1e-12)
    assert [float(v) for v in columns["est_yaw_rate_sensor"]] == pytest.approx(
        trace.reconstructed["yaw_rate_sensor"], rel=1e-8, abs=1e-12)
    assert columns["state_yaw_rate_sensor"] == [STATE_LABELS[c] for c in trace.states["yaw_rate_sensor"]]
    assert not list(out.glob("*.png"))


def test_default_out_dir(scenario_file, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main([str(scenario_file), "--no-plots", "--period", "0.005"]) == 0
    assert (tmp_path / "out" / "cli-test-5ms" / "trace.csv").is_file()
    assert "out/cli-test-5ms" in capsys.readouterr().out
    assert cli.default_out_dir("paper-fig8", 0.01).as_posix() == "out/paper-fig8-10ms"
    assert cli.default_out_dir("x", 0.001).as_posix() == "out/x-1ms"


@pytest.mark.parametrize("line, replacement, key", [
    ('speed = 7.0', 'speed = 7.0\ncolour = "red"', "colour"),
    ('duration = 5.0', 'duration = nan', "duration"),
    ('speed = 7.0', 'speed = -7.0', "speed"),
])
def test_bad_scenario_file_is_one_line_exit_2(tmp_path, capsys, line, replacement, key):
    path = tmp_path / "bad.toml"
    path.write_text(SCENARIO.replace(line, replacement))
    assert cli.main([str(path), "--out", str(tmp_path / "o")]) == 2
    message = _one_error_line(capsys)
    assert str(path) in message and key in message
    assert not (tmp_path / "o").exists()


def test_unknown_scenario_name_exit_2(capsys):
    assert cli.main(["no-such-scenario"]) == 2
    assert "no-such-scenario" in _one_error_line(capsys)


def test_bad_calibration_exit_2(scenario_file, tmp_path, capsys):
    calibration = tmp_path / "cal.toml"
    calibration.write_text("[vehicle]\nwheels = 4\n")
    assert cli.main([str(scenario_file), "--calibration", str(calibration), "--out", str(tmp_path / "o")]) == 2
    assert str(calibration) in _one_error_line(capsys)


@pytest.mark.parametrize("flags, named", [
    (["--period", "abc"], "argument --period: must be a number of seconds > 0, got 'abc'"),
    (["--period", "-0.01"], "argument --period: must be a finite number of seconds > 0, got '-0.01'"),
    (["--period", "nan"], "argument --period: must be a finite number of seconds > 0, got 'nan'"),
    (["--seed", "-1"], "argument --seed: must be an integer >= 0, got '-1'"),
    (["--bus", "--no-bus"], "argument --no-bus: not allowed with argument --bus"),
    (["--frobnicate"], "unrecognized arguments: --frobnicate")])
def test_bad_flags_exit_2(scenario_file, tmp_path, capsys, flags, named):
    assert cli.main([str(scenario_file), *flags, "--out", str(tmp_path / "o")]) == 2
    assert _one_error_line(capsys) == f"sbw-sim: error: command line: {named}"
    assert not (tmp_path / "o").exists()


def test_missing_scenario_exit_2(capsys):
    assert cli.main([]) == 2
    assert _one_error_line(capsys) == "sbw-sim: error: command line: the following arguments are required: SCENARIO"


def test_help_exits_0(capsys):
    assert cli.main(["--help"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("usage: sbw-sim ") and "--no-bus" in captured.out and not captured.err


def test_period_out_of_observer_range_exit_2(scenario_file, tmp_path, capsys):
    assert cli.main([str(scenario_file), "--period", "1.0", "--out", str(tmp_path / "o")]) == 2
    assert "period" in _one_error_line(capsys)


def test_default_runs_plant_and_ecu_over_the_virtual_bus(scenario_file, tmp_path):
    """The embedded default: bus.log in candump -L format that cantools decodes with the DBC,
    and the same fault decision as the pure core (--no-bus)."""
    out = tmp_path / "bus"
    assert cli.main([str(scenario_file), "--seed", "7", "--out", str(out), "--no-plots",
                     "--calibration", str(default_calibration_path())]) == 0
    lines = (out / "bus.log").read_text().splitlines()
    database = cantools.database.load_file(str(DEFAULT_DBC_PATH))
    names = set()
    for line in lines[:400]:
        frame = line.split()[2]
        frame_id, data = frame.split("#")
        names.add(database.get_message_by_frame_id(int(frame_id, 16)).name)
        database.decode_message(int(frame_id, 16), bytes.fromhex(data))
    assert {"SasSteering", "YrsYawRate", "InsSideslip", "EcuFaultStatus", "EcuParamFault"} <= names
    bus = json.loads((out / "metrics.json").read_text())
    assert cli.main([str(scenario_file), "--no-bus", "--seed", "7", "--out", str(tmp_path / "pure"),
                     "--no-plots"]) == 0
    pure = json.loads((tmp_path / "pure" / "metrics.json").read_text())
    assert bus["faults"][0]["detected"] and pure["faults"][0]["detected"]
    assert abs(bus["faults"][0]["detection_delay_s"] - pure["faults"][0]["detection_delay_s"]) <= 0.02


def test_progress_lines_when_not_a_terminal():
    stream = io.StringIO()
    progress = cli.StderrProgress("run", stream)
    for k in range(20):
        progress(k / 20)
    progress.done()
    assert stream.getvalue().splitlines() == [f"run {p:3d}%" for p in range(0, 101, 10)]


def test_summary_line():
    metrics = {"scenario": "s", "period_s": 0.001, "false_alarms": 1, "false_alarms_per_min": 0.5,
               "not_isolable": [],
               "faults": [{"target": "damping", "start": 4.0, "end": 10.0, "detected": True,
                           "detection_delay_s": 0.12, "isolated": True, "isolation_delay_s": 0.4,
                           "rmse_rel": 0.031},
                          {"target": "yaw_rate_sensor", "start": 4.0, "end": 10.0, "detected": False,
                           "detection_delay_s": None, "isolated": False, "isolation_delay_s": None,
                           "rmse_rel": None}]}
    line = cli.summary_line(metrics, cli.default_out_dir("s", 0.001))
    assert "\n" not in line and line.startswith("s @ 1 ms: ")
    assert "damping [4-10 s] detected +0.120 s, isolated +0.400 s, rmse 3.1 %" in line
    assert "yaw_rate_sensor [4-10 s] not detected, not isolated" in line
    assert "false alarms 1 (0.50/min)" in line
