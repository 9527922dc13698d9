"""Speed profile V(t): parsing, interpolation, the plant integrates with V(t), the sideslip
validity and the InsSpeed frame follow it, every bad input is one line (CLI exit 2)."""

from __future__ import annotations

import dataclasses
import uuid

import can
import numpy as np
import pytest

from plant.app import PlantApp
from plant.cli import main as plant_main
from plant.dynamics import step
from plant.params import PlantParameters
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from plant.speed import SpeedProfile
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.errors import ConfigError
from sbwsim import cli as sim_cli

GOOD = """\
name = "t"
duration = 16.0
speed = { times = [0.0, 6.0, 12.0], values = [5.0, 5.0, 15.0] }
seed = 1
[excitation]
kind = "sines"
amplitudes = [1.6, 0.8]
frequencies = [0.5, 0.17]
phases = [0.0, 1.0]
"""
PROFILE = SpeedProfile((0.0, 6.0, 12.0), (5.0, 5.0, 15.0))


def load(tmp_path, text: str = GOOD):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return load_scenario(path)


def test_piecewise_linear_held_after_the_last_point():
    assert [PROFILE.at(t) for t in (-1.0, 0.0, 3.0, 6.0, 9.0, 12.0, 13.0, 1e6)] == \
        [5.0, 5.0, 5.0, 5.0, 10.0, 15.0, 15.0, 15.0]
    assert PROFILE.at(7.5) == pytest.approx(7.5)
    assert SpeedProfile((0,), (7,)).at(100.0) == 7.0
    assert SpeedProfile([0, 1], [2, 4]).times_s == (0.0, 1.0)     # lists -> float tuples
    assert PROFILE.initial_m_per_s == 5.0


def test_scenario_keeps_the_initial_speed_and_the_profile(tmp_path):
    scenario = load(tmp_path)
    assert scenario.speed_m_per_s == 5.0 and scenario.speed_profile == PROFILE
    assert scenario.speed_at(9.0) == 10.0 and scenario.speed_at(20.0) == 15.0
    constant = load_scenario("paper-fig8")
    assert constant.speed_profile is None and constant.speed_at(3.0) == 7.0
    assert load(tmp_path, GOOD.replace("values = [5.0, 5.0, 15.0]", "values = [5, 5, 15]")
                ).speed_profile == PROFILE


def test_replacing_the_speed_of_a_profiled_scenario():
    scenario = dataclasses.replace(load_scenario("paper-fig8"), speed_profile=PROFILE,
                                   speed_m_per_s=5.0)
    with pytest.raises(ConfigError, match="must be the profile's initial speed 5.0"):
        dataclasses.replace(scenario, speed_m_per_s=10.0)
    plain = dataclasses.replace(scenario, speed_profile=None, speed_m_per_s=10.0)
    assert plain.speed_at(11.0) == 10.0


def test_samples_and_sideslip_validity_follow_v_of_t(tmp_path):
    run = PlantSimulator(load(tmp_path)).run(0.01)
    np.testing.assert_allclose(run["speed_m_per_s"], [PROFILE.at(t) for t in run["time_s"]])
    slow = dataclasses.replace(load(tmp_path), speed_m_per_s=0.5,
                               speed_profile=SpeedProfile((0.0, 2.0), (0.5, 3.0)))
    sim = PlantSimulator(slow)
    assert sim.step_to(0.3).sideslip_valid is False     # V = 0.875 < 1 m/s
    assert sim.step_to(0.5).sideslip_valid is True      # V = 1.125


def test_the_plant_integrates_with_v_of_t(tmp_path):
    scenario = load(tmp_path)
    params = PlantParameters()
    sim = PlantSimulator(scenario, params)
    dt = sim.dt_internal_s
    x = (0.0, 0.0, 0.0, 0.0)
    for k in range(9000):                               # to 9 s, through the ramp
        x = step(x, (scenario.excitation.torque_n_m(k * dt), 0.0, 0.0), dt, params,
                 PROFILE.at(k * dt))
    sample = sim.step_to(9.0)
    assert (sample.sideslip_rad, sample.yaw_rate_rad_per_s, sample.steering_angle_rad,
            sample.steering_rate_rad_per_s) == x
    # identical to the constant 5 m/s before the ramp starts, different after
    constant = dataclasses.replace(scenario, speed_profile=None)
    a = PlantSimulator(scenario).run(0.01)
    b = PlantSimulator(constant).run(0.01)
    before = a["time_s"] <= 6.0
    np.testing.assert_array_equal(a["yaw_rate_rad_per_s"][before], b["yaw_rate_rad_per_s"][before])
    assert np.abs(a["yaw_rate_rad_per_s"][~before] - b["yaw_rate_rad_per_s"][~before]).max() > 1e-3


