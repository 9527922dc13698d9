"""The one strict TOML reader of the project: every value checked, every problem one line.

Used by every loader (the ECU calibration, the plant parameters, scenarios and their
sub-tables): :func:`read_toml` reads the file, :class:`Table` validates one table of it, each
read naming ``prefix + key`` and the file in the :class:`~sbwbus.errors.ConfigError` it raises:

- ``unknown key noise.colour = 'red' (allowed: sideslip, yaw_rate, ...)``;
- ``missing required key fault[0].start`` (a key or a table);
- ``duration = -1.0 must be > 0``, ``tolerance.mass = 0.5 must be in (0, 0.5)``;
- ``speed.times[1] = nan must be finite``, ``bank.fault_prior_sigma = [...] must be a list of 4
  numbers``.

Pure: reads a file only in :func:`read_toml`; no python-can, no numerics.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from sbwbus.errors import ConfigError

#: A key that is not in the table.
MISSING = object()


def read_toml(path: str | Path, source: str, what: str) -> dict[str, Any]:
    """The parsed TOML document at ``path`` (``source`` names it in messages).

    Raises
    ------
    ConfigError
        ``<what> not found``, ``cannot read <what>: <reason>`` or ``not valid TOML: ...``.
    """
    try:
        with open(path, "rb") as stream:
            return tomllib.load(stream)
    except FileNotFoundError:
        raise ConfigError(f"{what} not found", source) from None
    except OSError as error:
        raise ConfigError(f"cannot read {what}: {error.strerror}", source) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"not valid TOML: {error}", source) from None


def check_number(key: str, value: object, source: str | None, *, minimum: float = -math.inf,
                 strict: bool = False, maximum: float = math.inf,
                 maximum_strict: bool = False) -> float:
    """Return ``value`` as a finite float within the bounds.

    Parameters
    ----------
    key, value, source:
        What is checked, for the message.
    minimum, strict:
        Lower bound; ``strict`` excludes it.
    maximum, maximum_strict:
        Upper bound; ``maximum_strict`` excludes it.

    Raises
    ------
    ConfigError
        Not an int or float (bool is refused), NaN/inf, or out of bounds: one line naming
        ``source``, ``key`` and the value (``must be > 0``; ``must be in (0, 0.5)`` when both
        bounds are finite).
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} = {value!r} must be a number, not {type(value).__name__}",
                          source)
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(f"{key} = {number!r} must be finite", source)
    low = number <= minimum if strict else number < minimum
    high = number >= maximum if maximum_strict else number > maximum
    if low or high:
        if math.isfinite(minimum) and math.isfinite(maximum):
            bounds = (f"in {'(' if strict else '['}{minimum:g}, {maximum:g}"
                      f"{')' if maximum_strict else ']'}")
        elif low:
            bounds = f"{'>' if strict else '>='} {minimum:g}"
        else:
            bounds = f"{'<' if maximum_strict else '<='} {maximum:g}"
        raise ConfigError(f"{key} = {number!r} must be {bounds}", source)
    return number


class Table:
    """One TOML table being validated: every read names ``prefix + key`` and the file.

    Parameters
    ----------
    table:
        The parsed table.
    prefix:
        Its place in the document (``"fault[0]."``, ``"vehicle."``, ``""`` at the top).
    source:
        The file, for the messages.
    allowed:
        Every key the table may hold; any other is a ConfigError.
    """

    def __init__(self, table: dict, prefix: str, source: str | None, allowed: tuple[str, ...]) -> None:
        self.table, self.prefix, self.source = table, prefix, source
        for key, value in table.items():
            if key not in allowed:
                shown = f"table [{prefix}{key}]" if isinstance(value, dict) else f"key {prefix}{key} = {value!r}"
                raise ConfigError(f"unknown {shown} (allowed: {', '.join(allowed)})", source)

    def raw(self, key: str, required: bool) -> object:
        """The value of ``key`` as parsed, or :data:`MISSING` (a ConfigError if ``required``)."""
        value = self.table.get(key, MISSING)
        if value is MISSING and required:
            raise ConfigError(f"missing required key {self.prefix}{key}", self.source)
        return value

    def number(self, key: str, default: float | None = None, minimum: float | None = None,
               strict: bool = False, maximum: float | None = None,
               maximum_strict: bool = False) -> float:
        """A number within the bounds (:func:`check_number`); ``default`` when missing
        (``None``: required)."""
        value = self.raw(key, default is None)
        if value is MISSING:
            return float(default)
        return check_number(self.prefix + key, value, self.source,
                            minimum=-math.inf if minimum is None else minimum, strict=strict,
                            maximum=math.inf if maximum is None else maximum,
                            maximum_strict=maximum_strict)

    def integer(self, key: str, default: int | None = None) -> int | None:
        """An int >= 0 (bool refused); ``default`` when missing (``None`` default = optional)."""
        value = self.raw(key, False)
        if value is MISSING:
            return default
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ConfigError(f"{self.prefix}{key} = {value!r} must be an integer >= 0",
                              self.source)
        return value

    def text(self, key: str, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        """A string (one of ``choices`` if given); ``default`` when missing (``None``: required)."""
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

    def numbers(self, key: str, minimum: float | None = None, strict: bool = False,
                length: int | None = None, maximum: float | None = None,
                maximum_strict: bool = False) -> tuple[float, ...]:
        """A required non-empty list of numbers, each as :meth:`number` (``key[i]`` named).

        With ``length`` the list is a fixed-size vector: it must have exactly that many items,
        and an item's message also shows the whole vector.
        """
        value = self.raw(key, True)
        name = self.prefix + key
        if length is not None and (not isinstance(value, list) or len(value) != length):
            raise ConfigError(f"{name} = {value!r} must be a list of {length} numbers", self.source)
        if not isinstance(value, list) or not value:
            raise ConfigError(f"{name} = {value!r} must be a non-empty list of numbers", self.source)
        bounds = {"minimum": -math.inf if minimum is None else minimum, "strict": strict,
                  "maximum": math.inf if maximum is None else maximum, "maximum_strict": maximum_strict}
        try:
            return tuple(check_number(f"{name}[{i}]", item, self.source, **bounds)
                         for i, item in enumerate(value))
        except ConfigError as error:
            if length is None:
                raise
            raise ConfigError(f"{error.message} (in {name} = {value!r})", self.source) from None

    def fail(self, key: str, message: str) -> ConfigError:
        """A ConfigError ``<prefix><key> = <value> <message>`` to raise."""
        return ConfigError(f"{self.prefix}{key} = {self.table.get(key)!r} {message}",
                           self.source)


def sub_table(top: Table, key: str, required: bool) -> dict | None:
    """The table ``top[key]`` (``None`` if missing and not required)."""
    value = top.raw(key, required)
    if value is MISSING:
        return None
    if not isinstance(value, dict):
        raise ConfigError(f"{top.prefix}{key} = {value!r} must be a table [{top.prefix}{key}]", top.source)
    return value
