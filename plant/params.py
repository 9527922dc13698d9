"""True (plant) parameters of the steer-by-wire test vehicle and their TOML file.

The values are Table 2 of the paper plus what its printed A, B1, B2 imply
(``/work/shared/design/model.md``)::

    I_s = 1 / 0.0654          R_s = 19.73 I_s          r_s = 0.719 I_s
    t_p + t_m = 0.8175 I_s / C_af

The plant integrates the physics with these *true* values; the ECU keeps its own nominal
calibration.  :meth:`PlantParameters.with_model_mismatch` (one fraction, fixed sign pattern)
and :meth:`PlantParameters.with_parameter_mismatch` (one fraction per parameter,
:class:`ParameterMismatch`) move the truth away from nominal.

The TOML file (default ``plant/vehicle.toml``) is flat: one ``key = value`` line per field of
:class:`PlantParameters`.  Keys left out keep the code default; unknown keys, non-numbers,
NaN/inf and out-of-range values raise :class:`~sbwbus.errors.ConfigError` with a one-line
message naming the file, the key and the value.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

from sbwbus.errors import ConfigError
from sbwbus.schema import Table, check_number, read_toml

PACKAGE_DIR = Path(__file__).resolve().parent
DEFAULT_PARAMETERS_PATH = PACKAGE_DIR / "vehicle.toml"

# Physical parameters scaled by with_model_mismatch, with the sign of their change.
MISMATCH_SIGNS: tuple[tuple[str, int], ...] = (
    ("mass_kg", +1),
    ("yaw_inertia_kg_m2", -1),
    ("front_cornering_stiffness_n_per_rad", -1),
    ("rear_cornering_stiffness_n_per_rad", +1),
    ("cg_to_front_axle_m", +1),
    ("cg_to_rear_axle_m", -1),
    ("steering_inertia_kg_m2", +1),
    ("steering_damping_n_m_s_per_rad", -1),
    ("steering_ratio", +1),
    ("total_trail_m", -1),
    ("coulomb_friction_n_m", +1),
)

# Keys of a scenario's [mismatch] table -> the PlantParameters field they scale.
PARAMETER_MISMATCH_FIELDS: Mapping[str, str] = {
    "mass": "mass_kg",
    "yaw_inertia": "yaw_inertia_kg_m2",
    "front_cornering_stiffness": "front_cornering_stiffness_n_per_rad",
    "rear_cornering_stiffness": "rear_cornering_stiffness_n_per_rad",
    "steering_damping": "steering_damping_n_m_s_per_rad",
}
PARAMETER_MISMATCH_LIMIT = 0.5       # every per-parameter fraction is in (-0.5, 0.5)

# Fields that may be zero (everything else must be strictly positive).
NON_NEGATIVE_FIELDS = frozenset({"coulomb_friction_n_m", "sideslip_min_speed_m_per_s"})


def display_path(path: Path | str) -> str:
    """Name a file for messages: shipped files relative to the repository, others as given."""
    resolved = Path(path).resolve()
    if resolved.is_relative_to(PACKAGE_DIR.parent):
        return resolved.relative_to(PACKAGE_DIR.parent).as_posix()
    return str(path)


def check_mismatch_fraction(key: str, value: object, source: str | None) -> float:
    """``value`` as a finite float in (−0.5, 0.5) or a one-line ConfigError naming ``key``."""
    limit = PARAMETER_MISMATCH_LIMIT
    number = check_number(key, value, source, minimum=-limit, strict=True)
    if number >= limit:
        raise ConfigError(f"{key} = {number!r} must be < {limit:g}", source)
    return number


@dataclasses.dataclass(frozen=True, slots=True)
class ParameterMismatch:
    """Per-parameter model mismatch: true p = nominal p · (1 + fraction), any sign.

    One fraction in (−0.5, 0.5) per key of :data:`PARAMETER_MISMATCH_FIELDS` (0 = exact).
    Construction validates every value (ConfigError naming ``mismatch.<key>``).
    """

    mass: float = 0.0
    yaw_inertia: float = 0.0
    front_cornering_stiffness: float = 0.0
    rear_cornering_stiffness: float = 0.0
    steering_damping: float = 0.0

    def __post_init__(self) -> None:
        for name in PARAMETER_MISMATCH_FIELDS:
            value = check_mismatch_fraction(f"mismatch.{name}", getattr(self, name), None)
            object.__setattr__(self, name, value)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, object], source: str | None = None
                     ) -> ParameterMismatch:
        """From ``{name: fraction}`` (missing names = 0); bad name or value -> ConfigError."""
        if isinstance(mapping, ParameterMismatch):
            return mapping
        allowed = tuple(PARAMETER_MISMATCH_FIELDS)
        values = {}
        for key, value in mapping.items():
            if key not in PARAMETER_MISMATCH_FIELDS:
                raise ConfigError(f"unknown key mismatch.{key} = {value!r} "
                                  f"(allowed: {', '.join(allowed)})", source)
            values[key] = check_mismatch_fraction(f"mismatch.{key}", value, source)
        return cls(**values)

    def as_dict(self) -> dict[str, float]:
        """``{name: fraction}`` for every parameter (zeros included)."""
        return {name: getattr(self, name) for name in PARAMETER_MISMATCH_FIELDS}

    @property
    def is_zero(self) -> bool:
        """True when every fraction is 0 (the truth is the nominal vehicle)."""
        return not any(self.as_dict().values())


@dataclasses.dataclass(frozen=True, slots=True)
class PlantParameters:
    """True physical parameters of the SbW vehicle (SI units in every field name).

    Attributes
    ----------
    mass_kg, yaw_inertia_kg_m2:
        m and I_z of the bicycle model, eq. (3).
    front_cornering_stiffness_n_per_rad, rear_cornering_stiffness_n_per_rad:
        C_af and C_ar (per axle, linear tyre region).
    cg_to_front_axle_m, cg_to_rear_axle_m:
        a and b.
    steering_inertia_kg_m2, steering_damping_n_m_s_per_rad, steering_ratio:
        I_s, R_s and r_s of the front-wheel system, eq. (1).
    total_trail_m:
        t_p + t_m of the aligning torque, eq. (4).
    coulomb_friction_n_m, friction_smoothing_rad_per_s:
        F_c of eq. (2) and the band ε of its smooth sign tanh(δ̇/ε).
    *_quantisation_*:
        Resolution of each sensor; the reading is rounded to a multiple of it.
    sideslip_min_speed_m_per_s:
        Below this speed the GPS/INS sideslip estimate is flagged invalid.
    """

    mass_kg: float = 290.0
    yaw_inertia_kg_m2: float = 251.0
    front_cornering_stiffness_n_per_rad: float = 2500.0
    rear_cornering_stiffness_n_per_rad: float = 2500.0
    cg_to_front_axle_m: float = 0.59
    cg_to_rear_axle_m: float = 0.72
    steering_inertia_kg_m2: float = 15.2905
    steering_damping_n_m_s_per_rad: float = 301.68
    steering_ratio: float = 10.9939
    total_trail_m: float = 0.0050
    coulomb_friction_n_m: float = 2.0
    friction_smoothing_rad_per_s: float = 1.0e-3
    sideslip_quantisation_rad: float = 1.0e-4
    yaw_rate_quantisation_rad_per_s: float = 1.0e-4
    steering_angle_quantisation_rad: float = 2.0e-5
    steering_rate_quantisation_rad_per_s: float = 1.0e-4
    sideslip_min_speed_m_per_s: float = 1.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            check_number(field.name, getattr(self, field.name), None, minimum=0.0,
                         strict=field.name not in NON_NEGATIVE_FIELDS)

    def with_model_mismatch(self, fraction: float) -> PlantParameters:
        """Return parameters off these (nominal) ones by ``fraction``.

        Every physical parameter p_i (the 11 of :data:`MISMATCH_SIGNS`) becomes
        ``p_i (1 + s_i fraction)`` with the deterministic sign pattern::

            m +, I_z −, C_af −, C_ar +, a +, b −, I_s +, R_s −, r_s +, t_p+t_m −, F_c +

        It alternates except for the tyre pair, which is swapped so that the stiffness shift
        (C_ar b up, C_af a down) offsets the geometry shift (a up, b down): the understeer term
        C_ar b − C_af a stays positive for any |fraction| < 1, so the true vehicle stays stable
        at every speed while every parameter, the steering pole and the gain are off.  Sensor
        resolutions, the friction band and the sideslip speed limit are not physical and are
        kept.  A negative fraction flips every sign.

        Raises
        ------
        ConfigError
            If ``fraction`` is not finite or ``|fraction| >= 1``.
        """
        fraction = check_number("model_mismatch", fraction, None, minimum=-1.0, strict=True)
        if fraction >= 1.0:
            raise ConfigError(f"model_mismatch = {fraction!r} must be < 1")
        changes = {name: getattr(self, name) * (1.0 + sign * fraction)
                   for name, sign in MISMATCH_SIGNS}
        return dataclasses.replace(self, **changes)

    def with_parameter_mismatch(self, mismatch: Mapping[str, float] | ParameterMismatch
                                ) -> PlantParameters:
        """Return these (nominal) parameters with p_i → p_i (1 + mismatch[i]) per parameter.

        ``mismatch`` is a :class:`ParameterMismatch` or a mapping ``{name: fraction}`` over
        the names of :data:`PARAMETER_MISMATCH_FIELDS` (missing = 0), e.g.
        ``{"mass": 0.05, "front_cornering_stiffness": -0.05}``.  Other parameters are kept.

        Raises
        ------
        ConfigError
            Unknown name (the message lists the allowed ones), a value that is not a finite
            number, or one outside (−0.5, 0.5).
        """
        fractions = ParameterMismatch.from_mapping(mismatch).as_dict()
        changes = {PARAMETER_MISMATCH_FIELDS[name]: getattr(self, PARAMETER_MISMATCH_FIELDS[name])
                   * (1.0 + fraction) for name, fraction in fractions.items() if fraction}
        return dataclasses.replace(self, **changes)


def load_plant_parameters(path: Path | str | None = None) -> PlantParameters:
    """Read :class:`PlantParameters` from a flat TOML file (default ``plant/vehicle.toml``).

    Raises
    ------
    ConfigError
        If the file is missing or not TOML, has an unknown key, a value that is not a number,
        is NaN/inf, or is non-positive (``coulomb_friction_n_m`` and
        ``sideslip_min_speed_m_per_s`` may be 0).  The message is one line, e.g.
        ``plant/vehicle.toml: mass_kg = -290.0 must be > 0``.
    """
    file_path = DEFAULT_PARAMETERS_PATH if path is None else Path(path)
    source = display_path(file_path)
    document = read_toml(file_path, source, "parameter file")
    table = Table(document, "", source, tuple(sorted(f.name for f in dataclasses.fields(PlantParameters))))
    return PlantParameters(**{key: table.number(key, minimum=0.0, strict=key not in NON_NEGATIVE_FIELDS)
                              for key in document})
