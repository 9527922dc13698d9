"""The ECU's nominal calibration as typed values: physical parameters, observer tuning, noise floor.

Every field carries its SI unit in its name.  Pure data: loading and validating the TOML file
is :mod:`ecu.calibration`'s job (the shell); the numerical package only receives these objects.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class VehicleCalibration:
    """Nominal bicycle-model parameters of the vehicle ([vehicle] of the calibration)."""

    mass_kg: float
    yaw_inertia_kg_m2: float
    front_cornering_stiffness_n_per_rad: float
    rear_cornering_stiffness_n_per_rad: float
    cg_to_front_axle_m: float
    cg_to_rear_axle_m: float
    speed_m_per_s: float


@dataclasses.dataclass(frozen=True)
class SteeringCalibration:
    """Nominal front-wheel steering system, eq. (1)-(2) ([steering] of the calibration)."""

    inertia_kg_m2: float
    damping_n_m_s_per_rad: float
    ratio: float
    total_trail_m: float
    coulomb_friction_n_m: float
    friction_band_rad_per_s: float


@dataclasses.dataclass(frozen=True)
class ObserverCalibration:
    """Period and design of the sliding-mode observer ([observer] of the calibration)."""

    period_s: float
    poles_rad_per_s: tuple[float, ...]
    lyapunov_q: tuple[float, ...]
    injection_gain: float
    boundary_layer_factor: float


@dataclasses.dataclass(frozen=True)
class NoiseCalibration:
    """1-sigma measurement noise of the four sensors ([noise] of the calibration)."""

    sideslip_rad: float
    yaw_rate_rad_per_s: float
    steering_angle_rad: float
    steering_rate_rad_per_s: float

    def as_tuple(self) -> tuple[float, float, float, float]:
        """Noise 1-sigma in state order ``[beta, gamma, delta, delta_dot]``."""
        return (self.sideslip_rad, self.yaw_rate_rad_per_s, self.steering_angle_rad,
                self.steering_rate_rad_per_s)


@dataclasses.dataclass(frozen=True)
class ToleranceCalibration:
    """Declared model tolerance: 1-sigma of each parameter's relative deviation from nominal."""

    mass: float
    yaw_inertia: float
    rear_cornering_stiffness: float
    front_cornering_stiffness: float
    steering_damping: float


@dataclasses.dataclass(frozen=True)
class BankCalibration:
    """Process noise and fault priors of the hypothesis filters (see :class:`ecu.fdi.bank.BankTuning`)."""

    state_noise_per_sqrt_s: tuple[float, ...]
    fault_prior_sigma: tuple[float, ...]
    fault_walk_per_sqrt_s: tuple[float, ...]
    sensor_drift_prior_sigma: tuple[float, ...]
    sensor_drift_walk_per_sqrt_s: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class DecisionCalibration:
    """Declared rates and horizons of the sequential test (see :class:`ecu.fdi.decision.DecisionTuning`)."""

    false_alarms_per_hour: float
    mis_isolation_probability: float
    false_clears_per_hour: float
    horizon_s: float
    separation_window_s: float
    minimum_fault: tuple[float, ...]
    max_coast_s: float


@dataclasses.dataclass(frozen=True)
class SpeedGridCalibration:
    """Speeds [m/s] at which models, sensitivities and observer gains are precomputed."""

    min_m_per_s: float
    max_m_per_s: float
    step_m_per_s: float


@dataclasses.dataclass(frozen=True)
class EcuCalibration:
    """The whole calibration; ``source`` names the file it came from."""

    vehicle: VehicleCalibration
    steering: SteeringCalibration
    observer: ObserverCalibration
    noise: NoiseCalibration
    tolerance: ToleranceCalibration
    bank: BankCalibration
    decision: DecisionCalibration
    speed_grid: SpeedGridCalibration
    source: str = "<defaults>"

    def bank_tuning(self):
        """The :class:`~ecu.fdi.bank.BankTuning` of this calibration."""
        from ecu.fdi.bank import BankTuning
        t = self.tolerance
        return BankTuning(
            measurement_sigma=self.noise.as_tuple(),
            state_noise_per_sqrt_s=tuple(self.bank.state_noise_per_sqrt_s),
            tolerance=(t.mass, t.yaw_inertia, t.rear_cornering_stiffness, t.front_cornering_stiffness,
                       t.steering_damping),
            fault_prior_sigma=tuple(self.bank.fault_prior_sigma),
            fault_walk_per_sqrt_s=tuple(self.bank.fault_walk_per_sqrt_s),
            sensor_drift_prior_sigma=tuple(self.bank.sensor_drift_prior_sigma),
            sensor_drift_walk_per_sqrt_s=tuple(self.bank.sensor_drift_walk_per_sqrt_s))

    def decision_tuning(self):
        """The :class:`~ecu.fdi.decision.DecisionTuning` of this calibration."""
        from ecu.fdi.decision import DecisionTuning
        d = self.decision
        return DecisionTuning(d.false_alarms_per_hour, d.mis_isolation_probability, d.false_clears_per_hour,
                              d.horizon_s, d.separation_window_s, tuple(d.minimum_fault), d.max_coast_s)

    def with_period(self, period_s: float) -> "EcuCalibration":
        """Return a copy with another observer period [s]."""
        return dataclasses.replace(self, observer=dataclasses.replace(self.observer, period_s=period_s))
