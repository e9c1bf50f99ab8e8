"""Versioned, pickle-free payloads for federated learning, carried in std_msgs/UInt8MultiArray.

Every federated message (a robot's model upload, the global model, experience up- and downloads,
round status) is a frozen dataclass here, and :func:`encode` turns it into one byte string::

    offset   size  field
    0        4     magic b"FLSW"
    4        4     H: length of the header, unsigned little-endian
    8        H     header: canonical JSON (ASCII, sorted keys, no blanks), e.g.
                   {"auth":null,"encoding":"int8","kind":"model_upload","metrics":{...},
                    "num_samples":2048,"robot_id":3,"round":7,"strategy":"fedavg","v":2}
    8+H      B     safetensors blob (its own u64 length, JSON tensor table, raw tensor bytes)
    8+H+B    32    HMAC-SHA256 tag, present only when the header says "auth":"hmac-sha256"
    end-4    4     CRC-32 (zlib.crc32) of every byte before it, unsigned little-endian

Why a length-prefixed JSON header rather than safetensors' ``__metadata__``: the header is read
and checked (size cap, magic, version, kind, authentication) before the tensor parser sees a
byte; it holds typed values (ints, lists, floats) instead of strings only; and because the
library writes ``__metadata__`` from a hash map, its bytes are not reproducible, whereas this
header is, so :func:`decode` can insist on the canonical form and :func:`encoded_size` is exact.

Why the CRC: without it a flipped digit of the round number, or of a weight, is a valid payload
of another message, and nothing downstream can tell. With it any damage on the way (every burst
of up to 32 bits, anything else but for one in 2**32) is the typed error ``corrupt``, or
``truncated`` when the frame's own lengths say bytes are missing. It sits last, after the
schema-1 layout's bytes, so that a decoder of either version still reads the other's header and
reports ``unsupported_version``; schema 2 is schema 1 plus this trailer.

Encodings apply to floating-point tensors; bool and integer tensors always travel losslessly
and keep their dtype. ``float32`` is exact for float32 input; ``float16`` has a relative error
of at most 2**-11 (absolute 2**-25 below 2**-14); ``int8`` stores ``round(x / scale)`` with the
symmetric per-tensor ``scale = max|x| / 127`` as its own 0-d float32 tensor ``"<name>:scale"``,
so ``|x - x_hat| <= scale / 2`` (plus the float32 rounding of ``x_hat``). Decoded floating
tensors are always float32 arrays.

:func:`decode` never unpickles: it parses the JSON header and hands the blob to safetensors'
Rust parser. Anything wrong with a payload raises :class:`WireFormatError`, whose ``reason``
says which check failed; nodes log it, count it and carry on.

Authentication is off by default. With ``auth_key`` the encoder appends an HMAC-SHA256 tag over
every byte before it; a decoder given a key rejects untagged or mistagged payloads, a decoder
without a key accepts tagged payloads unverified. A tag proves who sent a payload, not that it
is fresh: replays are the round number's business.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import numbers
import operator
import re
import struct
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType
from typing import Any, ClassVar, Final, TypeAlias

import numpy as np
import numpy.typing as npt
import safetensors.numpy

from fl_swarm_msgs_py import topics

Array: TypeAlias = npt.NDArray[Any]

SCHEMA_VERSION: Final = 2
"""Version of the frame layout and of the meaning of its header fields; decode accepts only this.

