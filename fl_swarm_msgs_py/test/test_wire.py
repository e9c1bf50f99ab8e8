"""The wire format without ROS: round trips, exact sizes, error bounds and every rejection."""

from __future__ import annotations

import ast
import json
import struct
import tracemalloc
import zlib
from dataclasses import FrozenInstanceError
from pathlib import Path

import numpy as np
import pytest
import safetensors.numpy

from fl_swarm_msgs_py import wire
from fl_swarm_msgs_py.wire import (
    DEFAULT_MAX_BYTES,
    MAGIC,
    SCALE_SUFFIX,
    SCHEMA_VERSION,
    Encoding,
    ExperienceDownload,
    ExperienceUpload,
    GlobalModel,
    Kind,
    ModelUpload,
    RejectReason,
    RoundStatus,
    WireFormatError,
    decode,
    describe,
    encode,
    encoded_size,
    messages_equal,
    peek_header,
    tensor_spec,
)


def model_tensors(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "actor.fc1.weight": rng.normal(0.0, 0.3, (16, 26)).astype(np.float32),
        "actor.fc1.bias": rng.normal(0.0, 0.1, 16).astype(np.float32),
        "actor.out.weight": rng.normal(0.0, 0.3, (2, 16)).astype(np.float32),
        "critic.fc2.weight": rng.normal(0.0, 0.3, (8, 18)).astype(np.float32),
        "critic.out.bias": np.zeros(1, np.float32),
    }


def transitions(n: int = 12, seed: int = 1) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.uniform(0.0, 3.5, (n, 26)).astype(np.float32),
        "action": rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32),
        "reward": rng.normal(0.0, 10.0, n).astype(np.float32),
        "next_obs": rng.uniform(0.0, 3.5, (n, 26)).astype(np.float32),
        "done": rng.random(n) < 0.1,
    }


def every_kind() -> list[wire.Message]:
    return [
        ModelUpload(
            robot_id=3,
            round=7,
            strategy="fedavg",
            tensors=model_tensors(),
            num_samples=2048,
            metrics={"episodic_return": 12.5, "success_rate": 0.25},
        ),
        GlobalModel(round=7, strategy="fedavg", tensors=model_tensors(2), contributors=(0, 3, 5)),
        ExperienceUpload(robot_id=5, round=2, tensors=transitions()),
        ExperienceDownload(round=2, tensors=transitions(30, seed=4)),
        RoundStatus(
            round=7,
            state="collecting",
            expected=(0, 3, 5),
            received=(3,),
            message="waiting for robots 0 and 5 — ünïcode too",
        ),
    ]


KIND_IDS = [kind.value for kind in Kind]


def seal(frame: bytes) -> bytes:
    """``frame`` with the CRC-32 trailer a sender appends: a hand-made payload is not damaged."""
    return frame + struct.pack("<I", zlib.crc32(frame))


def unsealed(payload: bytes) -> bytes:
    return payload[: -wire.CRC_BYTES]


def split(payload: bytes) -> tuple[dict[str, object], int, int]:
    """(header, offset of the safetensors blob, offset of its tensor data) of a payload."""
    (header_length,) = struct.unpack_from("<I", payload, 4)
    header = json.loads(payload[8 : 8 + header_length])
    blob = 8 + header_length
    (table_length,) = struct.unpack_from("<Q", payload, blob)
    return header, blob, blob + 8 + table_length


def reframe(payload: bytes, **changes: object) -> bytes:
    """``payload`` with header fields changed (None deletes), in canonical form."""
    header, blob, _ = split(payload)
    for key, value in changes.items():
        if value is None:
            header.pop(key)
        else:
            header[key] = value
    raw = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    return seal(MAGIC + struct.pack("<I", len(raw)) + raw + unsealed(payload)[blob:])


def with_blob(payload: bytes, tensors: dict[str, np.ndarray]) -> bytes:
    """``payload`` with its safetensors blob replaced by one holding ``tensors``."""
    _, blob, _ = split(payload)
    return seal(payload[:blob] + safetensors.numpy.save(tensors))


def rejection(payload: bytes, **kwargs: object) -> RejectReason:
    with pytest.raises(WireFormatError) as caught:
        decode(payload, **kwargs)
    assert str(caught.value).startswith(caught.value.reason.value + ": ")
    return caught.value.reason


