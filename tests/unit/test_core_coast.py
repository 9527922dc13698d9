"""Coasted periods of :class:`ecu.fdi.core.EcuCore` (a frame lost on the bus).

A period without all four measurement frames is predicted, not updated.  Its torque command is
used when its frame arrived; when that frame was lost too the prediction waits and runs on the
torque interpolated between the last known command and the next one -- exact for a command that
moves linearly, which these tests use to pin the catch-up against the torque-known coast.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore, EcuInputs
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator

PERIOD = 0.01


@pytest.fixture(scope="module")
def started():
    """A core after 3 s of paper-fig8 (fault-free so far), the plant at that time."""
    core = EcuCore(load_calibration())
    plant = PlantSimulator(load_scenario("paper-fig8"))
    for k in range(300):
        core.step(_inputs(plant.step_to(k * PERIOD)))
    return core, plant


def _inputs(sample, torque=None, **flags) -> EcuInputs:
    return EcuInputs(sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
                     sample.measured_steering_angle_rad, sample.measured_steering_rate_rad_per_s,
                     sample.torque_command_n_m if torque is None else torque, sample.speed_m_per_s, **flags)


def _ramp(k: int) -> float:
    return 0.3 + 0.02 * k               # N m: a command moving linearly in k


def _run(core: EcuCore, plant, lost: set[int], torque_lost: bool) -> EcuCore:
    """Periods 300..309 on the ramp command; ``lost`` periods coasted, with their torque frame
    lost too when ``torque_lost``."""
    for k in range(300, 310):
        sample = plant.step_to(k * PERIOD)
        if k in lost:
            core.step(_inputs(sample, _ramp(k), fresh=False, torque_fresh=not torque_lost))
        else:
            core.step(_inputs(sample, _ramp(k)))
    return core


@pytest.mark.parametrize("lost", [{303}, {303, 304, 305}, {301, 302, 306}])
def test_the_catch_up_on_a_linear_command_equals_the_coast_that_knew_the_torque(started, lost):
    core, plant = started
    known = _run(copy.deepcopy(core), copy.deepcopy(plant), lost, torque_lost=False)
    caught_up = _run(copy.deepcopy(core), copy.deepcopy(plant), lost, torque_lost=True)
    np.testing.assert_allclose(caught_up.bank.mean, known.bank.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(caught_up.bank.cov, known.bank.cov, rtol=0, atol=1e-12)
    np.testing.assert_allclose(caught_up.diagnosis.scores, known.diagnosis.scores, rtol=0, atol=1e-9)
    assert caught_up._torque == known._torque == _ramp(309)


def test_a_lost_torque_frame_defers_the_prediction_and_a_held_torque_differs(started):
    core, plant = started
    lost = copy.deepcopy(core)
    before = lost.bank.mean.copy()
    lost.step(_inputs(plant.step_to(3.0), _ramp(300), fresh=False, torque_fresh=False))
    np.testing.assert_array_equal(lost.bank.mean, before)          # nothing predicted yet
    assert lost._pending == 1
    held = copy.deepcopy(core)                                     # the old behaviour: hold u[k-1]
    held._predict(held._torque)
    known = copy.deepcopy(core)
    known.step(_inputs(plant.step_to(3.0), _ramp(300), fresh=False, torque_fresh=True))
    assert known._pending == 0
    assert not np.allclose(held.bank.mean, known.bank.mean, rtol=0, atol=1e-9)


def test_a_coast_past_the_limit_restarts_and_forgets_the_deferred_periods(started):
    core, plant = started
    core = copy.deepcopy(core)
    for k in range(core._max_coast + 1):
        out = core.step(_inputs(plant.step_to(3.0 + k * PERIOD), fresh=False, torque_fresh=False))
    assert not core.diagnosis.started and core._pending == 0 and core._torque is None
    assert out.observer_status.name == "HOLDING"
