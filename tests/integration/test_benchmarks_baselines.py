"""Each baseline on short noise-free scenarios: what it does, measured and asserted as found."""

from __future__ import annotations

import sys
from pathlib import Path

# benchmarks/ is not an installed package (pyproject lists ecu, plant, sbwbus, sbwsim): make the
# repository root importable also under a bare ``pytest`` or from another directory
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import dataclasses

import numpy as np
import pytest

from benchmarks.baselines.augmented_kf import AugmentedKalman
from benchmarks.baselines.kalman_chi2 import KalmanChi2
from benchmarks.baselines.paper_eq22 import PaperEq22
from benchmarks.product import EcuMethod
from benchmarks.recording import record_plant, run_method
from ecu.calibration import load_calibration
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from plant.scenario import load_scenario
from sbwsim.lockstep import run_lockstep

PERIOD = 0.01
CONFIRMED = int(FaultState.CONFIRMED)


@pytest.fixture(scope="module")
def calibration():
    return load_calibration().with_period(PERIOD)


@pytest.fixture(scope="module")
def yaw_step():
    return record_plant("yaw-rate-step-clean", PERIOD, 1, duration_s=8.0)


@pytest.fixture(scope="module")
def fig8():
    return record_plant("paper-fig8-clean", PERIOD, 1, duration_s=10.0)


def _window(run, start, end):
    return (run.time_s >= start) & (run.time_s < end)


def test_kalman_chi2_detects_and_isolates_a_yaw_rate_sensor_step(calibration, yaw_step):
    trace = run_method(KalmanChi2(calibration, np.array([2.0])), yaw_step)
    states = trace.states["yaw_rate_sensor"]
    assert not np.any(trace.detection_statistic[_window(yaw_step, 0.5, 4.0)] > 1.0)     # clean: quiet before
    confirmed = yaw_step.time_s[states == CONFIRMED]
    assert confirmed.size and 4.0 <= confirmed[0] <= 4.6                               # 0.5 s debounce
    assert all(not np.any(trace.states[name] == CONFIRMED) for name in FAULT_NAMES if name != "yaw_rate_sensor")
    assert np.all(trace.magnitudes["cornering_stiffness"] == 0.0)                       # no multiplicative
    # the innovation of a bias decays as the filter absorbs part of it: ~60 % remains at 10 ms
    held = np.median(trace.magnitudes["yaw_rate_sensor"][_window(yaw_step, 6.0, 8.0)]) / 0.03
    assert 0.4 < held < 0.8


def test_kalman_chi2_misisolates_a_cornering_stiffness_fault_as_a_yaw_rate_sensor_fault(calibration, fig8):
    trace = run_method(KalmanChi2(calibration, np.array([2.0])), fig8)
    assert np.any(trace.states["yaw_rate_sensor"] == CONFIRMED)
    assert not np.any(trace.states["cornering_stiffness"] == CONFIRMED)


def test_augmented_kf_converges_to_the_cornering_stiffness_change(calibration, fig8):
    trace = run_method(AugmentedKalman(calibration, np.full(4, 3.0)), fig8)
    estimate = float(np.mean(trace.magnitudes["cornering_stiffness"][_window(fig8, 8.0, 10.0)]))
    assert abs(estimate - (-750.0)) < 75.0
    assert np.any(trace.states["cornering_stiffness"] == CONFIRMED)


def test_augmented_kf_tracks_a_yaw_rate_sensor_step(calibration, yaw_step):
    trace = run_method(AugmentedKalman(calibration, np.full(4, 3.0)), yaw_step)
    estimate = float(np.mean(trace.magnitudes["yaw_rate_sensor"][_window(yaw_step, 6.0, 8.0)]))
    assert abs(estimate - 0.03) < 0.003


def test_eq22_under_reads_the_yaw_rate_sensor_fault_by_about_80_percent(calibration):
    """model.md says ~70 %; measured: the least-squares gain of f_hat on f is ~0.18 (10 ms)."""
    run = record_plant("paper-fig9-11-clean", PERIOD, 1)
    trace = run_method(PaperEq22(calibration), run)
    inside = _window(run, 4.0, 12.0)
    estimate, truth = trace.magnitudes["yaw_rate_sensor"][inside], run.truth["yaw_rate_sensor"][inside]
    gain = float(estimate @ truth / (truth @ truth))
    rmse_rel = float(np.sqrt(np.mean((estimate - truth) ** 2)) / np.max(np.abs(truth)))
    assert 0.1 < gain < 0.3
    assert rmse_rel > 0.4


def test_eq22_yaw_rate_step_shows_a_phantom_cornering_stiffness_fault(calibration, yaw_step):
    trace = run_method(PaperEq22(calibration), yaw_step)
    phantom = float(np.median(trace.magnitudes["cornering_stiffness"][_window(yaw_step, 5.0, 8.0)]))
    assert phantom > 500.0                                                              # N/rad, none injected


def test_eq22_no_phantom_sensor_fault_under_cornering_stiffness_alone(calibration, fig8):
    """M_m is the first block of M*: a pure dC_af inverts exactly, no sensor fault appears
    (model.md expects phantom sensor faults here; in the discrete observer there are none)."""
    trace = run_method(PaperEq22(calibration), fig8)
    during, before = _window(fig8, 5.0, 10.0), _window(fig8, 2.0, 4.0)
    for name in ("yaw_rate_sensor", "steering_angle_sensor"):
        rms = lambda mask, name=name: float(np.sqrt(np.mean(trace.magnitudes[name][mask] ** 2)))  # noqa: E731
        assert rms(during) < 1.5 * rms(before) + 1e-4
    estimate = float(np.median(trace.magnitudes["cornering_stiffness"][during]))
    assert -900.0 < estimate < -500.0                                                  # median; pointwise it spikes


def test_ecu_method_on_a_recording_decides_as_the_lockstep(calibration):
    scenario = dataclasses.replace(load_scenario("yaw-rate-step-clean"), duration_s=5.0)
    trace = run_lockstep(scenario, PERIOD, seed=3)
    mine = run_method(EcuMethod(calibration), record_plant(scenario, PERIOD, 3))
    for name in FAULT_NAMES:
        np.testing.assert_array_equal(mine.states[name], trace.states[name])
        np.testing.assert_allclose(mine.magnitudes[name], trace.reconstructed[name], rtol=0, atol=0)
    assert mine.candidates == trace.candidates


def test_undecided_baselines_report_ok(calibration, yaw_step):
    for klass in (PaperEq22, KalmanChi2, AugmentedKalman):
        trace = run_method(klass(calibration), yaw_step)
        assert all(np.all(trace.states[name] == 0) for name in FAULT_NAMES)
        assert trace.channel_statistics.shape[1] == len(klass.channels)