# ------------------------------------------------------------------------------ round trips


@pytest.mark.parametrize("message", every_kind(), ids=KIND_IDS)
def test_float32_round_trip_is_exact_for_every_kind(message):
    # Execute
    decoded = decode(encode(message), expected_kind=message.KIND)

    # Assert
    assert messages_equal(decoded, message)


@pytest.mark.parametrize("encoding", list(Encoding))
@pytest.mark.parametrize("message", every_kind(), ids=KIND_IDS)
def test_every_kind_and_encoding_round_trips_within_its_bound(message, encoding):
    # Execute
    payload = encode(message, encoding)
    decoded = decode(payload, expected_tensors=tensor_spec(message.tensors))

    # Assert
    assert len(payload) == encoded_size(message, encoding)
    assert peek_header(payload).encoding is encoding
    assert type(decoded) is type(message)
    for field in ("robot_id", "round", *message._FIELDS):
        assert getattr(decoded, field, None) == getattr(message, field, None)
    for name, original in message.tensors.items():
        got = decoded.tensors[name]
        if original.dtype == np.bool_:
            np.testing.assert_array_equal(got, original)
            assert got.dtype == np.bool_
            continue
        assert got.dtype == np.float32
        bound = {
            Encoding.FLOAT32: 0.0,
            Encoding.FLOAT16: np.abs(original).max() * 2.0**-11,
            Encoding.INT8: np.abs(original).max() / 127 * (0.5 + 1e-5),
        }[encoding]
        assert np.max(np.abs(got - original), initial=0.0) <= bound


def test_decoded_tensors_are_writable_and_sorted_and_messages_are_frozen():
    # Prepare
    message = every_kind()[0]

    # Execute
    decoded = decode(encode(message, Encoding.INT8))

    # Assert
    assert list(decoded.tensors) == sorted(message.tensors)
    assert all(a.flags.writeable for a in decoded.tensors.values())
    with pytest.raises(FrozenInstanceError):
        decoded.round = 8
    with pytest.raises(TypeError):
        decoded.tensors["actor.fc1.bias"] = np.zeros(1)


def test_exact_dtypes_travel_bit_exactly_under_every_encoding():
    # Prepare
    tensors = {
        "flags": np.array([True, False, True]),
        "u8": np.arange(256, dtype=np.uint8),
        "i8": np.array([-128, 0, 127], np.int8),
        "i16": np.array([-32768, 7], np.int16),
        "i32": np.array([[1, -2], [3, 2**31 - 1]], np.int32),
        "i64": np.array([-(2**63), 2**63 - 1], np.int64),
        "big_endian": np.array([1, -2, 2**30], dtype=">i4"),
        "scalar": np.array(True),
        "strided": np.arange(12, dtype=np.int16).reshape(3, 4).T,
    }
    message = ExperienceDownload(round=1, tensors=tensors)

    for encoding in Encoding:
        # Execute
        decoded = decode(encode(message, encoding))

        # Assert
        for name, original in tensors.items():
            assert decoded.tensors[name].dtype == original.dtype.newbyteorder("=")
            np.testing.assert_array_equal(decoded.tensors[name], original)


def test_big_endian_scalar_and_strided_floats_keep_values_and_shapes():
    tensors = {
        "x": np.array([1.5, -2.25], dtype=">f8"),
        "scalar": np.array(0.5, np.float32),
        "transposed": np.arange(6, dtype=np.float32).reshape(2, 3).T,
    }
    message = ExperienceDownload(round=1, tensors=tensors)
    for encoding in (Encoding.FLOAT32, Encoding.FLOAT16):
        decoded = decode(encode(message, encoding)).tensors
        for name, original in tensors.items():
            assert decoded[name].shape == original.shape
            np.testing.assert_array_equal(decoded[name], original)


def test_float_done_flags_survive_int8_exactly():
    # Prepare
    tensors = transitions()
    tensors["done"] = tensors["done"].astype(np.float32)
    message = ExperienceUpload(robot_id=1, round=0, tensors=tensors)

    # Execute
    decoded = decode(encode(message, Encoding.INT8))

    # Assert
    np.testing.assert_array_equal(decoded.tensors["done"], tensors["done"])


# ------------------------------------------------------------------------------ error bounds


