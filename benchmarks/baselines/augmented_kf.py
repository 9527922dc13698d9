"""The strong baseline: an extended Kalman filter with the four faults as random-walk states.

Augmented state ``xi = [x (4), theta = (dC_af, dR_s), f = (f_gamma, f_delta)]``.  The discrete
state equation is bilinear in ``theta`` and ``x`` -- the exact first-order ZOH fault effect of
:meth:`ecu.fdi.model.SbwModel.discretize` (``dPhi_j``, ``dGamma_j``: Frechet derivatives of the
matrix exponential):

    x[k+1]     = (Phi + sum_j theta_j dPhi_j) x[k] + (Gamma + sum_j theta_j dGamma_j) u[k] + w_x
    theta[k+1] = theta[k] + w_theta,     f[k+1] = f[k] + w_f              (random walks)
    y[k]       = x[k] + M_s f[k] + v

EKF: Jacobian ``F = [[Phi_theta, [dPhi_1 x + dGamma_1 u, dPhi_2 x + dGamma_2 u], 0], [0, I, 0],
[0, 0, I]]``, ``H = [I, 0, M_s]``, ``R = diag(sigma_noise^2)``, ``Q = T_s diag(q^2)``; the torque
of the period is the mean ``(u[k] + u[k+1]) / 2`` (as the ECU), the friction the smoothed
Coulomb torque of the estimate.

Random-walk intensities (:data:`RANDOM_WALK`, per sqrt(s)): 150 N/rad and 18 N m s/rad (6 % of
C_af and of R_s in 1 s), 0.02 rad/s (the Fig. 9 triangle moves 0.05 rad/s per s) and 0.0012 rad.
Chosen at 10 ms on seed 1 of the sensor-step, Fig. 8, Fig. 9-11, damping-step and no-fault
scenarios among 1x, 0.3x, 0.1x, 0.03x of (500, 60, 0.02, 0.004): larger walks keep sigma large
(|theta|/sigma of a -30 % C_af step ~2, undetectable), smaller ones lag (C_af error 27-51 %).
Initial standard deviations 1000 N/rad and 150 N m s/rad (the ECU's priors), 0.05 rad/s and
0.01 rad.  Process noise of ``x``: the KF baseline's (:data:`~benchmarks.baselines.kalman_chi2.PROCESS_NOISE`).

Detection: ``z_i = |xi_hat_i| / sigma_i`` of each fault component (``sigma_i`` from the EKF
covariance) above ``k_i``; isolation: every significant component; magnitudes: the estimates.
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.baselines.decision import DebouncedStates, normalised_maximum, ok_states
from benchmarks.baselines.kalman_chi2 import PROCESS_NOISE
from ecu.calibration import EcuCalibration
from ecu.fdi.model import FAULT_NAMES, SbwModel
from benchmarks.baselines.debounce import MonitorTuning

#: Random-walk intensities [unit / sqrt(s)] of dC_af, dR_s, f_gamma, f_delta.
RANDOM_WALK = (150.0, 18.0, 0.02, 0.0012)
#: Initial standard deviations of dC_af, dR_s, f_gamma, f_delta.
INITIAL_SIGMA = (1000.0, 150.0, 0.05, 0.01)
#: Augmented-state index of each fault, in FAULT_NAMES order.
FAULT_INDEX = (6, 7, 4, 5)
SPEED_REDESIGN_M_PER_S = 0.5


class AugmentedKalman:
    """EKF on the fault-augmented state with significance-test detection.

    Parameters
    ----------
    calibration : EcuCalibration
        Model, period and noise floor.
    thresholds : (4,) array or None
        ``k_i`` per fault (FAULT_NAMES order) on ``|xi_i| / sigma_i``; ``None`` decides nothing.
    """

    name = "augmented-kf"
    channels = FAULT_NAMES

    def __init__(self, calibration: EcuCalibration, thresholds: np.ndarray | None = None,
                 random_walk: tuple[float, ...] = RANDOM_WALK, initial_sigma: tuple[float, ...] = INITIAL_SIGMA,
                 monitor: MonitorTuning = MonitorTuning()) -> None:
        self.calibration = calibration
        self.period_s = calibration.observer.period_s
        self.thresholds = None if thresholds is None else np.asarray(thresholds, dtype=float)
        q = np.concatenate([np.square(PROCESS_NOISE), np.square(random_walk)]) * self.period_s
        self._q = np.diag(q)
        self._initial_sigma = np.asarray(initial_sigma, dtype=float)
        self._r = np.diag(np.square(calibration.noise.as_tuple()))
        self._decision = DebouncedStates(self.period_s, tuning=monitor)
        self._speed = math.nan
        self._xi: np.ndarray | None = None
        self.channel_statistics = np.zeros(4)
        self.detection_statistic = 0.0

    @property
    def candidates(self) -> tuple[str, ...]:
        return self._decision.candidates

    def _design_for(self, speed: float) -> None:
        model = SbwModel.from_calibration(self.calibration, speed)
        discrete = model.discretize(self.period_s)
        self.model, self.phi, self.gamma = model, discrete.phi, discrete.gamma
        self.phi_sensitivity, self.gamma_sensitivity = discrete.phi_sensitivity, discrete.gamma_sensitivity
        h = np.zeros((4, 8))
        h[:, :4] = model.c_matrix
        h[:, 6:] = model.fault_map_sensor
        self.h = h
        self._speed = speed

    def _start(self, y: np.ndarray, torque: float) -> None:
        self._xi = np.zeros(8)
        self._xi[:4] = y
        self._p = np.diag(np.concatenate([np.square(self.calibration.noise.as_tuple()),
                                          np.square(self._initial_sigma)]))
        self._previous_torque = torque

    def filter(self, y: np.ndarray, torque: float, speed: float) -> None:
        """EKF predict (mean torque of the period) and update with ``y``."""
        if not abs(speed - self._speed) <= SPEED_REDESIGN_M_PER_S:
            self._design_for(speed)
            self._xi = None
        if self._xi is None:
            self._start(y, torque)
            return
        xi, p = self._xi, self._p
        x, theta = xi[:4], xi[4:6]
        u = np.array([0.5 * (self._previous_torque + torque), self.model.friction_torque(x[3])])
        phi_theta = self.phi + np.tensordot(theta, self.phi_sensitivity, axes=1)
        gamma_theta = self.gamma + np.tensordot(theta, self.gamma_sensitivity, axes=1)
        f = np.eye(8)
        f[:4, :4] = phi_theta
        f[:4, 4:6] = (self.phi_sensitivity @ x + self.gamma_sensitivity @ u).T
        predicted = xi.copy()
        predicted[:4] = phi_theta @ x + gamma_theta @ u
        p = f @ p @ f.T + self._q
        h = self.h
        innovation = y - h @ predicted
        ph = p @ h.T
        s = h @ ph + self._r
        gain = np.linalg.solve(s, ph.T).T                 # K = P H^T S^{-1} (S symmetric)
        self._xi = predicted + gain @ innovation
        p = p - gain @ ph.T
        self._p = 0.5 * (p + p.T)
        self._previous_torque = torque

    def step(self, y: np.ndarray, torque: float, speed: float) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """One period: ``(states, magnitudes)`` per fault in FAULT_NAMES order."""
        self.filter(y, torque, speed)
        index = list(FAULT_INDEX)
        estimate = self._xi[index]
        sigma = np.sqrt(np.diag(self._p)[index])
        self.channel_statistics = np.abs(estimate) / sigma
        self.detection_statistic = normalised_maximum(self.channel_statistics, self.thresholds)
        magnitudes = tuple(estimate.tolist())
        if self.thresholds is None:
            return ok_states(), magnitudes
        isolated = tuple(name for name, z, k in zip(FAULT_NAMES, self.channel_statistics, self.thresholds) if z > k)
        return self._decision.update(isolated), magnitudes
