"""Property-based fuzzing of the fast codec (sbwbus/codec.py) over every message of the DBC.

- encode then decode gives every value back to half a resolution step, over each signal's whole
  DBC range (integers over their raw range); the E2E counter and CRC come back with it;
- any value beyond the range, ±inf included, saturates to the range; NaN is a ValueError
  naming the message; the wrong number of values a TypeError;
- any 8-byte payload decodes (to values inside the raw field) as cantools decodes it, and any
  other length is a ValueError.

Deterministic (``derandomize=True``).
"""

from __future__ import annotations

import math

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sbwbus.codec import MessageCodec, load_database
from sbwbus.dbc import DEFAULT_DBC_PATH

CODEC = load_database(DEFAULT_DBC_PATH)
REFERENCE = cantools.database.load_file(DEFAULT_DBC_PATH)
NAMES = [message.name for message in CODEC]
SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def in_range(spec):
    if spec.is_integer:
        return st.integers(spec.raw_min, spec.raw_max)
    return st.one_of(st.floats(spec.minimum, spec.maximum),
                     st.sampled_from((spec.minimum, spec.maximum)))


def beyond(spec):
    """Any number, out of range ones and ±inf included (no NaN)."""
    return st.one_of(in_range(spec), st.floats(allow_nan=False),
                     st.integers(-2 ** 70, 2 ** 70))


def encode(message: MessageCodec, values, counter: int) -> bytes:
    return message.encode_protected(values, counter) if message.protected \
        else message.encode(values)


@st.composite
def message_values(draw, values_of):
    message = CODEC[draw(st.sampled_from(NAMES))]
    return message, [draw(values_of(spec)) for spec in message.signals], draw(st.integers(0, 14))


@settings(max_examples=3000, **SETTINGS)
@given(case=message_values(in_range))
def test_round_trip_over_every_signal_range(case):
    message, values, counter = case
    data = encode(message, values, counter)
    assert len(data) == 8
    decoded = message.decode(data)
    for spec, value, back in zip(message.signals, values, decoded):
        if spec.is_integer:
            assert back == value and isinstance(back, int)
        else:
            assert abs(back - value) <= spec.resolution / 2 * (1 + 1e-9) + 1e-12, spec.name
            assert spec.minimum - 1e-9 <= back <= spec.maximum + 1e-9
    if message.protected:
        values_back, counter_back, crc_ok = message.decode_protected(data)
        assert (values_back, counter_back, crc_ok) == (decoded, counter, True)
    assert encode(message, decoded, counter) == data          # a decoded tuple is a fixed point


@settings(max_examples=3000, **SETTINGS)
@given(case=message_values(beyond))
def test_any_number_saturates_to_the_dbc_range(case):
    message, values, counter = case
    decoded = message.decode(encode(message, values, counter))
    for spec, value, back in zip(message.signals, values, decoded):
        step = spec.resolution
        assert spec.minimum - step <= back <= spec.maximum + step, spec.name
        if value >= spec.maximum:
            assert back == pytest.approx(spec.maximum, abs=step)
        elif value <= spec.minimum:
            assert back == pytest.approx(spec.minimum, abs=step)


@settings(max_examples=500, **SETTINGS)
@given(case=message_values(in_range), where=st.integers(0, 10), width=st.integers(0, 3))
def test_nan_is_refused_and_the_wrong_count_is_a_type_error(case, where, width):
    message, values, counter = case
    values[where % len(values)] = math.nan
    with pytest.raises(ValueError, match=f"message '{message.name}'.*NaN"):
        encode(message, values, counter)
    count = len(values) + width + 1
    with pytest.raises(TypeError, match=f"message '{message.name}': expected"):
        encode(message, [0.0] * count, counter)


@settings(max_examples=3000, **SETTINGS)
@given(name=st.sampled_from(NAMES), data=st.binary(min_size=8, max_size=8))
def test_any_payload_decodes_as_cantools_decodes_it(name, data):
    message = CODEC[name]
    decoded = message.as_dict(message.decode(data))
    reference = REFERENCE.get_message_by_name(name).decode(data, decode_choices=False,
                                                           scaling=True)
    for spec in message.signals:
        assert decoded[spec.name] == pytest.approx(reference[spec.name], rel=1e-12, abs=1e-12)
    if message.protected:
        values, counter, crc_ok = message.decode_protected(data)
        assert 0 <= counter <= 15 and isinstance(crc_ok, bool)


@settings(max_examples=500, **SETTINGS)
@given(name=st.sampled_from(NAMES),
       data=st.binary(max_size=64).filter(lambda payload: len(payload) != 8))
def test_any_other_length_is_a_value_error(name, data):
    message = CODEC[name]
    with pytest.raises(ValueError, match="payload must be 8 bytes"):
        message.decode(data)
    if message.protected:
        with pytest.raises(ValueError, match="payload must be 8 bytes"):
            message.decode_protected(data)
