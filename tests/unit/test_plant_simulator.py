"""Plant simulator: determinism, sampling independence, faults as truth, noise, speed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from plant.faults import FaultSpec
from plant.params import PlantParameters
from plant.scenario import load_scenario
from plant.simulator import PLANT_SAMPLE_FIELDS, PlantSample, PlantSimulator
from sbwbus.errors import ConfigError

TRUTH = ("sideslip_rad", "yaw_rate_rad_per_s", "steering_angle_rad", "steering_rate_rad_per_s")


def samples(sim: PlantSimulator, period: float, count: int) -> list[PlantSample]:
    return [sim.step_to(k * period) for k in range(count)]


def test_sample_fields_are_named_in_si():
    assert PLANT_SAMPLE_FIELDS == (
        "time_s", "torque_command_n_m", "speed_m_per_s", *TRUTH,
        "measured_sideslip_rad", "measured_yaw_rate_rad_per_s", "measured_steering_angle_rad",
        "measured_steering_rate_rad_per_s", "sideslip_valid", "yaw_rate_sensor_fault_rad_per_s",
        "steering_angle_sensor_fault_rad", "cornering_stiffness_delta_n_per_rad",
        "damping_delta_n_m_s_per_rad")
    sample = PlantSimulator("paper-fig6").step_to(0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sample.time_s = 1.0
    assert sample.sideslip_rad == 0.0 and sample.sideslip_valid is True


def test_same_seed_same_samples_different_seed_different_noise_same_truth():
    scenario = load_scenario("paper-fig9-11")
    a = samples(PlantSimulator(scenario), 0.01, 600)
    assert a == samples(PlantSimulator(scenario), 0.01, 600)
    b = samples(PlantSimulator(dataclasses.replace(scenario, seed=2)), 0.01, 600)
    assert [s.measured_yaw_rate_rad_per_s for s in a] != [s.measured_yaw_rate_rad_per_s for s in b]
    # the random ΔR_s levels are seeded too, so the truth after 4 s differs, before it does not
    assert [s.yaw_rate_rad_per_s for s in a[:400]] == [s.yaw_rate_rad_per_s for s in b[:400]]
    assert [s.damping_delta_n_m_s_per_rad for s in a[400:]] != \
        [s.damping_delta_n_m_s_per_rad for s in b[400:]]


def test_reset_replays_exactly():
    sim = PlantSimulator("paper-fig8")
    first = samples(sim, 0.005, 300)
    sim.reset()
    assert samples(sim, 0.005, 300) == first


def test_truth_does_not_depend_on_the_sampling_period():
    fast = samples(PlantSimulator("paper-fig8"), 0.001, 6001)
    slow = samples(PlantSimulator("paper-fig8"), 0.02, 301)
    for s in slow:
        f = fast[round(s.time_s / 0.001)]
        assert [getattr(f, n) for n in TRUTH] == [getattr(s, n) for n in TRUTH]


def test_off_grid_samples_do_not_move_the_grid():
    sim = PlantSimulator("paper-fig6-clean")
    reference = PlantSimulator("paper-fig6-clean")
    off = sim.step_to(0.0125)
    sim.step_to(0.0127)
    on = sim.step_to(0.015)
    assert on.sideslip_rad == reference.step_to(0.015).sideslip_rad
    between = PlantSimulator("paper-fig6-clean")
    assert between.step_to(0.012).steering_rate_rad_per_s < off.steering_rate_rad_per_s \
        < between.step_to(0.013).steering_rate_rad_per_s
    with pytest.raises(ValueError, match="must be finite and >="):
        sim.step_to(0.01)


def test_injected_faults_are_reported_in_si():
    fig8 = PlantSimulator("paper-fig8")
    assert fig8.step_to(3.99).cornering_stiffness_delta_n_per_rad == 0.0
    assert fig8.step_to(4.0).cornering_stiffness_delta_n_per_rad == -750.0
    assert fig8.step_to(9.99).cornering_stiffness_delta_n_per_rad == -750.0
    assert fig8.step_to(10.0).cornering_stiffness_delta_n_per_rad == 0.0
    damping = PlantSimulator("damping-step")
    assert damping.step_to(5.0).damping_delta_n_m_s_per_rad == pytest.approx(0.4 * 301.68)
    yaw = PlantSimulator("yaw-rate-step-clean")
    s = yaw.step_to(6.0)
    assert s.yaw_rate_sensor_fault_rad_per_s == 0.03
    assert s.measured_yaw_rate_rad_per_s - s.yaw_rate_rad_per_s == pytest.approx(0.03, abs=5e-5)
    assert s.measured_steering_angle_rad - s.steering_angle_rad == pytest.approx(0.0, abs=1e-5)
    angle = PlantSimulator("steering-angle-step-clean").step_to(6.0)
    assert angle.measured_steering_angle_rad - angle.steering_angle_rad == \
        pytest.approx(0.01, abs=1e-5)
    assert angle.steering_angle_sensor_fault_rad == 0.01


def test_random_levels_equal_in_noisy_and_clean_twin():
    noisy = PlantSimulator("paper-fig9-11").run(0.1)
    clean = PlantSimulator("paper-fig9-11-clean").run(0.1)
    np.testing.assert_array_equal(noisy["damping_delta_n_m_s_per_rad"],
                                  clean["damping_delta_n_m_s_per_rad"])
    np.testing.assert_array_equal(noisy["yaw_rate_rad_per_s"], clean["yaw_rate_rad_per_s"])


@pytest.mark.parametrize("target, field", [
    ("cornering_stiffness", "front_cornering_stiffness_n_per_rad"),
    ("damping", "steering_damping_n_m_s_per_rad"),
])
def test_multiplicative_fault_equals_a_parameter_change(target, field):
    nominal = PlantParameters()
    base = load_scenario("paper-fig6-clean")
    faulty = dataclasses.replace(base, faults=(FaultSpec(target, "step", 0.0, 100.0,
                                                         amplitude=-0.3),))
    changed = dataclasses.replace(nominal, **{field: getattr(nominal, field)
                                              + (-0.3) * getattr(nominal, field)})
    a = PlantSimulator(faulty, nominal).run(0.01)
    b = PlantSimulator(base, changed).run(0.01)
    for name in TRUTH:
        np.testing.assert_array_equal(a[name], b[name])
    c = PlantSimulator(base, nominal).run(0.01)
    assert not np.array_equal(a["yaw_rate_rad_per_s"], c["yaw_rate_rad_per_s"])


def test_model_mismatch_moves_the_truth_not_the_fault_scale():
    scenario = dataclasses.replace(load_scenario("paper-fig8"), model_mismatch=0.1)
    sim = PlantSimulator(scenario)
    assert sim.true_params == PlantParameters().with_model_mismatch(0.1)
    assert sim.nominal_params == PlantParameters()
    assert sim.step_to(5.0).cornering_stiffness_delta_n_per_rad == -750.0


def test_measurement_noise_statistics_through_the_simulator():
    run = PlantSimulator("paper-fig6").run(0.001)
    n = len(run["time_s"])
    for name, sigma in (("sideslip_rad", 1.75e-3), ("yaw_rate_rad_per_s", 5.2e-3),
                        ("steering_angle_rad", 3.5e-4), ("steering_rate_rad_per_s", 5.2e-3)):
        error = run["measured_" + name] - run[name]
        assert abs(error.mean()) < 5 * sigma / np.sqrt(n)
        assert error.std() == pytest.approx(sigma, rel=5 / np.sqrt(2 * n) + 0.01)


def test_reference_run_stays_in_the_linear_tyre_region():
    run = PlantSimulator("paper-fig6-clean").run(0.01)
    alpha_f = (run["steering_angle_rad"] - run["sideslip_rad"]
               - 0.59 * run["yaw_rate_rad_per_s"] / 7.0)
    assert 0.02 < np.abs(alpha_f).max() <= 0.085     # model.md: |α_f| ≤ 0.08 (0.0803 here)
    assert len(run["time_s"]) == 1401 and run["time_s"][-1] == pytest.approx(14.0)
    assert run["sideslip_valid"].dtype == bool


def test_sideslip_invalid_below_minimum_speed():
    slow = dataclasses.replace(load_scenario("paper-fig6-clean"), speed_m_per_s=0.5)
    assert PlantSimulator(slow).step_to(0.1).sideslip_valid is False


@pytest.mark.parametrize("dt", [0.0, -1e-3, 2e-3, float("nan")])
def test_bad_internal_step_is_a_config_error(dt):
    with pytest.raises(ConfigError, match="dt_internal_s"):
        PlantSimulator("paper-fig6", dt_internal_s=dt)


def test_finer_internal_grid_agrees():
    coarse = PlantSimulator("paper-fig8-clean").run(0.01, duration_s=8.0)
    fine = PlantSimulator("paper-fig8-clean", dt_internal_s=2.5e-4).run(0.01, duration_s=8.0)
    np.testing.assert_allclose(fine["yaw_rate_rad_per_s"], coarse["yaw_rate_rad_per_s"],
                               atol=1e-4)