2 added the CRC-32 trailer."""
MAGIC: Final = b"FLSW"
DEFAULT_MAX_BYTES: Final = 64 * 1024 * 1024
"""Largest payload :func:`decode` accepts unless told otherwise (a paper-size model is ~2.2 MB)."""
MAX_HEADER_BYTES: Final = 64 * 1024
"""Largest JSON header either side accepts; ids, metrics and the status text must fit."""
AUTH_HMAC_SHA256: Final = "hmac-sha256"
TAG_BYTES: Final = 32
CRC_BYTES: Final = 4
SCALE_SUFFIX: Final = ":scale"
"""An int8 tensor ``name`` has its scale in the 0-d float32 tensor ``name + SCALE_SUFFIX``."""
TRANSITION_KEYS: Final = ("obs", "action", "reward", "next_obs", "done")
"""Tensors of an :class:`ExperienceUpload`, each with the number of transitions as first axis."""
MAX_NAME_LENGTH: Final = 256
MAX_INT: Final = 2**63 - 1
FLOAT16_LIMIT: Final = 65520.0
"""Smallest magnitude float16 rounds to infinity (65504 is the largest finite float16)."""

_NAME_PATTERN = re.compile(r"[A-Za-z0-9_./\-]+")
_PREFIX = struct.Struct("<4sI")
_BLOB_PREFIX = struct.Struct("<Q")
_CRC = struct.Struct("<I")


class Encoding(StrEnum):
    """How floating-point tensors travel; bool and integer tensors are always exact."""

    FLOAT32 = "float32"
    FLOAT16 = "float16"
    INT8 = "int8"


class Kind(StrEnum):
    MODEL_UPLOAD = "model_upload"
    GLOBAL_MODEL = "global_model"
    EXPERIENCE_UPLOAD = "experience_upload"
    EXPERIENCE_DOWNLOAD = "experience_download"
    ROUND_STATUS = "round_status"


KIND_BY_TOPIC: Final[Mapping[str, Kind]] = MappingProxyType(
    {
        topics.MODEL_UPLOAD: Kind.MODEL_UPLOAD,
        topics.GLOBAL_MODEL: Kind.GLOBAL_MODEL,
        topics.EXPERIENCE_UPLOAD: Kind.EXPERIENCE_UPLOAD,
        topics.EXPERIENCE_DOWNLOAD: Kind.EXPERIENCE_DOWNLOAD,
        topics.ROUND_STATUS: Kind.ROUND_STATUS,
    }
)
"""The one kind of message each federated topic carries."""


class RejectReason(StrEnum):
    """Why :func:`decode` refused a payload, in the order the checks run."""

    OVERSIZE = "oversize"
    TRUNCATED = "truncated"
    BAD_MAGIC = "bad_magic"
    MALFORMED_HEADER = "malformed_header"
    UNSUPPORTED_VERSION = "unsupported_version"
    UNKNOWN_KIND = "unknown_kind"
    UNEXPECTED_KIND = "unexpected_kind"
    UNKNOWN_ENCODING = "unknown_encoding"
    CORRUPT = "corrupt"
    AUTH_FAILED = "auth_failed"
    MALFORMED_TENSORS = "malformed_tensors"
    NON_FINITE = "non_finite"
    TENSOR_MISMATCH = "tensor_mismatch"


class WireFormatError(ValueError):
    """A payload that is not a valid fl-swarm message; ``reason`` names the failed check."""

    def __init__(self, reason: RejectReason, detail: str) -> None:
        super().__init__(reason, detail)
        self.reason = reason
        self.detail = detail

    def __str__(self) -> str:
        return f"{self.reason.value}: {self.detail}"


# ---------------------------------------------------------------------------------------------
# Field validation, shared by the dataclasses (ValueError) and decode (WireFormatError).


def _as_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    number = operator.index(value)
    if not 0 <= number <= MAX_INT:
        raise ValueError(f"{name} must be in [0, 2**63), got {number}")
    return number


def _as_str(name: str, value: object) -> str:
    if not isinstance(value, str):
        raise ValueError(f"{name} must be a str, got {type(value).__name__}")
    return value


def _as_ids(name: str, value: object) -> tuple[int, ...]:
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Iterable):
        raise ValueError(f"{name} must be a sequence of robot ids, got {type(value).__name__}")
    return tuple(_as_int(f"{name}[{index}]", item) for index, item in enumerate(value))


def _as_metrics(name: str, value: object) -> Mapping[str, float]:
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a mapping of str to float, got {type(value).__name__}")
    metrics: dict[str, float] = {}
    for key, number in value.items():
        if not isinstance(key, str):
            raise ValueError(f"{name} keys must be str, got {key!r}")
        if isinstance(number, bool) or not isinstance(number, numbers.Real):
            raise ValueError(f"{name}[{key!r}] must be a real number, got {number!r}")
        if not math.isfinite(number):
            raise ValueError(f"{name}[{key!r}] must be finite, got {number!r}")
        metrics[key] = float(number)
    return MappingProxyType(metrics)


_FIELD_CHECKS: Final[Mapping[str, Callable[[str, object], object]]] = MappingProxyType(
    {
        "robot_id": _as_int,
        "round": _as_int,
        "strategy": _as_str,
        "num_samples": _as_int,
        "metrics": _as_metrics,
        "contributors": _as_ids,
        "state": _as_str,
        "expected": _as_ids,
        "received": _as_ids,
        "message": _as_str,
    }
)

_FLOAT_DTYPES: Final = frozenset(np.dtype(t) for t in (np.float16, np.float32, np.float64))
_EXACT_DTYPES: Final = frozenset(
    np.dtype(t) for t in (np.bool_, np.uint8, np.int8, np.int16, np.int32, np.int64)
)
"""Dtypes carried bit-exactly whatever the encoding."""


def _check_name(name: object) -> str:
    if (
        not isinstance(name, str)
        or len(name) > MAX_NAME_LENGTH
        or _NAME_PATTERN.fullmatch(name) is None
    ):
        raise ValueError(
            f"tensor name {name!r} must be 1-{MAX_NAME_LENGTH} characters of A-Z a-z 0-9 _ . / -"
        )
    return name


def _as_tensors(value: object) -> Mapping[str, Array]:
    if not isinstance(value, Mapping):
        raise ValueError(f"tensors must be a mapping of name to ndarray, got {type(value)}")
    tensors: dict[str, Array] = {}
    for name, array in value.items():
        _check_name(name)
        if not isinstance(array, np.ndarray):
            raise ValueError(f"tensor {name!r} must be a numpy ndarray, got {type(array)}")
        if array.dtype.newbyteorder("=") not in _FLOAT_DTYPES | _EXACT_DTYPES:
            raise ValueError(
                f"tensor {name!r} has dtype {array.dtype}; use float16/32/64, bool, uint8 "
                "or int8/16/32/64"
            )
        tensors[name] = array
    return MappingProxyType(tensors)


def _check_transitions(tensors: Mapping[str, Array]) -> None:
    if set(tensors) != set(TRANSITION_KEYS):
        missing = sorted(set(TRANSITION_KEYS) - set(tensors))
        extra = sorted(set(tensors) - set(TRANSITION_KEYS))
        raise ValueError(
            f"experience tensors must be exactly {list(TRANSITION_KEYS)}: "
            f"missing {missing}, unexpected {extra}"
        )
    lengths = {name: array.shape[0] if array.ndim else None for name, array in tensors.items()}
    if len(set(lengths.values())) != 1 or None in lengths.values():
        raise ValueError(f"experience tensors must share their first axis, got {lengths}")
    if tensors["obs"].shape != tensors["next_obs"].shape:
        raise ValueError(
            f"obs {tensors['obs'].shape} and next_obs {tensors['next_obs'].shape} differ in shape"
        )


def _normalise(message: object, names: tuple[str, ...]) -> None:
    for name in names:
        object.__setattr__(message, name, _FIELD_CHECKS[name](name, getattr(message, name)))


# ---------------------------------------------------------------------------------------------
# Messages. Construction validates and normalises fields (sequences become tuples, mappings
# become read-only); equality of tensor-carrying messages is identity, see messages_equal().


@dataclass(frozen=True, eq=False)
class ModelUpload:
    """A robot's locally trained actor and critic after a round, robot to aggregator."""

    KIND: ClassVar[Kind] = Kind.MODEL_UPLOAD
    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    _FIELDS: ClassVar[tuple[str, ...]] = ("strategy", "num_samples", "metrics")

    robot_id: int
    round: int
    strategy: str
    """Name of the federated strategy the robot trained for, e.g. "fedavg"."""
    tensors: Mapping[str, Array]
    """State-dict tensors prefixed by network: "actor.fc1.weight", "critic.out.bias", ..."""
    num_samples: int
    """Local transitions behind this update (the FedAvg weight)."""
    metrics: Mapping[str, float]
    """Episode metrics of the round, e.g. {"episodic_return": 12.5, "success_rate": 0.4}."""

    def __post_init__(self) -> None:
        _normalise(self, ("robot_id", "round", *self._FIELDS))
        object.__setattr__(self, "tensors", _as_tensors(self.tensors))