def test_int8_error_is_at_most_half_a_scale_per_tensor():
    # Prepare: tensors of very different magnitudes, including an all-zero one and a
    # subnormal one whose scale would underflow.
    rng = np.random.default_rng(5)
    tensors = {
        "small": rng.normal(0, 1e-3, 500).astype(np.float32),
        "large": rng.normal(0, 1e3, (20, 30)).astype(np.float32),
        "skewed": np.concatenate([rng.normal(0, 0.01, 99), [5.0]]).astype(np.float32),
        "zeros": np.zeros((3, 3), np.float32),
        "tiny": np.array([1e-44, -3e-45, 0.0], np.float32),
    }
    message = ExperienceDownload(round=0, tensors=tensors)
    payload = encode(message, Encoding.INT8)
    blob = safetensors.numpy.load(unsealed(payload)[split(payload)[1] :])

    # Execute
    decoded = decode(payload)

    # Assert: scale = max|x| / 127, |error| <= scale / 2 plus the float32 rounding of x_hat.
    for name, x in tensors.items():
        scale = np.float64(blob[name + SCALE_SUFFIX])
        expected_scale = np.float32(np.abs(x).max()) / np.float32(127)
        assert scale == expected_scale or (expected_scale == 0 and np.abs(x).max() > 0)
        x_hat = decoded.tensors[name]
        error = np.abs(x.astype(np.float64) - x_hat.astype(np.float64))
        rounding = np.spacing(np.abs(x_hat)).astype(np.float64) / 2
        assert np.all(error <= scale * (0.5 + 1e-12) + rounding), name
        assert blob[name].dtype == np.int8 and np.abs(blob[name].astype(int)).max() <= 127


def test_float16_error_is_relative_2_to_minus_11():
    # Prepare: normal range up to the float16 limit and the subnormal range below 2**-14.
    rng = np.random.default_rng(6)
    x = np.concatenate(
        [
            rng.uniform(-65000, 65000, 1000),
            rng.normal(0, 1, 1000),
            rng.uniform(-(2.0**-14), 2.0**-14, 1000),
        ]
    ).astype(np.float32)
    message = ExperienceDownload(round=0, tensors={"x": x})

    # Execute
    x_hat = decode(encode(message, Encoding.FLOAT16)).tensors["x"]

    # Assert
    error = np.abs(x.astype(np.float64) - x_hat)
    assert np.all(error <= np.maximum(np.abs(x) * 2.0**-11, 2.0**-25))


def test_float16_overflow_is_refused_at_encode():
    for big in (70000.0, -65520.0, 65520.0):
        message = ExperienceDownload(round=0, tensors={"x": np.array([1.0, big], np.float32)})
        with pytest.raises(ValueError, match="float16 range"):
            encode(message, Encoding.FLOAT16)
        assert decode(encode(message, Encoding.INT8)).tensors["x"][1] == big
    # Just below the limit rounds to the largest finite float16.
    edge = np.array([-65519.996, 65519.996, 65504.0], np.float32)
    decoded = decode(encode(ExperienceDownload(round=0, tensors={"x": edge}), Encoding.FLOAT16))
    np.testing.assert_array_equal(decoded.tensors["x"], [-65504.0, 65504.0, 65504.0])


# ------------------------------------------------------------------------------ exact sizes


@pytest.mark.parametrize("encoding", list(Encoding))
def test_encoded_size_is_exact_for_a_paper_size_model(encoding):
    # Prepare: actor 26-512-512-2 and critic 26-512-(512+2)-512-1, as torch state dicts.
    rng = np.random.default_rng(7)
    shapes = {
        "actor.fc1.weight": (512, 26),
        "actor.fc1.bias": (512,),
        "actor.fc2.weight": (512, 512),
        "actor.fc2.bias": (512,),
        "actor.out.weight": (2, 512),
        "actor.out.bias": (2,),
        "critic.fc1.weight": (512, 26),
        "critic.fc1.bias": (512,),
        "critic.fc2.weight": (512, 514),
        "critic.fc2.bias": (512,),
        "critic.out.weight": (1, 512),
        "critic.out.bias": (1,),
    }
    tensors = {k: rng.normal(0, 0.05, s).astype(np.float32) for k, s in shapes.items()}
    message = ModelUpload(
        robot_id=0, round=1, strategy="fedavg", tensors=tensors, num_samples=1, metrics={}
    )

    # Execute
    payload = encode(message, encoding)

    # Assert
    assert encoded_size(message, encoding) == len(payload)
    parameters = sum(a.size for a in tensors.values())
    assert parameters == 555_523
    itemsize = {Encoding.FLOAT32: 4, Encoding.FLOAT16: 2, Encoding.INT8: 1}[encoding]
    assert parameters * itemsize < len(payload) < parameters * itemsize + 3000


