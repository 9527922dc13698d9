"""Sensors: quantisation, additive faults, seeded white noise with the right statistics."""

from __future__ import annotations

import numpy as np
import pytest

from plant.params import PlantParameters
from plant.sensors import REFERENCE_NOISE, SensorModel, SensorNoise, quantise

PARAMS = PlantParameters()


def test_quantise_rounds_to_the_nearest_step():
    assert quantise(0.000149, 1e-4) == pytest.approx(1e-4, abs=1e-18)
    assert quantise(0.000151, 1e-4) == pytest.approx(2e-4, abs=1e-18)
    assert quantise(-0.000151, 1e-4) == pytest.approx(-2e-4, abs=1e-18)
    assert quantise(0.0, 2e-5) == 0.0


def test_noise_free_reading_is_the_quantised_truth():
    sensors = SensorModel(SensorNoise(), PARAMS, seed=3)
    x = (0.0123456, -0.0345678, 0.0234567, 0.1456789)
    y = sensors.measure(x)
    steps = (1e-4, 1e-4, 2e-5, 1e-4)
    for value, truth, q in zip(y, x, steps):
        assert abs(value - truth) <= q / 2 + 1e-15
        assert value / q == pytest.approx(round(value / q), abs=1e-9)
    assert y == pytest.approx((0.0123, -0.0346, 0.02346, 0.1457), abs=1e-15)


def test_sensor_faults_are_added_to_their_channel_only():
    sensors = SensorModel(SensorNoise(), PARAMS, seed=3)
    x = (0.01, 0.02, 0.03, 0.04)
    clean = sensors.measure(x)
    faulty = sensors.measure(x, yaw_rate_fault_rad_per_s=0.05, steering_angle_fault_rad=0.01)
    assert faulty[0] == clean[0] and faulty[3] == clean[3]
    assert faulty[1] - clean[1] == pytest.approx(0.05, abs=1e-4)
    assert faulty[2] - clean[2] == pytest.approx(0.01, abs=2e-5)


def draw(seed: int, count: int, noise=REFERENCE_NOISE) -> np.ndarray:
    sensors = SensorModel(noise, PARAMS, seed)
    return np.array([sensors.measure((0.0, 0.0, 0.0, 0.0)) for _ in range(count)])


def test_noise_statistics_within_bounds():
    n = 40_000
    y = draw(seed=11, count=n)
    sigma = np.array([REFERENCE_NOISE.sideslip_rad, REFERENCE_NOISE.yaw_rate_rad_per_s,
                      REFERENCE_NOISE.steering_angle_rad, REFERENCE_NOISE.steering_rate_rad_per_s])
    quant = np.array([1e-4, 1e-4, 2e-5, 1e-4])
    expected_std = np.sqrt(sigma ** 2 + quant ** 2 / 12)       # white noise + quantisation
    # 5-sigma bounds: std of the sample mean σ/√n, of the sample std σ/√(2n)
    np.testing.assert_array_less(np.abs(y.mean(axis=0)), 5 * expected_std / np.sqrt(n))
    np.testing.assert_allclose(y.std(axis=0), expected_std, rtol=5 / np.sqrt(2 * n))
    corr = np.corrcoef(y.T) - np.eye(4)
    assert np.abs(corr).max() < 5 / np.sqrt(n)
    lag = np.corrcoef(y[:-1, 1], y[1:, 1])[0, 1]                # white: no lag-1 correlation
    assert abs(lag) < 5 / np.sqrt(n)


def test_seeded_determinism_and_reset():
    a = draw(seed=5, count=3000)
    assert np.array_equal(a, draw(seed=5, count=3000))          # spans several noise blocks
    assert not np.array_equal(a, draw(seed=6, count=3000))
    sensors = SensorModel(REFERENCE_NOISE, PARAMS, seed=5)
    first = [sensors.measure((0, 0, 0, 0)) for _ in range(10)]
    sensors.reset()
    assert [sensors.measure((0, 0, 0, 0)) for _ in range(10)] == first


def test_noise_free_channel_stays_clean_with_others_noisy():
    y = draw(seed=1, count=500, noise=SensorNoise(yaw_rate_rad_per_s=0.01))
    assert np.all(y[:, [0, 2, 3]] == 0.0)
    assert y[:, 1].std() > 0.005