@dataclass(frozen=True, eq=False)
class GlobalModel:
    """The aggregated model of a round, aggregator to every robot."""

    KIND: ClassVar[Kind] = Kind.GLOBAL_MODEL
    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    _FIELDS: ClassVar[tuple[str, ...]] = ("strategy", "contributors")

    round: int
    strategy: str
    tensors: Mapping[str, Array]
    contributors: tuple[int, ...]
    """Robot ids whose uploads went into this model."""

    def __post_init__(self) -> None:
        _normalise(self, ("round", *self._FIELDS))
        object.__setattr__(self, "tensors", _as_tensors(self.tensors))


@dataclass(frozen=True, eq=False)
class ExperienceUpload:
    """A batch of a robot's transitions, robot to aggregator (shared-experience strategies).

    ``tensors`` holds exactly ``TRANSITION_KEYS``: obs (N, obs_dim), action (N, act_dim),
    reward (N,) or (N, 1), next_obs (N, obs_dim), done (N,). Make ``done`` bool to have it
    exact under every encoding (float 0/1 flags also survive all three exactly).
    """

    KIND: ClassVar[Kind] = Kind.EXPERIENCE_UPLOAD
    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    _FIELDS: ClassVar[tuple[str, ...]] = ()

    robot_id: int
    round: int
    tensors: Mapping[str, Array]

    def __post_init__(self) -> None:
        _normalise(self, ("robot_id", "round"))
        object.__setattr__(self, "tensors", _as_tensors(self.tensors))
        _check_transitions(self.tensors)


@dataclass(frozen=True, eq=False)
class ExperienceDownload:
    """Shared experience of a round, aggregator to every robot; tensor names are free."""

    KIND: ClassVar[Kind] = Kind.EXPERIENCE_DOWNLOAD
    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    _FIELDS: ClassVar[tuple[str, ...]] = ()

    round: int
    tensors: Mapping[str, Array]

    def __post_init__(self) -> None:
        _normalise(self, ("round",))
        object.__setattr__(self, "tensors", _as_tensors(self.tensors))


@dataclass(frozen=True)
class RoundStatus:
    """Where a round stands, aggregator to everyone (latched for late joiners)."""

    KIND: ClassVar[Kind] = Kind.ROUND_STATUS
    SCHEMA_VERSION: ClassVar[int] = SCHEMA_VERSION
    _FIELDS: ClassVar[tuple[str, ...]] = ("state", "expected", "received", "message")

    round: int
    state: str
    """Round state as the aggregator names it, e.g. "collecting", "aggregated"."""
    expected: tuple[int, ...]
    received: tuple[int, ...]
    message: str = ""
    """Free text for humans."""

    def __post_init__(self) -> None:
        _normalise(self, ("round", *self._FIELDS))

    @property
    def tensors(self) -> Mapping[str, Array]:
        """Always empty: a status carries no tensors."""
        return MappingProxyType({})


