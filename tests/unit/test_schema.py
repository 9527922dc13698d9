"""sbwbus.schema: the one strict TOML reader every loader uses (calibration, plant, scenarios)."""

from __future__ import annotations

import math

import pytest

from sbwbus.errors import ConfigError
from sbwbus.schema import MISSING, Table, check_number, read_toml, sub_table


@pytest.mark.parametrize("value, bounds, message", [
    (True, {}, "x = True must be a number, not bool"),
    ("1", {}, "x = '1' must be a number, not str"),
    (math.nan, {}, "x = nan must be finite"),
    (0, {"minimum": 0.0, "strict": True}, "x = 0.0 must be > 0"),
    (-1, {"minimum": 0.0}, "x = -1.0 must be >= 0"),
    (2, {"maximum": 1.0}, "x = 2.0 must be <= 1"),
    (0.5, {"minimum": 0.0, "strict": True, "maximum": 0.5, "maximum_strict": True}, "x = 0.5 must be in (0, 0.5)"),
    (1.5, {"minimum": 0.0, "maximum": 1.0}, "x = 1.5 must be in [0, 1]"),
])
def test_check_number_names_key_value_and_bound(value, bounds, message):
    with pytest.raises(ConfigError) as error:
        check_number("x", value, "f.toml", **bounds)
    assert str(error.value) == f"f.toml: {message}"


def test_bounds_that_hold_return_a_float():
    assert check_number("x", 3, None, minimum=0.0, strict=True) == 3.0
    assert check_number("x", 0.0, None, minimum=0.0) == 0.0


def test_table_reads_and_refuses_by_name():
    table = Table({"a": 1.0, "b": [1, 2], "n": 3, "s": "x"}, "t.", "f.toml", ("a", "b", "n", "s", "c"))
    assert table.number("a", minimum=0.0) == 1.0 and table.number("c", default=2.0) == 2.0
    assert table.numbers("b", length=2) == (1.0, 2.0) and table.integer("n") == 3
    assert table.text("s", choices=("x", "y")) == "x" and table.raw("c", False) is MISSING
    with pytest.raises(ConfigError, match=r"^f.toml: missing required key t.c$"):
        table.number("c")
    with pytest.raises(ConfigError, match=r"t.b = \[1, 2\] must be a list of 3 numbers"):
        table.numbers("b", length=3)
    with pytest.raises(ConfigError, match=r"^f.toml: t.b\[0\] = 1.0 must be > 1 \(in t.b = \[1, 2\]\)$"):
        table.numbers("b", minimum=1.0, strict=True, length=2)
    with pytest.raises(ConfigError, match=r"^f.toml: t.b\[0\] = 1.0 must be > 1$"):
        table.numbers("b", minimum=1.0, strict=True)


def test_unknown_keys_and_tables_name_the_allowed_ones():
    with pytest.raises(ConfigError, match=r"unknown key t.z = 1 \(allowed: a\)"):
        Table({"z": 1}, "t.", "f.toml", ("a",))
    with pytest.raises(ConfigError, match=r"unknown table \[t.z\] \(allowed: a\)"):
        Table({"z": {"k": 1}}, "t.", "f.toml", ("a",))
    top = Table({"sec": 3}, "", "f.toml", ("sec", "other"))
    with pytest.raises(ConfigError, match=r"sec = 3 must be a table \[sec\]"):
        sub_table(top, "sec", True)
    assert sub_table(top, "other", False) is None


def test_read_toml_errors_are_one_line(tmp_path):
    with pytest.raises(ConfigError, match="widget file not found"):
        read_toml(tmp_path / "absent.toml", "absent.toml", "widget file")
    with pytest.raises(ConfigError, match="cannot read widget file"):
        read_toml(tmp_path, "dir", "widget file")
    bad = tmp_path / "bad.toml"
    bad.write_text("a = = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML") as error:
        read_toml(bad, "bad.toml", "widget file")
    assert "\n" not in str(error.value)
    good = tmp_path / "good.toml"
    good.write_text("a = 1\n")
    assert read_toml(good, "good.toml", "widget file") == {"a": 1}
