"""Invariant zeros of the fault sets (model.md, "What can be reconstructed")."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ecu.calibration import load_calibration
from ecu.fdi.isolability import fault_set_posedness
from ecu.fdi.model import FAULT_NAMES, SbwModel

GAMMA, DELTA, CORNERING, DAMPING = FAULT_NAMES


@pytest.fixture(scope="module")
def calibration():
    return load_calibration()


@pytest.fixture(scope="module")
def model(calibration):
    return SbwModel.from_calibration(calibration)


def expected_zero(calibration, speed):
    """z(V) = [a m V - C_ar b (a + b) / V] / I_z (model.md)."""
    veh = calibration.vehicle
    a, b, m = veh.cg_to_front_axle_m, veh.cg_to_rear_axle_m, veh.mass_kg
    return (a * m * speed - veh.rear_cornering_stiffness_n_per_rad * b * (a + b) / speed) / veh.yaw_inertia_kg_m2


WELL_POSED = [
    (GAMMA,), (DELTA,), (CORNERING,), (DAMPING,),
    (CORNERING, DAMPING), (GAMMA, DELTA), (GAMMA, DAMPING), (DELTA, DAMPING),
]


@pytest.mark.parametrize("faults", WELL_POSED)
def test_well_posed_sets_at_7(model, faults):
    result = fault_set_posedness(model, faults)
    assert result.faults == faults
    assert not result.normal_rank_deficient
    assert result.well_posed
    assert all(z.real < 0 for z in result.zeros)


@pytest.mark.parametrize("faults", [(DELTA, CORNERING), (GAMMA, DELTA, CORNERING), (DELTA, CORNERING, DAMPING)])
def test_cornering_stiffness_with_steering_angle_bias_has_a_zero_at_origin(model, faults):
    result = fault_set_posedness(model, faults)
    assert not result.well_posed
    assert not result.normal_rank_deficient
    assert any(abs(z) < 1e-9 for z in result.zeros), result.zeros


def test_zero_at_origin_is_a_real_ambiguity(model):
    """A steering-angle bias f and dC_af = c give the same static effect: (−A) M_s e2 f ∝ M_m e1."""
    bias_effect = -model.a_matrix @ model.fault_map_sensor[:, 1]
    direction = model.fault_map_multiplicative[:, 0]
    scale = (bias_effect @ direction) / (direction @ direction)
    np.testing.assert_allclose(bias_effect, scale * direction, rtol=1e-12, atol=1e-15)


def test_non_minimum_phase_zero_at_7(model, calibration):
    result = fault_set_posedness(model, (CORNERING, DAMPING, GAMMA))
    assert not result.well_posed
    assert not result.normal_rank_deficient
    real_zeros = [z.real for z in result.zeros if abs(z.imag) < 1e-9]
    assert len(real_zeros) == 1
    assert real_zeros[0] == pytest.approx(3.43, abs=0.01)
    assert real_zeros[0] == pytest.approx(expected_zero(calibration, 7.0), rel=1e-9)


def test_fault_order_does_not_matter(model):
    zeros = {tuple(np.round(np.sort_complex(np.array(fault_set_posedness(model, perm).zeros)), 9))
             for perm in itertools.permutations((GAMMA, CORNERING, DAMPING))}
    assert len(zeros) == 1


@pytest.mark.parametrize("speed", [5.0, 7.0, 10.0, 15.0])
def test_zero_follows_the_formula(calibration, speed):
    model = SbwModel.from_calibration(calibration, speed_m_per_s=speed)
    result = fault_set_posedness(model, (GAMMA, CORNERING, DAMPING))
    expected = expected_zero(calibration, speed)
    assert expected > 0
    assert len(result.zeros) == 1
    assert result.zeros[0].real == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert abs(result.zeros[0].imag) < 1e-9
    assert not result.well_posed


def test_zero_changes_sign_near_3_71(calibration):
    veh = calibration.vehicle
    crossing = np.sqrt(veh.rear_cornering_stiffness_n_per_rad * veh.cg_to_rear_axle_m
                       * (veh.cg_to_front_axle_m + veh.cg_to_rear_axle_m) / (veh.cg_to_front_axle_m * veh.mass_kg))
    assert crossing == pytest.approx(3.71, abs=0.01)
    below = fault_set_posedness(SbwModel.from_calibration(calibration, crossing - 0.05), (GAMMA, CORNERING, DAMPING))
    above = fault_set_posedness(SbwModel.from_calibration(calibration, crossing + 0.05), (GAMMA, CORNERING, DAMPING))
    assert below.well_posed and below.zeros[0].real < 0
    assert not above.well_posed and above.zeros[0].real > 0
    for speed, result in ((crossing - 0.05, below), (crossing + 0.05, above)):
        assert result.zeros[0].real == pytest.approx(expected_zero(calibration, speed), rel=1e-9)


def test_all_four_faults_not_reconstructable(model):
    result = fault_set_posedness(model, FAULT_NAMES)
    assert not result.well_posed


def test_zeros_are_zeros_of_the_pencil(model):
    """At every reported zero s, [(sI − A) M_s[:, S], M_m[:, P]] loses column rank."""
    for faults in [(DELTA, CORNERING), (GAMMA, CORNERING, DAMPING)]:
        result = fault_set_posedness(model, faults)
        for s in result.zeros:
            columns = []
            for name in faults:
                index = FAULT_NAMES.index(name)
                if index < 2:
                    columns.append((s * np.eye(4) - model.a_matrix) @ model.fault_map_sensor[:, index])
                else:
                    columns.append(model.fault_map_multiplicative[:, index - 2].astype(complex))
            sigma = np.linalg.svd(np.array(columns).T, compute_uv=False)
            assert sigma[-1] < 1e-9 * sigma[0]
