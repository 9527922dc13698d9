"""Scenario files: every shipped one loads; every bad input is a one-line ConfigError."""

from __future__ import annotations

import dataclasses

import pytest

from plant.excitation import REFERENCE_EXCITATION, ExcitationSpec
from plant.faults import FaultSpec
from plant.params import ParameterMismatch
from plant.speed import SpeedProfile
from plant.scenario import list_scenarios, load_scenario
from plant.sensors import REFERENCE_NOISE, SensorNoise
from sbwbus.errors import ConfigError

BASE_NAMES = ("paper-fig6", "paper-fig8", "paper-fig9-11", "yaw-rate-step",
              "steering-angle-step", "yaw-rate-ramp", "damping-step",
              "ill-posed-caf-delta-bias", "no-fault-60s", "speed-ramp-caf", "random-steer-caf",
              "random-steer-no-fault", "intermittent-yaw-rate", "caf-piecewise",
              "no-fault-mismatch", "damping-step-v12", "yaw-rate-step-v15")
RANDOM_STEERING = ExcitationSpec(kind="random", rms_n_m=1.2, bandwidth_hz=1.5)
# Shipped scenarios (and their -clean twins) that differ from the reference 7 m/s sines drive.
SPEEDS = {"damping-step-v12": 12.0, "yaw-rate-step-v15": 15.0, "speed-ramp-caf": 5.0}
EXCITATIONS = {"random-steer-caf": RANDOM_STEERING, "random-steer-no-fault": RANDOM_STEERING}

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
[noise]
yaw_rate = 5.2e-3
[[fault]]
target = "cornering_stiffness"
shape = "step"
start = 4.0
end = 10.0
amplitude = -0.3
"""


def test_shipped_scenarios_are_listed_and_load():
    names = list_scenarios()
    assert set(names) == set(BASE_NAMES) | {f"{n}-clean" for n in BASE_NAMES}
    for name in names:
        scenario = load_scenario(name)
        assert scenario.name == name
        assert scenario.source == f"plant/scenarios/{name}.toml"
        base = name.removesuffix("-clean")
        assert scenario.excitation == EXCITATIONS.get(base, REFERENCE_EXCITATION)
        assert scenario.speed_m_per_s == SPEEDS.get(base, 7.0)
        assert (scenario.speed_profile is None) == (base != "speed-ramp-caf")
        assert scenario.mismatch.is_zero == (base != "no-fault-mismatch")
        assert scenario.model_mismatch == 0.0 and scenario.seed == 1
        assert scenario.noise == (SensorNoise() if name.endswith("-clean") else REFERENCE_NOISE)


@pytest.mark.parametrize("name", BASE_NAMES)
def test_clean_twin_differs_only_by_noise(name):
    noisy, clean = load_scenario(name), load_scenario(f"{name}-clean")
    assert dataclasses.replace(clean, name=noisy.name, description=noisy.description,
                               noise=noisy.noise, source=noisy.source) == noisy


def test_paper_scenarios_content():
    fig8 = load_scenario("paper-fig8")
    assert fig8.duration_s == 14.0 and fig8.seed == 1
    assert fig8.faults == (FaultSpec("cornering_stiffness", "step", 4.0, 10.0, amplitude=-0.3),)
    fig9 = load_scenario("paper-fig9-11")
    assert fig9.duration_s == 16.0
    assert fig9.faults == (
        FaultSpec("yaw_rate_sensor", "triangle", 4.0, 12.0, amplitude=0.05, period_s=4.0),
        FaultSpec("damping", "random", 4.0, 12.0, hold_s=1.0, low=-0.3, high=0.6))
    assert load_scenario("paper-fig6").faults == ()
    assert load_scenario("no-fault-60s").duration_s == 60.0
    assert {f.target for f in load_scenario("ill-posed-caf-delta-bias").faults} == \
        {"cornering_stiffness", "steering_angle_sensor"}
    assert load_scenario("yaw-rate-ramp").faults[0].shape == "ramp"
    assert load_scenario("damping-step").faults[0].amplitude == 0.4


def test_new_scenarios_content():
    cs = "cornering_stiffness"
    ramp = load_scenario("speed-ramp-caf")
    assert ramp.duration_s == 16.0
    assert ramp.speed_profile == SpeedProfile((0.0, 6.0, 12.0), (5.0, 5.0, 15.0))
    assert ramp.faults == (FaultSpec(cs, "step", 4.0, 14.0, amplitude=-0.3),)
    random_caf = load_scenario("random-steer-caf")
    assert random_caf.duration_s == 20.0
    assert random_caf.faults == (FaultSpec(cs, "step", 4.0, 16.0, amplitude=-0.25),)
    quiet = load_scenario("random-steer-no-fault")
    assert quiet.duration_s == 120.0 and quiet.faults == ()
    intermittent = load_scenario("intermittent-yaw-rate")
    assert intermittent.duration_s == 14.0
    assert intermittent.faults == tuple(FaultSpec("yaw_rate_sensor", "step", s, s + 1.0,
                                                  amplitude=0.03) for s in (4.0, 7.0, 10.0))
    piecewise = load_scenario("caf-piecewise")
    assert piecewise.duration_s == 14.0
    assert piecewise.faults == (FaultSpec(cs, "step", 4.0, 8.0, amplitude=-0.2),
                                FaultSpec(cs, "step", 8.0, 12.0, amplitude=-0.4))
    mismatch = load_scenario("no-fault-mismatch")
    assert mismatch.duration_s == 120.0 and mismatch.faults == ()
    assert mismatch.mismatch == ParameterMismatch(mass=0.05, yaw_inertia=0.05,
                                                  rear_cornering_stiffness=-0.05)
    for variant, original, speed in (("damping-step-v12", "damping-step", 12.0),
                                     ("yaw-rate-step-v15", "yaw-rate-step", 15.0)):
        assert dataclasses.replace(load_scenario(variant), name=original, speed_m_per_s=7.0,
                                   description=load_scenario(original).description,
                                   source=load_scenario(original).source) == \
            load_scenario(original)
        assert load_scenario(variant).speed_m_per_s == speed


def test_load_by_path(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(GOOD)
    scenario = load_scenario(path)
    assert scenario.source == str(path) and scenario.model_mismatch == 0.0
    assert scenario.noise == SensorNoise(yaw_rate_rad_per_s=5.2e-3)
    assert load_scenario(str(path)) == scenario


def replace_line(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


BAD = [
    # (toml text, exact message after "<file>: ")
    (replace_line("duration = 14.0", "duration = -1.0"), "duration = -1.0 must be > 0"),
    (replace_line("speed = 7.0", "speed = -7.0"), "speed = -7.0 must be > 0"),
    (replace_line("speed = 7.0", "speed = nan"), "speed = nan must be finite"),
    (replace_line("duration = 14.0", "duration = inf"), "duration = inf must be finite"),
    (replace_line("duration = 14.0", 'duration = "14"'),
     "duration = '14' must be a number, not str"),
    (replace_line("amplitude = -0.3", "amplitude = nan"), "fault[0].amplitude = nan must be finite"),
    (replace_line('target = "cornering_stiffness"', 'target = "tyre"'),
     "fault[0].target = 'tyre' must be one of 'cornering_stiffness', 'damping', "
     "'yaw_rate_sensor', 'steering_angle_sensor'"),
    (replace_line('shape = "step"', 'shape = "square"'),
     "fault[0].shape = 'square' must be one of 'step', 'ramp', 'triangle', 'sine', 'random', "
     "'intermittent'"),
    (replace_line("start = 4.0", "start = 10.0"), "fault[0].start = 10.0 must be < fault[0].end = 10.0"),
    (replace_line("end = 10.0", "end = 4.0"), "fault[0].start = 4.0 must be < fault[0].end = 4.0"),
    (replace_line("start = 4.0\n", ""), "missing required key fault[0].start"),
    (replace_line("amplitude = -0.3", "amplitude = -1.2"),
     "fault[0].amplitude = -1.2 would make the true cornering_stiffness non-positive (total "
     "fraction -1.2 of nominal must be > -1)"),
    (replace_line('kind = "sines"', 'kind = "noise"'),
     "excitation.kind = 'noise' must be one of 'sines', 'steps', 'chirp', 'random'"),
    (replace_line("phases = [0.0, 1.0]", "phases = [0.0]"),
     "excitation.phases = [0.0] must have as many entries as excitation.amplitudes (2)"),
    (replace_line("amplitudes = [1.6, 0.8]", 'amplitudes = [1.6, "x"]'),
     "excitation.amplitudes[1] = 'x' must be a number, not str"),
    (replace_line("frequencies = [0.5, 0.17]", "frequencies = 0.5"),
     "excitation.frequencies = 0.5 must be a non-empty list of numbers"),
    (replace_line("yaw_rate = 5.2e-3", "yaw_rate = -5.2e-3"), "noise.yaw_rate = -0.0052 must be >= 0"),
    (replace_line("seed = 1", "seed = -1"), "seed = -1 must be an integer >= 0"),
    (replace_line("seed = 1", "seed = 1.5"), "seed = 1.5 must be an integer >= 0"),
    (replace_line("seed = 1", "model_mismatch = 1.0"), "model_mismatch = 1.0 must be < 1"),
    (replace_line('name = "t"', 'name = " "'), "name = ' ' must not be empty"),
    (replace_line('name = "t"\n', ""), "missing required key name"),
    (GOOD.split("[excitation]")[0], "missing required key excitation"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m[:40] for _, m in BAD])
def test_bad_scenario_names_file_key_and_value(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert str(error.value) == f"{path}: {message}"
    assert error.value.source == str(path)


UNKNOWN = [
    (replace_line("duration = 14.0", "duration = 14.0\ndurration = 3.0"), "unknown key durration = 3.0"),
    (replace_line("amplitude = -0.3", "amplitude = -0.3\namplitud = -0.3"),
     "unknown key fault[0].amplitud = -0.3"),
    (replace_line("amplitude = -0.3", "amplitude = -0.3\nperiod = 4.0"),
     "unknown key fault[0].period = 4.0"),
    (replace_line('kind = "sines"', 'kind = "sines"\nf0 = 1.0'), "unknown key excitation.f0 = 1.0"),
    (replace_line("yaw_rate = 5.2e-3", "yaw = 5.2e-3"), "unknown key noise.yaw = 0.0052"),
]


@pytest.mark.parametrize("text, start", UNKNOWN, ids=[s for _, s in UNKNOWN])
def test_unknown_keys_at_every_level(tmp_path, text, start):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert str(error.value).startswith(f"{path}: {start} (allowed: ")
    assert "\n" not in str(error.value)


def test_other_excitation_kinds_and_fault_shapes(tmp_path):
    path = tmp_path / "kinds.toml"
    text = GOOD.split("[excitation]")[0] + """