Message: TypeAlias = ModelUpload | GlobalModel | ExperienceUpload | ExperienceDownload | RoundStatus
_MESSAGE_TYPES: Final[Mapping[Kind, type[Message]]] = MappingProxyType(
    {cls.KIND: cls for cls in (ModelUpload, GlobalModel, ExperienceUpload, ExperienceDownload)}
    | {Kind.ROUND_STATUS: RoundStatus}
)


def messages_equal(a: Message, b: Message) -> bool:
    """True if ``a`` and ``b`` have the same type, fields, tensor names, dtypes and values."""
    if type(a) is not type(b) or _robot_id(a) != _robot_id(b) or a.round != b.round:
        return False
    if any(_to_json(getattr(a, f)) != _to_json(getattr(b, f)) for f in a._FIELDS):
        return False
    if a.tensors.keys() != b.tensors.keys():
        return False
    return all(
        a.tensors[k].dtype == b.tensors[k].dtype and np.array_equal(a.tensors[k], b.tensors[k])
        for k in a.tensors
    )


# ---------------------------------------------------------------------------------------------
# Encoding.


def _robot_id(message: Message) -> int | None:
    return message.robot_id if isinstance(message, ModelUpload | ExperienceUpload) else None


def _to_json(value: object) -> object:
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, Mapping):
        return dict(value)
    return value


def _dump(header: Mapping[str, object]) -> bytes:
    text = json.dumps(
        header, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
    )
    return text.encode("ascii")


def _header_bytes(message: Message, encoding: Encoding, authenticated: bool) -> bytes:
    header: dict[str, object] = {
        "v": SCHEMA_VERSION,
        "kind": message.KIND.value,
        "encoding": encoding.value,
        "robot_id": _robot_id(message),
        "round": message.round,
        "auth": AUTH_HMAC_SHA256 if authenticated else None,
    }
    for name in message._FIELDS:
        header[name] = _to_json(getattr(message, name))
    raw = _dump(header)
    if len(raw) > MAX_HEADER_BYTES:
        raise ValueError(
            f"header of {len(raw)} bytes exceeds MAX_HEADER_BYTES={MAX_HEADER_BYTES}; "
            "shorten the status message, metrics or id lists"
        )
    return raw


def _finite_float32(name: str, array: Array) -> Array:
    with np.errstate(over="ignore"):  # float64 beyond the float32 range becomes inf, refused
        values = np.asarray(array, dtype="<f4", order="C")  # keeps 0-d arrays 0-d
    if not np.isfinite(values).all():
        raise ValueError(
            f"tensor {name!r} has {int(np.count_nonzero(~np.isfinite(values)))} non-finite "
            "values (as float32); refusing to send it"
        )
    return values


def _quantise_int8(values: Array) -> tuple[Array, Array]:
    """Symmetric per-tensor int8: q = round(x / scale), scale = max|x| / 127 (float32)."""
    peak = np.float32(np.max(np.abs(values))) if values.size else np.float32(0.0)
    scale = np.float32(peak / np.float32(127.0))
    if scale == 0.0 and peak > 0.0:
        scale = np.float32(np.finfo(np.float32).smallest_subnormal)
    if scale == 0.0:
        return np.zeros(values.shape, dtype=np.int8), np.array(scale, dtype="<f4")
    scaled = values.astype(np.float64)
    np.divide(scaled, np.float64(scale), out=scaled)
    np.rint(scaled, out=scaled)
    np.clip(scaled, -127.0, 127.0, out=scaled)
    return scaled.astype(np.int8), np.array(scale, dtype="<f4")


def _wire_tensors(message: Message, encoding: Encoding) -> dict[str, Array]:
    wire: dict[str, Array] = {}
    for name, array in _as_tensors(message.tensors).items():
        if array.dtype.newbyteorder("=") in _EXACT_DTYPES:
            wire[name] = np.asarray(array, dtype=array.dtype.newbyteorder("<"), order="C")
            continue
        values = _finite_float32(name, array)
        if encoding is Encoding.FLOAT32:
            wire[name] = values
        elif encoding is Encoding.FLOAT16:
            # float16 rounds |x| >= 65520 to inf; checking float32 extremes is 4x cheaper than
            # np.isfinite on the halves.
            if values.size and not -FLOAT16_LIMIT < values.min() <= values.max() < FLOAT16_LIMIT:
                raise ValueError(
                    f"tensor {name!r} exceeds the float16 range (max |x| = "
                    f"{float(np.max(np.abs(values)))}); send it as float32 or int8"
                )
            wire[name] = values.astype("<f2")
        else:
            wire[name], wire[name + SCALE_SUFFIX] = _quantise_int8(values)
    return wire


