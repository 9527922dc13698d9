"""Closed loop: a yaw-rate controller steers the plant, fed by the raw reading or the virtual sensor.

The fault-tolerant use of ``EcuVirtualSensors``: a proportional yaw-rate controller sets the
actuator torque every ECU period from the yaw-rate reference ``r(t)`` and a feedback signal,

    τ_s = clip(K (r − γ_fb), ±64 N m)        K = :data:`GAIN_N_M_S_PER_RAD`

with ``γ_fb`` either the yaw-rate sensor's reading (``measured``) or the ECU's corrected yaw rate
(``virtual``; while it is qualified not available the last available value is held).  The
plant (:class:`plant.simulator.PlantSimulator` with that torque instead of the scenario's
excitation) and the ECU core run in lockstep, one period apart like on the bus (the torque set
at period k acts over [k, k + 1]).  A yaw-rate sensor fault makes the raw loop track the faulty
reading (the true yaw rate is off by the fault); the virtual loop keeps the true yaw rate on the
reference as without the fault.

``python -m sbwsim.closedloop [--seeds N]`` prints, per sensor-fault scenario and feedback, the
rms and the mean of the true tracking error r − γ over the fault window, next to the same run
without the fault.
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import dataclasses
import math

import numpy as np

from ecu.calibration import EcuCalibration, load_calibration
from ecu.fdi.core import EcuCore, EcuInputs
from ecu.fdi.virtual import Qualifier
from plant.scenario import Scenario, load_scenario
from plant.simulator import PlantSimulator
from sbwbus.shell import OneLineArgumentParser, positive_int, run_main

#: Proportional gain [N m per rad/s]: a loop of ~1.7 rad/s on the SbW vehicle at 7 m/s (τ → δ is
#: nearly an integrator through R_s; 200 already oscillates with the 10 ms period's delay).
GAIN_N_M_S_PER_RAD = 100.0
#: The actuator command's range: SasTorque.SteerTorqueCmd in the DBC [N m].
MAX_TORQUE_N_M = 64.0
FEEDBACKS = ("measured", "virtual")
#: The yaw-rate sensor fault scenarios the study runs.
SCENARIOS = ("yaw-rate-step", "yaw-rate-ramp")
PROG = "python -m sbwsim.closedloop"


def reference_rad_per_s(t: float) -> float:
    """The yaw-rate reference r(t): 0.1 rad/s reached in 1 s, plus 0.05 rad/s at 0.2 Hz."""
    return 0.1 * min(t, 1.0) + 0.05 * math.sin(2.0 * math.pi * 0.2 * t)


@dataclasses.dataclass(frozen=True)
class ClosedLoopRun:
    """One closed-loop run, one row per ECU period (SI units)."""

    scenario: Scenario
    feedback: str
    time_s: np.ndarray
    reference_rad_per_s: np.ndarray
    true_yaw_rate_rad_per_s: np.ndarray
    feedback_rad_per_s: np.ndarray
    torque_n_m: np.ndarray
    qualifier: np.ndarray

    def tracking_error(self, start_s: float, end_s: float) -> tuple[float, float]:
        """(rms, mean) of r − γ_true over [start_s, end_s) [rad/s]."""
        window = (self.time_s >= start_s) & (self.time_s < end_s)
        error = self.reference_rad_per_s[window] - self.true_yaw_rate_rad_per_s[window]
        return float(np.sqrt(np.mean(error ** 2))), float(np.mean(error))


def run_closed_loop(scenario: Scenario | str, feedback: str, period_s: float = 0.01,
                    calibration: EcuCalibration | None = None, seed: int | None = None) -> ClosedLoopRun:
    """Run ``scenario``'s vehicle, noise and faults under the yaw-rate controller.

    Parameters
    ----------
    scenario:
        A scenario or a shipped name / path; its excitation is replaced by the controller.
    feedback:
        ``"measured"`` (the reading) or ``"virtual"`` (the ECU's corrected yaw rate).
    period_s:
        ECU and controller period [s].
    calibration:
        The ECU's (default: the shipped one).
    seed:
        Overrides the scenario's seed.
    """
    if feedback not in FEEDBACKS:
        raise ValueError(f"feedback = {feedback!r} must be one of {FEEDBACKS}")
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=seed)
    command = [0.0]
    plant = PlantSimulator(scenario, compiled=False, torque=lambda _t: command[0])
    core = EcuCore((calibration or load_calibration()).with_period(period_s))
    steps = int(round(scenario.duration_s / period_s))
    rows = np.empty((steps, 6))
    held = 0.0
    for k in range(steps):
        t = k * period_s
        sample = plant.step_to(t)
        out = core.step(EcuInputs(
            sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
            sample.measured_steering_angle_rad, sample.measured_steering_rate_rad_per_s,
            sample.torque_command_n_m, sample.speed_m_per_s, valid=sample.sideslip_valid))
        qualifier = out.virtual.yaw_rate_qualifier
        if feedback == "measured":
            held = sample.measured_yaw_rate_rad_per_s
        elif qualifier != Qualifier.NOT_AVAILABLE:
            held = out.virtual.yaw_rate_rad_per_s
        reference = reference_rad_per_s(t)
        command[0] = max(-MAX_TORQUE_N_M, min(MAX_TORQUE_N_M, GAIN_N_M_S_PER_RAD * (reference - held)))
        rows[k] = (t, reference, sample.yaw_rate_rad_per_s, held, command[0], int(qualifier))
    return ClosedLoopRun(scenario, feedback, rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4],
                         rows[:, 5].astype(np.int8))


def study(names: tuple[str, ...] = SCENARIOS, seeds: int = 5, period_s: float = 0.01) -> list[dict]:
    """Per scenario: the median over seeds 1..N of the tracking error over the fault window,
    for each feedback and for the same run without its fault (the baseline)."""
    rows = []
    for name in names:
        scenario = load_scenario(name)
        (fault,) = scenario.faults
        cases = {"no fault": (dataclasses.replace(scenario, faults=()), "measured"),
                 **{feedback: (scenario, feedback) for feedback in FEEDBACKS}}
        for label, (case, feedback) in cases.items():
            errors = [run_closed_loop(case, feedback, period_s, seed=seed).tracking_error(fault.start_s, fault.end_s)
                      for seed in range(1, seeds + 1)]
            rows.append({"scenario": name, "case": label, "runs": seeds,
                         "window_s": [fault.start_s, fault.end_s],
                         "rms_rad_per_s": float(np.median([e[0] for e in errors])),
                         "mean_rad_per_s": float(np.median([e[1] for e in errors]))})
    return rows


def format_study(rows: list[dict]) -> str:
    """Fixed-width table of :func:`study` rows."""
    lines = [f"{'scenario':<16}{'feedback':<11}{'runs':>5}{'rms r-gamma':>13}{'mean r-gamma':>14}"]
    for row in rows:
        lines.append(f"{row['scenario']:<16}{row['case']:<11}{row['runs']:>5}"
                     f"{row['rms_rad_per_s']:>13.4f}{row['mean_rad_per_s']:>14.4f}")
    return "\n".join(lines)


def build_parser() -> OneLineArgumentParser:
    """Return the ``python -m sbwsim.closedloop`` argument parser."""
    parser = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=positive_int, default=5, metavar="N", help="seeds 1..N (default 5)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """``python -m sbwsim.closedloop [--seeds N]``: print the study."""
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    print(f"yaw-rate controller K = {GAIN_N_M_S_PER_RAD:g} N m s/rad, 10 ms; true tracking error r - gamma "
          f"[rad/s] over the fault window, median over seeds 1..{args.seeds}:")
    print(format_study(study(seeds=args.seeds)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
