"""``sbw-ecu replay``: the ECU over a recorded log, deterministic, any python-can format."""

from __future__ import annotations

import dataclasses
import json

import can
import pytest

from ecu.calibration import load_calibration
from ecu.cli import main
from ecu.replay import replay
from plant.scenario import load_scenario
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.errors import ConfigError
from sbwsim.buslockstep import run_bus_lockstep

PERIOD = 0.01


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A bus lockstep log of yaw-rate-step cut to 4.6 s: the fault (from 4 s) is in it."""
    out = tmp_path_factory.mktemp("recorded")
    scenario = dataclasses.replace(load_scenario("yaw-rate-step"), duration_s=4.6)
    run_bus_lockstep(scenario, PERIOD, out)
    return out / "bus.log"


@pytest.fixture(scope="module")
def codec():
    return load_database(DEFAULT_DBC_PATH)


def ecu_lines(path):
    return [line.rsplit(" ", 1)[0] for line in path.read_text().splitlines()
            if line.split()[2][:2] in ("20", "21")]


def test_replay_is_byte_identical_run_to_run(recorded, tmp_path, capsys):
    for name in ("a", "b"):
        assert main(["replay", str(recorded), "--out", str(tmp_path / name)]) == 0
    for file in ("ecu.log", "metrics.json"):
        assert (tmp_path / "a" / file).read_bytes() == (tmp_path / "b" / file).read_bytes()
    err = capsys.readouterr().err
    assert "460 ticks" in err and "metrics.json" in err


def test_replay_reproduces_the_lockstep_ecu_frames(recorded, tmp_path, codec):
    result = replay(recorded, tmp_path, codec, load_calibration())
    assert result.ticks == 460
    assert ecu_lines(result.ecu_log) == ecu_lines(recorded)
    assert result.ecu_log.read_text().splitlines()[0].endswith(" T")


def test_metrics_from_the_truth_frames(recorded, tmp_path, codec):
    result = replay(recorded, tmp_path, codec, load_calibration())
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics == result.metrics
    assert metrics["scenario"] == "bus" and metrics["period_s"] == PERIOD
    (fault,) = metrics["faults"]
    assert fault["target"] == "yaw_rate_sensor"
    assert fault["start"] == pytest.approx(4.0)


def test_log_without_truth_gives_no_metrics(recorded, tmp_path, codec):
    stripped = tmp_path / "no-truth.log"
    stripped.write_text("".join(line for line in recorded.read_text().splitlines(True)
                                if " 500#" not in line))
    result = replay(stripped, tmp_path / "out", codec, load_calibration())
    assert result.metrics is None and not (tmp_path / "out" / "metrics.json").exists()
    assert ecu_lines(result.ecu_log) == ecu_lines(recorded)


def test_asc_log_replays_like_the_candump_log(recorded, tmp_path, codec):
    asc = tmp_path / "bus.asc"
    with can.LogReader(recorded) as reader, can.Logger(asc) as writer:
        for message in reader:
            writer.on_message_received(message)
    result = replay(asc, tmp_path / "out", codec, load_calibration())
    assert result.ticks == 460
    assert result.metrics["faults"][0]["target"] == "yaw_rate_sensor"


def test_missing_log_and_unknown_format_exit_2(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.log"), "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip().endswith("nope.log: log file not found")
    odd = tmp_path / "bus.xyz"
    odd.write_text("x")
    assert main(["replay", str(odd), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bus.xyz" in err and ".xyz" in err


def test_malformed_log_is_a_config_error(tmp_path, codec):
    bad = tmp_path / "bad.log"
    bad.write_text("(0.0) vcan0 100#00\nthis is not candump\n")
    with pytest.raises(ConfigError, match="bad.log: cannot read log"):
        replay(bad, tmp_path / "out", codec, load_calibration())


def test_garbage_blf_exits_2_with_one_line(tmp_path, capsys):
    garbage = tmp_path / "garbage.blf"
    garbage.write_bytes(b"not a blf file")
    assert main(["replay", str(garbage), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "garbage.blf: cannot read log" in err
