"""Physical limits of a scenario (plant.limits): named in one line, exit 2 from the CLIs."""

from __future__ import annotations

import math
import tomllib

import cantools
import pytest

from plant import cli as plant_cli
from plant.excitation import RANDOM_COMPONENTS
from plant.limits import (MAX_FAULT, MAX_FREQUENCY, MAX_NOISE, MAX_SPEED, MAX_TORQUE,
                          random_peak_n_m)
from plant.scenario import list_scenarios, load_scenario, parse_scenario, scenario_with
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.errors import ConfigError
from sbwsim import cli as sim_cli

HEAD = 'name = "t"\nduration = 14.0\nspeed = 7.0\n'
SINES = '[excitation]\nkind = "sines"\namplitudes = [1.6, 0.8]\nfrequencies = [0.5, 0.17]\n'


def parse(text: str):
    return parse_scenario(tomllib.loads(text), "scenario.toml")


def fault(target: str, shape: str = "step", **keys) -> str:
    lines = [f'target = "{target}"', f'shape = "{shape}"', "start = 4.0", "end = 10.0"]
    lines += [f"{key} = {value}" for key, value in keys.items()]
    return "[[fault]]\n" + "\n".join(lines) + "\n"


@pytest.mark.parametrize("text, message", [
    (HEAD.replace("14.0", "1e308") + SINES,
     "duration = 1e+308 is above the limit 86400 s (one day)"),
    (HEAD + SINES.replace("[0.5, 0.17]", "[1e6, 0.17]"),
     "excitation.frequencies[0] = 1000000.0 is above the limit 50 Hz (the Nyquist frequency"),
    (HEAD + SINES.replace("[1.6, 0.8]", "[1e9, 0.8]"),
     "excitation.amplitudes = [1000000000.0, 0.8]: the peak torque 1e+09 N m (the sum of "
     "|amplitudes|) is above the limit 64 N m (the range of SasTorque.SteerTorqueCmd"),
    (HEAD + SINES.replace("[1.6, 0.8]", "[40.0, -30.0]"), "the peak torque 70 N m"),
    (HEAD + '[excitation]\nkind = "steps"\ntimes = [0.0, 1e6]\nvalues = [1.0, 0.0]\n',
     "excitation.times[1] = 1000000.0 is above the limit 86400 s"),
    (HEAD + '[excitation]\nkind = "steps"\ntimes = [0.0, 1.0]\nvalues = [1.0, -65.0]\n',
     "excitation.values[1] = -65.0 is above the limit 64 N m"),
    (HEAD + '[excitation]\nkind = "chirp"\namplitude = 1.0\nf0 = 0.1\nf1 = 51.0\n'
            'sweep_duration = 5.0\n', "excitation.f1 = 51.0 is above the limit 50 Hz"),
    (HEAD + '[excitation]\nkind = "chirp"\namplitude = 100.0\nf0 = 0.1\nf1 = 1.0\n'
            'sweep_duration = 5.0\n', "excitation.amplitude = 100.0 is above the limit 64 N m"),
    (HEAD + '[excitation]\nkind = "random"\nrms = 6.0\nbandwidth = 1.5\n',
     "excitation.rms = 6.0: the peak torque 67.8823 N m (rms * sqrt(2 * 64))"),
    (HEAD.replace("7.0", "1000.0") + SINES,
     "speed = 1000.0 is above the limit 100 m/s (the range of InsSpeed.VehicleSpeed"),
    (HEAD.replace("7.0", "1e-9") + SINES,
     "speed = 1e-09 is below the limit 0.1 m/s (the bicycle model is singular at standstill)"),
    (HEAD.replace("speed = 7.0", "speed = { times = [0.0, 1.0], values = [7.0, 150.0] }")
     + SINES, "speed.values[1] = 150.0 is above the limit 100 m/s"),
    (HEAD + SINES + "[noise]\nyaw_rate = 10.0\n",
     "noise.yaw_rate = 10.0 is above the limit 3.2 rad/s (the range of YrsYawRate.YawRate"),
    (HEAD + SINES + fault("cornering_stiffness", amplitude="1e9"),
     "fault[0].amplitude = 1000000000.0 is above the limit 2 (+-200 % of nominal C_af)"),
    (HEAD + SINES + fault("yaw_rate_sensor", amplitude="-2.0"),
     "fault[0].amplitude = -2.0 is above the limit 1.6 rad/s"),
    (HEAD + SINES + fault("steering_angle_sensor", "sine", amplitude="0.01", period="1e-6"),
     "fault[0].period = 1e-06 is below the limit 0.02 s"),
    (HEAD + SINES + fault("damping", "random", hold="1e-300", low="-0.3", high="0.5"),
     "fault[0].hold = 1e-300 is below the limit 0.02 s"),
    (HEAD + SINES + fault("damping", "random", hold="1.0", low="-0.3", high="5.0"),
     "fault[0].high = 5.0 is above the limit 2"),
    (HEAD + SINES + fault("yaw_rate_sensor", amplitude="0.1").replace("10.0", "1e300"),
     "fault[0].end = 1e+300 is above the limit 86400 s"),
])
def test_a_physically_impossible_value_names_key_value_and_limit(text, message):
    with pytest.raises(ConfigError, match="^scenario.toml: ") as caught:
        parse(text)
    assert message in str(caught.value)
    assert "\n" not in str(caught.value)


