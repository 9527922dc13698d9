"""Plant and ECU apps in lockstep on one virtual bus: bus.log, determinism, same decisions."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np

from plant.scenario import load_scenario
from sbwsim.buslockstep import run_bus_lockstep
from sbwsim.lockstep import Trace, run_lockstep

PERIOD = 0.01
REPO = Path(__file__).resolve().parents[2]


def short(name: str, duration_s: float):
    return dataclasses.replace(load_scenario(name), duration_s=duration_s)


def test_bus_log_is_candump_format_that_cantools_decodes(tmp_path):
    trace = run_bus_lockstep(short("paper-fig8", 0.05), PERIOD, tmp_path)
    assert isinstance(trace, Trace) and trace.time_s.size == 5
    lines = (tmp_path / "bus.log").read_text().splitlines()
    assert len(lines) == 5 * 12                     # 6 plant (with truth) + 6 ECU frames a tick
    assert lines[0].startswith("(0.000000) vcan0 100#")
    assert lines[-1].startswith("(0.040000) vcan0 211#")
    wanted = [lines[i] for i in (0, 2, 3, 5, 6, 8, 9, 11)]
    result = subprocess.run([sys.executable, "-m", "cantools", "decode", "dbc/sbw.dbc"],
                            input="\n".join(wanted) + "\n", capture_output=True, text=True,
                            check=True, cwd=REPO)
    out = result.stdout
    for name in ("SasSteering(", "YrsYawRate(", "InsSideslip(", "PlantTruth(",
                 "EcuFaultStatus(", "EcuParamFault(", "EcuVirtualSensors(", "EcuRxErrors("):
        assert name in out, out
    assert "SideslipValid: valid" in out and "ObserverStatus:" in out
    assert "Wrong data size" not in out and "Unknown frame id" not in out


def test_runs_are_deterministic_and_isolated(tmp_path):
    scenario = short("yaw-rate-step", 0.5)
    first = run_bus_lockstep(scenario, PERIOD, tmp_path / "a")
    second = run_bus_lockstep(scenario, PERIOD, tmp_path / "b")
    assert (tmp_path / "a" / "bus.log").read_bytes() == (tmp_path / "b" / "bus.log").read_bytes()
    assert np.array_equal(first.estimated_state, second.estimated_state)


def test_without_out_dir_nothing_is_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_bus_lockstep(short("paper-fig8", 0.03), PERIOD, None)
    assert list(tmp_path.iterdir()) == []


def test_same_fault_decisions_as_the_pure_lockstep_within_one_period():
    bus = run_bus_lockstep("paper-fig8-clean", PERIOD, None).metrics()
    pure = run_lockstep("paper-fig8-clean", PERIOD).metrics()
    assert len(bus["faults"]) == len(pure["faults"]) >= 1
    for with_bus, without in zip(bus["faults"], pure["faults"]):
        assert with_bus["target"] == without["target"]
        assert with_bus["detected"] == without["detected"]
        assert with_bus["isolated"] == without["isolated"]
        for key in ("detection_delay_s", "isolation_delay_s"):
            if without[key] is None:
                assert with_bus[key] is None
            else:
                assert abs(with_bus[key] - without[key]) <= PERIOD + 1e-9, key
    assert bus["false_alarms"] == pure["false_alarms"]

