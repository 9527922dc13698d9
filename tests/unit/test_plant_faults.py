"""Fault shapes and excitation kinds: values at chosen times, seeded random levels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant.excitation import REFERENCE_EXCITATION, ExcitationSpec
from plant.faults import FaultProfile, FaultSchedule, FaultSpec, triangle_wave


def profile(shape, start=4.0, end=12.0, seed=1, **keys) -> FaultProfile:
    spec = FaultSpec(target="yaw_rate_sensor", shape=shape, start_s=start, end_s=end, **keys)
    return FaultProfile(spec, np.random.default_rng(seed) if shape == "random" else None)


@pytest.mark.parametrize("shape", ["step", "ramp", "triangle", "sine", "intermittent"])
def test_zero_outside_half_open_window(shape):
    f = profile(shape, amplitude=0.05, period_s=4.0)
    assert f.value(0.0) == 0.0
    assert f.value(3.999) == 0.0
    assert f.value(12.0) == 0.0
    assert f.value(20.0) == 0.0


def test_step():
    f = profile("step", amplitude=0.03)
    assert f.value(4.0) == 0.03 and f.value(8.0) == 0.03 and f.value(11.999) == 0.03


def test_ramp_is_an_incipient_drift():
    f = profile("ramp", amplitude=0.05)
    assert f.value(4.0) == 0.0
    assert f.value(8.0) == pytest.approx(0.025)
    assert f.value(10.0) == pytest.approx(0.0375)
    assert f.value(11.9999) == pytest.approx(0.05, abs=1e-6)


@pytest.mark.parametrize("tau, unit", [(0.0, 0.0), (0.5, 0.5), (1.0, 1.0), (2.0, 0.0), (3.0, -1.0),
                                       (3.5, -0.5), (4.0, 0.0), (5.0, 1.0), (7.0, -1.0)])
def test_triangle_starts_at_zero_and_rises(tau, unit):
    f = profile("triangle", amplitude=0.05, period_s=4.0)
    assert f.value(4.0 + tau) == pytest.approx(0.05 * unit, abs=1e-12)


def test_triangle_wave_unit():
    assert [triangle_wave(p) for p in (0, 0.125, 0.25, 0.5, 0.75, 1.0)] == \
        pytest.approx([0, 0.5, 1, 0, -1, 0])


def test_sine():
    f = profile("sine", amplitude=0.02, period_s=2.0)
    assert f.value(4.0) == pytest.approx(0.0)
    assert f.value(4.5) == pytest.approx(0.02)
    assert f.value(5.5) == pytest.approx(-0.02)


def test_intermittent_square_wave_50_percent_duty_on_first():
    f = profile("intermittent", amplitude=0.01, period_s=2.0)
    assert f.value(4.0) == 0.01 and f.value(4.9) == 0.01
    assert f.value(5.0) == 0.0 and f.value(5.9) == 0.0
    assert f.value(6.1) == 0.01
    times = np.arange(4.0, 12.0, 1e-3)
    assert np.mean([f.value(t) != 0 for t in times]) == pytest.approx(0.5, abs=1e-3)


def test_random_levels_piecewise_constant_uniform_and_seeded():
    f = profile("random", hold_s=1.0, low=-0.3, high=0.6)
    assert len(f.levels) == 8
    assert all(-0.3 <= level <= 0.6 for level in f.levels)
    assert len(set(f.levels)) == 8
    for k, level in enumerate(f.levels):
        assert f.value(4.0 + k) == level
        assert f.value(4.0 + k + 0.999) == level
    assert f.value(3.9) == 0.0 and f.value(12.0) == 0.0
    assert profile("random", hold_s=1.0, low=-0.3, high=0.6).levels == f.levels
    assert profile("random", seed=2, hold_s=1.0, low=-0.3, high=0.6).levels != f.levels
    # a window that is not a multiple of hold keeps the last level to the end
    g = profile("random", start=0.0, end=2.5, hold_s=1.0, low=0.0, high=1.0)
    assert len(g.levels) == 3 and g.value(2.49) == g.levels[2]


def test_random_needs_a_generator():
    spec = FaultSpec("damping", "random", 0.0, 1.0, hold_s=0.5, low=0.0, high=0.1)
    with pytest.raises(ValueError, match="Generator"):
        FaultProfile(spec)


def test_schedule_sums_per_target_and_seeds_random_faults_apart_from_noise():
    specs = (FaultSpec("yaw_rate_sensor", "step", 1.0, 3.0, amplitude=0.01),
             FaultSpec("yaw_rate_sensor", "step", 2.0, 4.0, amplitude=0.02),
             FaultSpec("cornering_stiffness", "step", 0.0, 5.0, amplitude=-0.3),
             FaultSpec("damping", "random", 0.0, 5.0, hold_s=1.0, low=-0.3, high=0.6),
             FaultSpec("steering_angle_sensor", "ramp", 0.0, 4.0, amplitude=0.01))
    schedule = FaultSchedule(specs, seed=7)
    assert schedule.sensor(2.5) == pytest.approx((0.03, 0.00625))
    assert schedule.sensor(1.5)[0] == pytest.approx(0.01)
    caf, rs = schedule.multiplicative(0.5)
    assert caf == -0.3 and -0.3 <= rs <= 0.6
    # levels come from default_rng([seed, RANDOM_FAULT_STREAM, index]), not default_rng(seed)
    assert rs != np.random.default_rng(7).uniform(-0.3, 0.6)
    assert FaultSchedule(specs, seed=7).multiplicative(0.5) == (caf, rs)
    assert FaultSchedule(specs, seed=8).multiplicative(0.5) != (caf, rs)
    assert FaultSchedule((), seed=1).multiplicative(1.0) == (0.0, 0.0)


def test_fault_minimum():
    assert FaultSpec("damping", "sine", 0, 1, amplitude=0.4, period_s=1).minimum() == -0.4
    assert FaultSpec("damping", "step", 0, 1, amplitude=0.4).minimum() == 0.0
    assert FaultSpec("damping", "random", 0, 1, hold_s=1, low=-0.3, high=0.6).minimum() == -0.3


def test_reference_excitation():
    def expected(t):
        return 1.6 * math.sin(2 * math.pi * 0.5 * t) + 0.8 * math.sin(2 * math.pi * 0.17 * t + 1)
    for t in (0.0, 0.3, 1.0, 7.25, 13.9):
        assert REFERENCE_EXCITATION.torque_n_m(t) == pytest.approx(expected(t), abs=1e-12)


def test_steps_excitation():
    e = ExcitationSpec(kind="steps", times_s=(1.0, 2.0, 5.0), values_n_m=(0.5, -0.5, 0.0))
    assert [e.torque_n_m(t) for t in (0.0, 0.999, 1.0, 1.5, 2.0, 4.9, 5.0, 9.0)] == \
        [0.0, 0.0, 0.5, 0.5, -0.5, -0.5, 0.0, 0.0]


def test_chirp_excitation_frequency_and_continuity():
    e = ExcitationSpec(kind="chirp", amplitude_n_m=1.0, start_frequency_hz=0.1,
                       end_frequency_hz=2.0, sweep_duration_s=10.0)
    assert e.torque_n_m(0.0) == 0.0
    t = 4.0
    assert e.torque_n_m(t) == pytest.approx(math.sin(2 * math.pi * (0.1 * t + 0.095 * t * t)))
    assert e.torque_n_m(10.0 + 1e-9) == pytest.approx(e.torque_n_m(10.0), abs=1e-6)
    # after the sweep: constant frequency f1 (period 0.5 s)
    assert e.torque_n_m(12.0) == pytest.approx(e.torque_n_m(12.5), abs=1e-9)


def test_sines_without_phases_default_to_zero():
    e = ExcitationSpec(kind="sines", amplitudes_n_m=(2.0,), frequencies_hz=(1.0,))
    assert e.torque_n_m(0.25) == pytest.approx(2.0)
