"""The nominal steer-by-wire model of the ECU: eq. (5)-(6) of the paper, as corrected in model.md.

State ``x = [beta, gamma, delta, delta_dot]`` (sideslip [rad], yaw rate [rad/s], front steering
angle [rad], steering rate [rad/s]); inputs ``u = [tau_s, tau_f]`` (actuator torque and Coulomb
friction torque [N m]); output ``y = C x + M_s f_s`` with ``C = I``.

The multiplicative faults enter as ``M_m Delta(x)`` with ``Delta = [dC_af Q1(x), dR_s Q2(x)]``,
``Q1 = delta - beta - a gamma / V`` (the front slip angle) and ``Q2 = delta_dot``.

The matrices of a whole speed grid are built in one pass (:func:`system_matrices`,
:func:`discretize_models`): start-up builds every speed of the calibrated grid.  SciPy is
imported on first discretisation, not with the module (a core built from cached tables never
needs it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ecu.fdi.parameters import EcuCalibration

#: Names of the four faults of the paper's Table 1, in the order used everywhere in the ECU.
FAULT_NAMES = ("yaw_rate_sensor", "steering_angle_sensor", "cornering_stiffness", "damping")
#: SI unit of each fault's reconstructed magnitude, same order as :data:`FAULT_NAMES`.
FAULT_UNITS = ("rad/s", "rad", "N/rad", "N m s/rad")
SENSOR_FAULTS = ("yaw_rate_sensor", "steering_angle_sensor")
MULTIPLICATIVE_FAULTS = ("cornering_stiffness", "damping")


@dataclasses.dataclass(frozen=True)
class SbwModel:
    """Continuous-time nominal SbW model at one speed.

    Attributes
    ----------
    a_matrix : (4, 4) ndarray
        System matrix ``A`` of eq. (5) [1/s].
    b_matrix : (4, 2) ndarray
        ``[B1, B2]``: actuator torque and friction torque input maps.
    c_matrix : (4, 4) ndarray
        Output matrix ``C = I``.
    fault_map_multiplicative : (4, 2) ndarray
        ``M_m`` of eq. (6).
    fault_map_sensor : (4, 2) ndarray
        ``M_s = [e2, e3]``: yaw-rate and steering-angle sensor faults.
    speed_m_per_s : float
        Longitudinal speed ``V`` the matrices were built for.
    cg_to_front_axle_m : float
        ``a``, needed by the regressor ``Q1``.
    """

    a_matrix: np.ndarray
    b_matrix: np.ndarray
    c_matrix: np.ndarray
    fault_map_multiplicative: np.ndarray
    fault_map_sensor: np.ndarray
    speed_m_per_s: float
    cg_to_front_axle_m: float
    coulomb_friction_n_m: float
    friction_band_rad_per_s: float

    @classmethod
    def from_calibration(cls, calibration: EcuCalibration, speed_m_per_s: float | None = None) -> "SbwModel":
        """Build ``A, B1, B2, M_m, M_s`` of eq. (5)-(6) from physical parameters.

        ``C0 = C_af + C_ar``, ``C1 = C_ar b - C_af a``, ``C2 = C_af a^2 + C_ar b^2``,
        ``C3 = (t_p + t_m) C_af``.
        """
        v = calibration.vehicle.speed_m_per_s if speed_m_per_s is None else float(speed_m_per_s)
        a_mat, b_mat, m_m, m_s = system_matrices(calibration, np.array([v]))
        st = calibration.steering
        return cls(a_mat[0], b_mat[0], np.eye(4), m_m[0], m_s[0], v, calibration.vehicle.cg_to_front_axle_m,
                   st.coulomb_friction_n_m, st.friction_band_rad_per_s)

    def regressors(self, x: np.ndarray) -> tuple[float, float]:
        """Return ``(Q1, Q2)``: ``Q1 = delta - beta - a gamma / V`` [rad], ``Q2 = delta_dot`` [rad/s]."""
        return (x[2] - x[0] - self.cg_to_front_axle_m * x[1] / self.speed_m_per_s, x[3])

    def regressor_map(self) -> np.ndarray:
        """``G`` with ``[Q1, Q2] = G x``, so that ``Delta_A = M_m diag(dC_af, dR_s) G``."""
        a_over_v = self.cg_to_front_axle_m / self.speed_m_per_s
        return np.array([[-1.0, -a_over_v, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])

    def friction_torque(self, steering_rate_rad_per_s: float) -> float:
        """Smoothed Coulomb friction ``tau_f = F_c tanh(delta_dot / band)`` [N m], eq. (2)."""
        return self.coulomb_friction_n_m * math.tanh(steering_rate_rad_per_s / self.friction_band_rad_per_s)

    def discretize(self, period_s: float) -> "DiscreteSbwModel":
        """Exact zero-order-hold discretisation with period ``T_s``.

        ``Phi = e^{A T_s}``, ``Psi = (1/T_s) int_0^{T_s} e^{A s} ds`` from the matrix exponential
        of the augmented matrix ``[[A, I], [0, 0]] T_s``; ``Gamma = T_s Psi B``;
        ``Gamma_m = T_s Psi M_m``.
        """
        return discretize_models((self,), period_s)[0]


@dataclasses.dataclass(frozen=True)
class DiscreteSbwModel:
    """ZOH-discretised model; ``dt`` travels with the system (``period_s``).

    ``x[k+1] = Phi x[k] + Gamma u[k] + Gamma_m Delta[k]``.
    """

    continuous: SbwModel
    period_s: float
    phi: np.ndarray
    psi: np.ndarray
    gamma: np.ndarray
    gamma_m: np.ndarray
    phi_sensitivity: np.ndarray      # (2, 4, 4): dPhi / d[dC_af, dR_s]
    gamma_sensitivity: np.ndarray    # (2, 4, 2): dGamma / d[dC_af, dR_s]


def system_matrices(calibration: EcuCalibration, speeds_m_per_s: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``A, [B1, B2], M_m, M_s`` of eq. (5)-(6) at every speed, from physical parameters.

    ``C0 = C_af + C_ar``, ``C1 = C_ar b - C_af a``, ``C2 = C_af a^2 + C_ar b^2``,
    ``C3 = (t_p + t_m) C_af``.

    Parameters
    ----------
    calibration : EcuCalibration
        The physical parameters (``vehicle``, ``steering``).
    speeds_m_per_s : (S,) ndarray
        Longitudinal speeds ``V`` [m/s], each finite and > 0.

    Returns
    -------
    a_matrix : (S, 4, 4) ndarray
    b_matrix : (S, 4, 2) ndarray
    fault_map_multiplicative : (S, 4, 2) ndarray
    fault_map_sensor : (S, 4, 2) ndarray

    Raises
    ------
    ValueError
        Naming the first speed that is not finite and > 0.
    """
    v = np.asarray(speeds_m_per_s, dtype=float)
    bad = ~(np.isfinite(v) & (v > 0.0))
    if v.ndim != 1 or bad.any():
        value = float(v[bad][0]) if v.ndim == 1 else v
        raise ValueError(f"speed_m_per_s = {value!r} must be a finite speed > 0")
    veh, st = calibration.vehicle, calibration.steering
    m, iz = veh.mass_kg, veh.yaw_inertia_kg_m2
    caf, car = veh.front_cornering_stiffness_n_per_rad, veh.rear_cornering_stiffness_n_per_rad
    a, b = veh.cg_to_front_axle_m, veh.cg_to_rear_axle_m
    i_s, r_s, ratio, trail = st.inertia_kg_m2, st.damping_n_m_s_per_rad, st.ratio, st.total_trail_m
    c0 = caf + car                      # C0 = C_af + C_ar
    c1 = car * b - caf * a              # C1 = C_ar b - C_af a
    c2 = caf * a**2 + car * b**2        # C2 = C_af a^2 + C_ar b^2
    c3 = trail * caf                    # C3 = (t_p + t_m) C_af
    count = v.size
    # complex parameters (a complex-step derivative) give complex matrices
    dtype = np.result_type(m, iz, caf, car, a, b, i_s, r_s, ratio, trail, v)
    a_mat = np.zeros((count, 4, 4), dtype=dtype)
    a_mat[:, 0, 0] = -c0 / (m * v)
    a_mat[:, 0, 1] = -1.0 + c1 / (m * v**2)
    a_mat[:, 0, 2] = caf / (m * v)
    a_mat[:, 1, 0] = c1 / iz
    a_mat[:, 1, 1] = -c2 / (iz * v)
    a_mat[:, 1, 2] = a * caf / iz
    a_mat[:, 2, 3] = 1.0
    a_mat[:, 3, 0] = c3 / i_s
    a_mat[:, 3, 1] = a * c3 / (i_s * v)
    a_mat[:, 3, 2] = -c3 / i_s
    a_mat[:, 3, 3] = -r_s / i_s
    b_mat = np.zeros((count, 4, 2), dtype=dtype)
    b_mat[:, 3, 0] = ratio / i_s        # B1 = (r_s / I_s) e4
    b_mat[:, 3, 1] = -1.0 / i_s         # B2 = -(1 / I_s) e4
    m_m = np.zeros((count, 4, 2), dtype=dtype)
    m_m[:, 0, 0] = 1.0 / (m * v)
    m_m[:, 1, 0] = a / iz
    m_m[:, 3, 0] = -trail / i_s
    m_m[:, 3, 1] = -1.0 / i_s
    m_s = np.zeros((count, 4, 2))
    m_s[:, 1, 0] = 1.0                  # yaw-rate sensor fault on gamma
    m_s[:, 2, 1] = 1.0                  # steering-angle sensor fault on delta
    return a_mat, b_mat, m_m, m_s


