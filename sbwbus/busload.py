"""Bus load from the DBC cycle times and the bitrate: checked at start-up, refused past 100 %.

Worst-case length of a classic CAN data frame with ``n`` data bytes, bit stuffing included
(Davis, Burns, Bril, Lukkien 2007)::

    standard 11-bit ID:  8n + 47 + floor((34 + 8n - 1) / 4)      n = 8  ->  135 bit
    extended 29-bit ID:  8n + 67 + floor((54 + 8n - 1) / 4)      n = 8  ->  160 bit

(47/67 = frame overhead incl. the 3-bit interframe space; 111 bit for 8 bytes with no stuffing.)
Every message of the DBC is counted — a bus carries all of them: the sender under check at its
own period, every other message at its ``GenMsgCycleTime``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping

from sbwbus.errors import ConfigError

#: Assumed bitrate when none is configured (vcan, virtual) [bit/s].
DEFAULT_ASSUMED_BITRATE = 500_000
#: Load fraction past which a warning is printed.
WARN_LOAD = 0.5
#: Load fraction past which the start-up is refused.
MAX_LOAD = 1.0


def classic_frame_bits(data_bytes: int = 8, extended: bool = False) -> int:
    """Worst-case bits on the wire of one classic CAN data frame (stuffing and IFS included)."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {data_bytes!r}")
    payload = 8 * data_bytes
    if extended:
        return payload + 67 + (54 + payload - 1) // 4
    return payload + 47 + (34 + payload - 1) // 4


@dataclasses.dataclass(frozen=True, slots=True)
class BusLoad:
    """Computed bus load.

    Attributes
    ----------
    frames_per_s, bits_per_s:
        Totals over every message.
    bitrate:
        Nominal bitrate [bit/s] used.
    bitrate_assumed:
        ``True`` when no bitrate was configured and :data:`DEFAULT_ASSUMED_BITRATE` was used.
    rates:
        ``{message name: frames/s}``.
    """

    frames_per_s: float
    bits_per_s: float
    bitrate: int
    bitrate_assumed: bool
    rates: Mapping[str, float]

    @property
    def fraction(self) -> float:
        """Load as a fraction of the bitrate (1.0 = 100 %)."""
        return self.bits_per_s / self.bitrate

    def describe(self) -> str:
        """One line: ``bus load 29.7 % (1100 frames/s, 148500 bit/s of 500000 bit/s assumed)``."""
        assumed = " assumed, no --bitrate" if self.bitrate_assumed else ""
        return (f"bus load {100.0 * self.fraction:.1f} % ({self.frames_per_s:.0f} frames/s "
                f"worst case {self.bits_per_s:.0f} bit/s of {self.bitrate} bit/s{assumed})")


def frame_rates(messages: Iterable[object], node: str, node_period_s: float) -> dict[str, float]:
    """``{message: frames/s}``: messages sent by ``node`` at ``1/node_period_s``, others at their
    cycle time.

    Parameters
    ----------
    messages:
        :class:`sbwbus.codec.MessageCodec` objects (``name``, ``senders``, ``period`` [s]).
    node:
        The sending node under check (``"SBW_ECU"``, ``"SAS"`` …); several nodes may be given
        as ``"SAS,YRS,INS"``.
    node_period_s:
        The node's send period [s].
    """
    nodes = set(node.split(","))
    return {message.name: (1.0 / node_period_s if nodes & set(message.senders)
                           else 1.0 / message.period)
            for message in messages}


def bus_load(messages: Iterable[object], rates: Mapping[str, float],
             bitrate: int | None) -> BusLoad:
    """Return the worst-case :class:`BusLoad` of ``rates`` at ``bitrate`` (``None``: assumed).

    Raises
    ------
    ConfigError
        ``bitrate`` not a positive integer.
    """
    assumed = bitrate is None
    rate = DEFAULT_ASSUMED_BITRATE if bitrate is None else bitrate
    if isinstance(rate, bool) or not isinstance(rate, int) or rate <= 0:
        raise ConfigError(f"bitrate = {bitrate!r} must be a positive integer [bit/s]",
                          "<flag --bitrate>")
    lengths = {message.name: message.length for message in messages}
    bits = sum(rates[name] * classic_frame_bits(lengths[name]) for name in rates)
    return BusLoad(sum(rates.values()), bits, rate, assumed, dict(rates))


def check_bus_load(load: BusLoad, warn_fraction: float = WARN_LOAD,
                   max_fraction: float = MAX_LOAD) -> str | None:
    """Refuse a load past ``max_fraction``; return a warning past ``warn_fraction``, else None.

    Raises
    ------
    ConfigError
        The load exceeds ``max_fraction``, naming the load, the limit and the rates.
    """
    if load.fraction > max_fraction:
        busiest = max(load.rates, key=load.rates.__getitem__)
        raise ConfigError(
            f"{load.describe()} exceeds the limit {100.0 * max_fraction:.0f} %; "
            f"busiest message '{busiest}' at {load.rates[busiest]:.0f} frames/s — "
            f"raise --period or --bitrate",
            "bus load check")
    if load.fraction > warn_fraction:
        return f"warning: {load.describe()} is above {100.0 * warn_fraction:.0f} %"
    return None
