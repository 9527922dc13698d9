"""The paper's reconstruction exactly as printed: eq. (22) with ``M* = [M_m, L M_s]`` and eq. (24).

Observer: the ECU's own design (:meth:`ecu.fdi.observer.ObserverDesign.design`: same ``L``,
``lambda``, ``rho``, boundary layer ``delta``) stepped by :class:`ecu.fdi.observer.SlidingModeObserver`
on the ZOH model (torque held over the period, as the observer is written).  Its *raw* injection

    nu[k] = L e_y[k] + rho lambda e_y[k] / (||e_y[k]|| + delta)

plays the role of ``lambda v_delta`` in eq. (22): in the paper's continuous sliding ``e_y = 0``
and the ``L e_y`` term vanishes; in the discrete boundary layer it does not, and dropping it
would only lose more of the fault.  With ``C = I``:

    [Delta_m1, Delta_m2, f_s]^T = (C M*)^+ C nu,        M* = [M_m, L M_s]          (22)
    dC_af = sgn(Q1) Delta_m1 / |Q1 + delta_f|,   dR_s = sgn(Q2) Delta_m2 / |Q2 + delta_f|  (24)

with ``Q1 = delta - beta - a gamma / V`` and ``Q2 = delta_dot`` on the observer state ``z``
(``Q(A, B, x_hat)``), pointwise, unfiltered.  The paper writes ``y = C x - M_s f_s`` (eq. 6);
the product's convention is ``y = C x + M_s f_s``, so the sensor part is reported as ``-f_s``.

Detection and isolation: channel ``i`` (the four reconstructed magnitudes) indicates its fault
when ``|f_hat_i| > h_i``; thresholds from fault-free runs (:mod:`benchmarks.baselines.decision`).
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.baselines.decision import DebouncedStates, normalised_maximum, ok_states
from ecu.calibration import EcuCalibration
from ecu.fdi.model import FAULT_NAMES, SbwModel
from benchmarks.baselines.debounce import MonitorTuning
from ecu.fdi.observer import ObserverDesign, SlidingModeObserver

#: delta_f of eq. (24): "a small positive scalar" (regressors are ~0.05 rad and ~0.1 rad/s).
DELTA_F = 1e-3
SPEED_REDESIGN_M_PER_S = 0.5


class PaperEq22:
    """Eq. (22)/(24) reconstruction with threshold detection.

    Parameters
    ----------
    calibration : EcuCalibration
        The ECU calibration (its period is the method's period).
    thresholds : (4,) array or None
        ``h_i`` per fault in :data:`~ecu.fdi.model.FAULT_NAMES` order (SI); ``None`` decides nothing
        (calibration runs).
    delta_f : float
        The small scalar of eq. (24).
    """

    name = "paper-eq22"
    channels = FAULT_NAMES

    def __init__(self, calibration: EcuCalibration, thresholds: np.ndarray | None = None,
                 delta_f: float = DELTA_F, monitor: MonitorTuning = MonitorTuning()) -> None:
        self.calibration = calibration
        self.period_s = calibration.observer.period_s
        self.thresholds = None if thresholds is None else np.asarray(thresholds, dtype=float)
        self.delta_f = delta_f
        self._decision = DebouncedStates(self.period_s, tuning=monitor)
        self._speed = math.nan
        self._z: np.ndarray | None = None
        self.channel_statistics = np.zeros(len(FAULT_NAMES))
        self.detection_statistic = 0.0
        self.magnitudes = np.zeros(len(FAULT_NAMES))

    @property
    def candidates(self) -> tuple[str, ...]:
        return self._decision.candidates

    def _design_for(self, speed: float) -> None:
        model = SbwModel.from_calibration(self.calibration, speed)
        design = ObserverDesign.design(model, self.calibration.observer, self.calibration.source)
        self.model = model
        self.observer = SlidingModeObserver(design)
        m_star = np.hstack([model.fault_map_multiplicative, design.gain_l @ model.fault_map_sensor])
        c = model.c_matrix
        self._inverse = np.linalg.pinv(c @ m_star) @ c          # (C M*)^+ C
        self._speed = speed

    def reconstruct(self, y: np.ndarray, torque: float, speed: float) -> np.ndarray:
        """One observer period; return the reconstructed faults in FAULT_NAMES order (SI)."""
        if not abs(speed - self._speed) <= SPEED_REDESIGN_M_PER_S:
            self._design_for(speed)
            self._z = None
        if self._z is None:
            self._z = self.observer.initial_state(y)
        z = self._z
        u = np.array([torque, self.model.friction_torque(z[3])])
        self._z, out = self.observer.step(z, u, y)
        f_star = self._inverse @ out.injection                  # [Delta_m1, Delta_m2, f_gamma, f_delta]
        q1, q2 = self.model.regressors(z)                       # Q(A, B, x_hat), x_hat = z
        values = np.array([
            -f_star[2], -f_star[3],                              # y = x + M_s f: f = -f_paper
            math.copysign(1.0, q1) * f_star[0] / abs(q1 + self.delta_f),    # (24)
            math.copysign(1.0, q2) * f_star[1] / abs(q2 + self.delta_f),
        ])
        return values

    def step(self, y: np.ndarray, torque: float, speed: float) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """One period: ``(states, magnitudes)`` per fault in FAULT_NAMES order."""
        values = self.reconstruct(y, torque, speed)
        self.magnitudes = values
        self.channel_statistics = np.abs(values)
        self.detection_statistic = normalised_maximum(self.channel_statistics, self.thresholds)
        if self.thresholds is None:
            return ok_states(), tuple(values.tolist())
        isolated = tuple(name for name, s, h in zip(FAULT_NAMES, self.channel_statistics, self.thresholds) if s > h)
        return self._decision.update(isolated), tuple(values.tolist())
