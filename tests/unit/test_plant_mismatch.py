"""Per-parameter model mismatch: [mismatch] table, PlantParameters.with_parameter_mismatch,
the simulator's truth, and every bad input as a one-line ConfigError (CLI exit 2)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant.cli import main as plant_main
from plant.params import (PARAMETER_MISMATCH_FIELDS, ParameterMismatch, PlantParameters)
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.errors import ConfigError
from sbwsim import cli as sim_cli

GOOD = """\
name = "t"
duration = 14.0
speed = 7.0
seed = 1
[excitation]
kind = "sines"
amplitudes = [1.6, 0.8]
frequencies = [0.5, 0.17]
phases = [0.0, 1.0]
[mismatch]
mass = 0.05
yaw_inertia = 0.05
front_cornering_stiffness = -0.05
rear_cornering_stiffness = 0.05
steering_damping = 0.0
[[fault]]
target = "cornering_stiffness"
shape = "step"
start = 4.0
end = 10.0
amplitude = -0.3
"""
ALLOWED = ("mass, yaw_inertia, front_cornering_stiffness, rear_cornering_stiffness, "
           "steering_damping")


def write(tmp_path, text: str):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_mismatch_table_is_read_and_kept_in_the_scenario(tmp_path):
    scenario = load_scenario(write(tmp_path, GOOD))
    assert scenario.mismatch == ParameterMismatch(mass=0.05, yaw_inertia=0.05,
                                                  front_cornering_stiffness=-0.05,
                                                  rear_cornering_stiffness=0.05)
    assert scenario.model_mismatch == 0.0
    assert scenario.mismatch.as_dict()["front_cornering_stiffness"] == -0.05
    partial = load_scenario(write(tmp_path, GOOD.replace("mass = 0.05\n", "").replace(
        "yaw_inertia = 0.05\n", "")))
    assert partial.mismatch.mass == 0.0 and partial.mismatch.yaw_inertia == 0.0
    empty = load_scenario(write(tmp_path, GOOD.split("[mismatch]")[0]))
    assert empty.mismatch == ParameterMismatch() and empty.mismatch.is_zero


def test_with_parameter_mismatch_scales_each_named_parameter_only():
    nominal = PlantParameters()
    mapping = {"mass": 0.1, "yaw_inertia": -0.2, "front_cornering_stiffness": 0.3,
               "rear_cornering_stiffness": -0.4, "steering_damping": 0.49}
    off = nominal.with_parameter_mismatch(mapping)
    for name, field in PARAMETER_MISMATCH_FIELDS.items():
        assert getattr(off, field) == pytest.approx(getattr(nominal, field) * (1 + mapping[name]))
    changed = set(PARAMETER_MISMATCH_FIELDS.values())
    for field in dataclasses.fields(PlantParameters):
        if field.name not in changed:
            assert getattr(off, field.name) == getattr(nominal, field.name)
    assert nominal.with_parameter_mismatch({}) == nominal
    assert nominal.with_parameter_mismatch(ParameterMismatch(mass=0.1)) == \
        nominal.with_parameter_mismatch({"mass": 0.1})


@pytest.mark.parametrize("mapping, message", [
    ({"masss": 0.1}, f"unknown key mismatch.masss = 0.1 (allowed: {ALLOWED})"),
    ({"mass": 0.5}, "mismatch.mass = 0.5 must be < 0.5"),
    ({"mass": -0.5}, "mismatch.mass = -0.5 must be > -0.5"),
    ({"mass": float("nan")}, "mismatch.mass = nan must be finite"),
    ({"mass": float("inf")}, "mismatch.mass = inf must be finite"),
    ({"mass": "0.1"}, "mismatch.mass = '0.1' must be a number, not str"),
    ({"mass": True}, "mismatch.mass = True must be a number, not bool"),
])
def test_with_parameter_mismatch_refuses_bad_input(mapping, message):
    with pytest.raises(ConfigError) as error:
        PlantParameters().with_parameter_mismatch(mapping)
    assert str(error.value) == message


def test_simulator_truth_is_mismatched_and_fault_truth_is_of_nominal(tmp_path):
    scenario = load_scenario(write(tmp_path, GOOD))
    sim = PlantSimulator(scenario)
    nominal = PlantParameters()
    assert sim.nominal_params == nominal
    assert sim.true_params == nominal.with_parameter_mismatch(scenario.mismatch)
    assert sim.true_params.front_cornering_stiffness_n_per_rad == pytest.approx(2375.0)
    # the fault is a fraction of NOMINAL, on top of the mismatched truth; its truth is SI
    assert sim.step_to(5.0).cornering_stiffness_delta_n_per_rad == -750.0
    exact = PlantSimulator(dataclasses.replace(scenario, mismatch=ParameterMismatch()))
    assert exact.step_to(5.0).cornering_stiffness_delta_n_per_rad == -750.0
    a = PlantSimulator(scenario).run(0.01, duration_s=3.0)
    b = PlantSimulator(scenario, nominal.with_parameter_mismatch(scenario.mismatch)).run(
        0.01, duration_s=3.0)
    c = exact.run(0.01, duration_s=3.0)
    assert not np.array_equal(a["yaw_rate_rad_per_s"], c["yaw_rate_rad_per_s"])
    # same truth as a nominal vehicle built with the mismatched values and no [mismatch]
    plain = PlantSimulator(dataclasses.replace(scenario, mismatch=ParameterMismatch()),
                           nominal.with_parameter_mismatch(scenario.mismatch)).run(
        0.01, duration_s=3.0)
    np.testing.assert_array_equal(a["yaw_rate_rad_per_s"], plain["yaw_rate_rad_per_s"])
    assert not np.array_equal(a["yaw_rate_rad_per_s"], b["yaw_rate_rad_per_s"])


def test_damping_fault_on_mismatched_damping():
    base = load_scenario("damping-step-clean")
    sim = PlantSimulator(dataclasses.replace(base, mismatch={"steering_damping": -0.2}))
    assert sim.true_params.steering_damping_n_m_s_per_rad == pytest.approx(0.8 * 301.68)
    assert sim.step_to(5.0).damping_delta_n_m_s_per_rad == pytest.approx(0.4 * 301.68)


def test_replace_with_a_mapping_and_both_mismatches_refused():
    base = load_scenario("paper-fig8")
    assert dataclasses.replace(base, mismatch={"mass": 0.05}).mismatch == \
        ParameterMismatch(mass=0.05)
    with pytest.raises(ConfigError, match="use one"):
        dataclasses.replace(base, mismatch={"mass": 0.05}, model_mismatch=0.1)
    with pytest.raises(ConfigError, match=r"unknown key mismatch.m = 0.1 \(allowed: mass, "):
        dataclasses.replace(base, mismatch={"m": 0.1})


def _bad(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


BAD = [
    (_bad("mass = 0.05", "mas = 0.05"), f"unknown key mismatch.mas = 0.05 (allowed: {ALLOWED})"),
    (_bad("mass = 0.05", "mass_kg = 0.05"),
     f"unknown key mismatch.mass_kg = 0.05 (allowed: {ALLOWED})"),
    (_bad("mass = 0.05", "mass = 0.5"), "mismatch.mass = 0.5 must be < 0.5"),
    (_bad("mass = 0.05", "mass = -0.5"), "mismatch.mass = -0.5 must be > -0.5"),
    (_bad("mass = 0.05", "mass = 0.7"), "mismatch.mass = 0.7 must be < 0.5"),
    (_bad("mass = 0.05", "mass = nan"), "mismatch.mass = nan must be finite"),
    (_bad("mass = 0.05", "mass = -inf"), "mismatch.mass = -inf must be finite"),
    (_bad("mass = 0.05", 'mass = "5%"'), "mismatch.mass = '5%' must be a number, not str"),
    (_bad("mass = 0.05", "mass = true"), "mismatch.mass = True must be a number, not bool"),
    (_bad("mass = 0.05", "mass = [0.05]"), "mismatch.mass = [0.05] must be a number, not list"),
    (_bad("seed = 1", "seed = 1\nmismatch = 0.05").split("[mismatch]")[0],
     "mismatch = 0.05 must be a table [mismatch]"),
    (_bad("seed = 1", "seed = 1\nmodel_mismatch = 0.0"),
     "mismatch = {'mass': 0.05, 'yaw_inertia': 0.05, 'front_cornering_stiffness': -0.05, "
     "'rear_cornering_stiffness': 0.05, 'steering_damping': 0.0} and model_mismatch = 0.0 are "
     "both given: use one ([mismatch] per parameter, or the legacy model_mismatch)"),
    (_bad("front_cornering_stiffness = -0.05", "front_cornering_stiffness = -0.45").replace(
        "amplitude = -0.3", "amplitude = -0.6"),
     "fault[0].amplitude = -0.6 would make the true cornering_stiffness non-positive (total "
     "fraction -1.05 of nominal must be > -1)"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m[:48] for _, m in BAD])
def test_bad_mismatch_table_is_one_line(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert str(error.value) == f"{path}: {message}"


@pytest.mark.parametrize("text, message", BAD, ids=[m[:48] for _, m in BAD])
def test_bad_mismatch_table_exits_2_in_both_clis(tmp_path, capsys, text, message):
    path = write(tmp_path, text)
    assert plant_main(["--scenario", str(path)]) == 2
    assert sim_cli.main([str(path), "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(f"{path}: {message}" in line for line in lines), lines
    assert not (tmp_path / "o").exists()
