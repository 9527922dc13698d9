"""Scenarios: a TOML file per test drive (excitation, noise, faults), strictly validated.

Schema (keys of the tables: :mod:`plant.excitation`, :mod:`plant.faults`)::

    name = "paper-fig8"          # required, non-empty
    description = "..."          # optional
    duration = 14.0              # s, > 0, required
    speed = 7.0                  # m/s, > 0, required; or a profile (plant.speed):
                                 #   speed = { times = [0.0, 6.0, 12.0], values = [5.0, 5.0, 15.0] }
    seed = 1                     # int ≥ 0, optional (default 0)
    model_mismatch = 0.0         # optional, in (-1, 1): see PlantParameters.with_model_mismatch
    [mismatch]                   # optional, instead of model_mismatch: true = nominal (1 + value)
                                 #   mass, yaw_inertia, front_cornering_stiffness,
                                 #   rear_cornering_stiffness, steering_damping: each in (-0.5, 0.5)
    [excitation]                 # required
    [noise]                      # optional: sideslip, yaw_rate, steering_angle, steering_rate
                                 #           (1-sigma, SI, ≥ 0, missing = 0); omit = noise-free
    [[fault]]                    # zero or more

Every problem (unknown key at any level, wrong type, NaN/inf, out of range or past a physical limit of
:mod:`plant.limits`, unknown kind, target or shape, missing required key, start ≥ end) is a
:class:`~sbwbus.errors.ConfigError` with one line naming the file, the key and the value, e.g.
``plant/scenarios/x.toml: fault[0].start = 10.0 must be < fault[0].end = 4.0``.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from pathlib import Path

from plant.excitation import RANDOM_COMPONENTS, ExcitationSpec, parse_excitation
from plant.faults import FAULT_SHAPES, FAULT_TARGETS, MULTIPLICATIVE_TARGETS, SHAPE_KEYS, FaultSpec
from plant.limits import check_scenario
from plant.params import MISMATCH_SIGNS, PACKAGE_DIR, ParameterMismatch, check_mismatch_fraction, display_path
from plant.sensors import SensorNoise
from plant.speed import SpeedProfile, parse_speed
from sbwbus.errors import ConfigError
from sbwbus.schema import MISSING, Table, check_number, read_toml, sub_table

SCENARIO_DIR = PACKAGE_DIR / "scenarios"
_TOP_KEYS = ("name", "description", "duration", "speed", "seed", "model_mismatch", "mismatch",
             "excitation", "noise", "fault")
_NOISE_KEYS = ("sideslip", "yaw_rate", "steering_angle", "steering_rate")
_FAULT_COMMON_KEYS = ("target", "shape", "start", "end")
_MISMATCH_SIGN = dict(MISMATCH_SIGNS)
_NOMINAL_FIELD = {"cornering_stiffness": "front_cornering_stiffness_n_per_rad",
                  "damping": "steering_damping_n_m_s_per_rad"}
_MISMATCH_KEY = {"cornering_stiffness": "front_cornering_stiffness", "damping": "steering_damping"}
#: The parameters :func:`sign_patterns` varies, in the order of its sign tuples.
SIGN_PATTERN_PARAMETERS = ("mass", "yaw_inertia", "front_cornering_stiffness",
                           "rear_cornering_stiffness")


@dataclasses.dataclass(frozen=True, slots=True)
class Scenario:
    """A validated scenario; ``source`` is the file it came from (for messages).

    ``model_mismatch`` (one fraction, fixed sign pattern) and ``mismatch`` (per parameter)
    are the two ways of moving the true vehicle off nominal; at most one is non-zero.
    ``speed_m_per_s`` is the initial speed; with a ``speed_profile`` it is the profile's first
    value and :meth:`speed_at` gives V(t).
    """

    name: str
    description: str
    duration_s: float
    speed_m_per_s: float
    seed: int
    excitation: ExcitationSpec
    noise: SensorNoise = SensorNoise()
    faults: tuple[FaultSpec, ...] = ()
    model_mismatch: float = 0.0
    mismatch: ParameterMismatch = ParameterMismatch()
    speed_profile: SpeedProfile | None = None
    source: str = "<scenario>"

    def __post_init__(self) -> None:
        if not isinstance(self.mismatch, ParameterMismatch):   # a {name: fraction} mapping
            object.__setattr__(self, "mismatch",
                               ParameterMismatch.from_mapping(self.mismatch, self.source))
        if self.model_mismatch and not self.mismatch.is_zero:
            raise ConfigError(f"model_mismatch = {self.model_mismatch!r} and mismatch = "
                              f"{self.mismatch.as_dict()!r} are both set: use one", self.source)
        if self.speed_profile is not None \
                and self.speed_m_per_s != self.speed_profile.initial_m_per_s:
            raise ConfigError(f"speed_m_per_s = {self.speed_m_per_s!r} must be the profile's "
                              f"initial speed {self.speed_profile.initial_m_per_s!r} (replace "
                              f"both, or set speed_profile=None)", self.source)
        check_scenario(self, RANDOM_COMPONENTS)          # the physical limits (plant.limits)

    def speed_at(self, t: float) -> float:
        """Longitudinal speed V(t) [m/s] at scenario time ``t`` [s]."""
        if self.speed_profile is None:
            return self.speed_m_per_s
        return self.speed_profile.at(t)


def _noise(table: dict | None, source: str) -> SensorNoise:
    if table is None:
        return SensorNoise()
    t = Table(table, "noise.", source, _NOISE_KEYS)
    return SensorNoise(*(t.number(key, default=0.0, minimum=0.0) for key in _NOISE_KEYS))


def _fault(table: object, index: int, source: str) -> FaultSpec:
    prefix = f"fault[{index}]."
    if not isinstance(table, dict):
        raise ConfigError(f"fault[{index}] = {table!r} must be a table [[fault]]", source)
    shape = Table(table, prefix, source, _FAULT_COMMON_KEYS + tuple(
        sorted({k for keys in SHAPE_KEYS.values() for k in keys}))).text("shape",
                                                                         choices=FAULT_SHAPES)
    t = Table(table, prefix, source, _FAULT_COMMON_KEYS + SHAPE_KEYS[shape])
    target = t.text("target", choices=FAULT_TARGETS)
    start, end = t.number("start", minimum=0.0), t.number("end", minimum=0.0)
    if start >= end:
        raise t.fail("start", f"must be < {prefix}end = {end!r}")
    extra = {}
    if "amplitude" in SHAPE_KEYS[shape]:
        extra["amplitude"] = t.number("amplitude")
    if "period" in SHAPE_KEYS[shape]:
        extra["period_s"] = t.number("period", minimum=0.0, strict=True)
    if shape == "random":
        extra.update(hold_s=t.number("hold", minimum=0.0, strict=True),
                     low=t.number("low"), high=t.number("high"))
        if extra["low"] > extra["high"]:
            raise t.fail("low", f"must be <= {prefix}high = {extra['high']!r}")
    return FaultSpec(target=target, shape=shape, start_s=start, end_s=end, **extra)


def _mismatch(top: Table, legacy: float) -> ParameterMismatch:
    table = sub_table(top, "mismatch", False)
    if table is None:
        return ParameterMismatch()
    if "model_mismatch" in top.table:
        raise ConfigError(f"mismatch = {table!r} and model_mismatch = {legacy!r} are both given: "
                          f"use one ([mismatch] per parameter, or the legacy model_mismatch)",
                          top.source)
    return ParameterMismatch.from_mapping(table, top.source)


def _check_positive_parameters(faults: tuple[FaultSpec, ...], mismatch: float,
                               per_parameter: ParameterMismatch, source: str) -> None:
    """C_af + ΔC_af and R_s + ΔR_s must stay > 0.

    True value = nominal (1 + s · model_mismatch + mismatch[p]) + Σ faults · nominal.
    """
    for target in MULTIPLICATIVE_TARGETS:
        floor = (1.0 + _MISMATCH_SIGN[_NOMINAL_FIELD[target]] * mismatch
                 + getattr(per_parameter, _MISMATCH_KEY[target]))
        for index, fault in enumerate(faults):
            if fault.target == target:
                floor += fault.minimum()
                if floor <= 0.0:
                    key = "low" if fault.shape == "random" else "amplitude"
                    value = fault.low if fault.shape == "random" else fault.amplitude
                    raise ConfigError(f"fault[{index}].{key} = {value!r} would make the true "
                                      f"{target} non-positive (total fraction {floor - 1.0:.3g}"
                                      f" of nominal must be > -1)", source)


def parse_scenario(table: dict, source: str) -> Scenario:
    """Validate a parsed scenario TOML ``table`` read from ``source`` (name used in messages)."""
    top = Table(table, "", source, _TOP_KEYS)
    name = top.text("name")
    if not name.strip():
        raise top.fail("name", "must not be empty")
    seed = top.integer("seed", default=0)
    mismatch = top.number("model_mismatch", default=0.0, minimum=-1.0, strict=True)
    if mismatch >= 1.0:
        raise top.fail("model_mismatch", "must be < 1")
    fault_list = top.raw("fault", False)
    fault_list = [] if fault_list is MISSING else fault_list
    if not isinstance(fault_list, list):
        raise ConfigError(f"fault = {fault_list!r} must be an array of tables [[fault]]", source)
    faults = tuple(_fault(item, i, source) for i, item in enumerate(fault_list))
    per_parameter = _mismatch(top, mismatch)
    _check_positive_parameters(faults, mismatch, per_parameter, source)
    speed, profile = parse_speed(top.raw("speed", True), source)
    return Scenario(
        name=name, description=top.text("description", default=""),
        duration_s=top.number("duration", minimum=0.0, strict=True),
        speed_m_per_s=speed, speed_profile=profile,
        seed=seed, excitation=parse_excitation(sub_table(top, "excitation", True), source),
        noise=_noise(sub_table(top, "noise", False), source), faults=faults,
        model_mismatch=mismatch, mismatch=per_parameter, source=source)


def list_scenarios() -> tuple[str, ...]:
    """Names of the shipped scenarios (``plant/scenarios/*.toml``), sorted."""
    return tuple(sorted(path.stem for path in SCENARIO_DIR.glob("*.toml")))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a shipped scenario by name (e.g. ``"paper-fig8"``) or any scenario file by path.

    A :class:`~pathlib.Path`, or a string containing a path separator or ending in ``.toml``,
    is a path; any other string is a shipped name.

    Raises
    ------
    ConfigError
        Unknown name, unreadable file, invalid TOML or any schema violation (one line).
    """
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or "/" in text or "\\" in text or text.endswith(".toml"):
        path = Path(name_or_path)
    else:
        path = SCENARIO_DIR / f"{text}.toml"
        if not path.is_file():
            raise ConfigError(f"unknown scenario {text!r} (shipped: "
                              f"{', '.join(list_scenarios())})", display_path(SCENARIO_DIR))
    source = display_path(path)
    return parse_scenario(read_toml(path, source, "scenario file"), source)


def sign_patterns(fraction: float) -> tuple[dict[str, float], ...]:
    """The 16 mismatch mappings ±``fraction`` on :data:`SIGN_PATTERN_PARAMETERS`.

    In ``itertools.product((+1, -1), repeat=4)`` order: the first is all ``+fraction``, the
    last all ``-fraction``; each is a fresh ``{name: ±fraction}`` dict for
    :func:`scenario_with` (``mismatch=``) or :meth:`PlantParameters.with_parameter_mismatch`.

    Raises
    ------
    ConfigError
        ``fraction`` not a finite number in (−0.5, 0.5).
    """
    value = check_mismatch_fraction("fraction", fraction, "sign_patterns")
    return tuple({name: sign * value for name, sign in zip(SIGN_PATTERN_PARAMETERS, signs)}
                 for signs in itertools.product((1, -1), repeat=len(SIGN_PATTERN_PARAMETERS)))


def scenario_with(base: Scenario, *, speed: float | SpeedProfile | Mapping | None = None,
                  mismatch: Mapping[str, float] | ParameterMismatch | None = None,
                  duration: float | None = None, seed: int | None = None,
                  name: str | None = None) -> Scenario:
    """A copy of ``base`` with overrides, validated like a scenario file.

    Parameters
    ----------
    base : Scenario
        The scenario to copy (unchanged).
    speed : float or SpeedProfile or mapping, optional
        A constant speed [m/s] > 0 (drops any profile), a :class:`~plant.speed.SpeedProfile`
        or ``{"times": [...], "values": [...]}`` as in a file.
    mismatch : mapping or ParameterMismatch, optional
        Replaces ``base.mismatch`` (missing names = 0), e.g. one of :func:`sign_patterns`.
    duration : float, optional
        Seconds, > 0.
    seed : int, optional
        ≥ 0: sensor noise, random fault levels and an unseeded random excitation.
    name : str, optional
        Non-empty; default ``base.name``.

    Raises
    ------
    ConfigError
        A bad value (one line, source ``scenario_with(<base name>)``), a mismatch on a base with
        ``model_mismatch``, or a mismatch that makes C_af or R_s non-positive under a fault.
    """
    source = f"scenario_with({base.name!r})"
    changes: dict[str, object] = {}
    if speed is not None:
        if isinstance(speed, SpeedProfile):
            speed = {"times": speed.times_s, "values": speed.values_m_per_s}
        initial, profile = parse_speed(dict(speed) if isinstance(speed, Mapping) else speed,
                                       source)
        changes.update(speed_m_per_s=initial, speed_profile=profile)
    if mismatch is not None:
        changes["mismatch"] = ParameterMismatch.from_mapping(mismatch, source)
    if duration is not None:
        changes["duration_s"] = check_number("duration", duration, source, minimum=0.0, strict=True)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"seed = {seed!r} must be an integer >= 0", source)
        changes["seed"] = seed
    if name is not None:
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"name = {name!r} must be a non-empty string", source)
        changes["name"] = name
    try:
        scenario = dataclasses.replace(base, **changes)          # plant.limits checks it
    except ConfigError as error:
        raise ConfigError(error.message, source) from None
    _check_positive_parameters(scenario.faults, scenario.model_mismatch, scenario.mismatch, source)
    return scenario
