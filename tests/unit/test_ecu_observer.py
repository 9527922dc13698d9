"""Discrete sliding mode observer: gain design, construction checks, convergence, injection."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from ecu.calibration import load_calibration
from ecu.fdi.model import SbwModel
from ecu.fdi.observer import MIN_BOUNDARY_LAYER_FACTOR, ObserverDesign, SlidingModeObserver
from sbwbus.errors import ConfigError


@pytest.fixture(scope="module")
def calibration():
    return load_calibration()


@pytest.fixture(scope="module")
def model(calibration):
    return SbwModel.from_calibration(calibration)


@pytest.fixture(scope="module")
def design(calibration, model):
    return ObserverDesign.design(model, calibration.observer, calibration.source)


def _tuning(calibration, **changes):
    return dataclasses.replace(calibration.observer, **changes)


def _zoh(a, b, period):
    """Independent ZOH of (a, b) through scipy.signal."""
    phi, gamma, *_ = scipy.signal.cont2discrete((a, b, np.eye(a.shape[0]), np.zeros((a.shape[0], b.shape[1]))),
                                                period, method="zoh")
    return phi, gamma


def _reference_torque(t):
    return 1.6 * np.sin(2 * np.pi * 0.5 * t) + 0.8 * np.sin(2 * np.pi * 0.17 * t + 1.0)


def _simulate(model, design, steps, x0, z0, sensor_fault=None):
    """Nominal linear plant (own ZOH, no friction) in lockstep with the observer.

    Returns the arrays x[k], z[k], y[k] and the list of ObserverOutput of each period."""
    period = design.period_s
    phi_p, gamma_p = _zoh(model.a_matrix, model.b_matrix, period)
    observer = SlidingModeObserver(design)
    x, z = np.array(x0, float), np.array(z0, float)
    xs, zs, ys, outs = [], [], [], []
    for k in range(steps):
        u = np.array([_reference_torque(k * period), 0.0])
        y = x + (np.zeros(4) if sensor_fault is None else sensor_fault)
        z_next, out = observer.step(z, u, y)
        xs.append(x), zs.append(z), ys.append(y), outs.append(out)
        x = phi_p @ x + gamma_p @ u
        z = z_next
    return np.array(xs), np.array(zs), np.array(ys), outs


# ------------------------------------------------------------------------------------- design

def test_gain_places_the_calibrated_poles(model, design, calibration):
    n_matrix = model.a_matrix - design.gain_l @ model.c_matrix
    placed = np.sort(np.linalg.eigvals(n_matrix).real)
    np.testing.assert_allclose(placed, np.sort(calibration.observer.poles_rad_per_s), rtol=1e-9)
    assert np.abs(np.linalg.eigvals(n_matrix).imag).max() < 1e-9


@pytest.mark.parametrize("q", [(1.0, 1.0, 1.0, 1.0), (1.0, 2.0, 3.0, 4.0), (0.1, 5.0, 0.7, 20.0)])
def test_lyapunov_solution(model, calibration, q):
    design = ObserverDesign.design(model, _tuning(calibration, lyapunov_q=q))
    p = design.lyapunov_p
    n_matrix = model.a_matrix - design.gain_l @ model.c_matrix
    np.testing.assert_allclose(p, p.T, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(p).min() > 0.0                       # P positive definite
    np.testing.assert_allclose(n_matrix.T @ p + p @ n_matrix, -np.diag(q), rtol=0, atol=1e-9)
    # lambda = P^{-1} C^T with C = I
    np.testing.assert_allclose(design.injection_map @ p, np.eye(4), rtol=0, atol=1e-9)
    np.testing.assert_allclose(design.injection_map, np.linalg.inv(p), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("rho, kappa", [(1.0, 1.5), (2.5, 1.0), (0.3, 2.0)])
def test_boundary_layer_rule(model, calibration, rho, kappa):
    tuning = _tuning(calibration, injection_gain=rho, boundary_layer_factor=kappa, lyapunov_q=(1.0, 2.0, 3.0, 4.0))
    design = ObserverDesign.design(model, tuning)
    lambda_max = np.abs(np.linalg.eigvals(design.injection_map)).max()
    assert design.injection_gain == rho
    assert design.boundary_layer == pytest.approx(kappa * rho * lambda_max * tuning.period_s, rel=1e-12)


def _independent_radius(model, tuning):
    period = tuning.period_s
    gain_l = scipy.signal.place_poles(model.a_matrix.T, np.eye(4), np.asarray(tuning.poles_rad_per_s)).gain_matrix.T
    n_matrix = model.a_matrix - gain_l
    p = scipy.linalg.solve_continuous_lyapunov(n_matrix.T, -np.diag(tuning.lyapunov_q))
    lam = np.linalg.inv(p)
    delta = tuning.boundary_layer_factor * tuning.injection_gain * np.abs(np.linalg.eigvals(lam)).max() * period
    phi, t_psi = _zoh(model.a_matrix, np.eye(4), period)           # Gamma of B = I is T Psi
    closed = phi - t_psi @ (gain_l + lam * tuning.injection_gain / delta)
    return float(np.abs(np.linalg.eigvals(closed)).max())


@pytest.mark.parametrize("period", [0.001, 0.002, 0.005, 0.01, 0.02])
def test_construction_at_supported_periods(model, calibration, period):
    tuning = _tuning(calibration, period_s=period)
    design = ObserverDesign.design(model, tuning)
    assert design.period_s == period
    assert design.model.period_s == period
    np.testing.assert_allclose(design.model.phi, scipy.linalg.expm(model.a_matrix * period), atol=1e-13)
    assert 0.0 < design.spectral_radius < 1.0
    assert design.spectral_radius == pytest.approx(_independent_radius(model, tuning), rel=1e-9)
    lambda_max = np.abs(np.linalg.eigvals(design.injection_map)).max()
    assert design.boundary_layer == pytest.approx(
        tuning.boundary_layer_factor * tuning.injection_gain * lambda_max * period, rel=1e-12)


def test_boundary_layer_factor_at_the_limit_is_accepted(model, calibration):
    design = ObserverDesign.design(model, _tuning(calibration, boundary_layer_factor=MIN_BOUNDARY_LAYER_FACTOR))
    assert design.spectral_radius < 1.0


@pytest.mark.parametrize("kappa", [0.8, 0.5, 0.3])
def test_boundary_layer_factor_below_limit_refused(model, calibration, kappa):
    assert MIN_BOUNDARY_LAYER_FACTOR == 1.0
    with pytest.raises(ConfigError) as info:
        ObserverDesign.design(model, _tuning(calibration, boundary_layer_factor=kappa), "my-cal.toml")
    text = str(info.value)
    assert "boundary_layer_factor" in text
    assert repr(kappa) in text                                       # the value
    assert "1.0" in text                                             # the limit
    assert "my-cal.toml" in text


def test_unstable_discrete_design_refused(model, calibration):
    tuning = _tuning(calibration, period_s=0.02, poles_rad_per_s=(-300.0, -310.0, -320.0, -330.0))
    with pytest.raises(ConfigError) as info:
        ObserverDesign.design(model, tuning, "fast-poles.toml")
    text = str(info.value)
    assert "fast-poles.toml" in text and "period_s" in text
    match = re.search(r"spectral radius ([0-9.]+) exceeds the limit 1 by ([0-9.]+)", text)
    assert match, text
    radius, excess = float(match.group(1)), float(match.group(2))
    expected = _independent_radius(model, tuning)
    assert expected > 1.0
    assert radius == pytest.approx(expected, abs=1e-4)
    assert excess == pytest.approx(expected - 1.0, abs=1e-4)


@pytest.mark.parametrize("poles", [(-10.0, -10.0, -14.0, -16.0), (-12.0, -12.0, -12.0, -12.0)])
def test_repeated_poles_refused(model, calibration, poles):
    with pytest.raises(ConfigError, match="distinct"):
        ObserverDesign.design(model, _tuning(calibration, poles_rad_per_s=poles))


@pytest.mark.parametrize("period", [0.0001, 0.1])
def test_period_out_of_range_refused(model, calibration, period):
    with pytest.raises(ConfigError, match=r"observer\.period_s"):
        ObserverDesign.design(model, _tuning(calibration, period_s=period))


# ------------------------------------------------------------------------------------ behaviour

def test_converges_from_wrong_initial_state(model, design):
    x0 = np.array([0.01, 0.05, 0.02, 0.0])
    z0 = x0 + np.array([0.3, -0.4, 0.2, 0.5])                         # ||e|| > delta: reaching phase
    assert np.linalg.norm(z0 - x0) > design.boundary_layer
    steps = int(round(3.0 / design.period_s))
    xs, zs, _, outs = _simulate(model, design, steps, x0, z0)
    assert not outs[0].sliding
    errors = np.linalg.norm(xs - zs, axis=1)
    assert errors[-1] < 1e-9 * max(1.0, np.abs(xs).max())
    assert np.abs(xs).max() > 0.01                                    # the plant really moved
    assert all(out.sliding for out in outs[steps // 2:])
    for out in outs[:5]:
        assert out.sliding == (np.linalg.norm(out.output_error) < design.boundary_layer)


def test_injection_vanishes_in_steady_sliding_without_faults(model, design):
    steps = int(round(3.0 / design.period_s))
    x0 = np.zeros(4)
    xs, zs, _, outs = _simulate(model, design, steps, x0, x0 + np.array([0.0, 0.02, -0.01, 0.0]))
    tail = np.array([out.injection for out in outs[-50:]])
    assert np.abs(tail).max() < 1e-9
    assert np.abs(outs[0].injection).max() > 1e-2                     # it was not zero to begin with


def test_initial_state_is_the_measurement(design):
    observer = SlidingModeObserver(design)
    y = np.array([0.1, 0.2, 0.3, 0.4])
    z = observer.initial_state(y)
    np.testing.assert_array_equal(z, y)
    assert z is not y


@pytest.fixture(scope="module")
def yaw_bias_run(model, calibration):
    """Constant yaw-rate sensor bias, 3 s, at several periods: the observer's steady injection."""
    runs = {}
    for period in (0.01, 0.001):
        design = ObserverDesign.design(model, _tuning(calibration, period_s=period))
        fault = np.array([0.0, 0.05, 0.0, 0.0])                       # y = x + M_s f, f_gamma = 0.05
        steps = int(round(3.0 / period))
        runs[period] = (design, fault, _simulate(model, design, steps, np.zeros(4), np.zeros(4), fault))
    return runs