def discretize_models(models: Sequence[SbwModel], period_s: float) -> tuple[DiscreteSbwModel, ...]:
    """Exact zero-order-hold discretisation of every model with period ``T_s``.

    ``Phi = e^{A T_s}``, ``Psi = (1/T_s) int_0^{T_s} e^{A s} ds`` from the matrix exponential
    of the augmented matrix ``[[A, I], [0, 0]] T_s``; ``Gamma = T_s Psi B``;
    ``Gamma_m = T_s Psi M_m``.

    The exact first-order sensitivity of ``Phi`` and ``Gamma`` to dC_af and dR_s: with
    ``Delta_A = sum_j theta_j E_j``, ``E_j = M_m[:, j] G[j, :]``,
    ``dPhi/dtheta_j = int_0^T e^{A (T-s)} E_j e^{A s} ds`` (the Frechet derivative ``L(X, E)``
    of the matrix exponential), and ``dGamma/dtheta_j`` from the same derivative of the
    augmented matrix ``X = [[A, B], [0, 0]] T``.  ``L(X, E)`` is the upper right block of
    ``expm([[X, E], [0, X]])`` (Higham, *Functions of Matrices*, thm. 3.6).  Regressing on
    ``dPhi x + dGamma u`` instead of ``Gamma_m Q`` keeps the variation of the state inside the
    period: at 10 ms the latter under-reads a damping fault by ~13 %.

    Parameters
    ----------
    models : sequence of SbwModel
        Continuous models (one per speed), each with 2 inputs.
    period_s : float
        ``T_s`` [s], finite and > 0.

    Returns
    -------
    tuple of DiscreteSbwModel
        In the order of ``models``; each ``continuous`` is the model it came from.
    """
    import scipy.linalg

    if not (math.isfinite(period_s) and period_s > 0.0):
        raise ValueError(f"period_s = {period_s!r} must be a finite period > 0")
    n, m = 4, 2
    count = len(models)
    a_mat = np.stack([model.a_matrix for model in models])
    b_mat = np.stack([model.b_matrix for model in models])
    aug = np.zeros((count, 2 * n, 2 * n))
    aug[:, :n, :n] = a_mat * period_s
    aug[:, :n, n:] = np.eye(n) * period_s
    expm = scipy.linalg.expm(aug)
    phi = expm[:, :n, :n]                       # Phi = e^{A T}
    integral = expm[:, :n, n:]                  # T Psi = int_0^T e^{A s} ds
    # Frechet derivatives of expm([[A, B], [0, 0]] T) in the directions E_j T, both j at once
    x_aug = np.zeros((count, n + m, n + m))
    x_aug[:, :n, :n] = a_mat * period_s
    x_aug[:, :n, n:] = b_mat * period_s
    block = np.zeros((count, 2, 2 * (n + m), 2 * (n + m)))
    block[:, :, :n + m, :n + m] = x_aug[:, None]
    block[:, :, n + m:, n + m:] = x_aug[:, None]
    for i, model in enumerate(models):
        g = model.regressor_map()
        for j in range(2):
            block[i, j, :n, n + m:n + m + n] = np.outer(model.fault_map_multiplicative[:, j], g[j]) * period_s
    frechet = scipy.linalg.expm(block)[:, :, :n + m, n + m:]
    return tuple(
        DiscreteSbwModel(
            continuous=model,
            period_s=float(period_s),
            phi=np.ascontiguousarray(phi[i]),
            psi=integral[i] / period_s,
            gamma=integral[i] @ model.b_matrix,
            gamma_m=integral[i] @ model.fault_map_multiplicative,
            phi_sensitivity=np.ascontiguousarray(frechet[i, :, :n, :n]),
            gamma_sensitivity=np.ascontiguousarray(frechet[i, :, :n, n:]),
        )
        for i, model in enumerate(models))
