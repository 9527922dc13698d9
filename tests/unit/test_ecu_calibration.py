"""ECU calibration loader: the shipped file, and bad files whose error names file, key and value."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

from ecu.calibration import (EcuCalibration, calibration_from_mapping, default_calibration_path,
                             load_calibration)
from sbwbus.errors import ConfigError

DATA = Path(__file__).resolve().parent / "data"
SHIPPED = default_calibration_path()


def shipped_text() -> str:
    return SHIPPED.read_text()


def write_variant(tmp_path: Path, text: str, name: str = "bad-calibration.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def replace_line(text: str, key: str, new_line: str) -> str:
    """Replace the line assigning ``key`` (exactly one) by ``new_line``."""
    pattern = re.compile(rf"^{re.escape(key)}\s*=.*$", re.MULTILINE)
    assert len(pattern.findall(text)) == 1, key
    return pattern.sub(new_line, text)


def load_error(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        load_calibration(path)
    assert info.value.source == str(path)
    text = str(info.value)
    assert str(path) in text                                       # names the file
    return text


# ------------------------------------------------------------------------------------- shipped

def test_shipped_calibration_loads():
    cal = load_calibration()
    assert isinstance(cal, EcuCalibration)
    assert cal.source == str(SHIPPED)
    assert SHIPPED.name == "calibration.toml" and SHIPPED.parent.name == "ecu"
    assert cal.vehicle.mass_kg == 290.0
    assert cal.vehicle.yaw_inertia_kg_m2 == 251.0
    assert cal.vehicle.speed_m_per_s == 7.0
    assert cal.steering.inertia_kg_m2 == pytest.approx(1 / 0.0654, rel=1e-4)
    assert cal.steering.damping_n_m_s_per_rad == pytest.approx(19.73 * cal.steering.inertia_kg_m2, rel=1e-4)
    assert cal.observer.period_s == 0.01
    assert cal.observer.poles_rad_per_s == (-10.0, -12.0, -14.0, -16.0)
    assert isinstance(cal.observer.poles_rad_per_s, tuple)
    assert len(set(cal.observer.poles_rad_per_s)) == 4
    assert cal.noise.as_tuple() == (1.75e-3, 5.2e-3, 3.5e-4, 5.2e-3)   # model.md reference noise
    for section in (cal.vehicle, cal.steering, cal.observer, cal.noise):
        for field in dataclasses.fields(section):
            value = getattr(section, field.name)
            for item in (value if isinstance(value, tuple) else (value,)):
                assert isinstance(item, float) and math.isfinite(item), field.name


def test_explicit_path_equals_default():
    assert load_calibration(SHIPPED) == load_calibration()
    assert load_calibration(str(SHIPPED)) == load_calibration()


def test_unchanged_copy_loads(tmp_path):
    path = write_variant(tmp_path, shipped_text(), "copy.toml")
    cal = load_calibration(path)
    assert cal.source == str(path)
    assert dataclasses.replace(cal, source="x") == dataclasses.replace(load_calibration(), source="x")


def test_integer_is_accepted_as_float(tmp_path):
    path = write_variant(tmp_path, replace_line(shipped_text(), "mass_kg", "mass_kg = 290"))
    cal = load_calibration(path)
    assert cal.vehicle.mass_kg == 290.0 and isinstance(cal.vehicle.mass_kg, float)


def test_zero_trail_is_allowed(tmp_path):
    path = write_variant(tmp_path, replace_line(shipped_text(), "total_trail_m", "total_trail_m = 0.0"))
    assert load_calibration(path).steering.total_trail_m == 0.0


def test_with_period():
    cal = load_calibration()
    other = cal.with_period(0.001)
    assert other.observer.period_s == 0.001
    assert other.observer.poles_rad_per_s == cal.observer.poles_rad_per_s
    assert cal.observer.period_s == 0.01                           # frozen original unchanged


# --------------------------------------------------------------------------------- bad files

def test_missing_file(tmp_path):
    path = tmp_path / "nowhere" / "calibration.toml"
    text = load_error(path)
    assert "not found" in text


def test_unknown_key(tmp_path):
    text = shipped_text().replace("mass_kg = 290.0", "mass_kg = 290.0\nmass_lb = 639.3", 1)
    msg = load_error(write_variant(tmp_path, text))
    assert "unknown key" in msg and "vehicle.mass_lb" in msg and "639.3" in msg


def test_unknown_section(tmp_path):
    msg = load_error(write_variant(tmp_path, shipped_text() + "\n[tyres]\nfront = 1.0\n"))
    assert "tyres" in msg


def test_wrong_type_string_for_number(tmp_path):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "mass_kg", 'mass_kg = "290"')))
    assert "vehicle.mass_kg" in msg and "'290'" in msg and "number" in msg


def test_wrong_type_bool_for_number(tmp_path):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "injection_gain", "injection_gain = true")))
    assert "observer.injection_gain" in msg and "True" in msg and "number" in msg


def test_negative_mass(tmp_path):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "mass_kg", "mass_kg = -290.0")))
    assert "vehicle.mass_kg" in msg and "-290.0" in msg and "> 0" in msg


def test_zero_inertia(tmp_path):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "inertia_kg_m2", "inertia_kg_m2 = 0.0")))
    assert "steering.inertia_kg_m2" in msg and "0.0" in msg


def test_negative_noise(tmp_path):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "yaw_rate_rad_per_s",
                                                          "yaw_rate_rad_per_s = -5.2e-3")))
    assert "noise.yaw_rate_rad_per_s" in msg and "-0.0052" in msg and ">= 0" in msg


@pytest.mark.parametrize("literal, shown", [("nan", "nan"), ("inf", "inf"), ("-inf", "-inf")])
def test_non_finite(tmp_path, literal, shown):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "damping_n_m_s_per_rad",
                                                          f"damping_n_m_s_per_rad = {literal}")))
    assert "steering.damping_n_m_s_per_rad" in msg and shown in msg and "finite" in msg


def test_nan_inside_pole_list(tmp_path):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "poles_rad_per_s",
                                                          "poles_rad_per_s = [-10.0, nan, -14.0, -16.0]")))
    assert "observer.poles_rad_per_s" in msg and "nan" in msg


def test_missing_section(tmp_path):
    text = shipped_text()
    head, _, _ = text.partition("[noise]")
    msg = load_error(write_variant(tmp_path, head))
    assert "missing required key noise" in msg          # one wording for every loader (sbwbus.schema)


def test_missing_key(tmp_path):
    text = replace_line(shipped_text(), "speed_m_per_s", "")
    msg = load_error(write_variant(tmp_path, text))
    assert "missing required key vehicle.speed_m_per_s" in msg


@pytest.mark.parametrize("poles", ["[-10.0, 12.0, -14.0, -16.0]", "[-10.0, -12.0, 0.0, -16.0]"])
def test_poles_not_negative(tmp_path, poles):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "poles_rad_per_s", f"poles_rad_per_s = {poles}")))
    assert "observer.poles_rad_per_s" in msg and "< 0" in msg
    numbers = [float(v) for v in poles.strip("[]").split(",")]
    assert repr(numbers) in msg                                    # the value as written


@pytest.mark.parametrize("value", ["[-10.0, -12.0, -14.0]", "-10.0", "[-10.0, -12.0, -14.0, '-16']"])
def test_poles_wrong_shape_or_type(tmp_path, value):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "poles_rad_per_s", f"poles_rad_per_s = {value}")))
    assert "observer.poles_rad_per_s" in msg


def test_lyapunov_q_not_positive(tmp_path):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), "lyapunov_q", "lyapunov_q = [1.0, 0.0, 1.0, 1.0]")))
    assert "observer.lyapunov_q" in msg and "> 0" in msg


def test_not_toml(tmp_path):
    msg = load_error(write_variant(tmp_path, "[vehicle\nmass_kg = 290.0\n"))
    assert "TOML" in msg


@pytest.mark.parametrize("name, key, value", [
    ("unknown-key.toml", "observer.poles_hz", "[1.0, 2.0]"),
    ("string-period.toml", "observer.period_s", "'10 ms'"),
    ("negative-poles-missing.toml", "observer.poles_rad_per_s", "[10.0, 12.0, 14.0, 16.0]"),
])
def test_checked_in_bad_files(name, key, value):
    path = DATA / name
    assert path.is_file(), path
    msg = load_error(path)
    assert key in msg and value in msg


def test_mapping_errors_name_the_source():
    with pytest.raises(ConfigError) as info:
        calibration_from_mapping({"vehicle": {}}, "<flag --calibration>")
    assert str(info.value).startswith("<flag --calibration>: ")


# ------------------------------------------- [tolerance] [bank] [decision] [speed_grid] sections

NEW_SECTIONS = ("tolerance", "bank", "decision", "speed_grid")


def test_shipped_new_sections_load_as_floats_and_tuples():
    cal = load_calibration()
    for section in (cal.tolerance, cal.bank, cal.decision, cal.speed_grid):
        for field in dataclasses.fields(section):
            value = getattr(section, field.name)
            for item in (value if isinstance(value, tuple) else (value,)):
                assert isinstance(item, float) and math.isfinite(item), field.name
    assert len(cal.bank.state_noise_per_sqrt_s) == 4 and len(cal.bank.sensor_drift_prior_sigma) == 2
    assert len(cal.decision.minimum_fault) == 4
    assert all(0.0 < getattr(cal.tolerance, f.name) < 0.5 for f in dataclasses.fields(cal.tolerance))
    assert 1.0 <= cal.speed_grid.min_m_per_s < cal.speed_grid.max_m_per_s


def test_tunings_carry_the_calibrated_values():
    cal = load_calibration()
    bank, decision = cal.bank_tuning(), cal.decision_tuning()
    assert bank.measurement_sigma == cal.noise.as_tuple()
    assert bank.tolerance == (cal.tolerance.mass, cal.tolerance.yaw_inertia, cal.tolerance.rear_cornering_stiffness,
                              cal.tolerance.front_cornering_stiffness, cal.tolerance.steering_damping)
    assert bank.state_noise_per_sqrt_s == cal.bank.state_noise_per_sqrt_s
    assert bank.fault_prior_sigma == cal.bank.fault_prior_sigma
    assert bank.fault_walk_per_sqrt_s == cal.bank.fault_walk_per_sqrt_s
    assert bank.sensor_drift_prior_sigma == cal.bank.sensor_drift_prior_sigma
    assert bank.sensor_drift_walk_per_sqrt_s == cal.bank.sensor_drift_walk_per_sqrt_s
    for field in dataclasses.fields(cal.decision):
        assert getattr(decision, field.name) == getattr(cal.decision, field.name), field.name


@pytest.mark.parametrize("section, anchor", [("tolerance", "steering_damping"), ("bank", "state_noise_per_sqrt_s"),
                                             ("decision", "horizon_s"), ("speed_grid", "step_m_per_s")])
def test_unknown_key_in_new_sections(tmp_path, section, anchor):
    pattern = re.compile(rf"^({re.escape(anchor)}\s*=.*)$", re.MULTILINE)
    text = pattern.sub(r"\1\nsurplus_knob = 42.5", shipped_text(), count=1)
    msg = load_error(write_variant(tmp_path, text))
    assert "unknown key" in msg and f"{section}.surplus_knob" in msg and "42.5" in msg


@pytest.mark.parametrize("line, key, shown, expect", [
    ('mass = "5 %"', "tolerance.mass", "'5 %'", "number"),
    ("horizon_s = true", "decision.horizon_s", "True", "number"),
    ('min_m_per_s = "3"', "speed_grid.min_m_per_s", "'3'", "number"),
    ("state_noise_per_sqrt_s = 0.001", "bank.state_noise_per_sqrt_s", "0.001", "list of 4"),
    ("fault_prior_sigma = [0.1, 0.05, 0.5]", "bank.fault_prior_sigma", "[0.1, 0.05, 0.5]", "list of 4"),
    ("sensor_drift_prior_sigma = [0.1, 0.01, 0.1]", "bank.sensor_drift_prior_sigma", "[0.1, 0.01, 0.1]", "list of 2"),
    ("minimum_fault = [0.01, '0.003', 0.15, 0.2]", "decision.minimum_fault", "'0.003'", "number"),
    ("fault_walk_per_sqrt_s = [0.001, 0.001, false, 0.02]", "bank.fault_walk_per_sqrt_s", "False", "number"),
])
def test_wrong_type_in_new_sections(tmp_path, line, key, shown, expect):
    name = line.partition("=")[0].strip()
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), name, line)))
    assert key in msg and shown in msg and expect in msg


@pytest.mark.parametrize("line, key, shown", [
    ("front_cornering_stiffness = nan", "tolerance.front_cornering_stiffness", "nan"),
    ("false_alarms_per_hour = inf", "decision.false_alarms_per_hour", "inf"),
    ("max_m_per_s = nan", "speed_grid.max_m_per_s", "nan"),
    ("state_noise_per_sqrt_s = [1.0e-3, nan, 1.0e-4, 5.0e-3]", "bank.state_noise_per_sqrt_s", "nan"),
    ("minimum_fault = [0.01, 0.003, -inf, 0.2]", "decision.minimum_fault", "-inf"),
])
def test_non_finite_in_new_sections(tmp_path, line, key, shown):
    name = line.partition("=")[0].strip()
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), name, line)))
    assert key in msg and shown in msg and "finite" in msg


@pytest.mark.parametrize("line, key, shown, bound", [
    ("mass = 0.0", "tolerance.mass", "0.0", "(0, 0.5)"),
    ("yaw_inertia = 0.5", "tolerance.yaw_inertia", "0.5", "(0, 0.5)"),
    ("rear_cornering_stiffness = -0.05", "tolerance.rear_cornering_stiffness", "-0.05", "(0, 0.5)"),
    ("mis_isolation_probability = 1.0", "decision.mis_isolation_probability", "1.0", "(0, 1)"),
    ("mis_isolation_probability = 0", "decision.mis_isolation_probability", "0", "(0, 1)"),
    ("false_alarms_per_hour = 0.0", "decision.false_alarms_per_hour", "0.0", "> 0"),
    ("false_clears_per_hour = -1.0", "decision.false_clears_per_hour", "-1.0", "> 0"),
    ("horizon_s = 0.0", "decision.horizon_s", "0.0", "> 0"),
    ("max_coast_s = -0.1", "decision.max_coast_s", "-0.1", ">= 0"),
    ("minimum_fault = [0.01, 0.0, 0.15, 0.2]", "decision.minimum_fault", "[0.01, 0.0, 0.15, 0.2]", "> 0"),
    ("fault_prior_sigma = [0.1, 0.05, 0.5, 0.0]", "bank.fault_prior_sigma", "[0.1, 0.05, 0.5, 0.0]", "> 0"),
    ("fault_walk_per_sqrt_s = [0.001, -0.001, 0.005, 0.02]", "bank.fault_walk_per_sqrt_s",
     "[0.001, -0.001, 0.005, 0.02]", ">= 0"),
    ("sensor_drift_prior_sigma = [0.0, 0.01]", "bank.sensor_drift_prior_sigma", "[0.0, 0.01]", "> 0"),
    ("sensor_drift_walk_per_sqrt_s = [0.02, -0.005]", "bank.sensor_drift_walk_per_sqrt_s", "[0.02, -0.005]", ">= 0"),
    ("step_m_per_s = 0.0", "speed_grid.step_m_per_s", "0.0", "> 0"),
    ("min_m_per_s = 0.5", "speed_grid.min_m_per_s", "0.5", ">= 1"),
    ("min_m_per_s = 40.0", "speed_grid.min_m_per_s", "40.0", "< speed_grid.max_m_per_s"),
    ("step_m_per_s = 0.01", "speed_grid.step_m_per_s", "0.01", "limit 400"),
])
def test_out_of_range_in_new_sections(tmp_path, line, key, shown, bound):
    name = line.partition("=")[0].strip()
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), name, line)))
    assert key in msg and shown in msg and bound in msg


def test_zero_walks_and_coast_are_allowed(tmp_path):
    text = replace_line(shipped_text(), "fault_walk_per_sqrt_s", "fault_walk_per_sqrt_s = [0.0, 0.0, 0.0, 0.0]")
    text = replace_line(text, "max_coast_s", "max_coast_s = 0")
    cal = load_calibration(write_variant(tmp_path, text))
    assert cal.bank.fault_walk_per_sqrt_s == (0.0, 0.0, 0.0, 0.0) and cal.decision.max_coast_s == 0.0


@pytest.mark.parametrize("section", NEW_SECTIONS)
def test_missing_new_section(tmp_path, section):
    text = shipped_text()
    start = text.index(f"\n[{section}]")
    following = text.find("\n[", start + 1)
    text = text[:start] + (text[following:] if following >= 0 else "\n")
    msg = load_error(write_variant(tmp_path, text))
    assert f"missing required key {section}" in msg


@pytest.mark.parametrize("key, section", [("steering_damping", "tolerance"), ("sensor_drift_walk_per_sqrt_s", "bank"),
                                          ("separation_window_s", "decision"), ("max_m_per_s", "speed_grid")])
def test_missing_key_in_new_sections(tmp_path, key, section):
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), key, "")))
    assert f"missing required key {section}.{key}" in msg


# ------------------------------------------------------------------------- physical ranges


@pytest.mark.parametrize("line, shown", [
    ("mass_kg = 1e-300", "vehicle.mass_kg = 1e-300 is outside the physical range [1, 100000]"),
    ("front_cornering_stiffness_n_per_rad = 1e300",
     "vehicle.front_cornering_stiffness_n_per_rad = 1e+300 is outside the physical range"),
    ("cg_to_front_axle_m = 1e300", "vehicle.cg_to_front_axle_m = 1e+300 is outside"),
    ("damping_n_m_s_per_rad = 1e300", "steering.damping_n_m_s_per_rad = 1e+300 is outside"),
    ("period_s = 1e308", "observer.period_s = 1e+308 is outside the physical range [0.0005, 0.05]"),
    ("poles_rad_per_s = [-10.0, -12.0, -1e-300, -16.0]",
     "observer.poles_rad_per_s = [-10.0, -12.0, -1e-300, -16.0]: -1e-300 is outside"),
    ("sideslip_rad = 1e300", "noise.sideslip_rad = 1e+300 is outside the physical range [0, 0.6]"),
    ("fault_prior_sigma = [0.1, 0.05, 1e300, 0.6]", "bank.fault_prior_sigma = [0.1, 0.05, 1e+300, "
                                                   "0.6]: 1e+300 is outside"),
    ("max_m_per_s = 1000.0", "speed_grid.max_m_per_s = 1000.0 is outside the physical range"),
])
def test_values_that_overflowed_the_core_are_refused_by_the_loader(tmp_path, line, shown):
    """Each of these ended in a LinAlgError or OverflowError traceback building the core."""
    name = line.partition("=")[0].strip()
    msg = load_error(write_variant(tmp_path, replace_line(shipped_text(), name, line)))
    assert shown in msg and "\n" not in msg
