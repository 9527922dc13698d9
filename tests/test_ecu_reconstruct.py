"""Fault reconstruction per hypothesis (ecu.fdi.reconstruct).

Two kinds of tests:

* closed loop on a noise-free *linear* plant simulated here with scipy's ZOH: observer ->
  ``equivalent_injection`` (the path of ``EcuCore``) -> ``HypothesisEstimator``; a constant sensor
  bias must be reconstructed to 1e-3 relative and a cornering-stiffness change to 2 %;
* exact structure with a synthetic injection built from eq. (*) of the module docstring.

Tuned numbers (time constants) are not asserted; only limits that any correct tuning reaches.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal

from ecu.calibration import load_calibration
from ecu.fdi.diagnosis import DiagnosisTuning, HypothesisBank
from ecu.fdi.model import FAULT_NAMES, SbwModel
from ecu.fdi.observer import ObserverDesign, SlidingModeObserver
from ecu.fdi.reconstruct import HypothesisEstimator, ReconstructionTuning

GAMMA, DELTA, CORNERING, DAMPING = FAULT_NAMES


def reference_torque(t):
    return 1.6 * np.sin(2 * np.pi * 0.5 * t) + 0.8 * np.sin(2 * np.pi * 0.17 * t + 1.0)


@dataclasses.dataclass
class Setup:
    calibration: object
    model: SbwModel
    design: ObserverDesign
    weights: np.ndarray


_SETUPS: dict[float, Setup] = {}


def setup_for(period: float, weighted: bool = True) -> Setup:
    """Shipped calibration at ``period``.  With ``weighted`` the least-squares row weights are
    the product's (inverse noise variances measured by the hypothesis bank, ~1 s to build at
    10 ms, far more at 1 ms); without, unit weights -- only for sensor-fault hypotheses, whose
    dynamic inversion does not use them."""
    key = (period, weighted)
    if key not in _SETUPS:
        calibration = load_calibration().with_period(period)
        model = SbwModel.from_calibration(calibration)
        design = ObserverDesign.design(model, calibration.observer)
        if weighted:
            bank = HypothesisBank(design, ReconstructionTuning(), DiagnosisTuning(), calibration.noise.as_tuple())
            weights = np.asarray(bank.weights, dtype=float)
        else:
            weights = np.ones(4)
        _SETUPS[key] = Setup(calibration, model, design, weights)
    return _SETUPS[key]


def closed_loop(setup: Setup, faults, duration_s, sensor_bias=(0.0, 0.0), onset_s=0.0, d_caf=0.0):
    """Plant (true A with C_af + d_caf, no friction, ZOH by scipy) -> observer -> estimator.

    Returns (time, estimates, estimator): estimates[i] = magnitudes() once the measurement of
    time[i] has been used (the equivalent injection of period k-1 needs y[k])."""
    cal = setup.calibration
    true_cal = dataclasses.replace(cal, vehicle=dataclasses.replace(
        cal.vehicle, front_cornering_stiffness_n_per_rad=cal.vehicle.front_cornering_stiffness_n_per_rad + d_caf))
    true = SbwModel.from_calibration(true_cal)
    period = setup.design.period_s
    phi, gamma, *_ = scipy.signal.cont2discrete((true.a_matrix, true.b_matrix, np.eye(4), np.zeros((4, 2))),
                                                period, method="zoh")
    observer = SlidingModeObserver(setup.design)
    estimator = HypothesisEstimator(faults, setup.design.model, ReconstructionTuning())
    bias = np.array([0.0, sensor_bias[0], sensor_bias[1], 0.0])
    x = np.zeros(4)
    z = None
    previous = None
    times, estimates = [], []
    for k in range(int(round(duration_s / period))):
        t = k * period
        u = np.array([reference_torque(t), 0.0])
        y = x + (bias if t >= onset_s - 1e-12 else 0.0)
        if z is None:
            z = observer.initial_state(y)
        z_next, out = observer.step(z, u, y)
        if previous is not None:
            r = observer.equivalent_injection(previous[0], out.output_error)
            estimator.step(r, previous[1], setup.weights)
            times.append(t)
            estimates.append(estimator.magnitudes())
        previous = (out, z)
        z = z_next
        x = phi @ x + gamma @ u
    return np.array(times), estimates, estimator


# ----------------------------------------------------------------------- closed loop, sensor bias

@pytest.mark.parametrize("period", [0.01, 0.001])
def test_yaw_rate_sensor_bias_reconstructed(period):
    bias = 0.05
    times, estimates, _ = closed_loop(setup_for(period, weighted=False), (GAMMA,), 4.0, sensor_bias=(bias, 0.0), onset_s=1.0)
    assert list(estimates[-1]) == [GAMMA]
    values = np.array([e[GAMMA] for e in estimates])
    assert np.all(np.abs(values[times < 1.0 - 1e-9]) < 1e-9)          # nothing before the onset
    settled = values[times >= 3.0]
    assert np.abs(settled - bias).max() < 1e-3 * bias, settled[-1]


@pytest.mark.parametrize("period", [0.01, 0.001])
def test_steering_angle_sensor_bias_reconstructed(period):
    bias = 0.01
    times, estimates, _ = closed_loop(setup_for(period, weighted=False), (DELTA,), 4.0, sensor_bias=(0.0, bias), onset_s=1.0)
    assert list(estimates[-1]) == [DELTA]
    values = np.array([e[DELTA] for e in estimates])
    assert np.all(np.abs(values[times < 1.0 - 1e-9]) < 1e-9)
    settled = values[times >= 3.0]
    assert np.abs(settled - bias).max() < 1e-3 * bias, settled[-1]


@pytest.mark.parametrize("faults, bias, index", [((GAMMA,), (0.05, 0.0), GAMMA), ((DELTA,), (0.0, 0.01), DELTA)])
def test_sensor_bias_standing_at_start_is_reconstructed(faults, bias, index):
    """A bias already present when the ECU (re)starts -- e.g. after an input outage, when the
    core restarts the observer on the measurement -- must still be found: {f_gamma} and
    {f_delta} are well posed (no zero at 0), the static rows carry (I - Phi) M_s f.
    The module docstring: f_delta "is pulled towards the static evidence of the other rows"."""
    value = max(bias)
    times, estimates, _ = closed_loop(setup_for(0.01, weighted=False), faults, 20.0, sensor_bias=bias, onset_s=0.0)
    values = np.array([e[index] for e in estimates])
    assert abs(values[-1] - value) < 0.01 * value, values[-1]


# ------------------------------------------------------------------ closed loop, cornering stiffness

def test_cornering_stiffness_change_reconstructed():
    d_caf = -750.0                                                     # true A built with C_af - 750
    times, estimates, estimator = closed_loop(setup_for(0.01), (CORNERING,), 8.0, d_caf=d_caf)
    values = np.array([e[CORNERING] for e in estimates])
    settled = values[times >= 3.0]                                     # "after a few seconds"
    worst = settled[np.argmax(np.abs(settled - d_caf))]
    assert abs(worst - d_caf) < 0.02 * abs(d_caf), (worst, settled[-1])


def test_no_fault_gives_zero_estimates():
    times, estimates, estimator = closed_loop(setup_for(0.01), (CORNERING, DAMPING), 3.0)
    for name in (CORNERING, DAMPING):
        assert abs(estimates[-1][name]) < 1e-6
    assert np.abs(estimator.residual).max() < 1e-12


# -------------------------------------------------------------------- exact structure (synthetic)

def _synthetic(period, sensor, theta, steps, faults, tuning=ReconstructionTuning()):
    """Drive an estimator with the exact ideal-sliding injection of eq. (*), the multiplicative
    part to first order: r[k] = M_s f[k+1] - Phi M_s f[k] + sum_j theta_j (dPhi_j x[k] + dGamma_j u[k]),
    z[k] = x[k] + M_s f[k]."""
    setup = setup_for(period, weighted=not set(faults) <= {GAMMA, DELTA})
    discrete = setup.design.model
    model = discrete.continuous
    estimator = HypothesisEstimator(faults, discrete, tuning)
    phi_p, gamma_p = discrete.phi, discrete.gamma
    m_s = model.fault_map_sensor
    x = np.zeros(4)
    history = []
    for k in range(steps):
        u = np.array([reference_torque(k * period), 0.0])
        f_now, f_next = sensor(k), sensor(k + 1)
        effect = sum(theta[j] * (discrete.phi_sensitivity[j] @ x + discrete.gamma_sensitivity[j] @ u)
                     for j in range(2))
        r = m_s @ f_next - discrete.phi @ m_s @ f_now + effect
        estimator.step(r, x + m_s @ f_now, setup.weights, u)
        history.append((f_next, estimator.f_gamma, estimator.f_delta, estimator.theta.copy(),
                        estimator.residual.copy()))
        x = phi_p @ x + gamma_p @ u + effect
    return estimator, history


def _triangle(k, period):
    t = k * period
    return 0.05 * (2.0 * abs(((t - 0.5) / 4.0) % 1.0 - 0.5) * 2.0 - 1.0) if t >= 0.5 else 0.0


@pytest.mark.parametrize("faults", [(GAMMA,), (DELTA,), (GAMMA, DELTA)])
def test_sensor_faults_exact_dynamic_inversion(faults):
    """With the ideal injection the dynamic inversion of rows 2 and 3 is exact, sample by sample."""
    period = 0.01
    use_g, use_d = GAMMA in faults, DELTA in faults

    def sensor(k):
        return np.array([_triangle(k, period) if use_g else 0.0, 0.2 * _triangle(k - 30, period) if use_d else 0.0])

    estimator, history = _synthetic(period, sensor, np.zeros(2), 600, faults)
    for f_next, g, h, _, residual in history:
        assert abs(g - f_next[0]) < 1e-12
        assert abs(h - f_next[1]) < 1e-12
        assert np.abs(residual).max() < 1e-12                          # H explains the data
    assert max(abs(entry[0][0]) for entry in history) > 0.01 or not use_g
    assert set(estimator.magnitudes()) == set(faults)


def test_wrong_hypothesis_leaves_a_residual():
    period = 0.01
    _, history = _synthetic(period, lambda k: np.array([_triangle(k, period), 0.0]), np.zeros(2), 300, ())
    assert np.abs(history[-1][4]).max() > 1e-4


@pytest.mark.parametrize("faults, theta", [((CORNERING,), (-750.0, 0.0)), ((DAMPING,), (0.0, 90.0)),
                                           ((CORNERING, DAMPING), (-750.0, 90.0))])
def test_least_squares_exact_without_prior(faults, theta):
    """Filtered injection and filtered regressors go through the same linear filter, so with
    exact data and a negligible ridge prior the least squares returns theta exactly."""
    tuning = dataclasses.replace(ReconstructionTuning(), prior_sigma_cornering_n_per_rad=1e12,
                                 prior_sigma_damping_n_m_s_per_rad=1e12)
    estimator, history = _synthetic(0.01, lambda k: np.zeros(2), np.array(theta), 300, faults, tuning)
    magnitudes = estimator.magnitudes()
    assert list(magnitudes) == list(faults)
    # the block-triangular fit takes dC_af from rows 1-2 only, ignoring the O(T^2) leak of the
    # damping column into them (Gamma_m[0:2, 1] ~ 1e-8): exact alone, ~1e-4 relative as a pair
    tolerance = 1e-9 if len(faults) == 1 else 1e-3
    for name, value in zip((CORNERING, DAMPING), theta):
        if name in faults:
            assert magnitudes[name] == pytest.approx(value, rel=tolerance)
    assert np.abs(history[-1][4]).max() < 1e-9 * max(abs(v) for v in theta)


def test_magnitudes_keys_and_reset():
    setup = setup_for(0.01)
    for faults in [(), (GAMMA,), (DAMPING, GAMMA), (GAMMA, DELTA), (CORNERING, DAMPING)]:
        estimator = HypothesisEstimator(faults, setup.design.model, ReconstructionTuning())
        assert tuple(estimator.magnitudes()) == faults
    estimator = HypothesisEstimator((GAMMA, CORNERING), setup.design.model, ReconstructionTuning())
    z = np.array([0.01, 0.1, 0.02, 0.3])
    for _ in range(20):
        estimator.step(np.array([1e-4, 2e-4, 0.0, 3e-3]), z, setup.weights)
    assert any(abs(v) > 0 for v in estimator.magnitudes().values())
    estimator.reset()
    assert all(v == 0.0 for v in estimator.magnitudes().values())
    assert np.all(estimator.residual == 0.0) and np.all(estimator.theta == 0.0)


def test_zero_injection_keeps_everything_zero():
    setup = setup_for(0.01)
    estimator = HypothesisEstimator((GAMMA, DELTA), setup.design.model, ReconstructionTuning())
    for _ in range(50):
        estimator.step(np.zeros(4), np.array([0.01, 0.1, 0.02, 0.3]), setup.weights)
    assert all(v == 0.0 for v in estimator.magnitudes().values())
    assert np.all(estimator.residual == 0.0)
