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
    assert "missing section" in msg and "noise" in msg


def test_missing_key(tmp_path):
    text = replace_line(shipped_text(), "speed_m_per_s", "")
    msg = load_error(write_variant(tmp_path, text))
    assert "missing key" in msg and "vehicle.speed_m_per_s" in msg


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
