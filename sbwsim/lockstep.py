"""Plant and ECU core stepped in lockstep without a bus: deterministic, far faster than real time."""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from ecu.calibration import EcuCalibration, load_calibration
from ecu.fdi.core import CoreTuning, EcuCore, EcuInputs
from ecu.metrics import FaultInterval, score
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.virtual import SENSOR_FAULTS
from plant.scenario import Scenario, load_scenario
from plant.simulator import PlantSimulator

#: PlantSample field holding the truth of each ECU fault.
TRUTH_FIELDS = {
    "yaw_rate_sensor": "yaw_rate_sensor_fault_rad_per_s",
    "steering_angle_sensor": "steering_angle_sensor_fault_rad",
    "cornering_stiffness": "cornering_stiffness_delta_n_per_rad",
    "damping": "damping_delta_n_m_s_per_rad",
}
STATE_FIELDS = ("sideslip_rad", "yaw_rate_rad_per_s", "steering_angle_rad", "steering_rate_rad_per_s")
MEASURED_FIELDS = ("measured_sideslip_rad", "measured_yaw_rate_rad_per_s", "measured_steering_angle_rad",
                   "measured_steering_rate_rad_per_s")
#: EcuOutputs.virtual fields of each corrected signal: (value, qualifier).
VIRTUAL_FIELDS = {"yaw_rate": ("yaw_rate_rad_per_s", "yaw_rate_qualifier"),
                  "steering_angle": ("steering_angle_rad", "steering_angle_qualifier")}


@dataclasses.dataclass
class Trace:
    """Time series of one run (SI units), columns as numpy arrays."""

    scenario: Scenario
    period_s: float
    time_s: np.ndarray
    true_state: np.ndarray            # (n, 4)
    estimated_state: np.ndarray       # (n, 4)
    truth: dict[str, np.ndarray]
    reconstructed: dict[str, np.ndarray]
    states: dict[str, np.ndarray]
    candidates: list[tuple[str, ...]]
    #: the plant's sensor readings (n, 4), what the ECU received
    measured_state: np.ndarray = dataclasses.field(default_factory=lambda: np.empty((0, 4)))
    #: per corrected signal (``yaw_rate``, ``steering_angle``): EcuVirtualSensors value and qualifier
    virtual: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    virtual_qualifiers: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    def intervals(self) -> list[FaultInterval]:
        return [FaultInterval(f.target, f.start_s, f.end_s) for f in self.scenario.faults]

    def metrics(self) -> dict:
        return score(self.time_s, self.truth, self.reconstructed, self.states, self.intervals(),
                     self.candidates, self.scenario.name, self.period_s)


def run_lockstep(scenario: Scenario | str, period_s: float = 0.01, calibration: EcuCalibration | None = None,
                 tuning: CoreTuning = CoreTuning(), seed: int | None = None,
                 progress: Callable[[float], None] | None = None) -> Trace:
    """Run ``scenario`` with the pure core at ``period_s``; ``seed`` overrides the scenario's."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=seed)
    calibration = (calibration or load_calibration()).with_period(period_s)
    core = EcuCore(calibration, tuning)
    plant = PlantSimulator(scenario)
    steps = int(round(scenario.duration_s / period_s))
    recorder = TraceRecorder(steps)
    report_every = max(1, steps // 20)
    for k in range(steps):
        sample = plant.step_to(k * period_s)
        out = core.step(EcuInputs(
            sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
            sample.measured_steering_angle_rad, sample.measured_steering_rate_rad_per_s,
            sample.torque_command_n_m, sample.speed_m_per_s, valid=sample.sideslip_valid))
        recorder.record(k, k * period_s, sample, out)
        if progress is not None and k % report_every == 0:
            progress(k / steps)
    return recorder.trace(scenario, period_s)


class TraceRecorder:
    """Preallocated :class:`Trace` columns, filled one period at a time (both runners use it)."""

    def __init__(self, steps: int) -> None:
        self.time_s = np.empty(steps)
        self.true_state = np.empty((steps, 4))
        self.measured_state = np.empty((steps, 4))
        self.estimated = np.empty((steps, 4))
        self.truth = {name: np.empty(steps) for name in FAULT_NAMES}
        self.reconstructed = {name: np.empty(steps) for name in FAULT_NAMES}
        self.states = {name: np.empty(steps, dtype=np.int8) for name in FAULT_NAMES}
        self.candidates: list[tuple[str, ...]] = []
        self.virtual = {name: np.empty(steps) for name in SENSOR_FAULTS}
        self.virtual_qualifiers = {name: np.empty(steps, dtype=np.int8) for name in SENSOR_FAULTS}

    def record(self, k: int, time_s: float, sample, outputs) -> None:
        """Row ``k`` at ``time_s`` [s]: the plant's sample and the ECU's outputs of that period."""
        self.time_s[k] = time_s
        self.true_state[k] = [getattr(sample, field) for field in STATE_FIELDS]
        self.measured_state[k] = [getattr(sample, field) for field in MEASURED_FIELDS]
        self.estimated[k] = outputs.estimated_state
        for name in FAULT_NAMES:
            self.truth[name][k] = getattr(sample, TRUTH_FIELDS[name])
            self.reconstructed[name][k] = outputs.magnitudes[name]
            self.states[name][k] = int(outputs.states[name])
        self.candidates.append(outputs.candidates)
        for name, (value, qualifier) in VIRTUAL_FIELDS.items():
            self.virtual[name][k] = getattr(outputs.virtual, value)
            self.virtual_qualifiers[name][k] = int(getattr(outputs.virtual, qualifier))

    def trace(self, scenario: Scenario, period_s: float) -> Trace:
        """The recorded run."""
        return Trace(scenario, period_s, self.time_s, self.true_state, self.estimated, self.truth,
                     self.reconstructed, self.states, self.candidates, self.measured_state, self.virtual,
                     self.virtual_qualifiers)
