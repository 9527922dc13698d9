"""States the issue requires to be reachable and stable, pinned to the plant's truth (seeded lockstep).

* ``not_estimable`` is reached by a confirmed ΔC_af when the excitation fades (paper-fig8 after
  the fault's end: the front slip angle carries little information from ~10.3 to ~11.8 s), with the
  last confident magnitude held (non-zero, within 10 % of the true ΔC_af);
* ``not_isolable`` is reached on the ill-posed ΔC_af + f_delta case, and neither fault is ever
  confirmed there;
* a speed ramp (5 -> 15 m/s during a ΔC_af fault) keeps the confirmed fault confirmed (or
  not estimable): it never falls back to ok / suspected before the fault's end, no other fault;
* dropped frames (10 % of the periods without a fresh sample, seeded) do not change the verdict of
  paper-fig8: ΔC_af confirmed within 1.0 s, no other fault ever confirmed.
"""

from __future__ import annotations


import numpy as np
import pytest

from ecu.fdi.core import EcuCore
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from sbwsim.lockstep import run_lockstep

pytestmark = pytest.mark.slow
C_AF = "cornering_stiffness"


def _others_never_confirmed(trace, name):
    for other in FAULT_NAMES:
        if other != name:
            assert not np.any(trace.states[other] == FaultState.CONFIRMED), other


def test_not_estimable_is_reached_with_the_magnitude_held():
    trace = run_lockstep("paper-fig8", 0.01, seed=1)
    states, magnitude = trace.states[C_AF], trace.reconstructed[C_AF]
    unexcited = states == FaultState.NOT_ESTIMABLE
    assert unexcited.any()
    true_fault = np.min(trace.truth[C_AF])                     # -750 N/rad
    held = magnitude[unexcited]
    assert np.all(np.abs(held - true_fault) <= 0.1 * abs(true_fault))
    _others_never_confirmed(trace, C_AF)


def test_not_isolable_is_reached_and_nothing_confirmed_on_the_ill_posed_case():
    trace = run_lockstep("ill-posed-caf-delta-bias", 0.01, seed=1)
    for name in (C_AF, "steering_angle_sensor"):
        assert np.any(trace.states[name] == FaultState.NOT_ISOLABLE), name
    for name in FAULT_NAMES:
        assert not np.any(trace.states[name] == FaultState.CONFIRMED), name
        assert np.all(trace.reconstructed[name] == 0.0), name


def test_a_speed_ramp_keeps_a_confirmed_fault_confirmed():
    trace = run_lockstep("speed-ramp-caf", 0.01, seed=1)
    fault = trace.scenario.faults[0]
    t = trace.time_s
    inside = (t >= fault.start_s) & (t < fault.end_s)
    states = trace.states[C_AF]
    confirmed = np.flatnonzero(inside & (states == FaultState.CONFIRMED))
    assert confirmed.size, "never confirmed"
    after = inside & (t >= t[confirmed[0]])
    assert np.all(np.isin(states[after], (FaultState.CONFIRMED, FaultState.NOT_ESTIMABLE)))
    ramp = (t >= 6.0) & (t < 12.0)                            # the speed moves 5 -> 15 m/s here
    assert np.any(ramp & (states == FaultState.CONFIRMED))
    _others_never_confirmed(trace, C_AF)


def test_dropped_frames_do_not_change_the_verdict(monkeypatch):
    rng = np.random.default_rng(5)
    step = EcuCore.step

    def lossy(self, inputs):
        if rng.random() < 0.1:
            inputs = inputs._replace(fresh=False)
        return step(self, inputs)

    monkeypatch.setattr(EcuCore, "step", lossy)
    trace = run_lockstep("paper-fig8", 0.01, seed=1)
    fault = trace.scenario.faults[0]
    t = trace.time_s
    confirmed = np.flatnonzero((t >= fault.start_s) & (trace.states[C_AF] == FaultState.CONFIRMED))
    assert confirmed.size and t[confirmed[0]] - fault.start_s <= 1.0
    assert np.all(trace.states[C_AF][t < fault.start_s] == FaultState.OK)
    _others_never_confirmed(trace, C_AF)



def test_missed_slots_re_anchor_the_filters_instead_of_faking_faults():
    """A loop that misses slots (periods between two calls > 1, as on an overloaded host) feeds
    samples whose spacing the filters cannot know: on fault-free data every state stays ok."""
    from ecu.calibration import load_calibration
    from ecu.fdi.core import EcuInputs
    from plant.scenario import load_scenario
    from plant.simulator import PlantSimulator

    rng = np.random.default_rng(3)
    core = EcuCore(load_calibration())
    plant = PlantSimulator(load_scenario("no-fault-60s"))
    k_last = -1
    for k in range(3000):
        sample = plant.step_to(k * 0.01)
        if rng.random() < 0.5:                  # this slot's tick never ran
            continue
        out = core.step(EcuInputs(sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
                                  sample.measured_steering_angle_rad, sample.measured_steering_rate_rad_per_s,
                                  sample.torque_command_n_m, sample.speed_m_per_s, periods=k - k_last))
        k_last = k
        assert all(state is FaultState.OK for state in out.states.values()), (k, out.states)
