"""Plant physics: eq. (1)-(4) against model.md, the analytic steady state, and fault equivalence."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant.dynamics import derivative, step, substep_count
from plant.params import PlantParameters

V = 7.0
# model.md, printed at V = 7 m/s
A_MODEL = np.array([[-2.4631, -0.9771, 1.2315, 0.0],
                    [1.2948, -1.2329, 5.8765, 0.0],
                    [0.0, 0.0, 0.0, 1.0],
                    [0.8175, 0.0689, -0.8175, -19.73]])
B1_MODEL = np.array([0.0, 0.0, 0.0, 0.719])
B2_MODEL = np.array([0.0, 0.0, 0.0, -0.0654])
M_M_MODEL = np.array([[4.926e-4, 0.0], [2.351e-3, 0.0], [0.0, 0.0], [-3.270e-4, -0.0654]])


@pytest.fixture
def frictionless() -> PlantParameters:
    return dataclasses.replace(PlantParameters(), coulomb_friction_n_m=0.0)


def jacobian(params, x0, u0, eps=1e-6) -> np.ndarray:
    """Central finite differences of derivative() in x."""
    columns = []
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = eps
        plus = np.array(derivative(0.0, x0 + dx, u0, params, V))
        minus = np.array(derivative(0.0, x0 - dx, u0, params, V))
        columns.append((plus - minus) / (2 * eps))
    return np.column_stack(columns)


def test_linear_part_matches_model_md(frictionless):
    a = jacobian(frictionless, np.zeros(4), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(a, A_MODEL, atol=1e-3)


def test_input_matrices_match_model_md(frictionless):
    x0 = (0.0, 0.0, 0.0, 0.0)
    b1 = np.array(derivative(0.0, x0, (1.0, 0.0, 0.0), frictionless, V))
    np.testing.assert_allclose(b1, B1_MODEL, atol=1e-4)
    # B2 multiplies τ_f = F_c sgn(δ̇): F_c = 1 N m, δ̇ far outside the tanh band
    unit_friction = dataclasses.replace(frictionless, coulomb_friction_n_m=1.0)
    fast = (0.0, 0.0, 0.0, 1.0)
    with_f = np.array(derivative(0.0, fast, (0.0, 0.0, 0.0), unit_friction, V))
    without = np.array(derivative(0.0, fast, (0.0, 0.0, 0.0), frictionless, V))
    np.testing.assert_allclose(with_f - without, B2_MODEL, atol=1e-6)


def test_fault_directions_are_m_m_times_q(frictionless):
    """∂ẋ/∂ΔC_af = M_m[:,0] Q1 and ∂ẋ/∂ΔR_s = M_m[:,1] Q2 (model.md, ΔA = M_m diag G)."""
    x = (0.01, -0.05, 0.03, 0.2)
    q1 = x[2] - x[0] - 0.59 * x[1] / V           # α_f
    q2 = x[3]                                    # δ̇
    base = np.array(derivative(0.0, x, (0.3, 0.0, 0.0), frictionless, V))
    d_caf = np.array(derivative(0.0, x, (0.3, 1.0, 0.0), frictionless, V)) - base
    d_rs = np.array(derivative(0.0, x, (0.3, 0.0, 1.0), frictionless, V)) - base
    np.testing.assert_allclose(d_caf, M_M_MODEL[:, 0] * q1, rtol=2e-3, atol=1e-12)
    np.testing.assert_allclose(d_rs, M_M_MODEL[:, 1] * q2, rtol=2e-3, atol=1e-12)


def test_steady_state_matches_bicycle_model(frictionless):
    p = frictionless
    m, a, b = p.mass_kg, p.cg_to_front_axle_m, p.cg_to_rear_axle_m
    caf, car = p.front_cornering_stiffness_n_per_rad, p.rear_cornering_stiffness_n_per_rad
    wheelbase = a + b
    understeer = m * (b * car - a * caf) / (wheelbase ** 2 * caf * car)   # K [s²/m²]
    torque = 0.5
    x = (0.0, 0.0, 0.0, 0.0)
    for _ in range(25_000):                     # 250 s: the slow steering pole is −0.072 1/s
        x = step(x, (torque, 0.0, 0.0), 0.01, p, V)
    beta, gamma, delta, rate = x
    # steady yaw gain of the bicycle model
    assert gamma / delta == pytest.approx(V / (wheelbase * (1.0 + understeer * V ** 2)), rel=1e-6)
    # aligning torque balances the actuator: r_s τ_s = C_af (t_p+t_m) α_f
    alpha_f = delta - beta - a * gamma / V
    assert alpha_f == pytest.approx(p.steering_ratio * torque / (caf * p.total_trail_m), rel=1e-6)
    # full linear steady state 0 = A x + B1 τ_s
    a_lin = jacobian(p, np.zeros(4), (0.0, 0.0, 0.0))
    b1_tau = np.array(derivative(0.0, (0.0, 0.0, 0.0, 0.0), (torque, 0.0, 0.0), p, V))
    expected = np.linalg.solve(a_lin, -b1_tau)
    np.testing.assert_allclose(x, expected, rtol=1e-6, atol=1e-9)
    assert abs(rate) < 1e-9


def test_rk4_matches_reference_ode_solver():
    p = PlantParameters()
    u = (1.2, -300.0, 40.0)
    x0 = (0.01, 0.02, -0.01, 0.05)
    x = x0
    for _ in range(2000):
        x = step(x, u, 1e-3, p, V)
    ref = solve_ivp(derivative, (0.0, 2.0), x0, args=(u, p, V), rtol=1e-11, atol=1e-13,
                    method="DOP853")
    np.testing.assert_allclose(x, ref.y[:, -1], rtol=1e-7, atol=1e-10)


@pytest.mark.parametrize("field, delta_index, delta", [
    ("front_cornering_stiffness_n_per_rad", 1, -750.0),
    ("steering_damping_n_m_s_per_rad", 2, 120.68),
])
def test_multiplicative_fault_is_exactly_a_parameter_change(field, delta_index, delta):
    nominal = PlantParameters()
    changed = dataclasses.replace(nominal, **{field: getattr(nominal, field) + delta})
    x_fault = x_param = (0.0, 0.0, 0.0, 0.0)
    for k in range(3000):
        torque = 1.6 * math.sin(2 * math.pi * 0.5 * k * 1e-3)
        u_fault = [torque, 0.0, 0.0]
        u_fault[delta_index] = delta
        x_fault = step(x_fault, u_fault, 1e-3, nominal, V)
        x_param = step(x_param, (torque, 0.0, 0.0), 1e-3, changed, V)
        assert x_fault == x_param
    unfaulted = (0.0, 0.0, 0.0, 0.0)
    for k in range(3000):
        unfaulted = step(unfaulted, (1.6 * math.sin(2 * math.pi * 0.5 * k * 1e-3), 0, 0),
                         1e-3, nominal, V)
    assert unfaulted != x_fault


def test_step_is_deterministic_and_substeps_at_most_1ms():
    p = PlantParameters()
    x0, u = (0.0, 0.01, 0.02, -0.1), (0.7, 0.0, 0.0)
    assert step(x0, u, 0.01, p, V) == step(x0, u, 0.01, p, V)
    assert substep_count(0.01, p, V) == 10
    assert substep_count(1e-3, p, V) == 1
    assert substep_count(2.5e-3, p, V) == 3
    fine = x0
    for _ in range(10):
        fine = step(fine, u, 1e-3, p, V)
    np.testing.assert_allclose(step(x0, u, 0.01, p, V), fine, rtol=1e-12, atol=1e-15)
    assert step(x0, u, 0.0, p, V) == x0


def test_narrow_friction_band_takes_more_substeps_and_stays_bounded():
    stiff = dataclasses.replace(PlantParameters(), friction_smoothing_rad_per_s=1e-6)
    assert substep_count(1e-3, stiff, V) > 1
    x = (0.0, 0.0, 0.0, 0.0)
    for k in range(2000):
        x = step(x, (0.1 * math.sin(k * 1e-3), 0.0, 0.0), 1e-3, stiff, V)
    assert all(math.isfinite(v) and abs(v) < 1.0 for v in x)


def test_step_refuses_bad_arguments():
    p = PlantParameters()
    with pytest.raises(ValueError, match="dt"):
        step((0, 0, 0, 0), (0, 0, 0), -1e-3, p, V)
    with pytest.raises(ValueError, match="speed"):
        step((0, 0, 0, 0), (0, 0, 0), 1e-3, p, 0.0)