@pytest.mark.parametrize("period", [0.01, 0.001])
def test_injection_with_yaw_rate_sensor_bias(model, yaw_bias_run, period):
    """In steady state with a nominal plant, e_y is constant and, from the error dynamics
    e_y+ = Phi (e_y - M_s f) + M_s f - T Psi nu, T Psi nu = (I - Phi)(M_s f - e_y); since
    I - Phi = -A T Psi (and A, Psi commute), nu = -A (M_s f - e_y) exactly.  Ideal sliding
    (e_y = 0) gives the equivalent injection -A M_s f of model.md."""
    design, fault, (_, _, _, outs) = yaw_bias_run[period]
    a = model.a_matrix
    last = outs[-1]
    np.testing.assert_allclose(last.injection, -a @ (fault - last.output_error), rtol=0, atol=1e-10)
    ideal = -a @ fault
    assert abs(ideal[0]) > 0.9 * 0.05 and abs(ideal[3]) > 0.05 * 0.05   # rows 1 and 4 carry it
    # the boundary layer leaves e_y ~ T: nu approaches -A M_s f on rows 1 and 4 as T -> 0
    deviation = np.abs(last.injection[[0, 3]] - ideal[[0, 3]]) / np.abs(ideal[[0, 3]])
    assert np.all(deviation < 70.0 * period), deviation