def test_a_constant_profile_is_the_constant_speed():
    base = load_scenario("paper-fig8-clean")
    flat = dataclasses.replace(base, speed_profile=SpeedProfile((0.0, 5.0), (7.0, 7.0)))
    a, b = PlantSimulator(base).run(0.01), PlantSimulator(flat).run(0.01)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])


def test_the_speed_frame_carries_v_of_t(tmp_path):
    codec = load_database(DEFAULT_DBC_PATH)
    speed = codec["InsSpeed"]
    channel = f"test-speed-{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as plant_bus, \
            can.Bus(interface="virtual", channel=channel) as listener:
        app = PlantApp(plant_bus, codec, PlantSimulator(load(tmp_path)))
        seen = {}
        for t in (0.0, 6.0, 9.0, 12.0, 14.0):
            app.tick(0, t)
            while (message := listener.recv(timeout=0)) is not None:
                if message.arbitration_id == speed.frame_id:
                    values, _, crc_ok = speed.decode_protected(bytes(message.data))
                    assert crc_ok
                    seen[t] = speed.as_dict(values)["VehicleSpeed"]
    assert seen == pytest.approx({0.0: 5.0, 6.0: 5.0, 9.0: 10.0, 12.0: 15.0, 14.0: 15.0},
                                 abs=0.002)


SPEED_LINE = "speed = { times = [0.0, 6.0, 12.0], values = [5.0, 5.0, 15.0] }"
BAD = [
    ("times = [1.0, 6.0, 12.0]", "speed.times = [1.0, 6.0, 12.0] must start at 0"),
    ("times = [0.0, 6.0, 6.0]", "speed.times = [0.0, 6.0, 6.0] must be strictly increasing"),
    ("times = [0.0, 8.0, 6.0]", "speed.times = [0.0, 8.0, 6.0] must be strictly increasing"),
    ("times = [-1.0, 6.0, 12.0]", "speed.times[0] = -1.0 must be >= 0"),
    ("times = [0.0, nan, 12.0]", "speed.times[1] = nan must be finite"),
    ("times = [0.0, inf, 12.0]", "speed.times[1] = inf must be finite"),
    ('times = [0.0, "6", 12.0]', "speed.times[1] = '6' must be a number, not str"),
    ("times = []", "speed.times = [] must be a non-empty list of numbers"),
    ("times = 0.0", "speed.times = 0.0 must be a non-empty list of numbers"),
    ("values = [5.0, 0.0, 15.0]", "speed.values[1] = 0.0 must be > 0"),
    ("values = [5.0, -5.0, 15.0]", "speed.values[1] = -5.0 must be > 0"),
    ("values = [5.0, 5.0, nan]", "speed.values[2] = nan must be finite"),
    ("values = [5.0, 5.0, true]", "speed.values[2] = True must be a number, not bool"),
    ("values = [5.0, 15.0]",
     "speed.values = [5.0, 15.0] must have as many entries as speed.times (3)"),
    ("values = 5.0", "speed.values = 5.0 must be a non-empty list of numbers"),
    ("values = [5.0, 5.0, 15.0], unit = 1", "unknown key speed.unit = 1 (allowed: times, values)"),
    ("values = [5.0, 5.0, 15.0], time = 1", "unknown key speed.time = 1 (allowed: times, values)"),
]


def _text(fragment: str) -> str:
    key = fragment.split(" = ")[0]
    old = {"times": "times = [0.0, 6.0, 12.0]", "values": "values = [5.0, 5.0, 15.0]"}[key]
    return GOOD.replace(SPEED_LINE, SPEED_LINE.replace(old, fragment))


BAD += [
    (None, "missing required key speed.values"),
    (None, "speed = '5' must be a number, not str"),
]
TEXTS = [_text(f) for f, _ in BAD[:-2]] + [
    GOOD.replace(SPEED_LINE, "speed = { times = [0.0] }"),
    GOOD.replace(SPEED_LINE, 'speed = "5"'),
]


@pytest.mark.parametrize("text, message", list(zip(TEXTS, [m for _, m in BAD])),
                         ids=[m for _, m in BAD])
def test_bad_speed_profile_is_one_line_and_exit_2(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as error:
        load_scenario(path)
    assert str(error.value) == f"{path}: {message}"
    assert plant_main(["--scenario", str(path)]) == 2
    assert sim_cli.main([str(path), "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(f"{path}: {message}" in line for line in lines), lines


def test_programmatic_profile_is_validated():
    with pytest.raises(ConfigError, match=r"^speed.times = \[1.0\] must start at 0$"):
        SpeedProfile((1.0,), (5.0,))
    with pytest.raises(ConfigError, match=r"^speed.values\[0\] = 0.0 must be > 0$"):
        SpeedProfile((0.0,), (0.0,))
