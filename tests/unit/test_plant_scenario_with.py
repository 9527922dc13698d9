"""Programmatic scenarios: sign_patterns (16 mismatch mappings) and scenario_with overrides."""

from __future__ import annotations

import dataclasses
import itertools

import pytest

from plant.params import ParameterMismatch, PlantParameters
from plant.scenario import SIGN_PATTERN_PARAMETERS, load_scenario, scenario_with, sign_patterns
from plant.simulator import PlantSimulator
from plant.speed import SpeedProfile
from sbwbus.errors import ConfigError


def test_sixteen_distinct_sign_patterns():
    patterns = sign_patterns(0.05)
    assert len(patterns) == 16
    assert SIGN_PATTERN_PARAMETERS == ("mass", "yaw_inertia", "front_cornering_stiffness",
                                       "rear_cornering_stiffness")
    signs = {tuple(round(p[n] / 0.05) for n in SIGN_PATTERN_PARAMETERS) for p in patterns}
    assert signs == set(itertools.product((1, -1), repeat=4))
    assert patterns[0] == dict.fromkeys(SIGN_PATTERN_PARAMETERS, 0.05)
    assert patterns[-1] == dict.fromkeys(SIGN_PATTERN_PARAMETERS, -0.05)
    for pattern in patterns:                       # each one is a valid mismatch
        PlantParameters().with_parameter_mismatch(pattern)
    patterns[0]["mass"] = 0.3                      # fresh dicts: nothing shared
    assert sign_patterns(0.05)[0]["mass"] == 0.05


@pytest.mark.parametrize("fraction, message", [
    (0.5, "fraction = 0.5 must be < 0.5"), (-0.6, "fraction = -0.6 must be > -0.5"),
    (float("nan"), "fraction = nan must be finite"), ("0.05", "must be a number, not str")])
def test_sign_patterns_refuses_bad_fraction(fraction, message):
    with pytest.raises(ConfigError, match=message):
        sign_patterns(fraction)


def test_scenario_with_overrides_speed_mismatch_duration_seed_name():
    base = load_scenario("no-fault-60s")
    pattern = sign_patterns(0.05)[5]
    variant = scenario_with(base, speed=15.0, mismatch=pattern, duration=20.0, seed=7,
                            name="sweep-5-15")
    assert variant.speed_m_per_s == 15.0 and variant.speed_profile is None
    assert variant.mismatch == ParameterMismatch(**pattern)
    assert (variant.duration_s, variant.seed, variant.name) == (20.0, 7, "sweep-5-15")
    assert dataclasses.replace(variant, speed_m_per_s=7.0, mismatch=ParameterMismatch(),
                               duration_s=60.0, seed=1, name=base.name) == base
    assert scenario_with(base) == base
    sim = PlantSimulator(variant)
    assert sim.true_params == PlantParameters().with_parameter_mismatch(pattern)
    assert sim.step_to(1.0).speed_m_per_s == 15.0


def test_scenario_with_a_speed_profile():
    base = load_scenario("paper-fig8")
    ramp = scenario_with(base, speed={"times": [0.0, 6.0, 12.0], "values": [5.0, 5.0, 15.0]})
    assert ramp.speed_m_per_s == 5.0 and ramp.speed_at(9.0) == 10.0
    profile = SpeedProfile((0.0, 2.0), (3.0, 9.0))
    assert scenario_with(base, speed=profile).speed_profile == profile
    back = scenario_with(ramp, speed=10.0)
    assert back.speed_profile is None and back.speed_at(9.0) == 10.0


@pytest.mark.parametrize("overrides, message", [
    ({"speed": -5.0}, "speed = -5.0 must be > 0"),
    ({"speed": float("nan")}, "speed = nan must be finite"),
    ({"speed": {"times": [1.0], "values": [5.0]}}, "speed.times = [1.0] must start at 0"),
    ({"speed": {"times": [0.0]}}, "missing required key speed.values"),
    ({"mismatch": {"mass": 0.6}}, "mismatch.mass = 0.6 must be < 0.5"),
    ({"mismatch": {"weight": 0.1}}, "unknown key mismatch.weight = 0.1 (allowed: mass, "),
    ({"duration": 0.0}, "duration = 0.0 must be > 0"),
    ({"duration": float("inf")}, "duration = inf must be finite"),
    ({"seed": -1}, "seed = -1 must be an integer >= 0"),
    ({"seed": True}, "seed = True must be an integer >= 0"),
    ({"name": " "}, "name = ' ' must be a non-empty string"),
])
def test_scenario_with_refuses_bad_values(overrides, message):
    with pytest.raises(ConfigError) as error:
        scenario_with(load_scenario("paper-fig8"), **overrides)
    assert str(error.value).startswith(f"scenario_with('paper-fig8'): {message}")
    assert "\n" not in str(error.value)


def test_scenario_with_keeps_the_fault_floor_and_one_kind_of_mismatch():
    base = dataclasses.replace(load_scenario("paper-fig8"), faults=(
        dataclasses.replace(load_scenario("paper-fig8").faults[0], amplitude=-0.7),))
    with pytest.raises(ConfigError, match="would make the true cornering_stiffness non-positive"):
        scenario_with(base, mismatch={"front_cornering_stiffness": -0.35})
    legacy = dataclasses.replace(load_scenario("paper-fig8"), model_mismatch=0.1)
    with pytest.raises(ConfigError, match="use one"):
        scenario_with(legacy, mismatch={"mass": 0.05})
