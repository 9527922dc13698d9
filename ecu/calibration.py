"""The ECU's nominal calibration: physical parameters, observer tuning and noise floor (TOML).

Every field carries its SI unit in its name.  Loading is strict: an unknown key, a wrong type,
a non-finite or out-of-range value raises :class:`~sbwbus.errors.ConfigError` naming the file,
the key and the value.
"""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path
from typing import Any

from ecu.fdi.parameters import (BankCalibration, DecisionCalibration, EcuCalibration, NoiseCalibration,
                                ObserverCalibration, SpeedGridCalibration, SteeringCalibration,
                                ToleranceCalibration, VehicleCalibration)
from sbwbus.errors import ConfigError
from sbwbus.schema import Table, read_toml, sub_table


#: Per ``[section]``: the dataclass it builds and, per key, the kind of value it holds:
#: ``pos`` (> 0), ``nonneg`` (>= 0), ``frac`` (in (0, 0.5): a fraction of nominal), ``prob``
#: (in (0, 1)), or a vector ``<sign>_vec<N>`` of N numbers each ``pos``, ``nonneg`` or ``neg``
#: (< 0, the stable poles).  Every value is also within its physical range (:data:`_LIMITS`).
_SECTIONS: dict[str, tuple[type, dict[str, str]]] = {
    "vehicle": (VehicleCalibration, {f.name: "pos" for f in dataclasses.fields(VehicleCalibration)}),
    "steering": (SteeringCalibration, {
        "inertia_kg_m2": "pos", "damping_n_m_s_per_rad": "pos", "ratio": "pos",
        "total_trail_m": "nonneg", "coulomb_friction_n_m": "nonneg", "friction_band_rad_per_s": "pos"}),
    "observer": (ObserverCalibration, {
        "period_s": "pos", "poles_rad_per_s": "neg_vec4", "lyapunov_q": "pos_vec4",
        "injection_gain": "pos", "boundary_layer_factor": "pos"}),
    "noise": (NoiseCalibration, {f.name: "nonneg" for f in dataclasses.fields(NoiseCalibration)}),
    "tolerance": (ToleranceCalibration, {f.name: "frac" for f in dataclasses.fields(ToleranceCalibration)}),
    "bank": (BankCalibration, {"state_noise_per_sqrt_s": "pos_vec4", "fault_prior_sigma": "pos_vec4",
                               "fault_walk_per_sqrt_s": "nonneg_vec4", "sensor_drift_prior_sigma": "pos_vec2",
                               "sensor_drift_walk_per_sqrt_s": "nonneg_vec2"}),
    "decision": (DecisionCalibration, {
        "false_alarms_per_hour": "pos", "mis_isolation_probability": "prob", "false_clears_per_hour": "pos",
        "horizon_s": "pos", "separation_window_s": "pos", "minimum_fault": "pos_vec4", "max_coast_s": "nonneg"}),
    "speed_grid": (SpeedGridCalibration, {"min_m_per_s": "pos", "max_m_per_s": "pos", "step_m_per_s": "pos"}),
}


#: Physical range [low, high] of each value (every item of a vector): wide around any real
#: vehicle, so that nothing the core derives from them overflows (a mass of 1e-300 kg or a
#: cornering stiffness of 1e300 N/rad ended in LinAlgError/OverflowError tracebacks).  The
#: period is the observer's own range; noise at most the DBC range of its signal; speeds at
#: most the DBC range of InsSpeed.VehicleSpeed (100 m/s).
_LIMITS: dict[str, tuple[float, float]] = {
    "vehicle.mass_kg": (1.0, 1e5), "vehicle.yaw_inertia_kg_m2": (1e-2, 1e6),
    "vehicle.front_cornering_stiffness_n_per_rad": (10.0, 1e7),
    "vehicle.rear_cornering_stiffness_n_per_rad": (10.0, 1e7),
    "vehicle.cg_to_front_axle_m": (1e-2, 20.0), "vehicle.cg_to_rear_axle_m": (1e-2, 20.0),
    "vehicle.speed_m_per_s": (1.0, 100.0),
    "steering.inertia_kg_m2": (1e-3, 1e4), "steering.damping_n_m_s_per_rad": (1e-3, 1e5),
    "steering.ratio": (1e-3, 1e4), "steering.total_trail_m": (0.0, 1.0),
    "steering.coulomb_friction_n_m": (0.0, 1e3), "steering.friction_band_rad_per_s": (1e-6, 10.0),
    "observer.period_s": (5e-4, 0.05), "observer.poles_rad_per_s": (-1e4, -1e-3),
    "observer.lyapunov_q": (1e-6, 1e6), "observer.injection_gain": (1e-6, 1e6),
    "observer.boundary_layer_factor": (1e-3, 1e3),
    "noise.sideslip_rad": (0.0, 0.6), "noise.yaw_rate_rad_per_s": (0.0, 3.2),
    "noise.steering_angle_rad": (0.0, 0.8), "noise.steering_rate_rad_per_s": (0.0, 16.0),
    **{f"bank.{f.name}": (0.0, 1e3) for f in dataclasses.fields(BankCalibration)},
    "speed_grid.max_m_per_s": (1.0, 100.0),
}


