"""Campaign files: loading, strict validation and deterministic expansion into run specs.

A campaign file (TOML) names a base scenario and the axes to sweep::

    [campaign]
    name = "yaw-sweep"             # required, non-empty
    description = "..."            # optional
    seed = 1                       # int >= 0: seed of the Latin hypercube / Sobol points (default 0)
    replicates = 3                 # int >= 1: run seeds 1..N per cell (default 1)
    periods_s = [0.01]             # ECU periods [s], each > 0 (default [0.01])
    batch_size = 16                # runs per Dask task, int >= 1 (default 16)

    [base]
    scenario = "yaw-rate-step"     # shipped name, or a path relative to this file
                                   # (required unless grid.scenario lists the scenarios)
    duration_s = 6.0               # optional: every run's duration [s]

    [grid]                         # explicit values, full factorial, in the order written
    speed_m_s = [5.0, 10.0]
    fault_magnitude = [0.01, 0.03]

    [sample]                       # optional: quasi-random points, crossed with the grid
    method = "lhs"                 # "lhs" (Latin hypercube) or "sobol" (scrambled; points 2^m)
    points = 8                     # int >= 1
    [sample.ranges]
    fault_onset_s = [2.0, 4.0]     # [low, high], low < high

    [quick]                        # optional: the smaller campaign of ``--quick``
    replicates = 3
    periods_s = [0.01]
    scenarios = ["yaw-rate-step"]  # replaces grid.scenario

    [[target]]                     # optional acceptance targets (see sbwsim.quality.Target)
    label = "sensor step detection"
    scenario = "yaw-rate-step"
    period_s = 0.01
    statistic = "detection_p90"
    op = "<="                      # "<=", ">=" or "report"
    limit = 0.05
    fault = "yaw_rate_sensor"      # optional

The axes (:data:`AXES`) act on the base scenario's TOML table (``fault_*`` on its first
``[[fault]]``) or on the ECU's decision tuning::

    scenario               the base scenario itself (grid only)
    speed_m_s, duration_s  speed (a constant, replacing any profile) [m/s], duration [s]
    fault_target           target of fault[0] (grid only)
    fault_shape            step, ramp, triangle, sine, intermittent (grid only); a periodic shape
                           takes fault_period_s, else the base fault's period, else half its length
    fault_magnitude        amplitude of fault[0] (its unit: rad/s, rad, or a fraction of nominal)
    fault_onset_s          start of fault[0] [s]; the end moves with it (same length)
    fault_length_s         end - start of fault[0] [s]
    fault_period_s         period of a periodic fault[0] [s]
    excitation_scale       factor on the excitation's amplitudes (sines, chirp), values (steps), rms
    noise_scale            factor on every sensor noise sigma
    mismatch_<parameter>   [mismatch] fraction of mass, yaw_inertia, front/rear_cornering_stiffness,
                           steering_damping (replaces model_mismatch)
    false_alarms_per_hour  the ECU's declared false-alarm rate, i.e. its decision threshold

Every expanded scenario is validated by
:func:`plant.scenario.parse_scenario`, so a value past a physical limit is refused before
anything runs.

Expansion order: grid cells (the first axis varying slowest) × sample points, then periods, then
seeds 1..replicates.  A run's id is the first 20 hex digits of the SHA-256 of its canonical
JSON (:func:`canonical_json`: sorted keys, no blanks) -- the scenario table, source, period,
seed and tuning, i.e. exactly what decides its result.  The same spec gives the same id on any
machine, in any campaign, in any order.

Every problem raises :class:`~sbwbus.errors.ConfigError` with one line naming the file, the key,
the limit and the value, e.g. ``c.toml: grid.speed_m_s = [] must be a non-empty list``.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from pathlib import Path

import numpy as np
from scipy.stats import qmc

from ecu.fdi.model import FAULT_NAMES
from plant.faults import FAULT_SHAPES, FAULT_TARGETS, SHAPE_KEYS
from plant.params import display_path
from plant.scenario import SCENARIO_DIR, list_scenarios, parse_scenario
from sbwbus.schema import MISSING, Table, sub_table
from sbwbus.errors import ConfigError

_CAMPAIGN_KEYS = ("name", "description", "seed", "replicates", "periods_s", "batch_size")
_BASE_KEYS = ("scenario", "duration_s")
_SAMPLE_KEYS = ("method", "points", "ranges")
_QUICK_KEYS = ("replicates", "periods_s", "scenarios")
_TOP_KEYS = ("campaign", "base", "grid", "sample", "quick", "target")
_TARGET_KEYS = ("label", "scenario", "period_s", "statistic", "op", "limit", "fault")
SAMPLE_METHODS = ("lhs", "sobol")
TARGET_OPS = ("<=", ">=", "report")
MISMATCH_AXES = ("mismatch_mass", "mismatch_yaw_inertia", "mismatch_front_cornering_stiffness",
                 "mismatch_rear_cornering_stiffness", "mismatch_steering_damping")
#: Axis name -> (value kind, lowest value or None, strict bound).  ``scenario``,
#: ``fault_target`` and ``fault_shape`` take strings and are grid-only.
AXES: dict[str, tuple[str, float | None, bool]] = {
    "scenario": ("text", None, False),
    "speed_m_s": ("number", 0.0, True),
    "duration_s": ("number", 0.0, True),
    "fault_target": ("text", None, False),
    "fault_shape": ("text", None, False),
    "fault_magnitude": ("number", None, False),
    "fault_onset_s": ("number", 0.0, False),
    "fault_length_s": ("number", 0.0, True),
    "fault_period_s": ("number", 0.0, True),
    "excitation_scale": ("number", 0.0, False),
    "noise_scale": ("number", 0.0, False),
    **{name: ("number", -0.5, True) for name in MISMATCH_AXES},
    "false_alarms_per_hour": ("number", 0.0, True),
}
_TEXT_CHOICES = {"fault_target": FAULT_TARGETS,
                 "fault_shape": tuple(shape for shape in FAULT_SHAPES if shape != "random")}
DEFAULT_PERIODS_S, DEFAULT_BATCH_SIZE = (0.01,), 16
#: Significant digits kept of a sampled value (ids stable across last-bit differences).
SAMPLE_DIGITS = 9


@dataclasses.dataclass(frozen=True)
class Target:
    """One acceptance target: ``statistic op limit`` for the summary rows of (scenario, period).

    ``fault=None``: every fault row of the scenario must meet it; else only that fault's row.
    ``op="report"``: no bound, the value is only printed (verdict INFO).
    """

    label: str
    scenario: str
    period_s: float
    statistic: str
    op: str
    limit: float
    fault: str | None = None


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One run: ``body`` decides the result (and the id), ``cell`` names the axis values.

    ``body`` keys: ``source`` (scenario name or path as given), ``scenario`` (its TOML table,
    axes applied), ``period_s``, ``seed``, ``tuning`` (decision overrides, may be empty).
    """

    run_id: str
    cell: dict
    body: dict


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A validated campaign file (see the module docstring); ``source`` names it in messages."""

    name: str
    description: str
    seed: int
    replicates: int
    periods_s: tuple[float, ...]
    batch_size: int
    base: str | None
    duration_s: float | None
    grid: tuple[tuple[str, tuple], ...]
    sample_method: str | None
    sample_points: int
    sample_ranges: tuple[tuple[str, float, float], ...]
    quick: dict
    targets: tuple[Target, ...]
    directory: Path
    source: str

    @property
    def axes(self) -> tuple[str, ...]:
        """Axis names in cell order: the grid's, then the sampled ones."""
        return tuple(name for name, _ in self.grid) + tuple(name for name, _, _ in self.sample_ranges)

    def with_quick(self) -> "Campaign":
        """The ``[quick]`` variant (the campaign itself when it has no ``[quick]`` table)."""
        changes = {key: value for key, value in self.quick.items() if key != "scenarios"}
        if "scenarios" in self.quick:
            changes["grid"] = tuple((name, self.quick["scenarios"] if name == "scenario" else values)
                                    for name, values in self.grid)
        return dataclasses.replace(self, **changes)