def encode(
    message: Message, encoding: Encoding = Encoding.FLOAT32, *, auth_key: bytes | None = None
) -> bytes:
    """The payload bytes of ``message``; ``len(result) == encoded_size(message, encoding)``.

    Raises ``ValueError`` for a message that must not be sent: a non-finite tensor, a float16
    overflow, an oversized header. ``auth_key`` appends an HMAC-SHA256 tag (off by default).
    """
    encoding = Encoding(encoding)
    header = _header_bytes(message, encoding, auth_key is not None)
    blob: bytes = safetensors.numpy.save(_wire_tensors(message, encoding))  # type: ignore[no-untyped-call]
    payload = b"".join((_PREFIX.pack(MAGIC, len(header)), header, blob))
    if auth_key is not None:
        payload += hmac.digest(auth_key, payload, hashlib.sha256)
    return payload + _CRC.pack(zlib.crc32(payload))


# safetensors 0.8 writes its tensor table ordered by dtype (this rank), then by name, with data
# packed in that order, and pads the JSON table with spaces to a multiple of 8 bytes. The test
# suite checks encoded_size() against encode() on random messages of every dtype and kind.
_SAFETENSORS_RANK: Final[Mapping[str, int]] = MappingProxyType(
    {"I64": 0, "F32": 1, "I32": 2, "F16": 3, "I16": 4, "I8": 5, "U8": 6, "BOOL": 7}
)
_SAFETENSORS_DTYPE: Final[Mapping[np.dtype[Any], tuple[str, int]]] = MappingProxyType(
    {
        np.dtype(np.int64): ("I64", 8),
        np.dtype(np.float32): ("F32", 4),
        np.dtype(np.int32): ("I32", 4),
        np.dtype(np.float16): ("F16", 2),
        np.dtype(np.int16): ("I16", 2),
        np.dtype(np.int8): ("I8", 1),
        np.dtype(np.uint8): ("U8", 1),
        np.dtype(np.bool_): ("BOOL", 1),
    }
)
_WIRE_FLOAT: Final[Mapping[Encoding, np.dtype[Any]]] = MappingProxyType(
    {
        Encoding.FLOAT32: np.dtype(np.float32),
        Encoding.FLOAT16: np.dtype(np.float16),
        Encoding.INT8: np.dtype(np.int8),
    }
)


def _safetensors_size(table: list[tuple[str, str, int, tuple[int, ...]]]) -> int:
    """Bytes of the safetensors blob of (name, dtype, itemsize, shape) entries."""
    table.sort(key=lambda entry: (_SAFETENSORS_RANK[entry[1]], entry[0]))
    json_length = 2 + max(len(table) - 1, 0)  # braces and commas
    offset = 0
    for name, dtype, itemsize, shape in table:
        end = offset + math.prod(shape) * itemsize
        dims = ",".join(map(str, shape))
        json_length += len(f'"{name}":{{"dtype":"{dtype}","shape":[{dims}],')
        json_length += len(f'"data_offsets":[{offset},{end}]}}')
        offset = end
    return _BLOB_PREFIX.size + json_length + (-json_length) % 8 + offset


def encoded_size(
    message: Message, encoding: Encoding = Encoding.FLOAT32, *, auth_key: bytes | None = None
) -> int:
    """Exact ``len(encode(message, encoding, auth_key=...))``, from shapes only (microseconds).

    Validates like :func:`encode` except for tensor values (finiteness, float16 range).
    """
    encoding = Encoding(encoding)
    header = _header_bytes(message, encoding, auth_key is not None)
    table: list[tuple[str, str, int, tuple[int, ...]]] = []
    for name, array in _as_tensors(message.tensors).items():
        native = array.dtype.newbyteorder("=")
        dtype, itemsize = _SAFETENSORS_DTYPE[
            native if native in _EXACT_DTYPES else _WIRE_FLOAT[encoding]
        ]
        table.append((name, dtype, itemsize, tuple(array.shape)))
        if native not in _EXACT_DTYPES and encoding is Encoding.INT8:
            table.append((name + SCALE_SUFFIX, "F32", 4, ()))
    tag = TAG_BYTES if auth_key is not None else 0
    return _PREFIX.size + len(header) + _safetensors_size(table) + tag + CRC_BYTES


# ---------------------------------------------------------------------------------------------
# Decoding.


@dataclass(frozen=True)
class WireHeader:
    """What a payload says about itself, read without touching its tensors."""

    schema_version: int
    kind: Kind
    encoding: Encoding
    robot_id: int | None
    round: int
    auth: str | None
    """``AUTH_HMAC_SHA256`` if the payload carries a tag (verified only if a key was given)."""
    fields: Mapping[str, object]
    """The kind's own header fields (strategy, num_samples, metrics, contributors, state...)."""
    payload_bytes: int


_COMMON_KEYS: Final = frozenset({"v", "kind", "encoding", "robot_id", "round", "auth"})
_KIND_VALUES: Final[frozenset[object]] = frozenset(kind.value for kind in Kind)
_ENCODING_VALUES: Final[frozenset[object]] = frozenset(encoding.value for encoding in Encoding)


def _reject_constant(name: str) -> object:
    raise ValueError(f"non-finite number {name} in header")


