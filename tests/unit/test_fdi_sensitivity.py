"""ecu.fdi.sensitivity: the discrete family against an independent derivative, the speed grid."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from ecu.calibration import load_calibration
from ecu.fdi.model import SbwModel
from ecu.fdi.sensitivity import PARAMETER_FIELDS, PARAMETER_NAMES, SpeedGrid, discrete_family

CAL = load_calibration()
PERIOD = 0.01
SPEEDS = np.array([3.0, 5.0, 7.0, 12.0, 30.0])


def exact_derivatives(calibration, speed: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``dPhi/dp_i`` and ``dGamma/dp_i`` without finite differences of the exponential:

    ``dA/dp_i, dB/dp_i`` by the complex step (``Im f(p0 (1 + i h)) / h``, exact to rounding for the
    rational entries of A and B), then the Frechet derivative of ``expm([[A, B], [0, 0]] T)`` in
    that direction (``scipy.linalg.expm_frechet``)."""
    h = 1e-30
    nominal = SbwModel.from_calibration(calibration, speed)
    n, m = 4, nominal.b_matrix.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = nominal.a_matrix * period_s
    aug[:n, n:] = nominal.b_matrix * period_s
    d_phi, d_gamma = [], []
    for name in PARAMETER_NAMES:
        section, field = PARAMETER_FIELDS[name]
        part = getattr(calibration, section)
        value = getattr(part, field)
        complex_cal = dataclasses.replace(calibration, **{section: dataclasses.replace(part, **{field: value * (1 + 1j * h)})})
        model = SbwModel.from_calibration(complex_cal, speed)
        direction = np.zeros((n + m, n + m))
        direction[:n, :n] = np.imag(np.asarray(model.a_matrix, dtype=complex)) / h * period_s
        direction[:n, n:] = np.imag(np.asarray(model.b_matrix, dtype=complex)) / h * period_s
        _, frechet = scipy.linalg.expm_frechet(aug, direction)
        d_phi.append(frechet[:n, :n])
        d_gamma.append(frechet[:n, n:])
    return np.array(d_phi), np.array(d_gamma)


def _close(actual: np.ndarray, expected: np.ndarray, rel: float, floor: float = 0.0) -> None:
    """``max |actual - expected| <= rel max |expected| + floor``.

    ``floor``: the rounding of a central difference of step ``1e-5`` of a matrix of size ``M``
    is ~``1e-16 M / 1e-5``; ``1e-9 M`` bounds it (dGamma is tiny next to Gamma)."""
    scale = float(np.max(np.abs(expected)))
    assert float(np.max(np.abs(actual - expected))) <= rel * scale + floor


@pytest.mark.parametrize("speed", [3.0, 7.0, 17.3, 30.0])
@pytest.mark.parametrize("period", [0.01, 0.001])
def test_sensitivities_match_the_exact_derivative(speed, period):
    family = discrete_family(CAL, speed, period)
    d_phi, d_gamma = exact_derivatives(CAL, speed, period)
    phi_floor, gamma_floor = 1e-9 * np.max(np.abs(family.phi)), 1e-9 * np.max(np.abs(family.gamma))
    for i in range(len(PARAMETER_NAMES)):
        _close(family.d_phi[i], d_phi[i], 1e-7, phi_floor)
        _close(family.d_gamma[i], d_gamma[i], 1e-7, gamma_floor)
    # the derivatives are not trivially small: every parameter moves Phi
    assert all(np.max(np.abs(d_phi[i])) > 1e3 * phi_floor for i in range(len(PARAMETER_NAMES)))