def canonical_json(value: object) -> str:
    """``value`` as JSON with sorted keys and no blanks (NaN/inf refused): the hashed form."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=False)


def run_id(body: dict) -> str:
    """The stable id of a run ``body``: 20 hex digits of the SHA-256 of its canonical JSON."""
    return hashlib.sha256(canonical_json(body).encode()).hexdigest()[:20]


def _int(table: Table, key: str, default: int, minimum: int) -> int:
    value = table.raw(key, False)
    if value is MISSING:
        return default
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{table.prefix}{key} = {value!r} must be an integer >= {minimum}", table.source)
    return value


def _axis_values(name: str, values: object, key: str, source: str) -> tuple:
    kind, minimum, strict = AXES[name]
    if not isinstance(values, list) or not values:
        raise ConfigError(f"{key} = {values!r} must be a non-empty list", source)
    checked = []
    for index, value in enumerate(values):
        item = f"{key}[{index}]"
        if kind == "text":
            if not isinstance(value, str) or not value.strip():
                raise ConfigError(f"{item} = {value!r} must be a non-empty string", source)
            choices = _TEXT_CHOICES.get(name)
            if choices and value not in choices:
                raise ConfigError(f"{item} = {value!r} must be one of {', '.join(map(repr, choices))}", source)
            checked.append(value)
        else:
            checked.append(_axis_number(name, value, item, source, minimum, strict))
    if len(set(checked)) != len(checked):
        raise ConfigError(f"{key} = {values!r} lists a value twice", source)
    return tuple(checked)


def _axis_number(name: str, value: object, key: str, source: str, minimum: float | None, strict: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} = {value!r} must be a number, not {type(value).__name__}", source)
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(f"{key} = {number!r} must be finite", source)
    if minimum is not None and ((number <= minimum) if strict else (number < minimum)):
        raise ConfigError(f"{key} = {number!r} must be {'>' if strict else '>='} {minimum:g}", source)
    if name in MISMATCH_AXES and number >= 0.5:
        raise ConfigError(f"{key} = {number!r} must be < 0.5", source)
    return number


def _axis_name(name: str, key: str, source: str, sampled: bool) -> str:
    if name not in AXES:
        raise ConfigError(f"unknown key {key} (axes: {', '.join(AXES)})", source)
    if sampled and AXES[name][0] == "text":
        raise ConfigError(f"{key} is a text axis: list its values in [grid], it cannot be sampled", source)
    return name


def _periods(table: Table, key: str) -> tuple[float, ...] | None:
    value = table.raw(key, False)
    if value is MISSING:
        return None
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{table.prefix}{key} = {value!r} must be a non-empty list of periods [s]", table.source)
    return table.numbers(key, minimum=0.0, strict=True)


def _sample(table: dict | None, source: str, grid_axes: set[str]) -> tuple[str | None, int, tuple]:
    if table is None:
        return None, 0, ()
    t = Table(table, "sample.", source, _SAMPLE_KEYS)
    method = t.text("method", choices=SAMPLE_METHODS)
    points = _int(t, "points", 0, 1) if "points" in table else t.raw("points", True)
    if method == "sobol" and points & (points - 1):
        raise ConfigError(f"sample.points = {points!r} must be a power of 2 for method = 'sobol'", source)
    ranges = t.raw("ranges", True)
    if not isinstance(ranges, dict) or not ranges:
        raise ConfigError(f"sample.ranges = {ranges!r} must be a non-empty table [sample.ranges]", source)
    out = []
    for name, bounds in ranges.items():
        key = f"sample.ranges.{name}"
        _axis_name(name, key, source, sampled=True)
        if name in grid_axes:
            raise ConfigError(f"{key} is also a grid axis: give it in one place", source)
        if not isinstance(bounds, list) or len(bounds) != 2:
            raise ConfigError(f"{key} = {bounds!r} must be a range [low, high]", source)
        _, minimum, strict = AXES[name]
        low, high = (_axis_number(name, value, f"{key}[{i}]", source, minimum, strict) for i, value in enumerate(bounds))
        if not low < high:
            raise ConfigError(f"{key} = {bounds!r} is an empty range: low must be < high", source)
        out.append((name, low, high))
    return method, points, tuple(out)


def _target(table: object, index: int, source: str) -> Target:
    if not isinstance(table, dict):
        raise ConfigError(f"target[{index}] = {table!r} must be a table [[target]]", source)
    t = Table(table, f"target[{index}].", source, _TARGET_KEYS)
    fault = t.raw("fault", False)
    if fault is not MISSING:
        fault = t.text("fault", choices=FAULT_NAMES)
    limit = t.raw("limit", True)
    if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not math.isfinite(limit):
        raise ConfigError(f"target[{index}].limit = {limit!r} must be a finite number", source)
    return Target(label=t.text("label"), scenario=t.text("scenario"),
                  period_s=t.number("period_s", minimum=0.0, strict=True), statistic=t.text("statistic"),
                  op=t.text("op", choices=TARGET_OPS), limit=limit, fault=None if fault is MISSING else fault)


def _quick(table: dict | None, source: str) -> dict:
    if table is None:
        return {}
    t = Table(table, "quick.", source, _QUICK_KEYS)
    quick = {}
    if "replicates" in table:
        quick["replicates"] = _int(t, "replicates", 1, 1)
    if "periods_s" in table:
        quick["periods_s"] = _periods(t, "periods_s")
    if "scenarios" in table:
        quick["scenarios"] = _axis_values("scenario", table["scenarios"], "quick.scenarios", source)
    return quick


def parse_campaign(document: dict, source: str, directory: Path) -> Campaign:
    """Validate a parsed campaign ``document`` read from ``source`` (paths relative to ``directory``)."""
    top = Table(document, "", source, _TOP_KEYS)
    head = Table(sub_table(top, "campaign", True), "campaign.", source, _CAMPAIGN_KEYS)
    name = head.text("name")
    if not name.strip():
        raise head.fail("name", "must not be empty")
    base_table = sub_table(top, "base", False)
    base = Table(base_table or {}, "base.", source, _BASE_KEYS)
    grid_table = sub_table(top, "grid", False) or {}
    grid = []
    for axis, values in grid_table.items():
        _axis_name(axis, f"grid.{axis}", source, sampled=False)
        grid.append((axis, _axis_values(axis, values, f"grid.{axis}", source)))
    method, points, ranges = _sample(sub_table(top, "sample", False), source, set(grid_table))
    base_scenario = base.text("scenario", default="") or None
    if base_scenario is None and "scenario" not in grid_table:
        raise ConfigError("missing required key base.scenario (or a grid.scenario list)", source)
    if base_scenario is not None and "scenario" in grid_table:
        raise ConfigError(f"base.scenario = {base_scenario!r} and grid.scenario are both given: use one", source)
    duration = base.number("duration_s", minimum=0.0, strict=True) if "duration_s" in base.table else None
    if duration is not None and "duration_s" in grid_table:
        raise ConfigError("base.duration_s and grid.duration_s are both given: use one", source)
    targets = top.raw("target", False)
    targets = [] if targets is MISSING else targets
    if not isinstance(targets, list):
        raise ConfigError(f"target = {targets!r} must be an array of tables [[target]]", source)
    quick = _quick(sub_table(top, "quick", False), source)
    if "scenarios" in quick and "scenario" not in grid_table:
        raise ConfigError("quick.scenarios needs a grid.scenario list to replace", source)
    if base_scenario is not None:
        grid.insert(0, ("scenario", (base_scenario,)))
    campaign = Campaign(
        name=name, description=head.text("description", default=""), seed=_int(head, "seed", 0, 0),
        replicates=_int(head, "replicates", 1, 1), periods_s=_periods(head, "periods_s") or DEFAULT_PERIODS_S,
        batch_size=_int(head, "batch_size", DEFAULT_BATCH_SIZE, 1), base=base_scenario, duration_s=duration,
        grid=tuple(grid), sample_method=method, sample_points=points, sample_ranges=ranges, quick=quick,
        targets=tuple(_target(item, i, source) for i, item in enumerate(targets)), directory=directory,
        source=source)
    for scenario in dict.fromkeys(values for axis, vs in campaign.grid if axis == "scenario" for values in vs):
        scenario_table(scenario, campaign.directory, campaign.source)
    return campaign


def load_campaign(path: str | Path) -> Campaign:
    """Load and validate the campaign file at ``path``.

    Raises
    ------
    ConfigError
        Unreadable file, invalid TOML, any schema violation, or a base scenario that does not load.
    """
    path = Path(path)
    source = display_path(path)
    try:
        with open(path, "rb") as stream:
            document = tomllib.load(stream)
    except OSError as error:
        raise ConfigError(f"cannot read campaign file: {error.strerror}", source) from error
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"not valid TOML: {error}".replace("\n", " "), source) from error
    return parse_campaign(document, source, path.resolve().parent)


def scenario_table(name_or_path: str, directory: Path, source: str) -> dict:
    """The TOML table of a scenario, validated: a shipped name, or a path relative to ``directory``."""
    is_path = "/" in name_or_path or "\\" in name_or_path or name_or_path.endswith(".toml")
    path = (directory / name_or_path) if is_path else SCENARIO_DIR / f"{name_or_path}.toml"
    if not is_path and not path.is_file():
        raise ConfigError(f"unknown scenario {name_or_path!r} (shipped: {', '.join(list_scenarios())})", source)
    try:
        with open(path, "rb") as stream:
            table = tomllib.load(stream)
    except OSError as error:
        raise ConfigError(f"scenario {name_or_path!r}: cannot read: {error.strerror}", source) from error
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"scenario {name_or_path!r}: not valid TOML: {error}".replace("\n", " "), source) from error
    parse_scenario(table, display_path(path))
    return table


def sample_points(campaign: Campaign) -> list[dict[str, float]]:
    """The sampled axis values, one dict per point (empty list of one ``{}`` without ``[sample]``)."""
    if campaign.sample_method is None:
        return [{}]
    dimension = len(campaign.sample_ranges)
    rng = np.random.default_rng(campaign.seed)
    if campaign.sample_method == "lhs":
        unit = qmc.LatinHypercube(d=dimension, rng=rng).random(campaign.sample_points)
    else:
        unit = qmc.Sobol(d=dimension, scramble=True, rng=rng).random_base2(int(math.log2(campaign.sample_points)))
    low = [low for _, low, _ in campaign.sample_ranges]
    high = [high for _, _, high in campaign.sample_ranges]
    scaled = qmc.scale(unit, low, high)
    return [{name: float(f"{value:.{SAMPLE_DIGITS}g}") for (name, _, _), value in zip(campaign.sample_ranges, row)}
            for row in scaled]


def cells(campaign: Campaign) -> list[dict]:
    """Every cell (axis name -> value): grid cells, the first axis slowest, × sample points."""
    names = [name for name, _ in campaign.grid]
    points = sample_points(campaign)
    return [{**dict(zip(names, combination)), **point}
            for combination in itertools.product(*(values for _, values in campaign.grid)) for point in points]


def _scale(values: object, factor: float) -> object:
    if isinstance(values, list):
        return [item * factor for item in values]
    return values * factor


def apply_cell(table: dict, cell: dict, duration_s: float | None, source: str) -> tuple[dict, dict]:
    """(scenario table, tuning) of ``cell`` applied to a copy of the base scenario ``table``."""
    document = copy.deepcopy(table)
    if duration_s is not None:
        document["duration"] = duration_s
    if "speed_m_s" in cell:
        document["speed"] = cell["speed_m_s"]
    if "duration_s" in cell:
        document["duration"] = cell["duration_s"]
    fault_axes = [name for name in cell if name.startswith("fault_")]
    if fault_axes:
        faults = document.get("fault")
        if not isinstance(faults, list) or not faults:
            raise ConfigError(f"axis {fault_axes[0]} needs a base scenario with a [[fault]] "
                              f"(scenario {document.get('name')!r} has none)", source)
        fault = faults[0]
        length = fault["end"] - fault["start"]
        if "fault_target" in cell:
            fault["target"] = cell["fault_target"]
        if "fault_shape" in cell:
            if fault.get("shape") == "random":
                raise ConfigError(f"axis fault_shape cannot change the random fault of scenario "
                                  f"{document.get('name')!r}", source)
            fault["shape"] = cell["fault_shape"]
            if "period" in SHAPE_KEYS[fault["shape"]]:
                fault.setdefault("period", cell.get("fault_period_s", length / 2.0))
            else:
                fault.pop("period", None)
        if "fault_period_s" in cell and "period" in SHAPE_KEYS[fault["shape"]]:
            fault["period"] = cell["fault_period_s"]
        if "fault_magnitude" in cell:
            if fault["shape"] == "random":
                raise ConfigError(f"axis fault_magnitude cannot set the random fault of scenario "
                                  f"{document.get('name')!r}", source)
            fault["amplitude"] = cell["fault_magnitude"]
        length = cell.get("fault_length_s", length)
        fault["start"] = cell.get("fault_onset_s", fault["start"])
        fault["end"] = fault["start"] + length
    if "excitation_scale" in cell:
        excitation = document["excitation"]
        key = {"sines": "amplitudes", "steps": "values", "chirp": "amplitude", "random": "rms"}[excitation["kind"]]
        excitation[key] = _scale(excitation[key], cell["excitation_scale"])
    if "noise_scale" in cell and "noise" in document:
        document["noise"] = {key: value * cell["noise_scale"] for key, value in document["noise"].items()}
    mismatch = {name.removeprefix("mismatch_"): cell[name] for name in MISMATCH_AXES if name in cell}
    if mismatch:
        document.pop("model_mismatch", None)
        document["mismatch"] = {**document.get("mismatch", {}), **mismatch}
    tuning = {"false_alarms_per_hour": cell["false_alarms_per_hour"]} if "false_alarms_per_hour" in cell else {}
    return document, tuning


def run_body(source: str, table: dict, period_s: float, seed: int, tuning: dict | None = None) -> dict:
    """The id-deciding part of a run spec (see :class:`RunSpec`)."""
    return {"source": source, "scenario": table, "period_s": float(period_s), "seed": int(seed),
            "tuning": dict(tuning or {})}


def expand(campaign: Campaign) -> list[RunSpec]:
    """Every run of ``campaign`` in expansion order (module docstring); each scenario validated.

    Raises
    ------
    ConfigError
        A cell makes a scenario invalid (names the campaign file, the cell and the scenario's
        own message), or two cells give the same run.
    """
    bases: dict[str, dict] = {}
    specs, seen = [], set()
    for index, cell in enumerate(cells(campaign)):
        source = cell["scenario"]
        if source not in bases:
            bases[source] = scenario_table(source, campaign.directory, campaign.source)
        table, tuning = apply_cell(bases[source], cell, campaign.duration_s, campaign.source)
        try:
            parse_scenario(table, f"cell {index} {canonical_json(cell)}")
        except ConfigError as error:
            raise ConfigError(str(error), campaign.source) from None
        for period in campaign.periods_s:
            for seed in range(1, campaign.replicates + 1):
                body = run_body(source, table, period, seed, tuning)
                spec = RunSpec(run_id(body), dict(cell, period_s=period, seed=seed), body)
                if spec.run_id in seen:
                    raise ConfigError(f"cell {index} {canonical_json(cell)} repeats a run of an earlier cell",
                                      campaign.source)
                seen.add(spec.run_id)
                specs.append(spec)
    return specs


def specs_digest(specs: list[RunSpec]) -> str:
    """SHA-256 over the run ids in order: equal for campaigns that run the same runs."""
    hasher = hashlib.sha256()
    for spec in specs:
        hasher.update(spec.run_id.encode())
    return hasher.hexdigest()


def batches(specs: list[RunSpec], size: int) -> list[list[RunSpec]]:
    """``specs`` cut into consecutive batches of ``size`` (the last may be shorter)."""
    return [specs[start:start + size] for start in range(0, len(specs), size)]