[excitation]
kind = "chirp"
amplitude = 1.0
f0 = 0.1
f1 = 2.0
sweep_duration = 10.0
[[fault]]
target = "damping"
shape = "random"
start = 0.0
end = 3.0
hold = 0.5
low = -0.2
high = 0.2
[[fault]]
target = "steering_angle_sensor"
shape = "intermittent"
start = 1.0
end = 3.0
amplitude = 0.01
period = 0.4
"""
    path.write_text(text)
    scenario = load_scenario(path)
    assert scenario.excitation.kind == "chirp" and scenario.excitation.sweep_duration_s == 10.0
    assert [f.shape for f in scenario.faults] == ["random", "intermittent"]
    path.write_text(text.replace("hold = 0.5\n", ""))
    with pytest.raises(ConfigError, match="missing required key fault\\[0\\].hold"):
        load_scenario(path)
    path.write_text(text.replace("low = -0.2", "low = 0.3"))
    with pytest.raises(ConfigError, match=r"fault\[0\].low = 0.3 must be <= fault\[0\].high"):
        load_scenario(path)


def test_steps_excitation_validation(tmp_path):
    path = tmp_path / "steps.toml"
    head = GOOD.split("[excitation]")[0]
    path.write_text(head + '[excitation]\nkind = "steps"\ntimes = [0.0, 2.0]\nvalues = [1.0, 0.0]\n')
    assert load_scenario(path).excitation.values_n_m == (1.0, 0.0)
    path.write_text(head + '[excitation]\nkind = "steps"\ntimes = [2.0, 1.0]\nvalues = [1.0, 0.0]\n')
    with pytest.raises(ConfigError, match=r"excitation.times = \[2.0, 1.0\] must be strictly"):
        load_scenario(path)


def test_structural_errors(tmp_path):
    path = tmp_path / "bad.toml"
    head = GOOD.split("[[fault]]")[0]
    path.write_text(head + "[fault]\ntarget = \"damping\"\n")
    with pytest.raises(ConfigError, match="must be an array of tables"):
        load_scenario(path)
    path.write_text(GOOD.replace("[noise]\nyaw_rate = 5.2e-3\n", "").replace(
        "seed = 1", "seed = 1\nnoise = 3.0"))
    with pytest.raises(ConfigError, match=r"noise = 3.0 must be a table \[noise\]"):
        load_scenario(path)
    path.write_text("name = = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML") as error:
        load_scenario(path)
    assert "\n" not in str(error.value)
    with pytest.raises(ConfigError, match="scenario file not found"):
        load_scenario(tmp_path / "absent.toml")


def test_unknown_shipped_name():
    with pytest.raises(ConfigError) as error:
        load_scenario("paper-fig99")
    assert str(error.value).startswith("plant/scenarios: unknown scenario 'paper-fig99' "
                                       "(shipped: caf-piecewise, ")