def test_every_shipped_scenario_is_within_the_limits():
    for name in list_scenarios():
        load_scenario(name)


def test_values_at_the_limits_are_accepted():
    parse(HEAD.replace("14.0", "86400.0") + SINES.replace("[1.6, 0.8]", "[32.0, -32.0]")
          .replace("[0.5, 0.17]", "[50.0, 0.0]"))
    parse(HEAD.replace("7.0", "100.0") + '[excitation]\nkind = "random"\nrms = 5.65\n'
                                          'bandwidth = 1.5\n')


def test_overrides_are_held_to_the_limits_too():
    with pytest.raises(ConfigError, match=r"^scenario_with\('paper-fig8'\): duration = 1000000.0 "
                                          r"is above the limit 86400 s"):
        scenario_with(load_scenario("paper-fig8"), duration=1e6)


def test_the_dbc_ranges_behind_the_limits():
    database = cantools.database.load_file(DEFAULT_DBC_PATH)

    def limit(message: str, signal: str) -> float:
        s = database.get_message_by_name(message).get_signal_by_name(signal)
        assert s.minimum == -s.maximum or s.minimum == 0.0
        return s.maximum

    assert MAX_TORQUE.value == limit("SasTorque", "SteerTorqueCmd")
    assert MAX_SPEED.value == limit("InsSpeed", "VehicleSpeed")
    assert MAX_FAULT["yaw_rate_sensor"].value == limit("PlantTruth", "TruthYrsFault")
    assert MAX_FAULT["steering_angle_sensor"].value == limit("PlantTruth", "TruthSasFault")
    nominal_caf, nominal_rs = 2500.0, 301.68        # plant/vehicle.toml
    assert MAX_FAULT["cornering_stiffness"].value * nominal_caf \
        <= limit("PlantTruth", "TruthDeltaCaf")
    assert MAX_FAULT["damping"].value * nominal_rs <= limit("PlantTruth", "TruthDeltaRs")
    for key, (message, signal) in {"sideslip": ("InsSideslip", "Sideslip"),
                                   "yaw_rate": ("YrsYawRate", "YawRate"),
                                   "steering_angle": ("SasSteering", "SteerAngle"),
                                   "steering_rate": ("SasSteering", "SteerRate")}.items():
        assert MAX_NOISE[key].value == limit(message, signal)
    sensor_period = database.get_message_by_name("SasSteering").cycle_time / 1000.0
    assert MAX_FREQUENCY.value == 0.5 / sensor_period


def test_the_random_excitation_peak_is_its_largest_possible_value():
    amplitude = 1.0 * math.sqrt(2.0 / RANDOM_COMPONENTS)       # each of the N components
    assert random_peak_n_m(1.0, RANDOM_COMPONENTS) == pytest.approx(RANDOM_COMPONENTS * amplitude)


@pytest.fixture
def overflowing(tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text(HEAD.replace("14.0", "1e308") + SINES)
    return path


def test_sbw_sim_exits_2_on_a_1e308_s_duration_not_an_overflow_traceback(overflowing, capsys):
    assert sim_cli.main([str(overflowing), "--no-bus", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"sbw-sim: error: {overflowing}: duration = 1e+308 is above the limit 86400 s "
                   f"(one day)"]


def test_sbw_plant_exits_2_on_it(overflowing, capsys):
    assert plant_cli.main(["-i", "virtual", "--scenario", str(overflowing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("sbw-plant: error: ") and "above the limit 86400 s" in err[-1]


def test_a_key_with_a_line_break_stays_one_line():
    r"""Found by tests/unit/test_fuzz_loaders.py: an unknown key "\n" split the error in two lines."""
    with pytest.raises(ConfigError) as caught:
        parse(HEAD + '"a\\nb" = 1\n' + SINES)
    assert len(str(caught.value).splitlines()) == 1 and "unknown key a\\nb = 1" in str(caught.value)
