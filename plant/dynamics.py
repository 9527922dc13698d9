"""True physics of the SbW vehicle: front-wheel system (1)-(2), bicycle model (3), aligning
torque (4) of the paper, integrated with fixed-step RK4.

State ``x = (β, γ, δ, δ̇)`` [rad, rad/s, rad, rad/s]; input
``u = (τ_s, ΔC_af, ΔR_s)`` [N m, N/rad, N m s/rad].  A multiplicative fault is a real change of
the parameter, ``C_af → C_af + ΔC_af`` and ``R_s → R_s + ΔR_s``, everywhere it appears.

Everything here is plain float arithmetic on tuples (no numpy per step): the simulator runs this
in lockstep at 1 ms for long scenarios.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from plant.params import PlantParameters

State = tuple[float, float, float, float]

MAX_SUBSTEP_S = 1.0e-3
# RK4 is stable on the negative real axis up to h λ ≈ 2.785; stay well inside.
RK4_STABLE_H_LAMBDA = 2.0


def _coefficients(params: PlantParameters, speed_m_per_s: float, torque_n_m: float,
                  cornering_delta_n_per_rad: float, damping_delta_n_m_s_per_rad: float
                  ) -> tuple[float, ...]:
    """Per-input constants of :func:`_rates`, with the faults folded into C_af and R_s."""
    c_af = params.front_cornering_stiffness_n_per_rad + cornering_delta_n_per_rad
    r_s = params.steering_damping_n_m_s_per_rad + damping_delta_n_m_s_per_rad
    inertia = params.steering_inertia_kg_m2
    return (
        c_af,                                                  # C_af + ΔC_af
        params.rear_cornering_stiffness_n_per_rad,             # C_ar
        params.cg_to_front_axle_m,                             # a
        params.cg_to_rear_axle_m,                              # b
        1.0 / speed_m_per_s,                                   # 1/V
        1.0 / (params.mass_kg * speed_m_per_s),                # 1/(mV)
        1.0 / params.yaw_inertia_kg_m2,                        # 1/I_z
        params.steering_ratio * torque_n_m / inertia,          # r_s τ_s / I_s
        c_af * params.total_trail_m / inertia,                 # C_af (t_p + t_m) / I_s
        params.coulomb_friction_n_m / inertia,                 # F_c / I_s
        1.0 / params.friction_smoothing_rad_per_s,             # 1/ε
        r_s / inertia,                                         # R_s / I_s
    )


def _rates(beta: float, gamma: float, delta: float, rate: float,
           k: tuple[float, ...]) -> State:
    """ẋ of eq. (1)-(4) for the constants ``k`` of :func:`_coefficients`."""
    c_af, c_ar, a, b, inv_v, inv_mv, inv_iz, drive, align, friction, inv_eps, damp = k
    alpha_f = delta - beta - a * gamma * inv_v               # α_f = δ − β − aγ/V
    alpha_r = b * gamma * inv_v - beta                       # α_r = −β + bγ/V
    force_f = c_af * alpha_f                                 # F_yf = C_af α_f
    force_r = c_ar * alpha_r                                 # F_yr = C_ar α_r
    return (
        (force_f + force_r) * inv_mv - gamma,                # β̇ = (F_yf + F_yr)/(mV) − γ
        (a * force_f - b * force_r) * inv_iz,                # γ̇ = (a F_yf − b F_yr)/I_z
        rate,                                                # δ̇
        drive - align * alpha_f                              # I_s δ̈ = r_s τ_s − τ_a
        - friction * math.tanh(rate * inv_eps) - damp * rate,  #   − F_c tanh(δ̇/ε) − R_s δ̇
    )


def derivative(t: float, x: Sequence[float], u: Sequence[float], params: PlantParameters,
               speed_m_per_s: float) -> State:
    r"""Right-hand side ẋ = f(t, x, u) of the true SbW plant (time-invariant; ``t`` unused).

    The argument order is python-control's ``updfcn(t, x, u, params)``; ``speed_m_per_s`` is
    extra, so ``scipy.integrate.solve_ivp(derivative, ..., args=(u, params, V))`` works as is.

    Equations, with C_af ← C_af + ΔC_af and R_s ← R_s + ΔR_s::

        α_f = δ − β − aγ/V                                   front slip angle
        τ_a = −C_af (t_p + t_m)(β + aγ/V − δ)                 (4) aligning torque
        τ_f = F_c tanh(δ̇/ε)                                  (2) smoothed F_c sgn(δ̇)
        I_s δ̈ + R_s δ̇ + τ_f = r_s τ_s − τ_a                  (1) front-wheel system
        β̇ = −C0/(mV) β + (−1 + C1/(mV²)) γ + C_af/(mV) δ      (3) bicycle model
        γ̇ = C1/I_z β − C2/(I_z V) γ + a C_af/I_z δ

    with C0 = C_af + C_ar, C1 = C_ar b − C_af a, C2 = C_af a² + C_ar b².

    Parameters
    ----------
    t : float
        Time [s]; unused.
    x : sequence of 4 float
        (β [rad], γ [rad/s], δ [rad], δ̇ [rad/s]).
    u : sequence of 3 float
        (τ_s [N m], ΔC_af [N/rad], ΔR_s [N m s/rad]).
    params : PlantParameters
        True parameters.
    speed_m_per_s : float
        Longitudinal speed V > 0.

    Returns
    -------
    tuple of 4 float
        ẋ = (β̇, γ̇, δ̇, δ̈).
    """
    k = _coefficients(params, speed_m_per_s, u[0], u[1], u[2])
    return _rates(float(x[0]), float(x[1]), float(x[2]), float(x[3]), k)


def substep_count(dt_s: float, params: PlantParameters, speed_m_per_s: float,
                  damping_delta_n_m_s_per_rad: float = 0.0) -> int:
    """Number of equal RK4 substeps for ``dt_s``: each ≤ 1 ms and h λ_max ≤ 2.

    λ_max bounds the fastest real mode: the steering pole (R_s + F_c/ε)/I_s (the tanh slope at
    δ̇ = 0 acts as extra damping) plus the bicycle rates C0/(mV) + C2/(I_z V).
    """
    p = params
    lam = ((p.steering_damping_n_m_s_per_rad + abs(damping_delta_n_m_s_per_rad)
            + p.coulomb_friction_n_m / p.friction_smoothing_rad_per_s)
           / p.steering_inertia_kg_m2
           + 2.0 * (p.front_cornering_stiffness_n_per_rad + p.rear_cornering_stiffness_n_per_rad)
           / (p.mass_kg * speed_m_per_s)
           + 2.0 * (p.front_cornering_stiffness_n_per_rad * p.cg_to_front_axle_m ** 2
                    + p.rear_cornering_stiffness_n_per_rad * p.cg_to_rear_axle_m ** 2)
           / (p.yaw_inertia_kg_m2 * speed_m_per_s))
    h_max = min(MAX_SUBSTEP_S, RK4_STABLE_H_LAMBDA / lam)
    return max(1, math.ceil(dt_s / h_max - 1.0e-9))


def step(x: Sequence[float], u: Sequence[float], dt: float, params: PlantParameters,
         speed: float) -> State:
    """Advance the true state by ``dt`` seconds with classic RK4 (inputs held over ``dt``).

    ``dt`` is split into :func:`substep_count` equal substeps of at most 1 ms.  Deterministic:
    the same arguments give bit-identical results.

    Parameters
    ----------
    x : sequence of 4 float
        (β [rad], γ [rad/s], δ [rad], δ̇ [rad/s]) at the start.
    u : sequence of 3 float
        (τ_s [N m], ΔC_af [N/rad], ΔR_s [N m s/rad]), zero-order held over ``dt``.
    dt : float
        Step [s], ≥ 0.
    params : PlantParameters
        True parameters.
    speed : float
        Longitudinal speed V [m/s] > 0.

    Returns
    -------
    tuple of 4 float
        The state at the end of the step.
    """
    if not dt >= 0.0:
        raise ValueError(f"dt = {dt!r} must be >= 0")
    if not speed > 0.0:
        raise ValueError(f"speed = {speed!r} must be > 0 (the bicycle model is singular at 0)")
    k = _coefficients(params, speed, u[0], u[1], u[2])
    count = substep_count(dt, params, speed, u[2])
    h = dt / count
    half = 0.5 * h
    sixth = h / 6.0
    b0, g0, d0, w0 = float(x[0]), float(x[1]), float(x[2]), float(x[3])
    for _ in range(count):
        k1 = _rates(b0, g0, d0, w0, k)
        k2 = _rates(b0 + half * k1[0], g0 + half * k1[1], d0 + half * k1[2], w0 + half * k1[3], k)
        k3 = _rates(b0 + half * k2[0], g0 + half * k2[1], d0 + half * k2[2], w0 + half * k2[3], k)
        k4 = _rates(b0 + h * k3[0], g0 + h * k3[1], d0 + h * k3[2], w0 + h * k3[3], k)
        b0 += sixth * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
        g0 += sixth * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
        d0 += sixth * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
        w0 += sixth * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
    return (b0, g0, d0, w0)
