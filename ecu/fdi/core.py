"""One control period of the ECU, pure computation: ``EcuCore.step(inputs) -> outputs``.

observer -> hypothesis bank -> debounced fault states and reconstructed magnitudes.  While an
input is invalid (timeout, E2E error, out of range, NaN) the core *holds*: it neither integrates
the observer nor updates the diagnosis, and restarts cleanly once the inputs are valid again.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np

from ecu.fdi.parameters import EcuCalibration
from ecu.fdi.diagnosis import DiagnosisTuning, HypothesisBank
from ecu.fdi.model import FAULT_NAMES, MULTIPLICATIVE_FAULTS, SbwModel
from ecu.fdi.monitor import FaultMonitor, FaultState, Indication, MonitorTuning
from ecu.fdi.observer import ObserverDesign, SlidingModeObserver
from ecu.fdi.reconstruct import ReconstructionTuning


class ObserverStatus(enum.IntEnum):
    """Observer status reported on the bus (DBC value table)."""

    INIT = 0
    SLIDING = 1
    HOLDING = 2
    REACHING = 3


@dataclasses.dataclass(frozen=True)
class EcuInputs:
    """Decoded inputs of one period, SI units; ``valid`` is False when any is stale or bad."""

    sideslip_rad: float
    yaw_rate_rad_per_s: float
    steering_angle_rad: float
    steering_rate_rad_per_s: float
    torque_command_n_m: float
    speed_m_per_s: float
    valid: bool = True


@dataclasses.dataclass(frozen=True)
class EcuOutputs:
    """Diagnostic result of one period.

    ``states`` and ``magnitudes`` are keyed by :data:`~ecu.fdi.model.FAULT_NAMES`; magnitudes in SI
    (rad/s, rad, N/rad, N m s/rad), zero for a fault that is not part of the current explanation.
    """

    states: dict[str, FaultState]
    magnitudes: dict[str, float]
    candidates: tuple[str, ...]
    observer_status: ObserverStatus
    estimated_state: tuple[float, float, float, float]
    detected: bool


@dataclasses.dataclass(frozen=True)
class CoreTuning:
    """Everything of the core that is not physics."""

    reconstruction: ReconstructionTuning = ReconstructionTuning()
    diagnosis: DiagnosisTuning = DiagnosisTuning()
    monitor: MonitorTuning = MonitorTuning()
    min_excitation: float = 0.0
    speed_redesign_m_per_s: float = 0.5
    settle_s: float = 3.0


class EcuCore:
    """The FDI core at a fixed period; the period travels with the calibration."""

    def __init__(self, calibration: EcuCalibration, tuning: CoreTuning = CoreTuning()) -> None:
        self.calibration = calibration
        self.tuning = tuning
        self.period_s = calibration.observer.period_s
        self._settle_steps = max(1, round(tuning.settle_s / self.period_s))
        self._settling = self._settle_steps
        self._design_for(calibration.vehicle.speed_m_per_s)

    def _design_for(self, speed_m_per_s: float) -> None:
        model = SbwModel.from_calibration(self.calibration, speed_m_per_s)
        self.model = model
        self.design = ObserverDesign.design(model, self.calibration.observer, self.calibration.source)
        self.observer = SlidingModeObserver(self.design)
        self._gamma_torque = self.design.model.gamma[:, 0].copy()
        self.bank = HypothesisBank(self.design, self.tuning.reconstruction, self.tuning.diagnosis,
                                   self.calibration.noise.as_tuple())
        self.speed_m_per_s = speed_m_per_s
        self._z: np.ndarray | None = None
        self._previous = None
        self._detected = False
        self._held = {name: 0.0 for name in FAULT_NAMES}
        # a fault that forms an ill-posed pair with another at this speed (dC_af with f_delta)
        # is confirmed only after the longer window in which the regressor variation separates them
        ambiguous = {name for pair in self.bank.ill_posed for name in pair}
        self.monitors = {name: FaultMonitor(self.period_s, self.tuning.monitor, slow=name in ambiguous)
                         for name in FAULT_NAMES}

    def step(self, inputs: EcuInputs) -> EcuOutputs:
        """Run one period."""
        y = np.array([inputs.sideslip_rad, inputs.yaw_rate_rad_per_s, inputs.steering_angle_rad,
                      inputs.steering_rate_rad_per_s])
        finite = bool(np.all(np.isfinite(y))) and math.isfinite(inputs.torque_command_n_m)
        if not (inputs.valid and finite):
            return self._hold()
        speed = inputs.speed_m_per_s
        if math.isfinite(speed) and speed > 1.0 and abs(speed - self.speed_m_per_s) > self.tuning.speed_redesign_m_per_s:
            self._design_for(speed)
        if self._z is None:
            self._z = self.observer.initial_state(y)
            self.bank.reset()
            self._settling = self._settle_steps
        z = self._z
        u = np.array([inputs.torque_command_n_m, self.model.friction_torque(z[3])])
        z_next, out = self.observer.step(z, u, y)
        if self._previous is None:
            diagnosis = self.bank.idle()
        else:
            previous_out, previous_y, previous_u = self._previous
            r = self.observer.equivalent_injection(previous_out, out.output_error)
            # the torque is sampled, not held: over the period it moves from u[k-1] to u[k]
            r -= self._gamma_torque * (0.5 * (u[0] - previous_u[0]))
            # regressors on the measured state of the period: in ideal sliding z = y, whereas the
            # boundary-layer z carries part of an unmodelled fault (~14 % of a damping fault)
            confirmed = frozenset(name for name, monitor in self.monitors.items()
                                  if monitor.state is FaultState.CONFIRMED)
            diagnosis = self.bank.step(r, previous_y, 0.5 * (u + previous_u), confirmed)
            if self._settling > 0:              # filters still settling: no verdict yet
                self._settling -= 1
                diagnosis = self.bank.idle()
            elif diagnosis.detected and not self._detected and \
                    all(monitor.state is FaultState.OK for monitor in self.monitors.values()):
                self.bank.restart_least_squares()   # onset: the fits start on the new regime
            self._detected = diagnosis.detected
        self._previous = (out, y, u)
        self._z = z_next
        indications, magnitudes = self._indications(diagnosis)
        indications = self._ambiguous_combinations(indications)
        states = {name: self.monitors[name].update(indications[name]) for name in FAULT_NAMES}
        for name in FAULT_NAMES:
            # a confirmed fault keeps its last reconstruction through a period without a verdict
            if name in magnitudes:
                self._held[name] = magnitudes[name]
            elif states[name] is FaultState.OK:
                self._held[name] = 0.0
        magnitudes = dict(self._held)
        if self._settling > 0:
            status = ObserverStatus.INIT
        else:
            status = ObserverStatus.SLIDING if out.sliding else ObserverStatus.REACHING
        return EcuOutputs(states, magnitudes, diagnosis.candidates, status,
                          tuple(float(v) for v in z), diagnosis.detected)

    def _indications(self, diagnosis) -> tuple[dict[str, Indication], dict[str, float]]:
        indications = {name: Indication.NONE for name in FAULT_NAMES}
        magnitudes: dict[str, float] = {}
        if diagnosis.isolated:
            estimator = self.bank.estimators[self.bank.hypotheses.index(diagnosis.isolated)]
            magnitudes.update(estimator.magnitudes())
            for name in diagnosis.isolated:
                indications[name] = Indication.ISOLATED
                if name in MULTIPLICATIVE_FAULTS:
                    excitation = estimator.excitation[MULTIPLICATIVE_FAULTS.index(name)]
                    if excitation < self.tuning.min_excitation:
                        indications[name] = Indication.UNEXCITED
        for name in diagnosis.candidates:
            indications[name] = Indication.AMBIGUOUS
        # a confirmed fault is reconstructed by the best hypothesis that holds it, even in a
        # period whose verdict is another one (its magnitude keeps moving, e.g. random dR_s)
        for name, monitor in self.monitors.items():
            if monitor.state is FaultState.CONFIRMED and name not in magnitudes:
                holder = self.bank.best_holding(name)
                if holder is not None:
                    magnitudes[name] = holder.magnitudes()[name]
        return indications, magnitudes

    def _ambiguous_combinations(self, indications: dict[str, Indication]) -> dict[str, Indication]:
        """Faults indicated together (now, or one still standing from before) that form an
        ill-posed pair at this speed are reported not isolable, never as confident faults."""
        standing = {name for name, monitor in self.monitors.items() if monitor.state is FaultState.CONFIRMED}
        standing |= {name for name, ind in indications.items() if ind is Indication.ISOLATED}
        for pair in self.bank.ill_posed:
            if set(pair) <= standing and any(indications[name] is Indication.ISOLATED for name in pair):
                for name in pair:
                    indications[name] = Indication.AMBIGUOUS
        return indications

    def _hold(self) -> EcuOutputs:
        """Inputs invalid: keep the last decisions, integrate nothing, restart when valid."""
        self._z = None
        self._previous = None
        states = {name: monitor.state for name, monitor in self.monitors.items()}
        return EcuOutputs(states, dict(self._held), (), ObserverStatus.HOLDING,
                          (0.0, 0.0, 0.0, 0.0), False)
