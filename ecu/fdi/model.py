"""The nominal steer-by-wire model of the ECU: eq. (5)-(6) of the paper, as corrected in model.md.

State ``x = [beta, gamma, delta, delta_dot]`` (sideslip [rad], yaw rate [rad/s], front steering
angle [rad], steering rate [rad/s]); inputs ``u = [tau_s, tau_f]`` (actuator torque and Coulomb
friction torque [N m]); output ``y = C x + M_s f_s`` with ``C = I``.

The multiplicative faults enter as ``M_m Delta(x)`` with ``Delta = [dC_af Q1(x), dR_s Q2(x)]``,
``Q1 = delta - beta - a gamma / V`` (the front slip angle) and ``Q2 = delta_dot``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg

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
        veh, st = calibration.vehicle, calibration.steering
        v = veh.speed_m_per_s if speed_m_per_s is None else float(speed_m_per_s)
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"speed_m_per_s = {v!r} must be a finite speed > 0")
        m, iz = veh.mass_kg, veh.yaw_inertia_kg_m2
        caf, car = veh.front_cornering_stiffness_n_per_rad, veh.rear_cornering_stiffness_n_per_rad
        a, b = veh.cg_to_front_axle_m, veh.cg_to_rear_axle_m
        i_s, r_s, ratio, trail = st.inertia_kg_m2, st.damping_n_m_s_per_rad, st.ratio, st.total_trail_m
        c0 = caf + car                      # C0 = C_af + C_ar
        c1 = car * b - caf * a              # C1 = C_ar b - C_af a
        c2 = caf * a**2 + car * b**2        # C2 = C_af a^2 + C_ar b^2
        c3 = trail * caf                    # C3 = (t_p + t_m) C_af
        a_mat = np.array([
            [-c0 / (m * v), -1.0 + c1 / (m * v**2), caf / (m * v), 0.0],
            [c1 / iz, -c2 / (iz * v), a * caf / iz, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [c3 / i_s, a * c3 / (i_s * v), -c3 / i_s, -r_s / i_s],
        ])
        b_mat = np.zeros((4, 2))
        b_mat[3, 0] = ratio / i_s           # B1 = (r_s / I_s) e4
        b_mat[3, 1] = -1.0 / i_s            # B2 = -(1 / I_s) e4
        m_m = np.array([
            [1.0 / (m * v), 0.0],
            [a / iz, 0.0],
            [0.0, 0.0],
            [-trail / i_s, -1.0 / i_s],
        ])
        m_s = np.zeros((4, 2))
        m_s[1, 0] = 1.0                     # yaw-rate sensor fault on gamma
        m_s[2, 1] = 1.0                     # steering-angle sensor fault on delta
        return cls(a_mat, b_mat, np.eye(4), m_m, m_s, v, a, st.coulomb_friction_n_m,
                   st.friction_band_rad_per_s)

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
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s = {period_s!r} must be a finite period > 0")
        n = 4
        aug = np.zeros((2 * n, 2 * n))
        aug[:n, :n] = self.a_matrix * period_s
        aug[:n, n:] = np.eye(n) * period_s
        expm = scipy.linalg.expm(aug)
        phi = expm[:n, :n]                          # Phi = e^{A T}
        integral = expm[:n, n:]                     # T Psi = int_0^T e^{A s} ds
        phi_sens, gamma_sens = self._sensitivities(period_s)
        return DiscreteSbwModel(
            continuous=self,
            period_s=float(period_s),
            phi=phi,
            psi=integral / period_s,
            gamma=integral @ self.b_matrix,
            gamma_m=integral @ self.fault_map_multiplicative,
            phi_sensitivity=phi_sens,
            gamma_sensitivity=gamma_sens,
        )

    def _sensitivities(self, period_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact first-order sensitivity of ``Phi`` and ``Gamma`` to dC_af and dR_s.

        With ``Delta_A = sum_j theta_j E_j``, ``E_j = M_m[:, j] G[j, :]``:
        ``dPhi/dtheta_j = int_0^T e^{A (T-s)} E_j e^{A s} ds`` (the Frechet derivative of the
        matrix exponential), and ``dGamma/dtheta_j`` from the same derivative of the augmented
        matrix ``[[A, B], [0, 0]] T``.  Regressing on ``dPhi x + dGamma u`` instead of
        ``Gamma_m Q`` keeps the variation of the state inside the period: at 10 ms the latter
        under-reads a damping fault by ~13 %.
        """
        n, m = 4, self.b_matrix.shape[1]
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = self.a_matrix * period_s
        aug[:n, n:] = self.b_matrix * period_s
        g = self.regressor_map()
        phi_sens = np.empty((2, n, n))
        gamma_sens = np.empty((2, n, m))
        for j in range(2):
            direction = np.zeros((n + m, n + m))
            direction[:n, :n] = np.outer(self.fault_map_multiplicative[:, j], g[j]) * period_s
            _, frechet = scipy.linalg.expm_frechet(aug, direction)
            phi_sens[j] = frechet[:n, :n]
            gamma_sens[j] = frechet[:n, n:]
        return phi_sens, gamma_sens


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
