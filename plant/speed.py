"""Longitudinal speed of a scenario: a constant or a piecewise-linear profile V(t).

In a scenario TOML, ``speed`` is a number [m/s] > 0, or an inline table::

    speed = { times = [0.0, 6.0, 12.0], values = [5.0, 5.0, 15.0] }   # s, m/s

``times`` start at 0 and are strictly increasing, ``values`` are > 0 and as many; V(t) is
linear between the points and held after the last one.  The plant integrates with V(t)
(zero-order held over each internal step, like the torque), flags the sideslip invalid and
sends the speed frame from V(t).
"""

from __future__ import annotations

import bisect
import dataclasses
from collections.abc import Sequence

from sbwbus.schema import Table, check_number
from sbwbus.errors import ConfigError

SPEED_PROFILE_KEYS = ("times", "values")


def _checked(times: Sequence[object], values: Sequence[object], source: str | None
             ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    for key, items in (("times", times), ("values", values)):
        if isinstance(items, (str, bytes)) or not isinstance(items, Sequence) or not items:
            raise ConfigError(f"speed.{key} = {items!r} must be a non-empty list of numbers",
                              source)
    t = tuple(check_number(f"speed.times[{i}]", v, source, minimum=0.0, strict=False)
              for i, v in enumerate(times))
    v = tuple(check_number(f"speed.values[{i}]", x, source, minimum=0.0, strict=True)
              for i, x in enumerate(values))
    if len(v) != len(t):
        raise ConfigError(f"speed.values = {list(values)!r} must have as many entries as "
                          f"speed.times ({len(t)})", source)
    if t[0] != 0.0:
        raise ConfigError(f"speed.times = {list(times)!r} must start at 0", source)
    if any(b <= a for a, b in zip(t, t[1:])):
        raise ConfigError(f"speed.times = {list(times)!r} must be strictly increasing", source)
    return t, v


@dataclasses.dataclass(frozen=True, slots=True)
class SpeedProfile:
    """Piecewise-linear V(t) [m/s] through (times_s[i], values_m_per_s[i]), held after the last.

    Construction validates (ConfigError naming ``speed.times`` / ``speed.values``).
    """

    times_s: tuple[float, ...]
    values_m_per_s: tuple[float, ...]

    def __post_init__(self) -> None:
        times, values = _checked(self.times_s, self.values_m_per_s, None)
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "values_m_per_s", values)

    @classmethod
    def from_lists(cls, times: Sequence[object], values: Sequence[object],
                   source: str | None = None) -> SpeedProfile:
        """Validated profile; problems name ``source`` (the file) in the ConfigError."""
        return cls(*_checked(times, values, source))

    @property
    def initial_m_per_s(self) -> float:
        return self.values_m_per_s[0]

    def at(self, t: float) -> float:
        """V(t) [m/s]; V(0) before 0, the last value after the last time."""
        times, values = self.times_s, self.values_m_per_s
        if t <= 0.0:
            return values[0]
        i = bisect.bisect_right(times, t)
        if i >= len(times):
            return values[-1]
        t0, t1 = times[i - 1], times[i]
        v0, v1 = values[i - 1], values[i]
        return v0 + (v1 - v0) * (t - t0) / (t1 - t0)


def parse_speed(value: object, source: str) -> tuple[float, SpeedProfile | None]:
    """The top-level ``speed`` of a scenario: (initial speed [m/s], profile or None)."""
    if isinstance(value, dict):
        table = Table(value, "speed.", source, SPEED_PROFILE_KEYS)
        profile = SpeedProfile.from_lists(table.raw("times", True), table.raw("values", True),
                                          source)
        return profile.initial_m_per_s, profile
    return check_number("speed", value, source, minimum=0.0, strict=True), None
