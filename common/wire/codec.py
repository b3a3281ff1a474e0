"""The one wire codec: messages <-> msgpack bytes, numpy arrays as an ext type, strict typed decoding.

Layout (docs/wire.md): a msgpack map {"type": class name, "version": SCHEMA_VERSION, "body": {field:
value}}; nested messages are maps of their fields; tuples are arrays; numpy arrays are ext type
ARRAY_EXT, whose data is a msgpack array [dtype str, shape, raw little-endian C-order bytes]. Images are
compressed by the sender (zstd, `common.wire.images`), so this codec never recompresses bytes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Callable
from typing import Any, TypeVar

import msgpack
import numpy as np

from common.errors import WireError
from common.wire.messages import MESSAGES, SCHEMA_VERSION

ARRAY_EXT = 1
"""msgpack ext type code of a numpy array."""

DEFAULT_MAX_BYTES = 64 * 1024 * 1024
"""Largest message encode/decode accept unless told otherwise (Weights callers pass more)."""

ARRAY_DTYPES = frozenset(["|b1", "|i1", "|u1", "<i2", "<u2", "<i4", "<u4", "<i8", "<u8", "<f2", "<f4", "<f8"])
"""The dtypes an array may have on the wire (numpy `dtype.str`): plain numeric, little-endian."""

REASONS = (
    "too_large",
    "not_msgpack",
    "bad_envelope",
    "bad_version",
    "unknown_type",
    "wrong_type",
    "bad_field",
    "bad_array",
    "unsigned",
    "bad_signature",
    "wrong_signer",
    "version_ahead",
)
"""Every WireError.reason: a bounded label set for `..._rejected_total{reason}` (`unsigned`,
`bad_signature` and `wrong_signer` are `common.wire.signing`'s, `version_ahead`
`common.policy.weights.check_version`'s)."""

_BY_TAG: dict[str, type] = {cls.__name__: cls for cls in MESSAGES}
_ENVELOPE = ("type", "version", "body")

M = TypeVar("M")
Converter = Callable[[Any], Any]
"""Checks one decoded value against a field's type and rebuilds it; a misfit raises `_Misfit`."""


def _array_to_ext(array: np.ndarray) -> msgpack.ExtType:
    if array.dtype.kind not in "biuf":
        raise WireError("bad_array", f"dtype {array.dtype} is not plain numeric (bool, int, uint, float)")
    if array.dtype.byteorder == ">":
        array = array.astype(array.dtype.newbyteorder("<"))
    if not array.flags.c_contiguous:  # not ascontiguousarray: it turns a 0-d array into 1-d
        array = array.copy(order="C")
    if array.dtype.str not in ARRAY_DTYPES:
        raise WireError("bad_array", f"dtype {array.dtype.str} cannot travel")
    return msgpack.ExtType(ARRAY_EXT, msgpack.packb([array.dtype.str, list(array.shape), array.data]))


def _default(value: Any) -> Any:
    """Pack what msgpack cannot pack itself: arrays, nested messages, numpy scalars."""
    if isinstance(value, np.ndarray):
        return _array_to_ext(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, np.bool_ | np.integer | np.floating):
        return value.item()
    raise WireError("bad_field", f"a {type(value).__name__} cannot be encoded")


def _ext_hook(code: int, data: bytes) -> np.ndarray:
    if code != ARRAY_EXT:
        raise WireError("bad_array", f"unknown ext type {code}")
    try:
        dtype, shape, raw = msgpack.unpackb(data)
    except (ValueError, TypeError) as exc:
        raise WireError("bad_array", f"array header: {exc}") from None
    if not isinstance(dtype, str) or dtype not in ARRAY_DTYPES:
        raise WireError("bad_array", f"dtype {dtype!r} is not one of {sorted(ARRAY_DTYPES)}")
    if not (
        isinstance(shape, list)
        and len(shape) <= 32
        and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)
    ):
        raise WireError("bad_array", f"shape {shape!r} is not a list of sizes")
    if not isinstance(raw, bytes) or len(raw) != math.prod(shape) * np.dtype(dtype).itemsize:
        raise WireError(
            "bad_array", f"{dtype} {shape} needs {math.prod(shape) * np.dtype(dtype).itemsize} bytes"
        )
    return np.frombuffer(raw, dtype=dtype).reshape(shape)