def test_encoded_size_reads_shapes_not_values():
    # Prepare: a 400 MB tensor that exists only as a broadcast view.
    huge = np.broadcast_to(np.float32(0.5), (20_000, 5_000))
    message = ExperienceDownload(round=0, tensors={"huge": huge})

    # Execute
    tracemalloc.start()
    try:
        sizes = {encoding: encoded_size(message, encoding) for encoding in Encoding}
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()

    # Assert
    assert peak < 1_000_000
    assert sizes[Encoding.FLOAT32] - sizes[Encoding.FLOAT16] == 2 * huge.size
    assert sizes[Encoding.FLOAT16] - sizes[Encoding.INT8] < 2 * huge.size


def test_authenticated_payloads_have_a_32_byte_tag():
    message = every_kind()[0]
    plain, tagged = encode(message), encode(message, auth_key=b"swarm key")
    assert len(tagged) == encoded_size(message, auth_key=b"swarm key")
    # The header says "auth":"hmac-sha256" instead of "auth":null, and the tag follows.
    assert len(tagged) - len(plain) == 32 + len('"hmac-sha256"') - len("null")


# ------------------------------------------------------------------------------ rejections


def test_truncation_at_every_length_is_rejected():
    for message in every_kind():
        payload = encode(message, Encoding.INT8)
        # Small payloads exhaustively, large ones at every 7th length and around each boundary.
        _, blob, data = split(payload)
        lengths = set(range(0, len(payload), 1 if len(payload) < 4000 else 7))
        lengths |= {n for b in (0, 4, 8, blob, blob + 8, data) for n in range(b - 2, b + 3)}
        for length in sorted(n for n in lengths if 0 <= n < len(payload)):
            assert rejection(payload[:length]) is RejectReason.TRUNCATED, length


def test_oversize_payloads_are_refused_before_anything_is_parsed():
    assert rejection(bytes(DEFAULT_MAX_BYTES + 1)) is RejectReason.OVERSIZE
    payload = encode(every_kind()[0])
    assert rejection(payload, max_bytes=len(payload) - 1) is RejectReason.OVERSIZE
    assert rejection(bytearray(payload), max_bytes=100) is RejectReason.OVERSIZE
    assert rejection(memoryview(payload), max_bytes=100) is RejectReason.OVERSIZE
    assert isinstance(decode(memoryview(payload), max_bytes=len(payload)), ModelUpload)


def test_header_problems_each_have_their_reason():
    payload = encode(every_kind()[0])
    assert rejection(b"GARBAGE!" + payload[8:]) is RejectReason.BAD_MAGIC
    assert rejection(reframe(payload, v=SCHEMA_VERSION + 1)) is RejectReason.UNSUPPORTED_VERSION
    assert rejection(reframe(payload, v="1")) is RejectReason.MALFORMED_HEADER
    assert rejection(reframe(payload, kind="gradient")) is RejectReason.UNKNOWN_KIND
    assert rejection(reframe(payload, encoding="int4")) is RejectReason.UNKNOWN_ENCODING
    assert rejection(reframe(payload, round=-1)) is RejectReason.MALFORMED_HEADER
    assert rejection(reframe(payload, round=True)) is RejectReason.MALFORMED_HEADER
    assert rejection(reframe(payload, num_samples=None)) is RejectReason.MALFORMED_HEADER
    assert rejection(reframe(payload, extra=1)) is RejectReason.MALFORMED_HEADER
    assert rejection(reframe(payload, metrics={"x": "high"})) is RejectReason.MALFORMED_HEADER
    assert rejection(reframe(payload, auth="rot13")) is RejectReason.MALFORMED_HEADER
    assert rejection(reframe(payload, robot_id=None)) is RejectReason.MALFORMED_HEADER
    status = encode(every_kind()[4])
    assert rejection(reframe(status, robot_id=3)) is RejectReason.MALFORMED_HEADER
    # A header that parses but is not byte-for-byte canonical.
    header_length = struct.unpack_from("<I", payload, 4)[0]
    version = f'"v":{SCHEMA_VERSION}'.encode()
    spaced = payload[8 : 8 + header_length].replace(version, version.replace(b":", b": "))
    body = unsealed(payload)[8 + header_length :]
    noncanonical = seal(MAGIC + struct.pack("<I", len(spaced)) + spaced + body)
    assert rejection(noncanonical) is RejectReason.MALFORMED_HEADER
    huge = unsealed(reframe(payload, round=1)).replace(b'"round":1', b'"round":1e999')
    huge = seal(MAGIC + struct.pack("<I", struct.unpack_from("<I", huge, 4)[0] + 4) + huge[8:])
    assert rejection(huge) is RejectReason.MALFORMED_HEADER
    too_long = seal(MAGIC + struct.pack("<I", wire.MAX_HEADER_BYTES + 1) + unsealed(payload)[8:])
    assert rejection(too_long) is RejectReason.MALFORMED_HEADER


