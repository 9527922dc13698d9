"""One plant run recorded once and replayed into every method (same seeds, same samples).

The plant is sampled exactly as :func:`sbwsim.lockstep.run_lockstep` samples it
(``PlantSimulator(scenario).step_to(k T_s)`` for ``k = 0 .. round(duration / T_s) - 1``, the
scenario's seed replaced), so the ECU fed from a recording makes the same decisions as in the
lockstep, and every baseline sees the very same measurements.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ecu.metrics import FaultInterval, score
from ecu.fdi.model import FAULT_NAMES
from plant.scenario import Scenario, load_scenario
from plant.simulator import PlantSimulator
from sbwsim.lockstep import TRUTH_FIELDS

MEASURED_FIELDS = ("measured_sideslip_rad", "measured_yaw_rate_rad_per_s",
                   "measured_steering_angle_rad", "measured_steering_rate_rad_per_s")


@dataclasses.dataclass(frozen=True)
class PlantRun:
    """Measurements and truth of one (scenario, period, seed), SI units.

    Attributes
    ----------
    measured : (n, 4) ndarray
        ``y[k] = [beta, gamma, delta, delta_dot]`` as the sensors report them.
    torque, speed : (n,) ndarray
        Actuator torque command [N m] and speed [m/s].
    valid : (n,) bool ndarray
        The INS sideslip validity.
    truth : dict of str to (n,) ndarray
        Injected fault per :data:`~ecu.fdi.model.FAULT_NAMES` name.
    """

    scenario: Scenario
    period_s: float
    seed: int
    time_s: np.ndarray
    measured: np.ndarray
    torque: np.ndarray
    speed: np.ndarray
    valid: np.ndarray
    truth: dict[str, np.ndarray]

    @property
    def steps(self) -> int:
        return int(self.time_s.size)

    def intervals(self) -> list[FaultInterval]:
        return [FaultInterval(f.target, f.start_s, f.end_s) for f in self.scenario.faults]


def record_plant(scenario: Scenario | str, period_s: float, seed: int,
                 duration_s: float | None = None) -> PlantRun:
    """Sample the plant of ``scenario`` (its seed replaced by ``seed``) every ``period_s``."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    changes = {"seed": seed} if duration_s is None else {"seed": seed, "duration_s": duration_s}
    scenario = dataclasses.replace(scenario, **changes)
    plant = PlantSimulator(scenario)
    steps = int(round(scenario.duration_s / period_s))
    measured = np.empty((steps, 4))
    torque, speed = np.empty(steps), np.empty(steps)
    valid = np.empty(steps, dtype=bool)
    truth = {name: np.empty(steps) for name in FAULT_NAMES}
    for k in range(steps):
        sample = plant.step_to(k * period_s)
        measured[k] = [getattr(sample, field) for field in MEASURED_FIELDS]
        torque[k], speed[k], valid[k] = sample.torque_command_n_m, sample.speed_m_per_s, sample.sideslip_valid
        for name in FAULT_NAMES:
            truth[name][k] = getattr(sample, TRUTH_FIELDS[name])
    return PlantRun(scenario, period_s, seed, np.arange(steps) * period_s, measured, torque, speed, valid, truth)


@dataclasses.dataclass
class MethodTrace:
    """What one method reported on one :class:`PlantRun`, per period."""

    method: str
    run: PlantRun
    states: dict[str, np.ndarray]
    magnitudes: dict[str, np.ndarray]
    candidates: list[tuple[str, ...]]
    detection_statistic: np.ndarray
    channel_statistics: np.ndarray

    def metrics(self) -> dict:
        """:func:`ecu.metrics.score` of this trace (the ``metrics.json`` dictionary)."""
        run = self.run
        return score(run.time_s, run.truth, self.magnitudes, self.states, run.intervals(),
                     self.candidates, run.scenario.name, run.period_s)


def run_method(method, run: PlantRun) -> MethodTrace:
    """Feed ``run`` to ``method`` (``step(y, torque, speed) -> (states, magnitudes)``).

    ``method`` also exposes ``candidates``, ``detection_statistic`` (scalar, 1 at its operating
    threshold) and ``channel_statistics`` (vector) after each step.
    """
    if not bool(np.all(run.valid)):
        raise ValueError(f"{run.scenario.name}: invalid sideslip periods are not supported by the baselines")
    steps = run.steps
    states = np.empty((steps, len(FAULT_NAMES)), dtype=np.int8)
    magnitudes = np.empty((steps, len(FAULT_NAMES)))
    detection = np.empty(steps)
    channels = None
    candidates: list[tuple[str, ...]] = []
    measured, torque, speed = run.measured, run.torque.tolist(), run.speed.tolist()
    for k in range(steps):
        state, magnitude = method.step(measured[k], torque[k], speed[k])
        states[k] = state
        magnitudes[k] = magnitude
        detection[k] = method.detection_statistic
        statistic = method.channel_statistics
        if channels is None:
            channels = np.empty((steps, len(statistic)))
        channels[k] = statistic
        candidates.append(method.candidates)
    return MethodTrace(method.name, run,
                       {name: states[:, i] for i, name in enumerate(FAULT_NAMES)},
                       {name: magnitudes[:, i] for i, name in enumerate(FAULT_NAMES)},
                       candidates, detection, channels if channels is not None else np.zeros((0, 0)))
