"""ECU nominal model (eq. 5-6 as corrected in design/model.md) and its exact ZOH discretisation."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from ecu.calibration import load_calibration
from ecu.fdi.model import FAULT_NAMES, SbwModel


@pytest.fixture(scope="module")
def calibration():
    return load_calibration()


@pytest.fixture(scope="module")
def model(calibration):
    return SbwModel.from_calibration(calibration)


def _with(calibration, **changes):
    """Calibration with some vehicle/steering fields replaced (by field name)."""
    vehicle = {k: v for k, v in changes.items() if hasattr(calibration.vehicle, k)}
    steering = {k: v for k, v in changes.items() if hasattr(calibration.steering, k)}
    assert len(vehicle) + len(steering) == len(changes), changes
    return dataclasses.replace(calibration, vehicle=dataclasses.replace(calibration.vehicle, **vehicle),
                               steering=dataclasses.replace(calibration.steering, **steering))


# --------------------------------------------------------------------------------- A, B, M at V=7

# model.md, "Continuous model": A at V = 7 printed to 4 decimals (A44 to 2).
MODEL_MD_A = np.array([
    [-2.4631, -0.9771, 1.2315, 0.0],
    [1.2948, -1.2329, 5.8765, 0.0],
    [0.0, 0.0, 0.0, 1.0],
    [0.8175, 0.0689, -0.8175, -19.73],
])
MODEL_MD_A_TOL = np.full((4, 4), 0.5e-4)
MODEL_MD_A_TOL[3, 3] = 0.5e-2


def test_shipped_speed_is_seven(model):
    assert model.speed_m_per_s == 7.0


def test_a_matrix_matches_model_md(model):
    assert model.a_matrix.shape == (4, 4)
    deviation = np.abs(model.a_matrix - MODEL_MD_A)
    assert np.all(deviation <= MODEL_MD_A_TOL + 1e-12), deviation


@pytest.mark.parametrize("row, col, printed, decimals", [
    (0, 0, -2.463, 3),        # paper A(1,1)
    (1, 2, 5.876, 3),         # paper A(2,3) (5.87649 truncated in the paper)
    (1, 0, 1.295, 3),
    (1, 1, -1.233, 3),
    (3, 0, 0.8175, 4),
    (3, 3, -19.73, 2),
])
def test_paper_correct_a_entries(model, row, col, printed, decimals):
    # the paper prints 3 decimals and sometimes truncates: allow one unit of the last digit
    assert abs(model.a_matrix[row, col] - printed) <= 10.0 ** -decimals


def test_a12_is_the_corrected_value_not_the_paper_misprint(model):
    assert model.a_matrix[0, 1] == pytest.approx(-0.9771, abs=1e-4)
    assert abs(model.a_matrix[0, 1] - (-0.576)) > 0.4


def test_input_maps(model):
    b = model.b_matrix
    assert b.shape == (4, 2)
    np.testing.assert_array_equal(b[:3], 0.0)
    assert b[3, 0] == pytest.approx(0.719, abs=5e-4)          # B1 = r_s / I_s e4
    assert b[3, 1] == pytest.approx(-0.0654, abs=5e-5)        # B2 = -1 / I_s e4
    np.testing.assert_array_equal(model.c_matrix, np.eye(4))


def test_multiplicative_fault_map(model):
    expected = np.array([[4.926e-4, 0.0], [2.351e-3, 0.0], [0.0, 0.0], [-3.270e-4, -0.0654]])
    mm = model.fault_map_multiplicative
    assert mm.shape == (4, 2)
    np.testing.assert_allclose(mm, expected, rtol=1e-3, atol=0.0)
    np.testing.assert_array_equal(mm[2], 0.0)                 # row 3 (delta' = delta_dot) untouched


def test_friction_input_equals_damping_fault_direction(model):
    # model.md: friction near delta_dot = 0 looks exactly like dR_s delta_dot because B2 = M_m(:,2)
    np.testing.assert_allclose(model.b_matrix[:, 1], model.fault_map_multiplicative[:, 1], rtol=0, atol=1e-15)


def test_sensor_fault_map(model):
    expected = np.zeros((4, 2))
    expected[1, 0] = 1.0
    expected[2, 1] = 1.0
    np.testing.assert_array_equal(model.fault_map_sensor, expected)
    assert FAULT_NAMES[:2] == ("yaw_rate_sensor", "steering_angle_sensor")


def test_model_formulas_from_parameters(calibration, model):
    veh, st = calibration.vehicle, calibration.steering
    m, iz, v = veh.mass_kg, veh.yaw_inertia_kg_m2, veh.speed_m_per_s
    assert model.b_matrix[3, 0] == pytest.approx(st.ratio / st.inertia_kg_m2, rel=1e-12)
    assert model.fault_map_multiplicative[0, 0] == pytest.approx(1.0 / (m * v), rel=1e-12)
    assert model.fault_map_multiplicative[1, 0] == pytest.approx(veh.cg_to_front_axle_m / iz, rel=1e-12)
    assert model.fault_map_multiplicative[3, 0] == pytest.approx(-st.total_trail_m / st.inertia_kg_m2, rel=1e-12)


# ------------------------------------------------------------------------ Delta_A = M_m diag(.) G

@pytest.mark.parametrize("field, step, column", [
    ("front_cornering_stiffness_n_per_rad", 10.0, 0),
    ("damping_n_m_s_per_rad", 1.0, 1),
])
def test_delta_a_matches_central_finite_differences(calibration, model, field, step, column):
    section = calibration.vehicle if hasattr(calibration.vehicle, field) else calibration.steering
    nominal = getattr(section, field)
    plus = SbwModel.from_calibration(_with(calibration, **{field: nominal + step})).a_matrix
    minus = SbwModel.from_calibration(_with(calibration, **{field: nominal - step})).a_matrix
    derivative = (plus - minus) / (2.0 * step)
    theta = np.zeros(2)
    theta[column] = 1.0
    predicted = model.fault_map_multiplicative @ np.diag(theta) @ model.regressor_map()
    np.testing.assert_allclose(derivative, predicted, rtol=0, atol=1e-9)
    assert np.abs(predicted).max() > 1e-4                     # not trivially zero


def test_large_parameter_change_is_exactly_linear(calibration, model):
    d_caf, d_rs = -750.0, 90.0
    faulty = SbwModel.from_calibration(_with(
        calibration,
        front_cornering_stiffness_n_per_rad=calibration.vehicle.front_cornering_stiffness_n_per_rad + d_caf,
        damping_n_m_s_per_rad=calibration.steering.damping_n_m_s_per_rad + d_rs))
    delta_a = model.fault_map_multiplicative @ np.diag([d_caf, d_rs]) @ model.regressor_map()
    np.testing.assert_allclose(faulty.a_matrix - model.a_matrix, delta_a, rtol=0, atol=1e-12)
    # the faults are in A only: B, M_m unchanged
    np.testing.assert_array_equal(faulty.b_matrix, model.b_matrix)
    np.testing.assert_array_equal(faulty.fault_map_multiplicative, model.fault_map_multiplicative)


def test_regressor_map_and_regressors(model):
    a, v = model.cg_to_front_axle_m, model.speed_m_per_s
    np.testing.assert_allclose(model.regressor_map(), [[-1.0, -a / v, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
                               rtol=0, atol=1e-15)
    x = np.array([0.013, -0.21, 0.047, 0.35])
    q1, q2 = model.regressors(x)
    assert q1 == pytest.approx(x[2] - x[0] - a * x[1] / v, abs=1e-15)   # front slip angle
    assert q2 == x[3]
    np.testing.assert_allclose(model.regressor_map() @ x, [q1, q2], rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------------- speed V

def test_a_depends_on_speed_as_the_formulas_say(calibration):
    veh, st = calibration.vehicle, calibration.steering
    v = 14.0
    m, iz = veh.mass_kg, veh.yaw_inertia_kg_m2
    caf, car = veh.front_cornering_stiffness_n_per_rad, veh.rear_cornering_stiffness_n_per_rad
    a, b = veh.cg_to_front_axle_m, veh.cg_to_rear_axle_m
    i_s, r_s, trail = st.inertia_kg_m2, st.damping_n_m_s_per_rad, st.total_trail_m
    c0, c1, c2, c3 = caf + car, car * b - caf * a, caf * a * a + car * b * b, trail * caf
    expected = np.array([
        [-c0 / (m * v), -1.0 + c1 / (m * v * v), caf / (m * v), 0.0],
        [c1 / iz, -c2 / (iz * v), a * caf / iz, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [c3 / i_s, a * c3 / (i_s * v), -c3 / i_s, -r_s / i_s],
    ])
    fast = SbwModel.from_calibration(calibration, speed_m_per_s=v)
    assert fast.speed_m_per_s == v
    np.testing.assert_allclose(fast.a_matrix, expected, rtol=1e-12, atol=1e-15)
    # the same through the calibrated speed
    via_cal = SbwModel.from_calibration(_with(calibration, speed_m_per_s=v))
    np.testing.assert_array_equal(via_cal.a_matrix, fast.a_matrix)
    assert fast.fault_map_multiplicative[0, 0] == pytest.approx(1.0 / (m * v), rel=1e-12)
    np.testing.assert_allclose(fast.regressor_map()[0, 1], -a / v, rtol=1e-12)


def test_speed_scaling_between_7_and_14(calibration, model):
    fast = SbwModel.from_calibration(calibration, speed_m_per_s=14.0)
    a7, a14 = model.a_matrix, fast.a_matrix
    assert a14[0, 0] == pytest.approx(a7[0, 0] / 2, rel=1e-12)              # 1/V
    assert a14[0, 1] + 1.0 == pytest.approx((a7[0, 1] + 1.0) / 4, rel=1e-12)  # 1/V^2
    assert a14[1, 1] == pytest.approx(a7[1, 1] / 2, rel=1e-12)
    assert a14[3, 1] == pytest.approx(a7[3, 1] / 2, rel=1e-12)
    for row, col in [(1, 0), (1, 2), (2, 3), (3, 0), (3, 2), (3, 3)]:        # speed independent
        assert a14[row, col] == a7[row, col]


@pytest.mark.parametrize("speed", [0.0, -7.0, math.nan, math.inf])
def test_invalid_speed_refused(calibration, speed):
    with pytest.raises(ValueError, match="speed_m_per_s"):
        SbwModel.from_calibration(calibration, speed_m_per_s=speed)


# ------------------------------------------------------------------------------ ZOH discretisation

@pytest.mark.parametrize("period", [0.001, 0.01, 0.02])
def test_zoh_discretisation(model, period):
    discrete = model.discretize(period)
    assert discrete.period_s == period
    assert discrete.continuous is model
    np.testing.assert_allclose(discrete.phi, scipy.linalg.expm(model.a_matrix * period), rtol=0, atol=1e-13)
    zero = np.zeros((4, 2))
    phi_b, gamma_b, *_ = scipy.signal.cont2discrete((model.a_matrix, model.b_matrix, np.eye(4), zero),
                                                    period, method="zoh")
    np.testing.assert_allclose(discrete.phi, phi_b, rtol=0, atol=1e-13)
    np.testing.assert_allclose(discrete.gamma, gamma_b, rtol=1e-10, atol=1e-15)
    _, gamma_m, *_ = scipy.signal.cont2discrete(
        (model.a_matrix, model.fault_map_multiplicative, np.eye(4), zero), period, method="zoh")
    np.testing.assert_allclose(discrete.gamma_m, gamma_m, rtol=1e-10, atol=1e-18)
    # Gamma = T Psi B, and Phi = I + A T Psi (definition of Psi)
    np.testing.assert_allclose(discrete.gamma, period * discrete.psi @ model.b_matrix, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(discrete.phi, np.eye(4) + model.a_matrix @ (period * discrete.psi),
                               rtol=0, atol=1e-12)


def test_psi_tends_to_identity(model):
    errors = []
    for period in (1e-2, 1e-3, 1e-4, 1e-6):
        psi = model.discretize(period).psi
        errors.append(np.abs(psi - np.eye(4)).max())
        # first order: Psi = I + A T / 2 + O(T^2)
        np.testing.assert_allclose(psi, np.eye(4) + model.a_matrix * period / 2,
                                   rtol=0, atol=np.abs(model.a_matrix @ model.a_matrix).max() * period**2)
    assert errors == sorted(errors, reverse=True)
    assert errors[-1] < 2e-5
    assert errors[0] > 1e-2                                   # Psi is not I at 10 ms


@pytest.mark.parametrize("period", [0.0, -0.01, math.nan])
def test_invalid_period_refused(model, period):
    with pytest.raises(ValueError, match="period_s"):
        model.discretize(period)


def test_friction_torque_smoothed_sign(model):
    fc = model.coulomb_friction_n_m
    assert model.friction_torque(0.0) == 0.0
    assert model.friction_torque(1.0) == pytest.approx(fc, rel=1e-9)
    assert model.friction_torque(-1.0) == pytest.approx(-fc, rel=1e-9)
    band = model.friction_band_rad_per_s
    assert model.friction_torque(band) == pytest.approx(fc * math.tanh(1.0), rel=1e-12)
