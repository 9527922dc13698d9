"""Plant parameters: the shipped TOML, validation messages, model mismatch."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant.dynamics import derivative
from plant.params import MISMATCH_SIGNS, PlantParameters, load_plant_parameters
from sbwbus.errors import ConfigError


def write(tmp_path, text: str):
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return path


def test_shipped_file_is_the_code_default_and_model_md():
    p = load_plant_parameters()
    assert p == PlantParameters()
    assert 1.0 / p.steering_inertia_kg_m2 == pytest.approx(0.0654, rel=1e-5)
    assert p.steering_damping_n_m_s_per_rad / p.steering_inertia_kg_m2 == pytest.approx(19.73,
                                                                                       rel=1e-4)
    assert p.steering_ratio / p.steering_inertia_kg_m2 == pytest.approx(0.719, rel=1e-4)
    assert (p.total_trail_m * p.front_cornering_stiffness_n_per_rad / p.steering_inertia_kg_m2
            == pytest.approx(0.8175, rel=1e-3))


def test_parameters_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PlantParameters().mass_kg = 1.0


def test_partial_file_keeps_defaults(tmp_path):
    p = load_plant_parameters(write(tmp_path, "mass_kg = 300\ncoulomb_friction_n_m = 0\n"))
    assert p.mass_kg == 300.0 and p.coulomb_friction_n_m == 0.0
    assert p.yaw_inertia_kg_m2 == PlantParameters().yaw_inertia_kg_m2


@pytest.mark.parametrize("line, message", [
    ("mass_kg = -290.0", "mass_kg = -290.0 must be > 0"),
    ("yaw_inertia_kg_m2 = 0", "yaw_inertia_kg_m2 = 0.0 must be > 0"),
    ("coulomb_friction_n_m = -1.0", "coulomb_friction_n_m = -1.0 must be >= 0"),
    ("mass_kg = nan", "mass_kg = nan must be finite"),
    ("steering_ratio = inf", "steering_ratio = inf must be finite"),
    ('mass_kg = "290"', "mass_kg = '290' must be a number, not str"),
    ("mass_kg = true", "mass_kg = True must be a number, not bool"),
])
def test_bad_value_names_file_key_and_value(tmp_path, line, message):
    path = write(tmp_path, line + "\n")
    with pytest.raises(ConfigError) as error:
        load_plant_parameters(path)
    assert str(error.value) == f"{path}: {message}"
    assert error.value.source == str(path)
    assert "\n" not in str(error.value)


def test_unknown_key_is_refused(tmp_path):
    path = write(tmp_path, "mass_kgs = 290.0\n")
    with pytest.raises(ConfigError) as error:
        load_plant_parameters(path)
    assert str(error.value).startswith(f"{path}: unknown key mass_kgs = 290.0 (allowed: ")
    assert "\n" not in str(error.value)


def test_missing_file_and_bad_toml_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="parameter file not found"):
        load_plant_parameters(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match="not valid TOML") as error:
        load_plant_parameters(write(tmp_path, "mass_kg = = 3\n"))
    assert "\n" not in str(error.value)


def test_shipped_files_are_named_relative_to_the_repository(tmp_path):
    from plant.params import DEFAULT_PARAMETERS_PATH, PACKAGE_DIR, display_path
    assert display_path(DEFAULT_PARAMETERS_PATH) == "plant/vehicle.toml"
    assert display_path(PACKAGE_DIR / "scenarios" / "x.toml") == "plant/scenarios/x.toml"
    assert display_path(tmp_path / "v.toml") == str(tmp_path / "v.toml")


def test_direct_construction_is_validated():
    with pytest.raises(ConfigError, match=r"^mass_kg = -1.0 must be > 0$"):
        PlantParameters(mass_kg=-1.0)


def test_model_mismatch_sign_pattern():
    nominal = PlantParameters()
    off = nominal.with_model_mismatch(0.1)
    for name, sign in MISMATCH_SIGNS:
        assert getattr(off, name) == pytest.approx(getattr(nominal, name) * (1 + 0.1 * sign))
    signs = [sign for _, sign in MISMATCH_SIGNS]
    assert set(signs) == {-1, 1} and len(signs) == 11
    for name in ("sideslip_quantisation_rad", "friction_smoothing_rad_per_s",
                 "steering_angle_quantisation_rad", "sideslip_min_speed_m_per_s"):
        assert getattr(off, name) == getattr(nominal, name)
    assert nominal.with_model_mismatch(0.0) == nominal
    assert nominal.with_model_mismatch(-0.1).mass_kg == pytest.approx(261.0)


@pytest.mark.parametrize("fraction", [-0.6, -0.3, 0.2, 0.6])
def test_mismatched_vehicle_stays_understeering_and_stable(fraction):
    p = dataclasses.replace(PlantParameters().with_model_mismatch(fraction),
                            coulomb_friction_n_m=0.0)
    assert p.rear_cornering_stiffness_n_per_rad * p.cg_to_rear_axle_m \
        > p.front_cornering_stiffness_n_per_rad * p.cg_to_front_axle_m
    for speed in (3.0, 7.0, 25.0):
        jac = np.column_stack([
            (np.array(derivative(0, np.eye(4)[j] * 1e-6, (0, 0, 0), p, speed))
             - np.array(derivative(0, -np.eye(4)[j] * 1e-6, (0, 0, 0), p, speed))) / 2e-6
            for j in range(4)])
        assert np.linalg.eigvals(jac).real.max() < 0


@pytest.mark.parametrize("fraction", [1.0, -1.0, float("nan"), 2.5])
def test_model_mismatch_out_of_range(fraction):
    with pytest.raises(ConfigError, match="model_mismatch"):
        PlantParameters().with_model_mismatch(fraction)
