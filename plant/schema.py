"""Strict reading of one TOML table: every value checked, every problem one line.

Shared by :mod:`plant.scenario` and its sub-tables (excitation, noise, faults, mismatch,
speed profile).  Each read names ``prefix + key`` and the file in the
:class:`~sbwbus.errors.ConfigError` it raises.
"""

from __future__ import annotations

import math

from plant.params import check_number
from sbwbus.errors import ConfigError

MISSING = object()


class Table:
    """One TOML table being validated: every read names ``prefix + key`` and the file."""

    def __init__(self, table: dict, prefix: str, source: str, allowed: tuple[str, ...]) -> None:
        self.table, self.prefix, self.source = table, prefix, source
        for key, value in table.items():
            if key not in allowed:
                raise ConfigError(f"unknown key {prefix}{key} = {value!r} "
                                  f"(allowed: {', '.join(allowed)})", source)

    def raw(self, key: str, required: bool) -> object:
        value = self.table.get(key, MISSING)
        if value is MISSING and required:
            raise ConfigError(f"missing required key {self.prefix}{key}", self.source)
        return value

    def number(self, key: str, default: float | None = None, minimum: float | None = None,
               strict: bool = False) -> float:
        value = self.raw(key, default is None)
        if value is MISSING:
            return float(default)
        low = -math.inf if minimum is None else minimum
        return check_number(self.prefix + key, value, self.source, minimum=low, strict=strict)

    def integer(self, key: str, default: int | None = None) -> int | None:
        """An int ≥ 0 (bool refused); ``default`` when missing (``None`` default = optional)."""
        value = self.raw(key, False)
        if value is MISSING:
            return default
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError(f"{self.prefix}{key} = {value!r} must be an integer >= 0",
                              self.source)
        return value

    def text(self, key: str, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        value = self.raw(key, default is None)
        if value is MISSING:
            return default
        if not isinstance(value, str):
            raise ConfigError(f"{self.prefix}{key} = {value!r} must be a string, "
                              f"not {type(value).__name__}", self.source)
        if choices and value not in choices:
            raise ConfigError(f"{self.prefix}{key} = {value!r} must be one of "
                              f"{', '.join(map(repr, choices))}", self.source)
        return value

    def numbers(self, key: str, minimum: float | None = None,
                strict: bool = False) -> tuple[float, ...]:
        value = self.raw(key, True)
        if not isinstance(value, list) or not value:
            raise ConfigError(f"{self.prefix}{key} = {value!r} must be a non-empty list of "
                              f"numbers", self.source)
        low = -math.inf if minimum is None else minimum
        return tuple(check_number(f"{self.prefix}{key}[{i}]", item, self.source, minimum=low,
                                  strict=strict) for i, item in enumerate(value))

    def fail(self, key: str, message: str) -> ConfigError:
        return ConfigError(f"{self.prefix}{key} = {self.table.get(key)!r} {message}",
                           self.source)


def sub_table(top: Table, key: str, required: bool) -> dict | None:
    """The table ``top[key]`` (``None`` if missing and not required)."""
    value = top.raw(key, required)
    if value is MISSING:
        return None
    if not isinstance(value, dict):
        raise ConfigError(f"{key} = {value!r} must be a table [{key}]", top.source)
    return value