def encode(message: object, max_bytes: int = DEFAULT_MAX_BYTES) -> bytes:
    """The wire bytes of a message (one of `messages.MESSAGES`).

    Raises:
        WireError: an unknown message type, a field value that cannot travel, or more than `max_bytes`.
    """
    name = type(message).__name__
    if _BY_TAG.get(name) is not type(message):
        raise WireError("unknown_type", f"{name} is not a wire message")
    envelope = {"type": name, "version": SCHEMA_VERSION, "body": _default(message)}
    data = msgpack.packb(envelope, default=_default, use_bin_type=True)
    if len(data) > max_bytes:
        raise WireError("too_large", f"{name} is {len(data)} bytes, over the limit of {max_bytes}")
    return data


@typing.overload
def decode(data: bytes, expected_type: type[M], max_bytes: int = ...) -> M: ...
@typing.overload
def decode(data: bytes, expected_type: None = None, max_bytes: int = ...) -> object: ...
def decode(data: bytes, expected_type: type | None = None, max_bytes: int = DEFAULT_MAX_BYTES) -> object:
    """The message that `encode` made `data` from, checked field by field against its type.

    Args:
        data: one message's bytes.
        expected_type: the message class the caller takes; any other one is rejected.
        max_bytes: larger payloads are rejected before they are parsed.

    Raises:
        WireError: with `reason` one of REASONS, and a message saying what is wrong where.
    """
    if len(data) > max_bytes:
        raise WireError("too_large", f"{len(data)} bytes, over the limit of {max_bytes}")
    try:
        envelope = msgpack.unpackb(data, raw=False, ext_hook=_ext_hook, strict_map_key=True)
    except WireError:
        raise
    except Exception as exc:  # msgpack's errors (truncated, extra data, bad utf-8, ...) share no base
        raise WireError("not_msgpack", f"{type(exc).__name__}: {exc}") from None
    if not isinstance(envelope, dict) or sorted(envelope) != sorted(_ENVELOPE):
        raise WireError("bad_envelope", f"a message is a map with keys {list(_ENVELOPE)}")
    version, tag = envelope["version"], envelope["type"]
    if type(version) is not int or version != SCHEMA_VERSION:  # True and 1.0 equal 1 but are not it
        raise WireError(
            "bad_version", f"schema version {excerpt(version)}, this build reads {SCHEMA_VERSION}"
        )
    cls = _BY_TAG.get(tag) if isinstance(tag, str) else None
    if cls is None:
        raise WireError("unknown_type", f"type {excerpt(tag)} is not one of {sorted(_BY_TAG)}")
    if expected_type is not None and cls is not expected_type:
        raise WireError("wrong_type", f"expected {expected_type.__name__}, got {tag}")
    try:
        return _converter(cls)(envelope["body"])
    except _Misfit as misfit:
        raise misfit.error(tag) from None


_TYPE_FIRST = b"\x83\xa4type"
"""How `encode`'s bytes begin: a 3-entry map whose first key is "type"."""


def message_type(data: bytes) -> str | None:
    """The type tag `encode` wrote at the start of `data`, read without parsing the rest.

    None if it is not there: such data may still decode, with its keys in another order.
    """
    if not data.startswith(_TYPE_FIRST) or len(data) < len(_TYPE_FIRST) + 1:
        return None
    header = data[len(_TYPE_FIRST)]
    if header & 0xE0 != 0xA0:  # a fixstr: every tag is shorter than 32 bytes
        return None
    start = len(_TYPE_FIRST) + 1
    try:
        return data[start : start + (header & 0x1F)].decode("ascii")
    except UnicodeDecodeError:
        return None