def default_calibration_path() -> Path:
    """The calibration shipped in the package (``ecu/calibration.toml``)."""
    return Path(str(resources.files("ecu") / "calibration.toml"))


def load_calibration(path: str | Path | None = None) -> EcuCalibration:
    """Load and validate a calibration TOML file (the shipped one when ``path`` is None)."""
    file = Path(path) if path is not None else default_calibration_path()
    return calibration_from_mapping(read_toml(file, str(file), "calibration file"), str(file))


#: The bounds of each kind of :data:`_SECTIONS` (keyword arguments of ``Table.number``).
_BOUNDS: dict[str, dict[str, Any]] = {
    "pos": {"minimum": 0.0, "strict": True}, "nonneg": {"minimum": 0.0},
    "neg": {"maximum": 0.0, "maximum_strict": True},
    "frac": {"minimum": 0.0, "strict": True, "maximum": 0.5, "maximum_strict": True},
    "prob": {"minimum": 0.0, "strict": True, "maximum": 1.0, "maximum_strict": True},
}


def calibration_from_mapping(document: dict[str, Any], source: str) -> EcuCalibration:
    """Validate a parsed TOML document into an :class:`EcuCalibration`."""
    top = Table(document, "", source, tuple(_SECTIONS))
    parts = {}
    for section, (klass, kinds) in _SECTIONS.items():
        table = Table(sub_table(top, section, True), f"{section}.", source, tuple(kinds))
        values = {}
        for key, kind in kinds.items():
            values[key] = _checked(table, key, kind)
        parts[section] = klass(**values)
    grid = parts["speed_grid"]
    if not grid.min_m_per_s < grid.max_m_per_s:
        raise ConfigError(f"speed_grid.min_m_per_s = {grid.min_m_per_s!r} must be < speed_grid.max_m_per_s = "
                          f"{grid.max_m_per_s!r}", source)
    if not 1.0 <= grid.min_m_per_s:
        raise ConfigError(f"speed_grid.min_m_per_s = {grid.min_m_per_s!r} must be >= 1 (the bicycle model is "
                          f"singular at 0)", source)
    count = (grid.max_m_per_s - grid.min_m_per_s) / grid.step_m_per_s
    if count > 400:
        raise ConfigError(f"speed_grid.step_m_per_s = {grid.step_m_per_s!r} gives {count:.0f} grid points, "
                          f"more than the limit 400", source)
    return EcuCalibration(source=source, **parts)


def _checked(table: Table, key: str, kind: str) -> float | tuple[float, ...]:
    """One value of ``kind`` (:data:`_SECTIONS`), then its physical range."""
    name = table.prefix + key
    if "_vec" in kind:
        sign, _, length = kind.partition("_vec")
        items = table.numbers(key, length=int(length), **_BOUNDS[sign])
        for item in items:
            _in_range(name, item, table.source, f"{table.table[key]!r}: {item!r}")
        return items
    number = table.number(key, **_BOUNDS[kind])
    _in_range(name, number, table.source, repr(table.table[key]))
    return number


def check_period(period_s: float, source: str) -> float:
    """``period_s`` within the physical range of ``observer.period_s``, before anything is built
    for it (a ``--period`` flag); ConfigError naming ``source`` otherwise."""
    _in_range("observer.period_s", period_s, source, repr(period_s))
    return period_s


def _in_range(key: str, number: float, source: str, shown: str) -> None:
    """The physical range of :data:`_LIMITS` (keys without one: no bound)."""
    low, high = _LIMITS.get(key, (-math.inf, math.inf))
    if not low <= number <= high:
        raise ConfigError(f"{key} = {shown} is outside the physical range [{low:g}, {high:g}]",
                          source)
