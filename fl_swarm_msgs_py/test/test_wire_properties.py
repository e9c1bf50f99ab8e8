"""Property-based tests of the wire format over random messages and random damage.

The properties, stated honestly:

- ``encoded_size`` equals ``len(encode(...))`` for every message, encoding and tag setting.
- Decoding an encoded message returns the same fields, bit-exact bool/integer tensors, and
  float tensors within the encoding's bound.
- Decoding any byte string returns a message or raises ``WireFormatError``; nothing else.
- A strict prefix of a payload, and a payload with bytes inserted anywhere, always raise: every
  length in the frame is checked exactly.
- Random corruption only ever yields the typed error: a bit flip anywhere, and any overwritten
  span that changes a byte, raise ``WireFormatError``. The CRC-32 trailer makes this so; it
  catches every burst of up to 32 bits for certain and longer random damage but for one time in
  2**32, which no test run reaches.
- With an authentication key, every bit flip anywhere raises.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fl_swarm_msgs_py.wire import (
    TRANSITION_KEYS,
    Encoding,
    ExperienceDownload,
    ExperienceUpload,
    GlobalModel,
    ModelUpload,
    RoundStatus,
    WireFormatError,
    decode,
    encode,
    encoded_size,
    tensor_spec,
)

PROPERTY_SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)

names = st.from_regex(r"[A-Za-z0-9_./\-]{1,10}", fullmatch=True)
shapes = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)
big_ints = st.integers(0, 2**63 - 1)
robot_ids = st.lists(st.integers(0, 2**63 - 1), max_size=4).map(tuple)
texts = st.text(max_size=20)
encodings = st.sampled_from(list(Encoding))
EXACT_DTYPES = [np.bool_, np.uint8, np.int8, np.int16, np.int32, np.int64]
FLOAT_DTYPES = [np.float16, np.float32, np.float64]


@st.composite
def tensors_of_any_dtype(draw: st.DrawFn, shape: tuple[int, ...] | None = None) -> np.ndarray:
    shape = draw(shapes) if shape is None else shape
    if draw(st.booleans()):
        dtype = draw(st.sampled_from(FLOAT_DTYPES))
        width = 16 if dtype is np.float16 else 32  # values exact in float32
        elements = st.floats(-1000, 1000, width=width, allow_subnormal=True)
        return draw(hnp.arrays(dtype, shape, elements=elements))
    return draw(hnp.arrays(draw(st.sampled_from(EXACT_DTYPES)), shape))


tensor_dicts = st.dictionaries(names, tensors_of_any_dtype(), max_size=5)


@st.composite
def experience_uploads(draw: st.DrawFn) -> ExperienceUpload:
    n, obs_dim, act_dim = draw(st.integers(0, 6)), draw(st.integers(1, 5)), draw(st.integers(1, 3))
    obs_shape = (n, obs_dim)
    shapes_by_key = {
        "obs": obs_shape,
        "action": (n, act_dim),
        "reward": draw(st.sampled_from([(n,), (n, 1)])),
        "next_obs": obs_shape,
        "done": (n,),
    }
    tensors = {key: draw(tensors_of_any_dtype(shapes_by_key[key])) for key in TRANSITION_KEYS}
    return ExperienceUpload(robot_id=draw(big_ints), round=draw(big_ints), tensors=tensors)


messages = st.one_of(
    st.builds(
        ModelUpload,
        robot_id=big_ints,
        round=big_ints,
        strategy=texts,
        tensors=tensor_dicts,
        num_samples=big_ints,
        metrics=st.dictionaries(
            texts, st.floats(allow_nan=False, allow_infinity=False), max_size=3
        ),
    ),
    st.builds(
        GlobalModel, round=big_ints, strategy=texts, tensors=tensor_dicts, contributors=robot_ids
    ),
    experience_uploads(),
    st.builds(ExperienceDownload, round=big_ints, tensors=tensor_dicts),
    st.builds(
        RoundStatus,
        round=big_ints,
        state=texts,
        expected=robot_ids,
        received=robot_ids,
        message=st.text(max_size=60),
    ),
)


def decode_or_error(payload: bytes, **kwargs: object) -> object:
    """The decoded message, or the WireFormatError; any other exception fails the test."""
    try:
        return decode(payload, **kwargs)
    except WireFormatError as error:
        return error


@PROPERTY_SETTINGS
@given(message=messages, encoding=encodings, tagged=st.booleans())
def test_encoded_size_is_exact(message, encoding, tagged):
    key = b"k" if tagged else None
    assert encoded_size(message, encoding, auth_key=key) == len(
        encode(message, encoding, auth_key=key)
    )


@PROPERTY_SETTINGS
@given(message=messages, encoding=encodings)
def test_round_trip_keeps_fields_exact_dtypes_and_float_bounds(message, encoding):
    # Execute
    payload = encode(message, encoding)
    decoded = decode(payload, expected_tensors=message.tensors)

    # Assert
    assert type(decoded) is type(message)
    for field in ("robot_id", "round", *message._FIELDS):
        assert getattr(decoded, field, None) == getattr(message, field, None)
    assert decoded.tensors.keys() == message.tensors.keys()
    for name, original in message.tensors.items():
        got = decoded.tensors[name]
        assert got.shape == original.shape
        if original.dtype.kind != "f":
            assert got.dtype == original.dtype
            np.testing.assert_array_equal(got, original)
            continue
        assert got.dtype == np.float32
        x = original.astype(np.float64)
        error = np.abs(x - got)
        exact = encoding is Encoding.FLOAT32 or (
            original.dtype == np.float16 and encoding is Encoding.FLOAT16
        )
        if exact:
            assert np.all(error == 0)
        elif encoding is Encoding.FLOAT16:
            assert np.all(error <= np.maximum(np.abs(x) * 2.0**-11, 2.0**-25))
        else:
            peak = np.float32(np.max(np.abs(x), initial=0.0))
            scale = max(float(peak / np.float32(127)), 2.0**-149 if peak > 0 else 0.0)
            rounding = np.spacing(np.abs(got)).astype(np.float64) / 2
            assert np.all(error <= scale * (0.5 + 1e-12) + rounding)


@PROPERTY_SETTINGS
@given(message=messages, encoding=encodings, data=st.data())
def test_every_strict_prefix_is_rejected(message, encoding, data):
    payload = encode(message, encoding)
    length = data.draw(st.integers(0, len(payload) - 1))
    assert isinstance(decode_or_error(payload[:length]), WireFormatError)


@PROPERTY_SETTINGS
@given(message=messages, encoding=encodings, data=st.data())
def test_inserted_bytes_are_always_rejected(message, encoding, data):
    payload = encode(message, encoding)
    position = data.draw(st.integers(0, len(payload)))
    inserted = data.draw(st.binary(min_size=1, max_size=9))
    damaged = payload[:position] + inserted + payload[position:]
    assert isinstance(decode_or_error(damaged), WireFormatError)


@PROPERTY_SETTINGS
@given(message=messages, encoding=encodings, data=st.data())
def test_a_bit_flip_anywhere_yields_the_typed_error(message, encoding, data):
    # Prepare
    payload = encode(message, encoding)
    position = data.draw(st.integers(0, len(payload) - 1))
    bit = data.draw(st.integers(0, 7))
    damaged = bytearray(payload)
    damaged[position] ^= 1 << bit
    spec = tensor_spec(decode(payload).tensors)

    # Execute / Assert
    assert isinstance(decode_or_error(bytes(damaged)), WireFormatError)
    assert isinstance(decode_or_error(bytes(damaged), expected_tensors=spec), WireFormatError)


@PROPERTY_SETTINGS
@given(message=messages, encoding=encodings, data=st.data())
def test_overwritten_spans_yield_the_typed_error(message, encoding, data):
    payload = encode(message, encoding)
    start = data.draw(st.integers(0, len(payload) - 1))
    junk = data.draw(st.binary(min_size=1, max_size=16))
    damaged = (payload[:start] + junk + payload[start + len(junk) :])[: len(payload)]
    assume(damaged != payload)
    assert isinstance(decode_or_error(damaged), WireFormatError)


@PROPERTY_SETTINGS
@given(junk=st.binary(max_size=300), prefixed=st.booleans())
def test_random_bytes_are_rejected(junk, prefixed):
    payload = (b"FLSW" + junk) if prefixed else junk
    assert isinstance(decode_or_error(payload), WireFormatError)


@settings(max_examples=60, deadline=None)
@given(message=messages, encoding=encodings, data=st.data())
def test_with_a_key_every_bit_flip_is_rejected(message, encoding, data):
    payload = encode(message, encoding, auth_key=b"swarm key")
    position = data.draw(st.integers(0, len(payload) - 1))
    damaged = bytearray(payload)
    damaged[position] ^= 1 << data.draw(st.integers(0, 7))
    assert isinstance(decode_or_error(bytes(damaged), auth_key=b"swarm key"), WireFormatError)
