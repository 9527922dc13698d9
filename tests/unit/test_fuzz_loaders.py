"""Property-based fuzzing of the scenario and calibration loaders with random TOML documents.

Documents are the shipped ones with random edits — any key replaced by any TOML value (huge and
tiny numbers, NaN, inf, strings, booleans, dates, arrays, tables), keys deleted, unknown keys
added — written as TOML text and loaded from the file, plus random bytes that are no TOML at
all.  A loader either returns, or raises the project's one-line :class:`ConfigError` naming the
file; a scenario it accepts runs in the plant, a calibration it accepts builds the ECU core
(or is refused by it with a ConfigError).  Deterministic (``derandomize=True``).
"""

from __future__ import annotations

import copy
import datetime
import json
import math
import tomllib

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from ecu.calibration import default_calibration_path, load_calibration
from ecu.fdi.core import EcuCore
from ecu.tablecache import load_or_build
from plant.scenario import SCENARIO_DIR, list_scenarios, load_scenario
from plant.simulator import PlantSimulator
from sbwbus.errors import ConfigError

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SCENARIOS = {name: tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text())
             for name in list_scenarios()}
CALIBRATION = tomllib.loads(default_calibration_path().read_text())


# ------------------------------------------------------------------------ TOML documents


def toml_key(key: str) -> str:
    bare = key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key)
    return key if bare else toml_string(key)


def toml_string(text: str) -> str:
    return json.dumps(text, ensure_ascii=True).replace("\\u007f", "\\u007F")