def test_the_crc_trailer_makes_damage_the_typed_error():
    # Prepare
    payload = encode(every_kind()[0])
    header_length = struct.unpack_from("<I", payload, 4)[0]
    _, _, data = split(payload)

    # Execute / Assert: the trailer is the CRC-32 of everything before it.
    assert payload[-4:] == struct.pack("<I", zlib.crc32(payload[:-4]))
    # A changed digit of the round and a changed weight would each be a valid message: the
    # CRC makes them corrupt.
    other_round = payload.replace(b'"round":7', b'"round":3')
    assert len(other_round) == len(payload)
    assert rejection(other_round) is RejectReason.CORRUPT
    weight = bytearray(payload)
    weight[data + 1] ^= 0x10
    assert rejection(bytes(weight)) is RejectReason.CORRUPT
    assert rejection(payload[:-4] + bytes(4)) is RejectReason.CORRUPT
    assert rejection(payload + b"\0") is RejectReason.CORRUPT
    # The same defects, sealed by the sender, are what they are.
    assert isinstance(decode(seal(unsealed(other_round))), ModelUpload)
    assert rejection(seal(unsealed(payload) + b"\0")) is RejectReason.MALFORMED_TENSORS
    # peek_header checks the CRC too: it never describes a damaged header.
    with pytest.raises(WireFormatError) as caught:
        peek_header(other_round)
    assert caught.value.reason is RejectReason.CORRUPT
    # A schema-1 payload (no trailer) still has its header where v1 put it.
    header = json.loads(payload[8 : 8 + header_length])
    raw = json.dumps({**header, "v": 1}, sort_keys=True, separators=(",", ":")).encode()
    v1 = MAGIC + struct.pack("<I", len(raw)) + raw + unsealed(payload)[8 + header_length :]
    assert rejection(v1) is RejectReason.UNSUPPORTED_VERSION


def test_a_payload_of_the_wrong_kind_is_refused_when_a_kind_is_expected():
    payload = encode(every_kind()[1])
    assert rejection(payload, expected_kind=Kind.MODEL_UPLOAD) is RejectReason.UNEXPECTED_KIND
    assert isinstance(decode(payload, expected_kind=Kind.GLOBAL_MODEL), GlobalModel)


