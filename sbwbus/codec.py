"""Fast frame codec generated at start-up from the DBC.

cantools costs 1.5–5 µs per frame; the hot loops of the ECU and the plant need a fraction of
that.  :func:`load_database` loads and validates the DBC (:mod:`sbwbus.dbc`) and generates, for
each message, plain Python functions with every constant inlined: one ``int.from_bytes`` and a
shift/mask/scale per signal to decode, a clamp/round/shift per signal and one ``to_bytes`` to
encode, and an unrolled table CRC for the E2E fields.  cantools stays the reference: the tests
check that both agree.

Conventions of every :class:`MessageCodec`:

- values are *physical* (SI units of the DBC), in the fixed order of :attr:`MessageCodec.names`:
  ascending start bit (the layout, not the order of lines in the file), without the E2E CRC
  and counter signals;
- decoded values are ``float`` for scaled signals and ``int`` for signals with factor 1 and
  offset 0 (states, flags, counters), as cantools returns them with ``decode_choices=False``;
- encoding *saturates* every value to the DBC ``[min|max]`` and rounds to the nearest
  resolution step (``round``, ties to even, as cantools); ±inf saturate.  It never raises for an
  out-of-range value.  NaN must not reach the bus: encoding a NaN raises ``ValueError`` naming
  the message and the signal, so the caller counts it and does not send the frame;
- the wrong number of values is a ``TypeError`` (our bug, never swallowed).

Examples
--------
>>> db = load_database("dbc/sbw.dbc")
>>> sas = db["SasSteering"]
>>> data = sas.encode_protected((0.1, -0.5), counter=3)
>>> values, counter, crc_ok = sas.decode_protected(data)
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

from cantools.database.can import Database, Message, Signal

from sbwbus.crc import CRC8_J1850_TABLE, CRC8_J1850_XOROUT
from sbwbus.dbc import FRAME_LENGTH, E2ELayout, e2e_layout, load_dbc, raw_range
from sbwbus.e2e import COUNTER_MAX, e2e_crc_start
from sbwbus.errors import ConfigError

Values = tuple[float | int, ...]


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """One data signal as the codec sees it.

    Attributes
    ----------
    name, unit:
        As in the DBC.
    start, length:
        Little-endian start bit and bit length.
    signed:
        Two's-complement raw value.
    scale, offset:
        ``physical = raw * scale + offset``; ``scale`` is also the resolution.
    minimum, maximum:
        The DBC range, to which encoding saturates.
    raw_min, raw_max:
        The raw values encoding ``minimum`` and ``maximum``.
    choices:
        Value table ``{raw: name}`` (empty when none).
    """

    name: str
    unit: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    raw_min: int
    raw_max: int
    choices: Mapping[int, str]

    @property
    def resolution(self) -> float:
        """The physical value of one raw step (``abs(scale)``)."""
        return abs(self.scale)

    @property
    def is_integer(self) -> bool:
        """``True`` when decoded values are ``int`` (factor 1, offset 0)."""
        return self.scale == 1 and self.offset == 0


class MessageCodec:
    """Encoder and decoder of one message, generated from the DBC.

    Attributes
    ----------
    name, frame_id, length:
        As in the DBC (``length`` is always 8).
    period:
        Cycle time [s] (``GenMsgCycleTime`` / 1000).
    senders, receivers:
        Node names.
    signals:
        The data signals, in codec order.
    names:
        ``signals``' names, in codec order.
    e2e:
        Where the E2E fields are and the data ID, or ``None`` when not protected.
    source:
        The generated Python source (for reading and debugging).
    decode:
        ``decode(data) -> tuple`` of physical values; ``ValueError`` when ``len(data) != 8``.
    encode:
        ``encode(values) -> bytes``; E2E fields, if any, are left 0.
    decode_protected:
        ``decode_protected(data) -> (values, counter, crc_ok)``.
    encode_protected:
        ``encode_protected(values, counter) -> bytes`` with the counter and CRC filled in.
    """

    __slots__ = (
        "name", "frame_id", "length", "period", "senders", "receivers", "signals", "names",
        "e2e", "source", "decode", "encode", "decode_protected", "encode_protected", "_index",
    )

    def __init__(self, message: Message, e2e: E2ELayout | None) -> None:
        self.name: str = message.name
        self.frame_id: int = message.frame_id
        self.length: int = message.length
        self.period: float = message.cycle_time / 1000.0
        self.senders: tuple[str, ...] = tuple(message.senders)
        self.receivers: frozenset[str] = frozenset(message.receivers)
        self.e2e = e2e
        e2e_names = {e2e.crc_signal, e2e.counter_signal} if e2e else set()
        self.signals: tuple[SignalSpec, ...] = tuple(
            _spec(signal)
            for signal in sorted(message.signals, key=_start_bit)
            if signal.name not in e2e_names
        )
        self.names: tuple[str, ...] = tuple(spec.name for spec in self.signals)
        self._index = {name: i for i, name in enumerate(self.names)}
        self.source = _generate(self.name, self.signals, e2e)
        namespace = _namespace(self.name, self.names, e2e)
        exec(compile(self.source, f"<sbwbus codec {self.name}>", "exec"), namespace)  # noqa: S102
        self.decode: Callable[[bytes], Values] = namespace["decode"]
        self.encode: Callable[[Sequence[float]], bytes] = namespace["encode"]
        self.decode_protected: Callable[[bytes], tuple[Values, int, bool]] = namespace[
            "decode_protected"
        ]
        self.encode_protected: Callable[[Sequence[float], int], bytes] = namespace[
            "encode_protected"
        ]

    @property
    def data_id(self) -> int | None:
        """The E2E data ID, or ``None`` when the message is not protected."""
        return None if self.e2e is None else self.e2e.data_id

    @property
    def protected(self) -> bool:
        """``True`` when the message carries an E2E counter and CRC."""
        return self.e2e is not None

    def index(self, name: str) -> int:
        """Return the position of signal ``name`` in the value tuples.

        Raises
        ------
        KeyError
            ``name`` is not a data signal of this message.
        """
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(
                f"message '{self.name}' has no data signal '{name}'; it has {list(self.names)}"
            ) from None

    def as_dict(self, values: Sequence[float]) -> dict[str, float]:
        """Return ``{signal name: value}`` for a value tuple in codec order."""
        return dict(zip(self.names, values, strict=True))

    def from_dict(self, mapping: Mapping[str, float]) -> Values:
        """Return the value tuple in codec order from ``{signal name: value}``.

        Raises
        ------
        KeyError
            A signal of the message is missing from ``mapping``, or ``mapping`` names a signal
            the message does not have.
        """
        unknown = set(mapping) - set(self.names)
        if unknown:
            raise KeyError(f"message '{self.name}' has no data signal(s) {sorted(unknown)}")
        try:
            return tuple(mapping[name] for name in self.names)
        except KeyError as error:
            raise KeyError(f"message '{self.name}': no value for signal {error}") from None

    def __repr__(self) -> str:
        return (
            f"MessageCodec({self.name!r}, frame_id=0x{self.frame_id:03X}, "
            f"names={self.names!r}, data_id={self.data_id!r})"
        )


class Codec:
    """All message codecs of one DBC.

    Parameters
    ----------
    database:
        A validated cantools database (see :func:`sbwbus.dbc.load_dbc`).
    source:
        The file it came from.

    Attributes
    ----------
    database:
        The cantools database (the reference codec, and everything the fast codec ignores).
    source:
        The DBC file.
    messages:
        Every :class:`MessageCodec`, in DBC order.
    by_frame_id:
        ``{frame_id: MessageCodec}`` (read-only).
    """

    __slots__ = ("database", "source", "messages", "by_frame_id", "_by_name")

    def __init__(self, database: Database, source: str) -> None:
        self.database = database
        self.source = source
        self.messages: tuple[MessageCodec, ...] = tuple(
            MessageCodec(message, e2e_layout(database, message, source))
            for message in database.messages
        )
        self._by_name = {codec.name: codec for codec in self.messages}
        self.by_frame_id: Mapping[int, MessageCodec] = MappingProxyType(
            {codec.frame_id: codec for codec in self.messages}
        )

    def __getitem__(self, name: str) -> MessageCodec:
        """Return the codec of message ``name``; ``KeyError`` naming the known messages."""
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(
                f"{self.source}: no message '{name}'; messages are {list(self._by_name)}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def require(self, required: Mapping[str, Iterable[str]]) -> None:
        """Check that the DBC has every message and data signal of ``{message: signals}``.

        The one check of what a DBC must hold for a user (the ECU's inputs and outputs, the
        plant's frames): :func:`load_database` ``require=`` and the apps call it.

        Raises
        ------
        ConfigError
            The first missing message or signal, naming the DBC file.
        """
        for name, signals in required.items():
            codec = self._by_name.get(name)
            if codec is None:
                raise ConfigError(f"required message '{name}' is missing", self.source)
            for signal in signals:
                if signal not in codec.names:
                    raise ConfigError(f"message '{name}' (0x{codec.frame_id:03X}): required signal "
                                      f"'{signal}' is missing", self.source)

    def __iter__(self) -> Iterator[MessageCodec]:
        return iter(self.messages)

    def __len__(self) -> int:
        return len(self.messages)

    def sent_by(self, node: str) -> tuple[MessageCodec, ...]:
        """Return the messages ``node`` sends, in DBC order."""
        return tuple(codec for codec in self.messages if node in codec.senders)

    def received_by(self, node: str) -> tuple[MessageCodec, ...]:
        """Return the messages ``node`` receives, in DBC order."""
        return tuple(codec for codec in self.messages if node in codec.receivers)


def load_database(
    path: str | os.PathLike[str],
    require: Mapping[str, Iterable[str]] | None = None,
) -> Codec:
    """Load and validate a DBC and generate its fast codecs.

    Parameters
    ----------
    path:
        The DBC file (the project's is :data:`sbwbus.dbc.DEFAULT_DBC_PATH`).
    require:
        Optional ``{message name: signal names}`` the caller needs, e.g.
        ``{"SasSteering": ["SteerAngle", "SteerRate"]}``.

    Returns
    -------
    Codec

    Raises
    ------
    ConfigError
        Missing file, parse error, a broken contract rule (DLC, E2E, cycle time, range …) or a
        required message/signal missing; one line naming the file and what is wrong.
    """
    codec = Codec(load_dbc(path), os.fspath(path))
    codec.require(require or {})
    return codec


def _start_bit(signal: Signal) -> int:
    """Sort key: the little-endian start bit."""
    return signal.start


def _spec(signal: Signal) -> SignalSpec:
    """Build the codec view of one cantools signal."""
    raw_min, raw_max = raw_range(signal)
    choices = {int(raw): str(name) for raw, name in (signal.choices or {}).items()}
    return SignalSpec(
        name=signal.name,
        unit=signal.unit or "",
        start=signal.start,
        length=signal.length,
        signed=signal.is_signed,
        scale=signal.scale,
        offset=signal.offset,
        minimum=signal.minimum,
        maximum=signal.maximum,
        raw_min=raw_min,
        raw_max=raw_max,
        choices=MappingProxyType(choices),
    )


# --------------------------------------------------------------------------- code generation


def _namespace(name: str, names: tuple[str, ...], e2e: E2ELayout | None) -> dict[str, object]:
    """Globals of the generated functions: the CRC table and the slow error paths."""

    def length_error(data: bytes) -> ValueError:
        return ValueError(
            f"message '{name}': payload must be {FRAME_LENGTH} bytes, got {len(data)}"
        )

    def count_error(values: Sequence[float]) -> TypeError:
        count = len(values) if hasattr(values, "__len__") else "?"
        return TypeError(
            f"message '{name}': expected {len(names)} values {list(names)}, got {count}"
        )

    def nan_error(values: Sequence[float]) -> ValueError:
        bad = [n for n, v in zip(names, values) if v != v]  # noqa: PLR0124  (NaN test)
        return ValueError(
            f"message '{name}': signal(s) {bad} are NaN; NaN must not reach the bus"
        )

    def counter_error(counter: int) -> ValueError:
        return ValueError(
            f"message '{name}': E2E counter must be in 0..15 (0..{COUNTER_MAX} in sequence), "
            f"got {counter!r}"
        )

    def unprotected(*_: object) -> None:
        raise TypeError(f"message '{name}' is not E2E protected (no E2EDataId in the DBC)")

    return {
        "_T": CRC8_J1850_TABLE,
        "_from_bytes": int.from_bytes,
        "_length_error": length_error,
        "_count_error": count_error,
        "_nan_error": nan_error,
        "_counter_error": counter_error,
        "_unprotected": unprotected,
        "_CRC_START": e2e_crc_start(e2e.data_id) if e2e else 0,
    }


def _num(value: float) -> str:
    """Exact Python literal of a number."""
    return repr(value)


def _decode_expr(spec: SignalSpec) -> str:
    """Expression computing the physical value of ``spec`` from the payload integer ``v``."""
    mask = (1 << spec.length) - 1
    field = f"v >> {spec.start}" if spec.start else "v"
    if spec.start + spec.length < 64:
        field = f"{field} & {mask}"
    if spec.signed:
        half = 1 << (spec.length - 1)
        raw = f"(({field} ^ {half}) - {half})"
    else:
        raw = f"({field})"
    if spec.is_integer:
        return raw
    if spec.offset == 0:
        return f"{raw} * {_num(spec.scale)}"
    return f"({raw} * {_num(spec.scale)} + {_num(spec.offset)})"


def _encode_lines(index: int, spec: SignalSpec) -> list[str]:
    """Statements turning physical ``v<i>`` into the shifted raw field ``r<i>``."""
    low = spec.raw_min * spec.scale + spec.offset
    high = spec.raw_max * spec.scale + spec.offset
    if low > high:
        low, high = high, low
    low_s, high_s = _num(low), _num(high)
    value = f"v{index}"
    clamped = f"({low_s} if {value} < {low_s} else {high_s} if {value} > {high_s} else {value})"
    if spec.is_integer:
        raw = f"round({clamped})"
    elif spec.offset == 0:
        raw = f"round({clamped} / {_num(spec.scale)})"
    else:
        raw = f"round(({clamped} - {_num(spec.offset)}) / {_num(spec.scale)})"
    if spec.signed:
        raw = f"({raw} & {(1 << spec.length) - 1})"
    shift = f" << {spec.start}" if spec.start else ""
    return [f"r{index} = {raw}{shift}"]


def _generate(name: str, signals: tuple[SignalSpec, ...], e2e: E2ELayout | None) -> str:
    """Return the Python source of decode/encode/decode_protected/encode_protected."""
    count = len(signals)
    values = ", ".join(f"v{i}" for i in range(count))
    unpack = f"{values}, = values" if count == 1 else f"{values} = values"
    decoded = ", ".join(_decode_expr(spec) for spec in signals)
    decoded = f"({decoded},)" if count == 1 else f"({decoded})"
    convert = [line for i, spec in enumerate(signals) for line in _encode_lines(i, spec)]
    packed = " | ".join(f"r{i}" for i in range(count))
    to_bytes = f"to_bytes({FRAME_LENGTH}, 'little')"

    to_raw = [
        "    try:",
        f"        {unpack}",
        "    except ValueError:",
        "        raise _count_error(values) from None",
        "    try:",
        *(f"        {line}" for line in convert),
        "    except ValueError:",
        "        raise _nan_error(values) from None",
    ]
    lines = [
        f"# generated from the DBC for message {name}",
        "def decode(data):",
        f"    if len(data) != {FRAME_LENGTH}:",
        "        raise _length_error(data)",
        "    v = _from_bytes(data, 'little')",
        f"    return {decoded}",
        "",
        "def encode(values):",
        *to_raw,
        f"    return ({packed}).{to_bytes}",
        "",
    ]
    if e2e is None:
        lines += [
            "decode_protected = _unprotected",
            "encode_protected = _unprotected",
        ]
        return "\n".join(lines) + "\n"

    crc_bytes = [i for i in range(FRAME_LENGTH) if i != e2e.crc_byte]
    crc_steps = [f"c = _T[_CRC_START ^ b[{crc_bytes[0]}]]"]
    crc_steps += [f"c = _T[c ^ b[{i}]]" for i in crc_bytes[1:]]
    crc_shift = f" << {8 * e2e.crc_byte}" if e2e.crc_byte else ""
    lines += [
        "def decode_protected(b):",
        f"    if len(b) != {FRAME_LENGTH}:",
        "        raise _length_error(b)",
        "    v = _from_bytes(b, 'little')",
        *(f"    {step}" for step in crc_steps),
        f"    return {decoded}, v >> {e2e.counter_start} & 15, "
        f"(c ^ {CRC8_J1850_XOROUT}) == b[{e2e.crc_byte}]",
        "",
        "def encode_protected(values, counter):",
        "    if counter >> 4:",
        "        raise _counter_error(counter)",
        *to_raw,
        f"    x = {packed} | counter << {e2e.counter_start}",
        f"    b = x.{to_bytes}",
        *(f"    {step}" for step in crc_steps),
        f"    return (x | (c ^ {CRC8_J1850_XOROUT}){crc_shift}).{to_bytes}",
    ]
    return "\n".join(lines) + "\n"
