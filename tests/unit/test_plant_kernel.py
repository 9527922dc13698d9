"""The compiled plant period (plant.kernel) against its oracle, the pure-python path.

Agreement bound everywhere: |kernel − oracle| ≤ 1e-9 (SI) + 1e-12 |oracle|, on 10^4 random
(state, input, parameter, step) cases of one internal step, on every shipped scenario (every
sample of a 20 s run, truth and measurements) and on synthetic scenarios covering every
excitation kind, fault shape and target, speed profiles and both kinds of mismatch.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from plant import kernel
from plant.dynamics import step, substep_count
from plant.excitation import ExcitationSpec
from plant.faults import FAULT_SHAPES, FAULT_TARGETS, FaultSchedule, FaultSpec
from plant.kernel_tables import (FAULT_SHAPE_CODES, FAULT_TARGET_CODES, TORQUE_KINDS, fault_tables,
                                 plant_vector, speed_table, torque_table)
from plant.params import PlantParameters
from plant.scenario import Scenario, list_scenarios, load_scenario, parse_scenario
from plant.simulator import PLANT_SAMPLE_FIELDS, PlantSimulator

RTOL, ATOL = 1.0e-12, 1.0e-9
PHYSICAL = ("mass_kg", "yaw_inertia_kg_m2", "front_cornering_stiffness_n_per_rad",
            "rear_cornering_stiffness_n_per_rad", "cg_to_front_axle_m", "cg_to_rear_axle_m",
            "steering_inertia_kg_m2", "steering_damping_n_m_s_per_rad", "steering_ratio",
            "total_trail_m", "coulomb_friction_n_m", "friction_smoothing_rad_per_s")


def assert_runs_agree(compiled: dict, oracle: dict) -> None:
    for name in PLANT_SAMPLE_FIELDS:
        np.testing.assert_allclose(compiled[name].astype(float), oracle[name].astype(float),
                                   rtol=RTOL, atol=ATOL, err_msg=name)


def both_runs(scenario, period_s: float, duration_s: float, **kwargs) -> tuple[dict, dict]:
    return (PlantSimulator(scenario, compiled=True, **kwargs).run(period_s, duration_s),
            PlantSimulator(scenario, compiled=False, **kwargs).run(period_s, duration_s))


def random_case(rng: np.random.Generator):
    """Random true parameters, state, inputs, speed and step (some of them multi-substep)."""
    nominal = PlantParameters()
    true = dataclasses.replace(nominal, **{
        name: getattr(nominal, name) * rng.uniform(0.6, 1.4) for name in PHYSICAL})
    x = (rng.normal(0.0, 0.1), rng.normal(0.0, 0.5), rng.normal(0.0, 0.2),
         rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-7.0, 1.0))   # δ̇ also inside the tanh band
    torque = rng.normal(0.0, 5.0)
    caf_fraction, rs_fraction = rng.uniform(-0.9, 1.0), rng.uniform(-0.9, 4.0)
    speed = 10.0 ** rng.uniform(-2.5, 1.6)                           # 3 mm/s .. 40 m/s
    dt = rng.uniform(1.0e-6, 1.0e-3)
    return nominal, true, x, torque, caf_fraction, rs_fraction, speed, dt


def held_tables(nominal, true, torque, caf_fraction, rs_fraction, speed):
    """Kernel tables of constant inputs: a step of τ_s at 0, step faults on [0, 1), constant V."""
    kind, torque_rows = torque_table(ExcitationSpec(kind="steps", times_s=(0.0,),
                                                    values_n_m=(torque,)), 0)
    faults, levels = fault_tables(FaultSchedule((
        FaultSpec("cornering_stiffness", "step", 0.0, 1.0, amplitude=caf_fraction),
        FaultSpec("damping", "step", 0.0, 1.0, amplitude=rs_fraction)), 0))
    return (plant_vector(true, nominal), kind, torque_rows, speed_table(speed, None), faults,
            levels)


def test_one_internal_step_agrees_with_dynamics_step_on_random_cases():
    rng = np.random.default_rng(20261215)
    count = 10_000
    got, expected, grids, starts = (np.zeros((count, 4)) for _ in range(4))
    multi = 0
    for case in range(count):
        nominal, true, x, torque, caf_fraction, rs_fraction, speed, dt = random_case(rng)
        u = (torque, caf_fraction * nominal.front_cornering_stiffness_n_per_rad,
             rs_fraction * nominal.steering_damping_n_m_s_per_rad)
        expected[case] = step(x, u, dt, true, speed)
        starts[case] = grids[case] = x
        out = np.zeros(kernel.OUT_SIZE)
        tables = held_tables(nominal, true, torque, caf_fraction, rs_fraction, speed)
        if case % 2:                                   # a grid step: k 0 -> 1, sampled at t_1
            kernel.advance_period(grids[case], out, 0, 1, dt, dt, *tables)
        else:                                          # between grid points: t_0 -> t = dt < 2 dt
            kernel.advance_period(grids[case], out, 0, 0, 2.0 * dt, dt, *tables)
        got[case] = out[:4]
        multi += substep_count(dt, true, speed, u[2]) > 1
    assert multi > 500                                 # the substep count is exercised too
    np.testing.assert_allclose(got, expected, rtol=RTOL, atol=ATOL)
    np.testing.assert_array_equal(grids[1::2], got[1::2])     # the grid moved to t_1 ...
    np.testing.assert_array_equal(grids[0::2], starts[0::2])  # ... or did not move


@pytest.mark.slow
@pytest.mark.parametrize("name", list_scenarios())
def test_every_shipped_scenario_agrees_sample_by_sample(name):
    scenario = load_scenario(name)
    compiled, oracle = both_runs(scenario, 0.01, min(scenario.duration_s, 20.0))
    assert_runs_agree(compiled, oracle)


@pytest.mark.parametrize("name, period_s, dt_internal_s", [
    ("random-steer-caf", 0.0037, 1.0e-3),             # samples between grid points
    ("speed-ramp-caf", 0.01, 2.5e-4),                 # finer grid under a speed profile
    ("paper-fig9-11", 0.001, 7.0e-4),                 # grid not commensurate with the samples
])
def test_off_grid_sampling_and_other_grids_agree(name, period_s, dt_internal_s):
    scenario = load_scenario(name)
    compiled, oracle = both_runs(scenario, period_s, 8.0, dt_internal_s=dt_internal_s)
    assert_runs_agree(compiled, oracle)


def every_fault() -> str:
    """One [[fault]] per (target, shape), staggered windows; C_af and R_s stay > 0."""
    tables = []
    for i, (target, shape) in enumerate((t, s) for t in FAULT_TARGETS for s in FAULT_SHAPES):
        lines = [f'target = "{target}"', f'shape = "{shape}"', f"start = {1.0 + 0.37 * i:.2f}",
                 f"end = {9.0 + 0.21 * i:.2f}"]
        if shape == "random":
            lines += ["hold = 0.73", "low = -0.2", "high = 0.15"]
        else:
            scale = 0.03 if target.endswith("sensor") else 0.05
            lines.append(f"amplitude = {-scale * (1 + i % 3):.2f}")
        if shape in ("triangle", "sine", "intermittent"):
            lines.append(f"period = {0.9 + 0.1 * i:.2f}")
        tables.append("[[fault]]\n" + "\n".join(lines))
    return "\n".join(tables)


EXCITATIONS = {
    "sines": 'kind = "sines"\namplitudes = [1.6, -0.8, 0.3]\nfrequencies = [0.5, 0.17, 2.1]\n'
             'phases = [0.0, 1.0, -2.5]',
    "sines-no-phases": 'kind = "sines"\namplitudes = [-1.1]\nfrequencies = [0.4]',
    "steps": 'kind = "steps"\ntimes = [0.5, 2.0, 2.0005, 6.3]\nvalues = [1.0, -2.0, 0.5, 0.0]',
    "chirp": 'kind = "chirp"\namplitude = 1.4\nf0 = 0.1\nf1 = 2.0\nsweep_duration = 6.0',
    "random": 'kind = "random"\nrms = 1.2\nbandwidth = 3.0',
    "random-seeded": 'kind = "random"\nrms = 0.7\nbandwidth = 1.0\nseed = 12',
}
# (top-level lines, [mismatch] table or "")
DRIVES = {
    "constant": ("speed = 7.0", ""),
    "profile": ("speed = { times = [0.0, 2.0, 5.0, 8.0], values = [0.4, 0.4, 12.0, 3.0] }", ""),
    "model-mismatch": ("speed = 9.0\nmodel_mismatch = 0.08", ""),
    "mismatch": ("speed = { times = [0.0, 4.0], values = [5.0, 15.0] }",
                 "mass = 0.1\nyaw_inertia = -0.1\nfront_cornering_stiffness = -0.05\n"
                 "rear_cornering_stiffness = 0.05\nsteering_damping = 0.2"),
}
# every excitation and every drive at least once
CASES = [("sines", "constant"), ("sines-no-phases", "model-mismatch"), ("steps", "profile"),
         ("chirp", "mismatch"), ("random", "profile"), ("random-seeded", "mismatch"),
         ("random", "constant")]


def synthetic(excitation: str, drive: str) -> Scenario:
    top, mismatch = DRIVES[drive]
    text = "\n".join([
        'name = "kernel"', "duration = 10.0", "seed = 5", top,
        "[noise]", "sideslip = 1.75e-3", "yaw_rate = 5.2e-3", "steering_angle = 3.5e-4",
        "steering_rate = 5.2e-3",
        *(["[mismatch]", mismatch] if mismatch else []),
        "[excitation]", EXCITATIONS[excitation], every_fault()])
    return parse_scenario(tomllib.loads(text), "<test>")


@pytest.mark.parametrize("excitation, drive", CASES)
def test_every_kind_shape_target_and_drive_agrees(excitation, drive):
    scenario = synthetic(excitation, drive)
    assert len(scenario.faults) == len(FAULT_TARGETS) * len(FAULT_SHAPES)
    compiled, oracle = both_runs(scenario, 0.01, 10.0)
    assert_runs_agree(compiled, oracle)
    for name in ("cornering_stiffness_delta_n_per_rad", "damping_delta_n_m_s_per_rad",
                 "yaw_rate_sensor_fault_rad_per_s", "steering_angle_sensor_fault_rad"):
        assert np.unique(oracle[name]).size > 50, name            # the faults are on and vary


def test_noise_stream_state_and_reset_are_those_of_the_oracle():
    scenario = load_scenario("paper-fig9-11")
    compiled = PlantSimulator(scenario)
    oracle = PlantSimulator(scenario, compiled=False)
    times = [0.0, 0.0, 0.0104, 0.5, 0.5, 0.73, 2.0, 4.5, 4.5003, 6.0]
    runs = []
    for sim in (compiled, oracle):
        first = [sim.step_to(t) for t in times]
        sim.reset()
        assert [sim.step_to(t) for t in times] == first
        runs.append({name: np.array([getattr(s, name) for s in first], dtype=float)
                     for name in PLANT_SAMPLE_FIELDS})
    assert_runs_agree(*runs)
    np.testing.assert_allclose(compiled.state, oracle.state, rtol=RTOL, atol=ATOL)
    assert compiled.grid_time_s == oracle.grid_time_s == 6.0
    with pytest.raises(ValueError, match="must be finite"):
        compiled.step_to(1.0)


def test_kernel_is_compiled_for_one_signature_only():
    PlantSimulator("speed-ramp-caf").run(0.01, 0.5)
    assert len(kernel.advance_period.signatures) == 1
    tables = held_tables(PlantParameters(), PlantParameters(), 1.0, 0.0, 0.0, 7.0)
    out = np.zeros(kernel.OUT_SIZE)
    with pytest.raises(TypeError):                     # float32 state: no silent recompilation
        kernel.advance_period(np.zeros(4, np.float32), out, 0, 1, 1e-3, 1e-3, *tables)
    with pytest.raises(TypeError):                     # strided view
        kernel.advance_period(np.zeros(8)[::2], out, 0, 1, 1e-3, 1e-3, *tables)
    assert len(kernel.advance_period.signatures) == 1


def test_importing_the_simulator_does_not_import_numba():
    code = ("import sys, plant.simulator; print('numba' in sys.modules); "
            "plant.simulator.PlantSimulator('paper-fig8', compiled=False).step_to(0.1); "
            "print('numba' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["False", "False"]


def test_exact_sum_is_math_fsum():
    rng = np.random.default_rng(3)
    cases = [[], [-0.0], [1e-16, 1.0, 1e16], [1.0, 1e100, 1.0, -1e100], [0.1] * 10,
             [1.0, -1.0, 1e-300]]
    cases += [list(rng.normal(0, 1, n) * 10.0 ** rng.integers(-20, 20, n)) for n in range(1, 40)]
    cases += [list(np.r_[v, -v[:-1]]) for v in (rng.normal(0, 1, 9) for _ in range(20))]
    for terms in cases:
        values = np.array(terms, dtype=float)
        got = kernel.exact_sum(values, values.size, np.zeros(values.size + 1))
        assert got == math.fsum(terms), terms


def test_bisect_right_and_table_codes():
    times = np.array([0.0, 0.5, 0.5000001, 2.0, 7.25])
    for t in (-1.0, 0.0, 0.25, 0.5, 0.50000005, 2.0, 7.25, 9.0):
        assert kernel.bisect_right(times, t) == bisect.bisect_right(times.tolist(), t)
    assert sorted(FAULT_TARGET_CODES) == sorted(FAULT_TARGETS)
    assert sorted(FAULT_SHAPE_CODES) == sorted(FAULT_SHAPES)
    assert len(set(FAULT_SHAPE_CODES.values())) == len(FAULT_SHAPES)
    assert len(set(TORQUE_KINDS.values())) == len(TORQUE_KINDS) == 4