def test_multiplicative_fault_directions_match_the_models_frechet_sensitivities():
    """A relative front-cornering / damping change is the model's absolute dC_af / dR_s times nominal."""
    for speed in (4.0, 7.0, 25.0):
        family = discrete_family(CAL, speed, PERIOD)
        model = SbwModel.from_calibration(CAL, speed).discretize(PERIOD)
        caf = CAL.vehicle.front_cornering_stiffness_n_per_rad
        r_s = CAL.steering.damping_n_m_s_per_rad
        i_c, i_r = PARAMETER_NAMES.index("front_cornering_stiffness"), PARAMETER_NAMES.index("steering_damping")
        phi_floor, gamma_floor = 1e-9 * np.max(np.abs(family.phi)), 1e-9 * np.max(np.abs(family.gamma))
        _close(family.d_phi[i_c], caf * model.phi_sensitivity[0], 1e-7, phi_floor)
        _close(family.d_phi[i_r], r_s * model.phi_sensitivity[1], 1e-7, phi_floor)
        _close(family.d_gamma[i_c], caf * model.gamma_sensitivity[0], 1e-7, gamma_floor)
        _close(family.d_gamma[i_r], r_s * model.gamma_sensitivity[1], 1e-7, gamma_floor)


def test_nominal_matrices_match_the_models_own_discretisation():
    for speed in (3.0, 7.0, 30.0):
        family = discrete_family(CAL, speed, PERIOD)
        model = SbwModel.from_calibration(CAL, speed).discretize(PERIOD)
        np.testing.assert_allclose(family.phi, model.phi, rtol=0, atol=1e-12)
        np.testing.assert_allclose(family.gamma, model.gamma, rtol=0, atol=1e-12)
        assert family.speed_m_per_s == speed and family.period_s == PERIOD


@pytest.fixture(scope="module")
def grid():
    return SpeedGrid(CAL, SPEEDS, PERIOD)


def _fields(family):
    return (family.phi, family.gamma, family.d_phi, family.d_gamma)


def test_grid_is_exact_at_every_grid_point(grid):
    for speed in SPEEDS:
        expected = discrete_family(CAL, speed, PERIOD)
        got = grid.at(float(speed))
        assert got.speed_m_per_s == speed and got.period_s == PERIOD
        for a, b in zip(_fields(got), _fields(expected)):
            np.testing.assert_array_equal(a, b)


def test_grid_interpolates_linearly_between_points(grid):
    for i in range(SPEEDS.size - 1):
        lo, hi = discrete_family(CAL, SPEEDS[i], PERIOD), discrete_family(CAL, SPEEDS[i + 1], PERIOD)
        for w in (0.25, 0.5, 0.9):
            speed = (1 - w) * SPEEDS[i] + w * SPEEDS[i + 1]
            index, weight = grid.index(speed)
            assert index == i and weight == pytest.approx(w, abs=1e-12)
            got = grid.at(speed)
            assert got.speed_m_per_s == pytest.approx(speed, abs=1e-12)
            for a, b_lo, b_hi in zip(_fields(got), _fields(lo), _fields(hi)):
                np.testing.assert_allclose(a, (1 - w) * b_lo + w * b_hi, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("speed, end", [(1.0, 0), (2.999, 0), (-5.0, 0), (math.nan, 0), (30.001, -1),
                                        (1e6, -1), (math.inf, 0)])
def test_grid_clamps_outside(grid, speed, end):
    expected = discrete_family(CAL, SPEEDS[end], PERIOD)
    got = grid.at(speed)
    assert got.speed_m_per_s == SPEEDS[end]
    for a, b in zip(_fields(got), _fields(expected)):
        np.testing.assert_array_equal(a, b)


def test_grid_index_clamped_values(grid):
    assert grid.index(0.5) == (0, 0.0)
    assert grid.index(math.nan) == (0, 0.0)
    assert grid.index(1e3) == (SPEEDS.size - 2, 1.0)
    assert grid.index(7.0) == (2, 0.0)


def test_single_point_grid():
    grid = SpeedGrid(CAL, np.array([7.0]), PERIOD)
    expected = discrete_family(CAL, 7.0, PERIOD)
    for speed in (3.0, 7.0, 20.0):
        for a, b in zip(_fields(grid.at(speed)), _fields(expected)):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("speeds", [[], [3.0, 3.0], [5.0, 4.0], [0.0, 3.0], [-1.0, 3.0], [[3.0, 4.0]]])
def test_bad_grids_are_rejected(speeds):
    with pytest.raises(ValueError):
        SpeedGrid(CAL, np.array(speeds, dtype=float), PERIOD)
