"""Coasted periods of :class:`ecu.fdi.core.EcuCore` (a frame lost on the bus).

A period without all four measurement frames is predicted, not updated.  Its torque command is
used when its frame arrived; when that frame was lost the period waits and runs -- predicted, or
updated with its measurement when only the torque frame was lost -- on the torque interpolated
between the last known command and the next one.  Interpolation is exact for a command that
moves linearly, which these tests use to pin the catch-up against the runs that knew the torque.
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


def _run(core: EcuCore, plant, lost: set[int], how: str) -> EcuCore:
    """Periods 300..309 on the ramp command; in the ``lost`` periods: ``"torque"`` only the torque
    frame lost, ``"all"`` every frame, ``"sensors"`` the sensors' frames (torque known), ``"none"``
    nothing (the lossless run)."""
    flags = {"torque": dict(fresh=False, torque_fresh=False),
             "all": dict(fresh=False, torque_fresh=False, measurement_fresh=False),
             "sensors": dict(fresh=False, measurement_fresh=False),
             "none": {}}[how]
    for k in range(300, 310):
        sample = plant.step_to(k * PERIOD)
        core.step(_inputs(sample, _ramp(k), **(flags if k in lost else {})))
    return core


@pytest.mark.parametrize("lost", [{303}, {303, 304, 305}, {301, 302, 306}])
@pytest.mark.parametrize(("how", "reference"), [("all", "sensors"), ("torque", "none")])
def test_the_catch_up_on_a_linear_command_equals_the_run_that_knew_the_torque(started, lost, how, reference):
    core, plant = started
    known = _run(copy.deepcopy(core), copy.deepcopy(plant), lost, reference)
    caught_up = _run(copy.deepcopy(core), copy.deepcopy(plant), lost, how)
    np.testing.assert_allclose(caught_up.bank.mean, known.bank.mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(caught_up.bank.cov, known.bank.cov, rtol=0, atol=1e-10)
    np.testing.assert_allclose(caught_up.diagnosis.scores, known.diagnosis.scores, rtol=0, atol=1e-9)
    np.testing.assert_allclose(caught_up._z, known._z, rtol=0, atol=1e-12)
    assert caught_up._torque == pytest.approx(known._torque, abs=1e-15) and known._torque == _ramp(309)


def test_a_lost_torque_frame_defers_the_prediction_and_a_held_torque_differs(started):
    core, plant = started[0], copy.deepcopy(started[1])
    lost = copy.deepcopy(core)
    before = lost.bank.mean.copy()
    lost.step(_inputs(plant.step_to(3.0), _ramp(300), fresh=False, torque_fresh=False))
    np.testing.assert_array_equal(lost.bank.mean, before)          # nothing predicted yet
    assert len(lost._pending) == 1 and lost._pending[0] is not None
    held = copy.deepcopy(core)                                     # the old behaviour: hold u[k-1]
    held._predict(held._torque)
    known = copy.deepcopy(core)
    known.step(_inputs(plant.step_to(3.0), _ramp(300), fresh=False, torque_fresh=True))
    assert known._pending == []
    assert not np.allclose(held.bank.mean, known.bank.mean, rtol=0, atol=1e-9)


def test_a_coast_past_the_limit_restarts_and_forgets_the_deferred_periods(started):
    core, plant = copy.deepcopy(started[0]), copy.deepcopy(started[1])
    for k in range(core._max_coast + 1):
        out = core.step(_inputs(plant.step_to(3.0 + k * PERIOD), fresh=False, torque_fresh=False))
    assert not core.diagnosis.started and core._pending == [] and core._torque is None
    assert out.observer_status.name == "HOLDING"


def test_a_torque_gap_longer_than_interpolation_bridges_re_anchors(started):
    core, plant = copy.deepcopy(started[0]), copy.deepcopy(started[1])
    periods = core._max_pending + 1
    for k in range(periods):
        core.step(_inputs(plant.step_to(3.0 + k * PERIOD), fresh=False, torque_fresh=False))
    assert len(core._pending) == periods
    calls = []
    reanchor = core.diagnosis.reanchor
    core.diagnosis.reanchor = lambda y: (calls.append(y), reanchor(y))
    core.step(_inputs(plant.step_to(3.0 + periods * PERIOD)))
    assert len(calls) == 1 and core._pending == [] and not core._reanchor


def test_a_long_torque_gap_ended_by_a_torque_frame_alone_re_anchors_at_the_next_measurement(started):
    core, plant = copy.deepcopy(started[0]), copy.deepcopy(started[1])
    periods = core._max_pending + 1
    for k in range(periods):
        core.step(_inputs(plant.step_to(3.0 + k * PERIOD), fresh=False, torque_fresh=False))
    before = core.bank.mean.copy()
    core.step(_inputs(plant.step_to(3.0 + periods * PERIOD), fresh=False, torque_fresh=True))
    np.testing.assert_array_equal(core.bank.mean, before)          # nothing interpolated
    assert core._reanchor and core._pending == []
    calls = []
    reanchor = core.diagnosis.reanchor
    core.diagnosis.reanchor = lambda y: (calls.append(y), reanchor(y))
    core.step(_inputs(plant.step_to(3.0 + (periods + 1) * PERIOD)))
    assert len(calls) == 1 and not core._reanchor
