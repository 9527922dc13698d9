"""Plant simulator: the true vehicle of a scenario, sampled on demand.

The truth is integrated on a fixed internal grid t_k = k · dt_internal (≤ 1 ms) with the
actuator torque, the multiplicative faults and the speed V(t) (:meth:`Scenario.speed_at`)
zero-order held over each internal step::

    x_{k+1} = RK4(x_k; τ_s(t_k), ΔC_af(t_k), ΔR_s(t_k), V(t_k))   plant.dynamics.step
    ΔC_af(t) = f_C(t) · C_af,nom        ΔR_s(t) = f_R(t) · R_s,nom   (fractions of nominal)

so the truth does not depend on how often it is sampled.  A sample at a time between grid
points is integrated from the last grid point without moving the grid.  Measurements are drawn
per sample (:class:`plant.sensors.SensorModel`), so the noise stream depends on the seed and the
sequence of sample calls only.  Pure: no I/O, no clock, no global random state.

By default the internal steps between two samples run as one compiled call
(:func:`plant.kernel.advance_period`, numba, imported on the first compiled simulator so that
importing this module stays cheap); ``compiled=False`` runs the pure-python path above
(:func:`plant.dynamics.step` per internal step), the kernel's oracle.  Both evaluate the same
inputs at the same instants; the sensor noise is drawn here in either case.

``torque=`` replaces the scenario's excitation by a function of time the caller controls (a
closed-loop controller sets the command it holds for the next period; pure-python path only).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from plant.dynamics import State, step
from plant.faults import FaultSchedule
from plant.params import PlantParameters, load_plant_parameters
from plant.scenario import Scenario, load_scenario
from plant.sensors import SensorModel
from sbwbus.errors import ConfigError

MAX_INTERNAL_STEP_S = 1.0e-3


@dataclasses.dataclass(frozen=True, slots=True)
class PlantSample:
    """Truth, measurements and injected faults at one sample time (SI units)."""

    time_s: float
    torque_command_n_m: float
    speed_m_per_s: float
    sideslip_rad: float
    yaw_rate_rad_per_s: float
    steering_angle_rad: float
    steering_rate_rad_per_s: float
    measured_sideslip_rad: float
    measured_yaw_rate_rad_per_s: float
    measured_steering_angle_rad: float
    measured_steering_rate_rad_per_s: float
    sideslip_valid: bool
    yaw_rate_sensor_fault_rad_per_s: float
    steering_angle_sensor_fault_rad: float
    cornering_stiffness_delta_n_per_rad: float
    damping_delta_n_m_s_per_rad: float


PLANT_SAMPLE_FIELDS = tuple(field.name for field in dataclasses.fields(PlantSample))


class PlantSimulator:
    """The true SbW vehicle driven by a scenario.

    Parameters
    ----------
    scenario : Scenario or str or Path
        The scenario, or a shipped name / path for :func:`plant.scenario.load_scenario`.
    params : PlantParameters, optional
        Nominal plant parameters (default: ``plant/vehicle.toml``).  The truth integrated is
        ``params.with_model_mismatch(scenario.model_mismatch)
        .with_parameter_mismatch(scenario.mismatch)`` (at most one of them is not zero);
        fault fractions are of ``params`` (before mismatch) and add on top of the mismatched
        truth, so the reported fault truth (ΔC_af [N/rad], ΔR_s [N m s/rad]) does not depend
        on the mismatch.
    dt_internal_s : float
        Internal integration grid, 0 < dt ≤ 1 ms.
    compiled : bool
        Integrate with the compiled kernel (default) or the pure-python oracle.
    torque : callable, optional
        τ_s(t) [N m] instead of the scenario's excitation (needs ``compiled=False``: the
        kernel reads the excitation from its tables).

    Raises
    ------
    ConfigError
        Bad ``dt_internal_s``, ``torque`` with ``compiled=True`` (or a bad scenario name/file).
    """

    def __init__(self, scenario: Scenario | str | Path, params: PlantParameters | None = None,
                 dt_internal_s: float = MAX_INTERNAL_STEP_S, compiled: bool = True,
                 torque: Callable[[float], float] | None = None) -> None:
        if not isinstance(scenario, Scenario):
            scenario = load_scenario(scenario)
        if isinstance(dt_internal_s, bool) or not isinstance(dt_internal_s, (int, float)) \
                or not 0.0 < dt_internal_s <= MAX_INTERNAL_STEP_S:
            raise ConfigError(f"dt_internal_s = {dt_internal_s!r} must be in (0, 0.001] s",
                              "PlantSimulator")
        self.scenario = scenario
        self.nominal_params = load_plant_parameters() if params is None else params
        true_params = (self.nominal_params.with_model_mismatch(scenario.model_mismatch)
                       if scenario.model_mismatch else self.nominal_params)
        self.true_params = (true_params if scenario.mismatch.is_zero
                            else true_params.with_parameter_mismatch(scenario.mismatch))
        self.dt_internal_s = float(dt_internal_s)
        self._speed_at = scenario.speed_at
        if torque is not None and compiled:
            raise ConfigError("an external torque needs compiled=False (the kernel reads the "
                              "scenario's excitation)", "PlantSimulator")
        self._torque = torque or scenario.excitation.torque_function(scenario.seed)
        self._faults = FaultSchedule(scenario.faults, scenario.seed)
        self._sensors = SensorModel(scenario.noise, self.true_params, scenario.seed)
        self._caf_nominal = self.nominal_params.front_cornering_stiffness_n_per_rad
        self._rs_nominal = self.nominal_params.steering_damping_n_m_s_per_rad
        self._min_speed = self.true_params.sideslip_min_speed_m_per_s
        self.compiled = bool(compiled)
        if self.compiled:
            from plant.kernel import OUT_SIZE, advance_period    # numba: only when compiled
            from plant.kernel_tables import kernel_tables
            self._advance = advance_period
            self._tables = kernel_tables(scenario, self.true_params, self.nominal_params,
                                         self._faults)
            self._grid = np.zeros(4)                      # x at the last grid point
            self._out = np.zeros(OUT_SIZE)                # x(t), τ_s, V, f_C, f_R, f_γ, f_δ
        self.reset()

    def reset(self) -> None:
        """Back to t = 0 at rest (x = 0) with the noise stream restarted from the seed."""
        self._x: State = (0.0, 0.0, 0.0, 0.0)
        if self.compiled:
            self._grid[:] = 0.0
        self._k = 0
        self._last_time_s = 0.0
        self._sensors.reset()

    @property
    def state(self) -> State:
        """True state (β, γ, δ, δ̇) at the last internal grid point."""
        return tuple(self._grid.tolist()) if self.compiled else self._x

    @property
    def grid_time_s(self) -> float:
        """Time [s] of the last internal grid point reached."""
        return self._k * self.dt_internal_s

    def _inputs(self, t: float) -> tuple[float, float, float]:
        """(τ_s [N m], ΔC_af [N/rad], ΔR_s [N m s/rad]) applied from ``t``."""
        caf_fraction, rs_fraction = self._faults.multiplicative(t)
        return (self._torque(t), caf_fraction * self._caf_nominal,
                rs_fraction * self._rs_nominal)

    def step_to(self, t: float) -> PlantSample:
        """Advance the truth to time ``t`` [s] (≥ the previous call's) and sample it.

        Raises
        ------
        ValueError
            If ``t`` is not finite or goes back in time.
        """
        if not math.isfinite(t) or t < self._last_time_s:
            raise ValueError(f"t = {t!r} must be finite and >= {self._last_time_s!r}")
        self._last_time_s = t
        target = math.floor(t / self.dt_internal_s + 1.0e-9)
        if self.compiled:
            x, torque, speed, caf_fraction, rs_fraction, yaw_fault, angle_fault = \
                self._compiled_period(target, t)
        else:
            x = self._oracle_period(target, t)
            torque, speed = self._torque(t), self._speed_at(t)
            caf_fraction, rs_fraction = self._faults.multiplicative(t)
            yaw_fault, angle_fault = self._faults.sensor(t)
        measured = self._sensors.measure(x, yaw_fault, angle_fault)
        return PlantSample(
            time_s=t, torque_command_n_m=torque, speed_m_per_s=speed,
            sideslip_rad=x[0], yaw_rate_rad_per_s=x[1], steering_angle_rad=x[2],
            steering_rate_rad_per_s=x[3],
            measured_sideslip_rad=measured[0], measured_yaw_rate_rad_per_s=measured[1],
            measured_steering_angle_rad=measured[2],
            measured_steering_rate_rad_per_s=measured[3],
            sideslip_valid=speed >= self._min_speed,
            yaw_rate_sensor_fault_rad_per_s=yaw_fault,
            steering_angle_sensor_fault_rad=angle_fault,
            cornering_stiffness_delta_n_per_rad=caf_fraction * self._caf_nominal,
            damping_delta_n_m_s_per_rad=rs_fraction * self._rs_nominal)

    def _oracle_period(self, target: int, t: float) -> State:
        """Pure python: x_{k+1} = step(x_k, u(t_k), dt, V(t_k)) up to ``target``, then to ``t``."""
        dt, params, speed_at = self.dt_internal_s, self.true_params, self._speed_at
        x, k = self._x, self._k
        while k < target:
            x = step(x, self._inputs(k * dt), dt, params, speed_at(k * dt))
            k += 1
        self._x, self._k = x, k
        remainder = t - k * dt
        if remainder > 1.0e-9 * dt:
            x = step(x, self._inputs(k * dt), remainder, params, speed_at(k * dt))
        return x

    def _compiled_period(self, target: int, t: float) -> tuple:
        """The same period in one kernel call: (x(t), τ_s, V, f_C, f_R, f_γ, f_δ at ``t``)."""
        tables = self._tables
        self._advance(self._grid, self._out, self._k, target, self.dt_internal_s, float(t),
                      tables.plant, tables.torque_kind, tables.torque, tables.speed,
                      tables.faults, tables.levels)
        self._k = max(self._k, target)
        b, g, d, w, torque, speed, caf, rs, yaw, angle = self._out.tolist()
        return (b, g, d, w), torque, speed, caf, rs, yaw, angle

    def run(self, sample_period_s: float, duration_s: float | None = None
            ) -> dict[str, np.ndarray]:
        """Reset, then sample every ``sample_period_s`` on [0, duration] (default: scenario's).

        Returns
        -------
        dict of str to numpy.ndarray
            One array per :class:`PlantSample` field (``sideslip_valid`` as bool).
        """
        if not sample_period_s > 0.0:
            raise ValueError(f"sample_period_s = {sample_period_s!r} must be > 0")
        duration = self.scenario.duration_s if duration_s is None else duration_s
        count = math.floor(duration / sample_period_s + 1.0e-9) + 1
        self.reset()
        rows = []
        for i in range(count):
            sample = self.step_to(i * sample_period_s)
            rows.append([getattr(sample, name) for name in PLANT_SAMPLE_FIELDS])
        columns = list(zip(*rows))
        return {name: np.asarray(column, dtype=bool if name == "sideslip_valid" else float)
                for name, column in zip(PLANT_SAMPLE_FIELDS, columns)}
