"""The compiled FDI period against its oracle: the numpy bank, the Python diagnosis, the numpy SMO.

* the observer kernel equals :class:`SlidingModeObserver.step` to 1e-12 over 10^4 random steps;
* whole scenarios (plant in the loop, every shipped scenario with faults, mismatch, speed
  profiles, random steering) give *identical* fault states and candidate sets period for period
  and magnitudes equal to 1e-9 relative, with ``EcuCore`` built with ``CoreTuning(compiled=True)``
  (the product) and ``compiled=False`` (the readable implementation);
* that agreement is not vacuous: each scenario with a fault reaches ``confirmed`` or
  ``not_isolable`` on the product path (checked against the plant's truth in tests/integration/test_verdicts*.py).

The filter bank alone is compared with the loop-per-filter oracle in tests/unit/test_fdi_bank.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ecu.calibration import load_calibration
from ecu.fdi.compiledobserver import CompiledSlidingModeObserver
from ecu.fdi.core import CoreTuning, speed_tables
from ecu.fdi.monitor import FaultState
from ecu.fdi.observer import SlidingModeObserver
from plant.scenario import load_scenario, scenario_with
from sbwsim.lockstep import Trace, run_lockstep
from tests.verdictcompare import assert_identical_verdicts

SCENARIOS = sorted(p.stem for p in (Path(__file__).parents[2] / "plant" / "scenarios").glob("*.toml")
                   if not p.stem.endswith("-clean"))


def test_observer_kernel_matches_numpy_over_ten_thousand_random_steps():
    cal = load_calibration()
    tables = speed_tables(cal)
    rng = np.random.default_rng(5)
    worst = 0.0
    for k in range(10_000):
        design = tables.designs[int(rng.integers(len(tables.designs)))]
        reference, product = SlidingModeObserver(design), CompiledSlidingModeObserver(design)
        z = rng.normal(0.0, 0.1, 4)
        # errors inside and far outside the boundary layer
        y = z + rng.normal(0.0, design.boundary_layer * (0.3 if k % 2 else 30.0), 4)
        u = rng.normal(0.0, 2.0, 2)
        z_ref, out_ref = reference.step(z, u, y)
        z_new, out = product.step(z, u, y)
        assert out.sliding == out_ref.sliding, k
        for a, b in ((z_new, z_ref), (out.output_error, out_ref.output_error), (out.injection, out_ref.injection)):
            scale = max(float(np.max(np.abs(b))), 1e-300)
            worst = max(worst, float(np.max(np.abs(a - b))) / scale)
    assert worst <= 1e-12, worst


def _compare(product: Trace, oracle: Trace) -> None:
    assert_identical_verdicts(product, oracle)
    np.testing.assert_allclose(product.estimated_state, oracle.estimated_state, rtol=0, atol=1e-9)


def _decided(trace: Trace) -> bool:
    codes = (int(FaultState.CONFIRMED), int(FaultState.NOT_ISOLABLE), int(FaultState.NOT_ESTIMABLE))
    return any(np.isin(states, codes).any() for states in trace.states.values())


def test_short_fault_scenario_gives_identical_verdicts():
    """Default tier: 8 s of paper-fig9-11 (two faults, a level change) at 10 ms."""
    scenario = scenario_with(load_scenario("paper-fig9-11"), duration=8.0, seed=4)
    product = run_lockstep(scenario, 0.01)
    oracle = run_lockstep(scenario, 0.01, tuning=CoreTuning(compiled=False))
    assert _decided(product)
    _compare(product, oracle)


@pytest.mark.slow
@pytest.mark.parametrize("name", SCENARIOS)
def test_every_shipped_scenario_gives_identical_verdicts(name):
    scenario = load_scenario(name)
    product = run_lockstep(scenario, 0.01, seed=11)
    oracle = run_lockstep(scenario, 0.01, tuning=CoreTuning(compiled=False), seed=11)
    if scenario.faults:
        assert _decided(product), name
    _compare(product, oracle)


@pytest.mark.slow
def test_one_millisecond_period_gives_identical_verdicts():
    scenario = scenario_with(load_scenario("paper-fig8"), duration=6.0, seed=2)
    product = run_lockstep(scenario, 0.001)
    oracle = run_lockstep(scenario, 0.001, tuning=CoreTuning(compiled=False))
    _compare(product, oracle)


def _overloads() -> dict[str, int]:
    """Number of compiled (or cache-loaded) overloads of every numba dispatcher of the product."""
    import importlib
    counts = {}
    for module_name in ("ecu.fdi.kernel", "ecu.fdi.diagnosiskernel", "plant.kernel", "plant.kernel_tables"):
        module = importlib.import_module(module_name)
        for name, value in vars(module).items():
            if hasattr(value, "signatures") and hasattr(value, "py_func"):
                counts[f"{module_name}.{name}"] = len(value.signatures)
    return counts


@pytest.mark.parametrize("cached", [False, True], ids=["built tables", "tables from the cache"])
def test_no_kernel_is_compiled_or_loaded_inside_a_period(tmp_path, cached):
    """``EcuCore``'s construction-time warm-up must reach the overloads the periods use: a new
    overload inside a period is a cache load (~30 ms natively, ~100 ms in the VM) or a compile
    (seconds).  The tables are read-only arrays (as the CLI gets them, built or from the cache)
    while the warm-up works on a deep copy (writable): the argument types must not depend on it."""
    from ecu.fdi.core import EcuCore, EcuInputs
    from ecu.tablecache import load_or_build
    from plant.simulator import PlantSimulator

    calibration = load_calibration()
    if cached:
        load_or_build(calibration, tmp_path)
    tables = load_or_build(calibration, tmp_path if cached else None)
    assert tables.loaded is cached
    core = EcuCore(calibration, tables=tables.tables)
    before = _overloads()
    # a speed ramp (grid cells change), a fault (detection, verdict, clearing), then fault-free
    scenario = load_scenario("speed-ramp-caf")
    plant = PlantSimulator(scenario)
    for k in range(int(round(scenario.duration_s / core.period_s))):
        s = plant.step_to(k * core.period_s)
        core.step(EcuInputs(s.measured_sideslip_rad, s.measured_yaw_rate_rad_per_s, s.measured_steering_angle_rad,
                            s.measured_steering_rate_rad_per_s, s.torque_command_n_m, s.speed_m_per_s,
                            valid=s.sideslip_valid))
    after = _overloads()
    assert {name: (before.get(name, 0), n) for name, n in after.items() if n != before.get(name, 0)} == {}


def test_the_diagnosis_kernel_names_the_bank_kernel_it_compiles_in():
    """numba's cache of ``diagnosis_step`` is invalidated by changes of its own file only: the
    hash of ``kernel.py`` in ``diagnosiskernel.py`` must follow every change of ``kernel.py``
    (update ``KERNEL_SOURCE_SHA256``), or a stale cache links the old bank code in."""
    import hashlib

    from ecu.fdi import diagnosiskernel, kernel

    digest = hashlib.sha256(Path(kernel.__file__).read_bytes()).hexdigest()
    assert diagnosiskernel.KERNEL_SOURCE_SHA256 == digest