def test_equivalent_injection_is_the_ideal_one(model, yaw_bias_run):
    """``equivalent_injection`` = T Psi nu[k-1] + e[k] - Phi e[k-1]: with a constant yaw-rate bias
    it is exactly T Psi (-A M_s f) = (I - Phi) M_s f, rows 1 and 4 included."""
    design, fault, (_, zs, ys, outs) = yaw_bias_run[0.01]
    observer = SlidingModeObserver(design)
    discrete = design.model
    r = observer.equivalent_injection(outs[-2], outs[-1].output_error)
    ideal = discrete.period_s * discrete.psi @ (-model.a_matrix @ fault)
    np.testing.assert_allclose(r, ideal, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(r, (np.eye(4) - discrete.phi) @ fault, rtol=1e-9, atol=1e-15)


def test_equivalent_injection_is_the_one_step_prediction_error(model, yaw_bias_run):
    """Algebraically r[k-1] = y[k] - Phi y[k-1] - Gamma u[k-1], whatever the observer state."""
    design, _, (_, zs, ys, outs) = yaw_bias_run[0.01]
    observer = SlidingModeObserver(design)
    discrete = design.model
    for k in (1, 2, 7, 150):
        u = np.array([_reference_torque((k - 1) * discrete.period_s), 0.0])
        r = observer.equivalent_injection(outs[k - 1], outs[k].output_error)
        np.testing.assert_allclose(r, ys[k] - discrete.phi @ ys[k - 1] - discrete.gamma @ u, rtol=0, atol=1e-14)