def toml_value(value) -> str:
    """One TOML value (inline), for the types tomllib returns."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, (datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(item) for item in value) + "]"
    return "{" + ", ".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"


def toml_document(document: dict) -> str:
    return "".join(f"{toml_key(key)} = {toml_value(value)}\n" for key, value in document.items())


def test_the_writer_writes_what_tomllib_reads():
    for document in (*SCENARIOS.values(), CALIBRATION):
        assert tomllib.loads(toml_document(document)) == document


numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.floats(-100, 100),
    st.integers(-2 ** 63, 2 ** 63 - 1), st.integers(-10, 10),
    st.sampled_from((0, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300, 1e300, 1e9, 1e6, 86400.0,
                     86400.001, 64.0, 50.0, 100.0, 0.1, 0.02, 2.0, 0.5, -0.5, 0.4999, 1.6)))
scalars = st.one_of(numbers, st.text(max_size=8), st.booleans(), st.dates(),
                    st.sampled_from(("sines", "steps", "chirp", "random", "step", "ramp",
                                     "triangle", "sine", "intermittent", "damping",
                                     "cornering_stiffness", "yaw_rate_sensor",
                                     "steering_angle_sensor", "")))
keys = st.one_of(st.sampled_from(("name", "duration", "speed", "seed", "times", "values",
                                  "amplitude", "period", "hold", "low", "high", "kind",
                                  "extra", "mass_kg", "period_s", "min_m_per_s")),
                 st.text(max_size=6))
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(keys, inner, max_size=4)), max_leaves=8)


def containers(node, path=()):
    """Every (path, table-or-array) of ``node``, the root included."""
    yield path, node
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        if isinstance(value, (dict, list)):
            yield from containers(value, path + (key,))


def number_spots(node):
    """Every (container, key) holding a number (not a bool)."""
    for _, container in containers(node):
        items = container.items() if isinstance(container, dict) else enumerate(container)
        for key, value in items:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                yield container, key


@st.composite
def edited(draw, base: dict) -> dict:
    """``base`` with 1..5 random edits: a number replaced by a number (most often), any value
    replaced, deleted or added at any level."""
    document = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 5))):
        action = draw(st.sampled_from(("number", "number", "number", "replace", "delete",
                                       "add")))
        spots = list(number_spots(document))
        if action == "number" and spots:
            node, key = spots[draw(st.integers(0, len(spots) - 1))]
            node[key] = draw(numbers)
            continue
        spots = list(containers(document))
        _, node = spots[draw(st.integers(0, len(spots) - 1))]
        if isinstance(node, dict):
            if action == "add" or not node:
                node[draw(keys)] = draw(values)
                continue
            key = draw(st.sampled_from(sorted(node)))
        else:
            if action == "add" or not node:
                node.append(draw(values))
                continue
            key = draw(st.integers(0, len(node) - 1))
        if action == "delete":
            del node[key]
        else:
            node[key] = draw(values)
    return document


@st.composite
def scenario_documents(draw):
    return draw(edited(SCENARIOS[draw(st.sampled_from(sorted(SCENARIOS)))]))


def load(loader, tmp_path_factory, text: str):
    path = tmp_path_factory.mktemp("doc") / "fuzz.toml"
    path.write_text(text, encoding="utf-8")
    try:
        return loader(path)
    except ConfigError as error:
        message = str(error)
        assert len(message.splitlines()) == 1 and message.startswith(str(path)), message
        event("ConfigError")
        return None


# ------------------------------------------------------------------------------ scenarios


@settings(max_examples=1500, **SETTINGS)
@given(document=scenario_documents())
def test_a_random_scenario_document_loads_or_is_a_one_line_config_error(tmp_path_factory,
                                                                        document):
    scenario = load(load_scenario, tmp_path_factory, toml_document(document))
    if scenario is not None:
        event("accepted")


@settings(max_examples=300, **SETTINGS)
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(
    lambda data: data.decode("latin-1"))))
def test_random_text_is_a_one_line_config_error(tmp_path_factory, text):
    for loader in (load_scenario, load_calibration):
        load(loader, tmp_path_factory, text)


@st.composite
def scaled(draw, base: dict) -> dict:
    """``base`` with 1..4 of its numbers scaled by up to 10^±3, sign flipped now and then."""
    document = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 4))):
        spots = list(number_spots(document))
        node, key = spots[draw(st.integers(0, len(spots) - 1))]
        sign = draw(st.sampled_from((1, 1, 1, -1)))
        node[key] = sign * node[key] * 10.0 ** draw(st.floats(-3, 3))
    return document


@st.composite
def scaled_scenarios(draw):
    return draw(scaled(SCENARIOS[draw(st.sampled_from(sorted(SCENARIOS)))]))


@settings(max_examples=120, **SETTINGS)
@given(document=scaled_scenarios())
def test_an_accepted_scenario_runs_in_the_plant(tmp_path_factory, document):
    scenario = load(load_scenario, tmp_path_factory, toml_document(document))
    if scenario is None:
        return
    event("accepted: run")
    simulator = PlantSimulator(scenario)
    for k in range(1, 6):
        sample = simulator.step_to(0.01 * k)
        assert all(math.isfinite(getattr(sample, name)) for name in (
            "sideslip_rad", "yaw_rate_rad_per_s", "steering_angle_rad",
            "steering_rate_rad_per_s"))


# ---------------------------------------------------------------------------- calibration


@settings(max_examples=1500, **SETTINGS)
@given(document=edited(CALIBRATION))
def test_a_random_calibration_document_loads_or_is_a_one_line_config_error(tmp_path_factory,
                                                                           document):
    if load(load_calibration, tmp_path_factory, toml_document(document)) is not None:
        event("accepted")


@settings(max_examples=60, **SETTINGS)
@given(document=scaled(CALIBRATION))
def test_an_accepted_calibration_builds_the_core_or_is_refused_by_it(tmp_path_factory,
                                                                     document):
    calibration = load(load_calibration, tmp_path_factory, toml_document(document))
    if calibration is None:
        return
    try:
        tables = load_or_build(calibration, None)
        EcuCore(calibration, tables=tables.tables)
    except ConfigError as error:
        assert len(str(error).splitlines()) == 1
        event("refused by the core")
        return
    event("core built")