def _as_bytes(payload: bytes | bytearray | memoryview, max_bytes: int) -> bytes:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise TypeError(f"payload must be bytes-like, got {type(payload).__name__}")
    size = payload.nbytes if isinstance(payload, memoryview) else len(payload)
    if size > max_bytes:
        raise WireFormatError(
            RejectReason.OVERSIZE, f"payload of {size} bytes exceeds max_bytes={max_bytes}"
        )
    return payload if isinstance(payload, bytes) else bytes(payload)


def _parse_frame(
    data: bytes, expected_kind: Kind | None, auth_key: bytes | None
) -> tuple[WireHeader, bytes]:
    """Check everything before the tensors; return the header and the safetensors blob."""
    size = len(data)
    if data[:4] != MAGIC[: min(size, 4)]:
        raise WireFormatError(RejectReason.BAD_MAGIC, f"starts with {data[:4]!r}, not {MAGIC!r}")
    if size < _PREFIX.size:
        raise WireFormatError(
            RejectReason.TRUNCATED, f"{size} bytes, shorter than the {_PREFIX.size}-byte prefix"
        )
    _, header_length = _PREFIX.unpack_from(data)
    if header_length > MAX_HEADER_BYTES:
        raise WireFormatError(
            RejectReason.MALFORMED_HEADER,
            f"declared header of {header_length} bytes exceeds {MAX_HEADER_BYTES}",
        )
    body_start = _PREFIX.size + header_length
    if size < body_start:
        raise WireFormatError(
            RejectReason.TRUNCATED,
            f"header declares {header_length} bytes but only {size - _PREFIX.size} follow",
        )
    raw = data[_PREFIX.size : body_start]
    try:
        header = json.loads(raw.decode("ascii"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise WireFormatError(RejectReason.MALFORMED_HEADER, f"header is not JSON: {exc}") from exc
    if not isinstance(header, dict):
        raise WireFormatError(RejectReason.MALFORMED_HEADER, "header is not a JSON object")
    version = header.get("v")
    if type(version) is not int:
        raise WireFormatError(RejectReason.MALFORMED_HEADER, f"schema version {version!r}")
    if version != SCHEMA_VERSION:
        raise WireFormatError(
            RejectReason.UNSUPPORTED_VERSION,
            f"schema version {version}, this decoder reads {SCHEMA_VERSION}",
        )
    try:
        canonical = _dump(header) == raw
    except (ValueError, RecursionError):  # e.g. 1e999 parses as inf
        canonical = False
    if not canonical:
        raise WireFormatError(RejectReason.MALFORMED_HEADER, "header is not in canonical form")
    kind_value, encoding_value = header.get("kind"), header.get("encoding")
    if kind_value not in _KIND_VALUES:
        raise WireFormatError(RejectReason.UNKNOWN_KIND, f"unknown kind {kind_value!r}")
    kind = Kind(str(kind_value))
    if expected_kind is not None and kind is not Kind(expected_kind):
        raise WireFormatError(
            RejectReason.UNEXPECTED_KIND, f"got {kind.value}, expected {Kind(expected_kind).value}"
        )
    if encoding_value not in _ENCODING_VALUES:
        raise WireFormatError(RejectReason.UNKNOWN_ENCODING, f"unknown encoding {encoding_value!r}")
    encoding = Encoding(str(encoding_value))
    auth = header.get("auth")
    if auth not in (None, AUTH_HMAC_SHA256):
        raise WireFormatError(RejectReason.MALFORMED_HEADER, f"unknown auth scheme {auth!r}")
    cls = _MESSAGE_TYPES[kind]
    keys = _COMMON_KEYS | set(cls._FIELDS)
    if header.keys() != keys:
        raise WireFormatError(
            RejectReason.MALFORMED_HEADER,
            f"{kind.value} header keys: missing {sorted(keys - header.keys())}, "
            f"unexpected {sorted(header.keys() - keys)}",
        )
    try:
        has_robot = kind in (Kind.MODEL_UPLOAD, Kind.EXPERIENCE_UPLOAD)
        robot_id = (_as_int if has_robot else _as_none)("robot_id", header["robot_id"])
        round_ = _as_int("round", header["round"])
        fields = {name: _FIELD_CHECKS[name](name, header[name]) for name in cls._FIELDS}
    except ValueError as exc:
        raise WireFormatError(RejectReason.MALFORMED_HEADER, str(exc)) from exc
    tag_length = TAG_BYTES if auth is not None else 0
    blob_end = size - tag_length - CRC_BYTES
    if blob_end < body_start:
        raise WireFormatError(
            RejectReason.TRUNCATED, f"payload ends {body_start - blob_end} bytes early"
        )
    (declared_crc,) = _CRC.unpack_from(data, blob_end + tag_length)
    if zlib.crc32(memoryview(data)[: blob_end + tag_length]) != declared_crc:
        raise _damage_error(data[body_start:blob_end])
    if auth_key is not None:
        if auth is None:
            raise WireFormatError(RejectReason.AUTH_FAILED, "payload carries no tag")
        if not hmac.compare_digest(
            hmac.digest(auth_key, memoryview(data)[:blob_end], hashlib.sha256),
            data[blob_end : blob_end + tag_length],
        ):
            raise WireFormatError(RejectReason.AUTH_FAILED, "HMAC-SHA256 tag does not match")
    wire_header = WireHeader(
        schema_version=version,
        kind=kind,
        encoding=encoding,
        robot_id=robot_id,
        round=round_,
        auth=auth,
        fields=MappingProxyType(fields),
        payload_bytes=size,
    )
    return wire_header, data[body_start:blob_end]


def _as_none(name: str, value: object) -> None:
    if value is not None:
        raise ValueError(f"{name} must be null for this kind, got {value!r}")


def _blob_extent(blob: bytes) -> int | None:
    """Bytes the blob's own lengths declare (prefix, table, data); None if its table is unreadable.

    Raises the TRUNCATED error when they already exceed ``len(blob)`` before the table is read.
    """
    if len(blob) < _BLOB_PREFIX.size:
        raise WireFormatError(
            RejectReason.TRUNCATED, f"tensor blob of {len(blob)} bytes lacks its length prefix"
        )
    (table_length,) = _BLOB_PREFIX.unpack_from(blob)
    if _BLOB_PREFIX.size + table_length > len(blob):
        raise WireFormatError(
            RejectReason.TRUNCATED,
            f"tensor table declares {table_length} bytes, {len(blob) - 8} follow",
        )
    try:
        table = json.loads(blob[_BLOB_PREFIX.size : _BLOB_PREFIX.size + table_length])
        end = max(
            (int(v["data_offsets"][1]) for k, v in table.items() if k != "__metadata__"),
            default=0,
        )
    except Exception:
        return None
    if _BLOB_PREFIX.size + table_length + end > len(blob):
        raise WireFormatError(
            RejectReason.TRUNCATED,
            f"tensor data declares {end} bytes, {len(blob) - 8 - table_length} follow",
        )
    return int(_BLOB_PREFIX.size + table_length + end)


def _damage_error(blob: bytes) -> WireFormatError:
    """The CRC failed: truncated if the blob's own lengths say bytes are missing, else corrupt."""
    try:
        _blob_extent(blob)
    except WireFormatError as truncated:
        return truncated
    return WireFormatError(RejectReason.CORRUPT, "CRC-32 does not match: the payload was damaged")


def _blob_error(blob: bytes, exc: Exception) -> WireFormatError:
    """Tell a truncated blob from a malformed one after safetensors refused it."""
    try:
        if _blob_extent(blob) is None:
            return WireFormatError(
                RejectReason.MALFORMED_TENSORS, f"unreadable tensor table: {exc}"
            )
    except WireFormatError as truncated:
        return truncated
    return WireFormatError(RejectReason.MALFORMED_TENSORS, f"safetensors refused blob: {exc}")


def _load_tensors(blob: bytes, encoding: Encoding) -> dict[str, Array]:
    try:
        raw: dict[str, Array] = safetensors.numpy.load(blob)  # type: ignore[no-untyped-call]
    except Exception as exc:
        raise _blob_error(blob, exc) from exc
    wire_float = _WIRE_FLOAT[encoding]
    tensors: dict[str, Array] = {}
    for name, array in sorted(raw.items()):
        if encoding is Encoding.INT8 and name.endswith(SCALE_SUFFIX):
            base = name[: -len(SCALE_SUFFIX)]
            if base not in raw or raw[base].dtype != np.int8:
                raise WireFormatError(
                    RejectReason.MALFORMED_TENSORS, f"scale {name!r} has no int8 tensor {base!r}"
                )
            continue
        try:
            _check_name(name)
        except ValueError as exc:
            raise WireFormatError(RejectReason.MALFORMED_TENSORS, str(exc)) from None
        scale_name = name + SCALE_SUFFIX
        if encoding is Encoding.INT8 and scale_name in raw:
            scale = raw[scale_name]
            if scale.dtype != np.float32 or scale.shape != ():
                raise WireFormatError(
                    RejectReason.MALFORMED_TENSORS,
                    f"scale {scale_name!r} is {scale.dtype}{list(scale.shape)}, not 0-d float32",
                )
            if not np.isfinite(scale):
                raise WireFormatError(RejectReason.NON_FINITE, f"scale {scale_name!r} is {scale}")
            if scale < 0 or array.dtype != np.int8:
                raise WireFormatError(
                    RejectReason.MALFORMED_TENSORS,
                    f"scale {scale_name!r} is {scale} for a {array.dtype} tensor",
                )
            values = array.astype(np.float32)
            with np.errstate(over="ignore"):  # a corrupt huge scale overflows: refused below
                values *= scale
        elif array.dtype == wire_float and encoding is not Encoding.INT8:
            values = array.astype(np.float32, copy=False)
        elif array.dtype in _EXACT_DTYPES:
            if array.dtype == np.bool_ and np.any(array.view(np.uint8) > 1):
                raise WireFormatError(
                    RejectReason.MALFORMED_TENSORS,
                    f"bool tensor {name!r} holds bytes other than 0/1",
                )
            tensors[name] = array
            continue
        else:
            raise WireFormatError(
                RejectReason.MALFORMED_TENSORS,
                f"tensor {name!r} has dtype {array.dtype}, not allowed with {encoding.value}",
            )
        if not np.isfinite(values).all():
            bad = int(values.size - np.count_nonzero(np.isfinite(values)))
            raise WireFormatError(
                RejectReason.NON_FINITE, f"tensor {name!r} has {bad} NaN/Inf values"
            )
        tensors[name] = values
    return tensors


ExpectedTensors: TypeAlias = (
    Mapping[str, tuple[tuple[int, ...], np.dtype[Any] | str]] | Mapping[str, Array]
)
"""name -> (shape, dtype) or name -> reference array; a float dtype means "float32 on decode"."""


def _decoded_dtype(dtype: npt.DTypeLike) -> np.dtype[Any]:
    resolved = np.dtype(dtype)
    return np.dtype(np.float32) if resolved.kind == "f" else resolved.newbyteorder("=")


def tensor_spec(tensors: Mapping[str, Array]) -> dict[str, tuple[tuple[int, ...], np.dtype[Any]]]:
    """name -> (shape, dtype as decoded) of ``tensors``, for ``decode(expected_tensors=...)``."""
    return {name: (tuple(a.shape), _decoded_dtype(a.dtype)) for name, a in tensors.items()}


def _normalise_spec(expected: ExpectedTensors) -> dict[str, tuple[tuple[int, ...], np.dtype[Any]]]:
    spec: dict[str, tuple[tuple[int, ...], np.dtype[Any]]] = {}
    for name, entry in expected.items():
        if isinstance(entry, np.ndarray):
            spec[name] = (tuple(entry.shape), _decoded_dtype(entry.dtype))
        else:
            shape, dtype = entry
            spec[name] = (tuple(int(d) for d in shape), _decoded_dtype(dtype))
    return spec


def _check_spec(tensors: Mapping[str, Array], expected: ExpectedTensors) -> None:
    spec = _normalise_spec(expected)
    problems = []
    if missing := spec.keys() - tensors.keys():
        problems.append(f"missing {sorted(missing)}")
    if unexpected := tensors.keys() - spec.keys():
        problems.append(f"unexpected {sorted(unexpected)}")
    for name in sorted(spec.keys() & tensors.keys()):
        shape, dtype = spec[name]
        got = tensors[name]
        if got.shape != shape or got.dtype != dtype:
            problems.append(
                f"{name!r} is {got.dtype}{list(got.shape)}, expected {dtype}{list(shape)}"
            )
    if problems:
        more = f"; and {len(problems) - 4} more" if len(problems) > 4 else ""
        raise WireFormatError(RejectReason.TENSOR_MISMATCH, "; ".join(problems[:4]) + more)


def peek_header(
    payload: bytes | bytearray | memoryview,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
    expected_kind: Kind | None = None,
    auth_key: bytes | None = None,
) -> WireHeader:
    """Read and check a payload's header, CRC (and tag, given a key) without parsing its tensors."""
    header, _ = _parse_frame(_as_bytes(payload, max_bytes), expected_kind, auth_key)
    return header


def decode(
    payload: bytes | bytearray | memoryview,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
    expected_tensors: ExpectedTensors | None = None,
    expected_kind: Kind | None = None,
    auth_key: bytes | None = None,
) -> Message:
    """The message in ``payload``, or :class:`WireFormatError` saying why there is none.

    Floating tensors come back as float32 arrays (float16/int8 dequantised), bool and integer
    tensors with their own dtype. ``expected_tensors`` (see :data:`ExpectedTensors`) must then
    match names, shapes and decoded dtypes exactly; ``expected_kind`` must match the kind.
    """
    header, blob = _parse_frame(_as_bytes(payload, max_bytes), expected_kind, auth_key)
    tensors = _load_tensors(blob, header.encoding)
    if expected_tensors is not None:
        _check_spec(tensors, expected_tensors)
    cls = _MESSAGE_TYPES[header.kind]
    kwargs: dict[str, Any] = dict(header.fields, round=header.round)
    if cls is not RoundStatus:
        kwargs["tensors"] = tensors
    elif tensors:
        raise WireFormatError(
            RejectReason.TENSOR_MISMATCH, f"round_status carries tensors {sorted(tensors)}"
        )
    if header.robot_id is not None:
        kwargs["robot_id"] = header.robot_id
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise WireFormatError(RejectReason.TENSOR_MISMATCH, str(exc)) from exc


def describe(header: WireHeader) -> str:
    """One log line for a header: kind, robot, round, encoding, size and the kind's fields."""
    robot = f" robot={header.robot_id}" if header.robot_id is not None else ""
    fields = " ".join(
        f"{name}={_short(value)}" for name, value in header.fields.items() if name != "message"
    )
    text = f" message={header.fields['message']!r}" if header.fields.get("message") else ""
    auth = f" auth={header.auth}" if header.auth else ""
    return (
        f"{header.kind.value} v{header.schema_version}{robot} round={header.round} "
        f"encoding={header.encoding.value} size={header.payload_bytes} B{auth} {fields}{text}"
    ).rstrip()


def _short(value: object) -> str:
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{v:.4g}" for k, v in value.items()) + "}"
    if isinstance(value, tuple):
        return "[" + ",".join(map(str, value)) + "]"
    return str(value)
