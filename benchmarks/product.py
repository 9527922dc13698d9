"""The product under test behind the baselines' interface: ``EcuCore`` as a method.

``step(y, torque, speed) -> (states, magnitudes)`` builds :class:`ecu.fdi.core.EcuInputs` (always
valid: the benchmark scenarios keep the INS sideslip valid) and calls
:meth:`ecu.fdi.core.EcuCore.step`.  Fed from a :class:`benchmarks.recording.PlantRun`, it makes the
same decisions as :func:`sbwsim.lockstep.run_lockstep` on that scenario and seed.

Its detection statistic for the threshold sweep is the largest CUSUM statistic of the sequential
test, ``max_j W_j`` over the fault hypotheses (``core.diagnosis.scores``, index 0 -- no fault --
unused), over the detection threshold ``h_detect`` (``core.diagnosis.thresholds.detect``; the
core detects at ``max_j W_j >= h_detect``).  Negative statistics are reported as 0.  A multiplier
``c`` of this normalised statistic is the threshold ``c h_detect``, i.e. another declared
``DecisionTuning.false_alarms_per_hour``.
"""

from __future__ import annotations

import copy

import numpy as np

from ecu.calibration import EcuCalibration
from ecu.fdi.core import CoreTuning, EcuCore, EcuInputs
from ecu.fdi.model import FAULT_NAMES


class EcuMethod:
    """The ECU core (SMO + hypothesis filter bank + sequential test) as a benchmark method.

    Parameters
    ----------
    calibration : EcuCalibration
        Used when ``template`` is None.
    template : EcuCore, optional
        A core already designed at the calibration's period; deep-copied (the design at 1 ms
        takes seconds, a copy microseconds).
    """

    name = "ecu-smo"
    channels = ("w_max",)

    def __init__(self, calibration: EcuCalibration | None = None, template: EcuCore | None = None,
                 tuning: CoreTuning = CoreTuning()) -> None:
        if template is None:
            if calibration is None:
                raise ValueError("EcuMethod needs a calibration or a template core")
            template = EcuCore(calibration, tuning)
        self.core = copy.deepcopy(template)
        self.period_s = self.core.period_s
        self._threshold = self.core.diagnosis.thresholds.detect
        self.candidates: tuple[str, ...] = ()
        self.channel_statistics = np.ones(1)
        self.detection_statistic = 0.0

    def step(self, y: np.ndarray, torque: float, speed: float) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """One period of the core: ``(states, magnitudes)`` per fault in FAULT_NAMES order."""
        out = self.core.step(EcuInputs(float(y[0]), float(y[1]), float(y[2]), float(y[3]),
                                       torque, speed, valid=True))
        self.candidates = out.candidates
        scores = getattr(self.core.diagnosis, "scores", None)       # set by the first reset
        score = max(float(np.max(scores[1:])), 0.0) if scores is not None else 0.0
        self.channel_statistics = np.array([score])
        self.detection_statistic = score / self._threshold
        return (tuple(int(out.states[name]) for name in FAULT_NAMES),
                tuple(float(out.magnitudes[name]) for name in FAULT_NAMES))