def test_tensor_problems_each_have_their_reason():
    payload = encode(every_kind()[0])
    ok = model_tensors()
    assert rejection(with_blob(payload, {**ok, "bad name!": ok["actor.fc1.bias"]})) is (
        RejectReason.MALFORMED_TENSORS
    )
    half = {**ok, "actor.fc1.bias": ok["actor.fc1.bias"].astype(np.float16)}
    assert rejection(with_blob(payload, half)) is RejectReason.MALFORMED_TENSORS
    double = {**ok, "actor.fc1.bias": ok["actor.fc1.bias"].astype(np.float64)}
    assert rejection(with_blob(payload, double)) is RejectReason.MALFORMED_TENSORS
    unsigned = {**ok, "counts": np.arange(3, dtype=np.uint32)}
    assert rejection(with_blob(payload, unsigned)) is RejectReason.MALFORMED_TENSORS
    int8 = encode(every_kind()[0], Encoding.INT8)
    orphan = {"ghost" + SCALE_SUFFIX: np.array(0.1, np.float32)}
    assert rejection(with_blob(int8, orphan)) is RejectReason.MALFORMED_TENSORS
    bad_scale = {"w": np.ones(3, np.int8), "w" + SCALE_SUFFIX: np.array([0.1], np.float32)}
    assert rejection(with_blob(int8, bad_scale)) is RejectReason.MALFORMED_TENSORS
    negative = {"w": np.ones(3, np.int8), "w" + SCALE_SUFFIX: np.array(-0.1, np.float32)}
    assert rejection(with_blob(int8, negative)) is RejectReason.MALFORMED_TENSORS
    assert rejection(seal(unsealed(payload) + b"\0")) is RejectReason.MALFORMED_TENSORS
    flags = {"f": np.frombuffer(b"\x00\x01\x02", np.uint8).view(np.bool_)}
    assert rejection(with_blob(payload, flags)) is RejectReason.MALFORMED_TENSORS
    experience = encode(every_kind()[2])
    no_done = {k: v for k, v in transitions().items() if k != "done"}
    assert rejection(with_blob(experience, no_done)) is RejectReason.TENSOR_MISMATCH
    status = encode(every_kind()[4])
    assert rejection(with_blob(status, {"x": np.ones(1, np.float32)})) is (
        RejectReason.TENSOR_MISMATCH
    )


def nan_at(payload: bytes, name: str, bits: bytes) -> bytes:
    """``payload`` with the first element of tensor ``name`` overwritten by ``bits``."""
    _, blob, data = split(payload)
    table = json.loads(payload[blob + 8 : data])
    start = data + table[name]["data_offsets"][0]
    return seal(unsealed(payload)[:start] + bits + unsealed(payload)[start + len(bits) :])


def test_nan_and_inf_are_rejected_in_every_encoding():
    # Prepare
    message = every_kind()[1]
    name = "actor.fc1.weight"
    f32, f16, i8 = (encode(message, e) for e in Encoding)

    # Execute / Assert
    assert rejection(nan_at(f32, name, np.float32(np.nan).tobytes())) is RejectReason.NON_FINITE
    assert rejection(nan_at(f32, name, np.float32(-np.inf).tobytes())) is RejectReason.NON_FINITE
    assert rejection(nan_at(f16, name, np.float16(np.inf).tobytes())) is RejectReason.NON_FINITE
    scale = name + SCALE_SUFFIX
    assert rejection(nan_at(i8, scale, np.float32(np.nan).tobytes())) is RejectReason.NON_FINITE
    assert rejection(nan_at(i8, scale, np.float32(3e38).tobytes())) is RejectReason.NON_FINITE
    for bad in (np.nan, np.inf, 1e39):  # 1e39 overflows float32
        tensors = {**model_tensors(), name: np.full((2, 2), bad, np.float64)}
        with pytest.raises(ValueError, match="non-finite"):
            encode(GlobalModel(round=1, strategy="fedavg", tensors=tensors, contributors=()))
    with pytest.raises(ValueError, match="finite"):
        ModelUpload(
            robot_id=1, round=1, strategy="s", tensors={}, num_samples=1, metrics={"r": np.nan}
        )


def test_expected_tensor_spec_mismatch_names_every_difference():
    # Prepare
    message = every_kind()[0]
    payload = encode(message, Encoding.FLOAT16)
    spec = tensor_spec(message.tensors)

    # Execute / Assert
    assert messages_equal(decode(payload, expected_tensors=spec), decode(payload))
    float64_reference = {k: v.astype(np.float64) for k, v in message.tensors.items()}
    assert isinstance(decode(payload, expected_tensors=float64_reference), ModelUpload)
    wrong_shape = {**spec, "actor.fc1.bias": ((17,), "float32")}
    missing = {**spec, "actor.fc3.weight": ((2, 2), np.float32)}
    extra = {k: v for k, v in spec.items() if k != "critic.out.bias"}
    wrong_dtype = {**spec, "critic.out.bias": ((1,), "bool")}
    for expected, text in [
        (wrong_shape, "'actor.fc1.bias' is float32[16], expected float32[17]"),
        (missing, "missing ['actor.fc3.weight']"),
        (extra, "unexpected ['critic.out.bias']"),
        (wrong_dtype, "'critic.out.bias' is float32[1], expected bool[1]"),
    ]:
        with pytest.raises(WireFormatError, match=text.replace("[", r"\[")) as caught:
            decode(payload, expected_tensors=expected)
        assert caught.value.reason is RejectReason.TENSOR_MISMATCH


