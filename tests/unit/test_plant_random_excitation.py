"""kind = "random" excitation: rms, band limit, seeding, continuous time, validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant.cli import main as plant_main
from plant.excitation import RANDOM_COMPONENTS, ExcitationSpec, RandomTorque
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.errors import ConfigError
from sbwsim import cli as sim_cli

SPEC = ExcitationSpec(kind="random", rms_n_m=1.2, bandwidth_hz=1.5)
HEAD = """\
name = "t"
duration = 20.0
speed = 7.0
seed = 3
"""
GOOD = HEAD + """[excitation]
kind = "random"
rms = 1.2
bandwidth = 1.5
"""


def sampled(torque, duration: float, rate: float) -> np.ndarray:
    return np.array([torque(k / rate) for k in range(int(duration * rate))])


@pytest.mark.parametrize("seed", [0, 1, 7])
@pytest.mark.parametrize("rms, bandwidth", [(1.2, 1.5), (0.5, 4.0)])
def test_rms_over_a_long_window(seed, rms, bandwidth):
    x = sampled(RandomTorque(rms, bandwidth, seed), 600.0, 40.0)
    assert np.sqrt(np.mean(x ** 2)) == pytest.approx(rms, rel=0.02)
    assert abs(x.mean()) < 0.05 * rms


def test_nothing_above_the_bandwidth():
    torque = RandomTorque(1.2, 1.5, 5)
    frequencies = torque.frequencies_hz
    assert frequencies.size == RANDOM_COMPONENTS
    assert frequencies.min() > 0.0 and frequencies.max() <= 1.5
    # every slot of (0, B] has its component: the band is covered evenly
    assert np.array_equal(np.floor(frequencies / 1.5 * RANDOM_COMPONENTS - 1e-12),
                          np.arange(RANDOM_COMPONENTS))
    rate, duration = 20.0, 800.0
    x = sampled(torque, duration, rate)
    power = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    f = np.fft.rfftfreq(x.size, 1.0 / rate)
    assert power[f > 1.6].sum() < 1e-6 * power.sum()
    assert power[f < 0.75].sum() == pytest.approx(0.5 * power.sum(), rel=0.15)


def test_same_seed_same_signal_other_seed_other_signal():
    t = np.linspace(0.0, 30.0, 3001)
    a = [SPEC.torque_function(1)(x) for x in t]
    assert a == [SPEC.torque_function(1)(x) for x in t]
    b = [SPEC.torque_function(2)(x) for x in t]
    assert np.corrcoef(a, b)[0, 1] < 0.5
    own = dataclasses.replace(SPEC, seed=11)
    assert [own.torque_function(1)(x) for x in t] == [own.torque_function(2)(x) for x in t]
    assert own.torque_n_m(0.37) == own.torque_function(99)(0.37)
    assert SPEC.torque_n_m(0.37) == SPEC.torque_function(0)(0.37)


def test_evaluable_at_any_time_and_smooth():
    torque = SPEC.torque_function(4)
    for t in (0.0, 1e-7, 0.0004999, 3.14159, 1234.5678):
        assert np.isfinite(torque(t)) and isinstance(torque(t), float)
    h = 1e-6
    slope_bound = 2 * np.pi * 1.5 * 1.2 * np.sqrt(2 * RANDOM_COMPONENTS)
    for t in np.linspace(0.0, 20.0, 101):
        assert abs(torque(t + h) - torque(t)) <= slope_bound * h


def test_simulator_uses_the_run_seed_unless_the_excitation_has_its_own(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(GOOD)
    scenario = load_scenario(path)
    assert scenario.excitation == ExcitationSpec(kind="random", rms_n_m=1.2, bandwidth_hz=1.5)
    a = PlantSimulator(scenario).run(0.01, duration_s=5.0)
    again = PlantSimulator(scenario).run(0.01, duration_s=5.0)
    np.testing.assert_array_equal(a["torque_command_n_m"], again["torque_command_n_m"])
    np.testing.assert_array_equal(a["yaw_rate_rad_per_s"], again["yaw_rate_rad_per_s"])
    other = PlantSimulator(dataclasses.replace(scenario, seed=4)).run(0.01, duration_s=5.0)
    assert not np.array_equal(a["torque_command_n_m"], other["torque_command_n_m"])
    np.testing.assert_array_equal(a["torque_command_n_m"],
                                  [SPEC.torque_function(3)(t) for t in a["time_s"]])
    path.write_text(GOOD + "seed = 42\n")
    fixed = load_scenario(path)
    assert fixed.excitation.seed == 42
    x = PlantSimulator(fixed).run(0.01, duration_s=2.0)["torque_command_n_m"]
    y = PlantSimulator(dataclasses.replace(fixed, seed=9)).run(0.01, duration_s=2.0)
    np.testing.assert_array_equal(x, y["torque_command_n_m"])


def test_truth_does_not_depend_on_the_sampling_period(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(GOOD)
    scenario = load_scenario(path)
    fast = PlantSimulator(scenario).run(0.001, duration_s=4.0)
    slow = PlantSimulator(scenario).run(0.02, duration_s=4.0)
    np.testing.assert_array_equal(fast["yaw_rate_rad_per_s"][::20], slow["yaw_rate_rad_per_s"])


BAD = [
    ("rms = 1.2", "rms = 0.0", "excitation.rms = 0.0 must be > 0"),
    ("rms = 1.2", "rms = -1.2", "excitation.rms = -1.2 must be > 0"),
    ("rms = 1.2", "rms = nan", "excitation.rms = nan must be finite"),
    ("rms = 1.2", "rms = inf", "excitation.rms = inf must be finite"),
    ("rms = 1.2", 'rms = "1.2"', "excitation.rms = '1.2' must be a number, not str"),
    ("rms = 1.2\n", "", "missing required key excitation.rms"),
    ("bandwidth = 1.5", "bandwidth = 0.0", "excitation.bandwidth = 0.0 must be > 0"),
    ("bandwidth = 1.5", "bandwidth = -1.0", "excitation.bandwidth = -1.0 must be > 0"),
    ("bandwidth = 1.5", "bandwidth = 10.5", "excitation.bandwidth = 10.5 must be <= 10 Hz"),
    ("bandwidth = 1.5", "bandwidth = nan", "excitation.bandwidth = nan must be finite"),
    ("bandwidth = 1.5", "bandwidth = [1.5]",
     "excitation.bandwidth = [1.5] must be a number, not list"),
    ("bandwidth = 1.5\n", "", "missing required key excitation.bandwidth"),
    ("bandwidth = 1.5", "bandwidth = 1.5\nseed = -1", "excitation.seed = -1 must be an integer >= 0"),
    ("bandwidth = 1.5", "bandwidth = 1.5\nseed = 1.5", "excitation.seed = 1.5 must be an integer >= 0"),
    ("bandwidth = 1.5", "bandwidth = 1.5\nseed = true",
     "excitation.seed = True must be an integer >= 0"),
    ("bandwidth = 1.5", 'bandwidth = 1.5\nseed = "1"',
     "excitation.seed = '1' must be an integer >= 0"),
    ('kind = "random"', 'kind = "randm"',
     "excitation.kind = 'randm' must be one of 'sines', 'steps', 'chirp', 'random'"),
]


def _text(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


@pytest.mark.parametrize("old, new, message", BAD, ids=[m for _, _, m in BAD])
def test_bad_random_excitation_is_one_line_and_exit_2(tmp_path, capsys, old, new, message):
    path = tmp_path / "bad.toml"
    path.write_text(_text(old, new))
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert str(error.value) == f"{path}: {message}"
    assert plant_main(["--scenario", str(path)]) == 2
    assert sim_cli.main([str(path), "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(f"{path}: {message}" in line for line in lines), lines


@pytest.mark.parametrize("extra", ["amplitude = 1.0", "frequencies = [0.5]", "phases = [0.0]"])
def test_keys_of_other_kinds_are_refused(tmp_path, extra):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD + extra + "\n")
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    key, value = extra.split(" = ")
    assert str(error.value).startswith(f"{path}: unknown key excitation.{key} = ")
    assert "(allowed: kind, rms, bandwidth, seed)" in str(error.value)
