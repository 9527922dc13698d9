"""Plant and ECU core stepped in lockstep without a bus: deterministic, far faster than real time."""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from ecu.calibration import EcuCalibration, load_calibration
from ecu.fdi.core import CoreTuning, EcuCore, EcuInputs
from ecu.metrics import FaultInterval, score
from ecu.fdi.model import FAULT_NAMES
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
    time_s = np.arange(steps) * period_s
    true_state = np.empty((steps, 4))
    estimated = np.empty((steps, 4))
    truth = {name: np.empty(steps) for name in FAULT_NAMES}
    reconstructed = {name: np.empty(steps) for name in FAULT_NAMES}
    states = {name: np.empty(steps, dtype=np.int8) for name in FAULT_NAMES}
    candidates: list[tuple[str, ...]] = []
    report_every = max(1, steps // 20)
    for k in range(steps):
        sample = plant.step_to(k * period_s)
        out = core.step(EcuInputs(
            sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
            sample.measured_steering_angle_rad, sample.measured_steering_rate_rad_per_s,
            sample.torque_command_n_m, sample.speed_m_per_s, valid=sample.sideslip_valid))
        true_state[k] = [getattr(sample, field) for field in STATE_FIELDS]
        estimated[k] = out.estimated_state
        for name in FAULT_NAMES:
            truth[name][k] = getattr(sample, TRUTH_FIELDS[name])
            reconstructed[name][k] = out.magnitudes[name]
            states[name][k] = int(out.states[name])
        candidates.append(out.candidates)
        if progress is not None and k % report_every == 0:
            progress(k / steps)
    return Trace(scenario, period_s, time_s, true_state, estimated, truth, reconstructed, states, candidates)
