"""The "conventional" detector: steady-state Kalman filter, windowed innovation chi-square test.

Nominal ZOH model ``x[k+1] = Phi x[k] + Gamma u + w``, ``y = x + v`` with
``R = diag(sigma_noise^2)`` (the calibration's noise floor) and a *low* process noise
``Q = T_s diag(q^2)`` (:data:`PROCESS_NOISE`), so that a fault shows in the innovation instead of
being tracked.  Steady state from the discrete Riccati equation:

    P = Phi P Phi^T - Phi P (P + R)^{-1} P Phi^T + Q,   S = P + R,   K = P S^{-1}
    nu[k] = y[k] - x_pred[k],   x_upd = x_pred + K nu,   x_pred[k+1] = Phi x_upd + Gamma u

(the prediction uses the mean torque of the period ``(u[k] + u[k+1]) / 2``, as the ECU does, and
the smoothed Coulomb friction of the estimate).  Detection statistic: the normalised innovation
squared ``NIS = nu^T S^{-1} nu / 4`` (chi-square with 4 degrees of freedom over 4, mean 1),
averaged by an EWMA of time constant ``window_s`` (``c = 1 - exp(-T_s / window_s)``):

    g[k] = g[k-1] + c (NIS[k] - g[k-1]),      alarm: g > h

Isolation: the channel with the largest EWMA of ``nu_i^2 / S_ii`` is taken to carry a sensor fault
on that channel -- yaw rate -> ``yaw_rate_sensor``, steering angle -> ``steering_angle_sensor``;
sideslip or steering rate (no such fault in the catalogue) -> not isolable, all four candidates.
Multiplicative faults are never isolated and have no magnitude (0); a sensor fault's magnitude is
the EWMA of its channel's innovation.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from benchmarks.baselines.decision import DebouncedStates, ok_states
from ecu.calibration import EcuCalibration
from ecu.fdi.model import FAULT_NAMES, SbwModel
from benchmarks.baselines.debounce import MonitorTuning

#: Process noise intensity q per state [unit / sqrt(s)]: beta, gamma, delta, delta_dot.
PROCESS_NOISE = (1e-3, 1e-3, 1e-4, 1e-2)
#: EWMA window of the innovation statistics [s] (the ECU's score window).
WINDOW_S = 0.2
#: Innovation channel -> the sensor fault it isolates (None: not in the fault catalogue).
CHANNEL_FAULT = (None, "yaw_rate_sensor", "steering_angle_sensor", None)
SPEED_REDESIGN_M_PER_S = 0.5


class KalmanChi2:
    """Steady-state KF innovation test with per-channel isolation.

    Parameters
    ----------
    calibration : EcuCalibration
        Model, period and noise floor (``R``).
    thresholds : (1,) array or None
        ``h`` on the windowed NIS; ``None`` decides nothing (calibration runs).
    """

    name = "kalman-chi2"
    channels = ("nis",)

    def __init__(self, calibration: EcuCalibration, thresholds: np.ndarray | None = None,
                 process_noise: tuple[float, ...] = PROCESS_NOISE, window_s: float = WINDOW_S,
                 monitor: MonitorTuning = MonitorTuning()) -> None:
        self.calibration = calibration
        self.period_s = calibration.observer.period_s
        self.thresholds = None if thresholds is None else np.asarray(thresholds, dtype=float)
        self.process_noise = np.asarray(process_noise, dtype=float)
        self._ewma = 1.0 - math.exp(-self.period_s / window_s)
        self._decision = DebouncedStates(self.period_s, tuning=monitor)
        self._speed = math.nan
        self._x: np.ndarray | None = None
        self._previous_torque = 0.0
        self._nis = 1.0
        self._channel = np.ones(4)
        self._innovation = np.zeros(4)
        self.channel_statistics = np.ones(1)
        self.detection_statistic = 0.0

    @property
    def candidates(self) -> tuple[str, ...]:
        return self._decision.candidates

    def _design_for(self, speed: float) -> None:
        model = SbwModel.from_calibration(self.calibration, speed)
        discrete = model.discretize(self.period_s)
        r = np.diag(np.square(self.calibration.noise.as_tuple()))
        q = np.diag(np.square(self.process_noise)) * self.period_s
        p = scipy.linalg.solve_discrete_are(discrete.phi.T, model.c_matrix.T, q, r)   # a priori P
        s = model.c_matrix @ p @ model.c_matrix.T + r
        self.model, self.phi, self.gamma = model, discrete.phi, discrete.gamma
        self.gain = p @ model.c_matrix.T @ np.linalg.inv(s)
        self.s_inverse = np.linalg.inv(s)
        self.s_diagonal = np.diag(s).copy()
        self._speed = speed

    def filter(self, y: np.ndarray, torque: float, speed: float) -> None:
        """Predict to this period with the mean torque, update with ``y``, update the EWMAs."""
        if not abs(speed - self._speed) <= SPEED_REDESIGN_M_PER_S:
            self._design_for(speed)
            self._x = None
        if self._x is None:
            self._x = np.array(y, dtype=float)
            self._previous_torque = torque
            return
        x = self._x
        u = np.array([0.5 * (self._previous_torque + torque), self.model.friction_torque(x[3])])
        predicted = self.phi @ x + self.gamma @ u
        innovation = y - predicted
        self._x = predicted + self.gain @ innovation
        self._previous_torque = torque
        c = self._ewma
        nis = float(innovation @ self.s_inverse @ innovation) / 4.0
        self._nis += c * (nis - self._nis)
        self._channel += c * (innovation * innovation / self.s_diagonal - self._channel)
        self._innovation += c * (innovation - self._innovation)

    def step(self, y: np.ndarray, torque: float, speed: float) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """One period: ``(states, magnitudes)`` per fault in FAULT_NAMES order."""
        self.filter(y, torque, speed)
        magnitudes = (float(self._innovation[1]), float(self._innovation[2]), 0.0, 0.0)
        self.channel_statistics = np.array([self._nis])
        h = None if self.thresholds is None else float(self.thresholds[0])
        self.detection_statistic = self._nis if h is None else self._nis / h
        if h is None:
            return ok_states(), magnitudes
        if not self._nis > h:
            return self._decision.update(), magnitudes
        fault = CHANNEL_FAULT[int(np.argmax(self._channel))]
        if fault is None:
            return self._decision.update(ambiguous=FAULT_NAMES), magnitudes
        return self._decision.update(isolated=(fault,)), magnitudes
