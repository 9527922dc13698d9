"""The ECU's nominal calibration: physical parameters, observer tuning and noise floor (TOML).

Every field carries its SI unit in its name.  Loading is strict: an unknown key, a wrong type,
a non-finite or out-of-range value raises :class:`~sbwbus.errors.ConfigError` naming the file,
the key and the value.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from sbwbus.errors import ConfigError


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


# per section: field -> (kind, lower bound, strictly greater?)  kinds: "pos", "nonneg", "vec", "neg_vec"
_SECTIONS: dict[str, tuple[type, dict[str, str]]] = {
    "vehicle": (VehicleCalibration, {f.name: "pos" for f in dataclasses.fields(VehicleCalibration)}),
    "steering": (SteeringCalibration, {
        "inertia_kg_m2": "pos", "damping_n_m_s_per_rad": "pos", "ratio": "pos",
        "total_trail_m": "nonneg", "coulomb_friction_n_m": "nonneg", "friction_band_rad_per_s": "pos"}),
    "observer": (ObserverCalibration, {
        "period_s": "pos", "poles_rad_per_s": "neg_vec4", "lyapunov_q": "pos_vec4",
        "injection_gain": "pos", "boundary_layer_factor": "pos"}),
    "noise": (NoiseCalibration, {f.name: "nonneg" for f in dataclasses.fields(NoiseCalibration)}),
}


def default_calibration_path() -> Path:
    """The calibration shipped in the package (``ecu/calibration.toml``)."""
    return Path(str(resources.files("ecu") / "calibration.toml"))


def load_calibration(path: str | Path | None = None) -> EcuCalibration:
    """Load and validate a calibration TOML file (the shipped one when ``path`` is None)."""
    file = Path(path) if path is not None else default_calibration_path()
    source = str(file)
    try:
        with open(file, "rb") as handle:
            document = tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError("calibration file not found", source) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"not valid TOML: {error}", source) from None
    return calibration_from_mapping(document, source)


def calibration_from_mapping(document: dict[str, Any], source: str) -> EcuCalibration:
    """Validate a parsed TOML document into an :class:`EcuCalibration`."""
    unknown = sorted(set(document) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"unknown section [{unknown[0]}]; expected one of {sorted(_SECTIONS)}", source)
    parts = {}
    for section, (klass, kinds) in _SECTIONS.items():
        table = document.get(section)
        if not isinstance(table, dict):
            raise ConfigError(f"missing section [{section}]", source)
        unknown = sorted(set(table) - set(kinds))
        if unknown:
            raise ConfigError(f"unknown key {section}.{unknown[0]} = {table[unknown[0]]!r}", source)
        values = {}
        for key, kind in kinds.items():
            if key not in table:
                raise ConfigError(f"missing key {section}.{key}", source)
            values[key] = _checked(f"{section}.{key}", table[key], kind, source)
        parts[section] = klass(**values)
    return EcuCalibration(source=source, **parts)


def _checked(key: str, value: Any, kind: str, source: str) -> Any:
    if kind.endswith("vec4"):
        if not isinstance(value, list) or len(value) != 4:
            raise ConfigError(f"{key} = {value!r} must be a list of 4 numbers", source)
        items = tuple(_number(key, item, source) for item in value)
        if kind.startswith("neg") and any(item >= 0.0 for item in items):
            raise ConfigError(f"{key} = {value!r} must all be < 0 (stable poles)", source)
        if kind.startswith("pos") and any(item <= 0.0 for item in items):
            raise ConfigError(f"{key} = {value!r} must all be > 0", source)
        return items
    number = _number(key, value, source)
    if kind == "pos" and number <= 0.0:
        raise ConfigError(f"{key} = {value!r} must be > 0", source)
    if kind == "nonneg" and number < 0.0:
        raise ConfigError(f"{key} = {value!r} must be >= 0", source)
    return number


def _number(key: str, value: Any, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} = {value!r} must be a number, not {type(value).__name__}", source)
    if not math.isfinite(value):
        raise ConfigError(f"{key} = {value!r} must be finite", source)
    return float(value)
