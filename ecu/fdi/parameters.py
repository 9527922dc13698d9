"""The ECU's nominal calibration as typed values: physical parameters, observer tuning, noise floor.

Every field carries its SI unit in its name.  Pure data: loading and validating the TOML file
is :mod:`ecu.calibration`'s job (the shell); the numerical package only receives these objects.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class VehicleCalibration:
    mass_kg: float
    yaw_inertia_kg_m2: float
    front_cornering_stiffness_n_per_rad: float
    rear_cornering_stiffness_n_per_rad: float
    cg_to_front_axle_m: float
    cg_to_rear_axle_m: float
    speed_m_per_s: float


@dataclasses.dataclass(frozen=True)
class SteeringCalibration:
    inertia_kg_m2: float
    damping_n_m_s_per_rad: float
    ratio: float
    total_trail_m: float
    coulomb_friction_n_m: float
    friction_band_rad_per_s: float


@dataclasses.dataclass(frozen=True)
class ObserverCalibration:
    period_s: float
    poles_rad_per_s: tuple[float, ...]
    lyapunov_q: tuple[float, ...]
    injection_gain: float
    boundary_layer_factor: float


@dataclasses.dataclass(frozen=True)
class NoiseCalibration:
    sideslip_rad: float
    yaw_rate_rad_per_s: float
    steering_angle_rad: float
    steering_rate_rad_per_s: float

    def as_tuple(self) -> tuple[float, float, float, float]:
        """Noise 1-sigma in state order ``[beta, gamma, delta, delta_dot]``."""
        return (self.sideslip_rad, self.yaw_rate_rad_per_s, self.steering_angle_rad,
                self.steering_rate_rad_per_s)


@dataclasses.dataclass(frozen=True)
class EcuCalibration:
    """The whole calibration; ``source`` names the file it came from."""

    vehicle: VehicleCalibration
    steering: SteeringCalibration
    observer: ObserverCalibration
    noise: NoiseCalibration
    source: str = "<defaults>"

    def with_period(self, period_s: float) -> "EcuCalibration":
        """Return a copy with another observer period [s]."""
        return dataclasses.replace(self, observer=dataclasses.replace(self.observer, period_s=period_s))