def test_authentication_is_off_by_default_and_checked_when_keyed():
    # Prepare
    message = every_kind()[0]
    key = b"swarm key"
    tagged = encode(message, auth_key=key)

    # Execute / Assert
    assert messages_equal(decode(tagged, auth_key=key), message)
    assert messages_equal(decode(tagged), message)  # no key: accepted, tag unverified
    assert peek_header(tagged).auth == wire.AUTH_HMAC_SHA256
    assert rejection(tagged, auth_key=b"other key") is RejectReason.AUTH_FAILED
    assert rejection(encode(message), auth_key=key) is RejectReason.AUTH_FAILED
    _, blob, data = split(tagged)
    for position in (10, blob + 3, data + 5, len(tagged) - 1):  # header, table, data, tag
        flipped = bytearray(tagged)
        flipped[position] ^= 0x01
        with pytest.raises(WireFormatError):
            decode(bytes(flipped), auth_key=key)


def test_errors_are_value_errors_with_a_reason():
    with pytest.raises(ValueError) as caught:
        decode(b"")
    assert isinstance(caught.value, WireFormatError)
    assert caught.value.reason is RejectReason.TRUNCATED
    with pytest.raises(TypeError):
        decode("not bytes")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ constructors


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: ExperienceDownload(round=-1, tensors={}), r"round must be in \[0"),
        (lambda: ExperienceDownload(round=True, tensors={}), "round must be an integer"),
        (lambda: ExperienceDownload(round=0, tensors={"a b": np.ones(1)}), "tensor name"),
        (lambda: ExperienceDownload(round=0, tensors={"x:scale": np.ones(1)}), "tensor name"),
        (lambda: ExperienceDownload(round=0, tensors={"c": np.ones(1, np.complex64)}), "dtype"),
        (lambda: ExperienceDownload(round=0, tensors={"l": [1.0]}), "numpy ndarray"),
        (lambda: GlobalModel(round=0, strategy="s", tensors={}, contributors="12"), "sequence"),
        (lambda: RoundStatus(round=0, state="s", expected=(1, -2), received=()), r"expected\[1\]"),
        (
            lambda: ExperienceUpload(
                robot_id=0, round=0, tensors={**transitions(), "done": np.zeros(3, bool)}
            ),
            "share their first axis",
        ),
        (
            lambda: ExperienceUpload(
                robot_id=0, round=0, tensors={**transitions(), "next_obs": np.zeros((12, 3))}
            ),
            "differ in shape",
        ),
    ],
)
def test_constructors_refuse_invalid_fields(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_constructors_normalise_sequences_and_numpy_scalars():
    status = RoundStatus(round=np.int64(4), state="done", expected=[2, 1], received=np.arange(2))
    assert status == RoundStatus(round=4, state="done", expected=(2, 1), received=(0, 1))
    assert type(status.round) is int and status.received == (0, 1)
    upload = ModelUpload(
        robot_id=np.uint8(2), round=0, strategy="s", tensors={}, num_samples=3, metrics={"r": 1}
    )
    assert upload.metrics == {"r": 1.0} and type(upload.metrics["r"]) is float


def test_describe_names_the_header_fields():
    line = describe(peek_header(encode(every_kind()[0], Encoding.INT8)))
    assert line.startswith(f"model_upload v{SCHEMA_VERSION} robot=3 round=7 encoding=int8 size=")
    assert "strategy=fedavg num_samples=2048 metrics={episodic_return:12.5," in line
    status = describe(peek_header(encode(every_kind()[4])))
    assert "state=collecting expected=[0,3,5] received=[3]" in status
    assert "message='waiting for robots 0 and 5" in status


def test_wire_module_stays_pure_and_never_unpickles():
    source = Path(wire.__file__).read_text()
    imported = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert imported.isdisjoint({"pickle", "torch", "rclpy", "std_msgs", "dill", "cloudpickle"})
    assert "np.load" not in source and "allow_pickle" not in source