EXCERPT = 40
"""Characters of a received value an error message quotes at most: errors are logged, and the bytes
are an attacker's."""


def excerpt(value: Any) -> str:
    """A short, escaped quote of a received value for an error message (`repr`, cut to EXCERPT)."""
    text = repr(value)
    return text if len(text) <= EXCERPT else f"{text[: EXCERPT - 3]}..."


class _Misfit(Exception):
    """A decoded value that does not fit its field type.

    Converters take no path (building one per field was most of the decode's time); the containers
    a misfit passes through prepend their step to `where` on its way out, so only a failure pays.
    """

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail
        self.where: list[str] = []

    def error(self, root: str) -> WireError:
        """The WireError a caller sees: the field's path from `root`, then what is wrong."""
        return WireError("bad_field", f"{root}{''.join(reversed(self.where))}{self.detail}")


def _fail(wanted: str, value: Any) -> typing.NoReturn:
    raise _Misfit(f" must be {wanted}, got {type(value).__name__}")


def _scalar(kind: type) -> Converter:
    # msgpack yields exact types, so `type(...) is` is the check (and it keeps bool out of int).
    def convert(value: Any) -> Any:
        if type(value) is kind:
            return value
        if kind is float and type(value) is int:
            return float(value)
        _fail(kind.__name__, value)

    return convert


def _array(value: Any) -> Any:
    if not isinstance(value, np.ndarray):
        _fail("an array (ext type)", value)
    return value


def _optional(inner: Converter) -> Converter:
    return lambda value: None if value is None else inner(value)


def _sequence(inner: Converter) -> Converter:
    def convert(value: Any) -> tuple[Any, ...]:
        if not isinstance(value, list):
            _fail("an array", value)
        items = []
        for index, item in enumerate(value):
            try:
                items.append(inner(item))
            except _Misfit as misfit:
                misfit.where.append(f"[{index}]")
                raise
        return tuple(items)

    return convert


def _mapping(inner: Converter) -> Converter:
    def convert(value: Any) -> dict[str, Any]:
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            _fail("a map with string keys", value)
        items = {}
        for key, item in value.items():
            try:
                items[key] = inner(item)
            except _Misfit as misfit:
                misfit.where.append(f".{key}")
                raise
        return items

    return convert


def _message(cls: type) -> Converter:
    hints = typing.get_type_hints(cls)
    fields = {f.name: _converter(hints[f.name]) for f in dataclasses.fields(cls)}

    def convert(value: Any) -> Any:
        if not isinstance(value, dict):
            _fail(f"a {cls.__name__} map", value)
        if value.keys() != fields.keys():
            missing, extra = sorted(fields.keys() - value.keys()), sorted(value.keys() - fields.keys())
            raise _Misfit(f": missing fields {missing}, unknown fields {extra}")
        kwargs = {}
        for name, conv in fields.items():
            try:
                kwargs[name] = conv(value[name])
            except _Misfit as misfit:
                misfit.where.append(f".{name}")
                raise
        try:
            return cls(**kwargs)
        except ValueError as exc:
            raise _Misfit(f": {exc}") from None

    return convert


@functools.cache
def _converter(tp: Any) -> Converter:
    """The converter of a field type used in messages.py (a closed set; anything else is a bug)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp in (int, float, bool, str, bytes):
        return _scalar(tp)
    if tp is np.ndarray:
        return _array
    if dataclasses.is_dataclass(tp):
        return _message(tp)  # type: ignore[arg-type]
    if origin in (types.UnionType, typing.Union) and len(args) == 2 and type(None) in args:
        return _optional(_converter(next(a for a in args if a is not type(None))))
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return _sequence(_converter(args[0]))
    if origin is dict and args[0] is str:
        return _mapping(_converter(args[1]))
    raise TypeError(f"no wire converter for field type {tp!r}")
