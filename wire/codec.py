"""msgpack codec for every wire message, with limits, for bytes from untrusted peers.

Theory of operation
-------------------
A message travels as one msgpack array ``[TYPE, SCHEMA_VERSION, field1, field2, ...]`` with the
fields in dataclass order. Nested dataclasses become arrays of their fields, tuples become
arrays, mappings become maps and None becomes nil.

Decoding trusts nothing. In order: the size limit (before any parsing), msgpack's own length
limits and ``strict_map_key``, a nesting-depth limit, the type tag, the schema version, the
field count, then each field against its declared type. Finally the dataclass's own
``__post_init__`` checks ranges. Any failure raises ``DecodeError`` and nothing else, so a
process can drop and count a bad message with a single ``except``.

Per-type decoders are built once, at import, from ``dataclasses.fields`` and
``typing.get_type_hints``; adding a message type means adding it to ``MESSAGE_TYPES``. They
are built twice: as closures, one per field type (the reference, which names what is wrong),
and compiled into one function per message (``wire.compiled``), which well-formed messages
take; a message the compiled one rejects is decoded again by the closures for the error.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, cast

import msgpack

from wire import compiled
from wire.body import SEEN_MAX, Command, Observation
from wire.messages import (
    DATA_ITEMS_MAX,
    SCHEMA_VERSION,
    STR_LEN_MAX,
    Ack,
    Event,
    State,
)

WireMessage = State | Event | Ack | Observation | Command

SIZE_MAX_BYTES = 64 * 1024
DEPTH_MAX = 8
# msgpack counts str length in UTF-8 bytes; a character takes at most 4.
_STR_BYTES_MAX = 4 * STR_LEN_MAX
_UNPACK_LIMITS: dict[str, Any] = {
    "raw": False,
    "strict_map_key": True,
    "max_str_len": _STR_BYTES_MAX,
    "max_bin_len": 0,  # no field is bytes
    "max_ext_len": 0,  # no field is an extension type
    "max_array_len": SEEN_MAX,
    "max_map_len": DATA_ITEMS_MAX,
}

# Everything that parsing or constructing hostile input may raise. Kept explicit rather than
# `Exception` so that a bug in this module (say an AttributeError) surfaces in the fuzz tests.
_DECODE_FAILURES = (
    msgpack.UnpackException,
    ValueError,  # includes MessageError, UnicodeDecodeError, ExtraData, FormatError, StackError
    TypeError,
    OverflowError,
    RecursionError,
    KeyError,
    IndexError,
)

Decoder = Callable[[object], object]


class DecodeError(ValueError):
    """Bytes that are not a well-formed message of a known type."""


class EncodeError(ValueError):
    """A message that cannot be put on the wire (a value msgpack cannot carry, or too big)."""


MESSAGE_TYPES: dict[str, type] = {
    cls.TYPE: cls for cls in (State, Event, Ack, Observation, Command)
}


# --- encoding -----------------------------------------------------------------------------


def encode(msg: WireMessage) -> bytes:
    """Serialise a registered message to msgpack bytes."""
    encoder = _ENCODERS.get(type(msg))
    if encoder is None:
        raise EncodeError(f"not a registered message type: {type(msg).__name__}")
    body = encoder(msg)
    try:
        data: bytes = msgpack.packb(body, use_bin_type=True)
    except (OverflowError, TypeError, ValueError) as exc:
        raise EncodeError(f"{msg.TYPE}: {exc}") from exc
    if len(data) > SIZE_MAX_BYTES:
        raise EncodeError(f"{msg.TYPE}: {len(data)} bytes exceeds {SIZE_MAX_BYTES}")
    return data


def _field_values(obj: object) -> list[object]:
    return [_to_wire(getattr(obj, name)) for name in _field_names(type(obj))]


_NAMES: dict[type, tuple[str, ...]] = {}
_PLAIN = frozenset({int, float, str, bool, type(None), bytes})


def _field_names(cls: type) -> tuple[str, ...]:
    names = _NAMES.get(cls)
    if names is None:
        names = _NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
    return names


def _to_wire(value: object) -> object:
    kind = type(value)
    if kind in _PLAIN:
        return value
    if kind in _NAMES or (dataclasses.is_dataclass(value) and not isinstance(value, type)):
        return _field_values(value)
    if isinstance(value, tuple):
        return [_to_wire(item) for item in value]
    if isinstance(value, Mapping):
        return {key: _to_wire(item) for key, item in value.items()}
    return value


# --- decoding -----------------------------------------------------------------------------


def decode(data: bytes) -> WireMessage:
    """Parse and validate bytes from a peer; raise DecodeError for anything malformed."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError(f"expected bytes, got {type(data).__name__}")
    size = memoryview(data).nbytes
    if size > SIZE_MAX_BYTES:
        raise DecodeError(f"{size} bytes exceeds the {SIZE_MAX_BYTES}-byte limit")
    try:
        obj = msgpack.unpackb(data, **_UNPACK_LIMITS)
    except _DECODE_FAILURES as exc:
        raise DecodeError(_reason(exc)) from exc
    try:
        return _decode_message(obj)
    except DecodeError:
        # The typed decoders descend only as deep as the schema (at most DEPTH_MAX), so a
        # deeper message always fails there; measuring its depth only then keeps the hot
        # path free of a walk over every value, and still names the real problem.
        _check_depth(obj)
        raise
    except _DECODE_FAILURES as exc:
        raise DecodeError(_reason(exc)) from exc


def _reason(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return text if len(text) <= 120 else text[:117] + "..."


def _check_depth(obj: object) -> None:
    # Iterative, so a hostile nesting cannot exhaust the Python stack while being measured.
    stack: list[tuple[object, int]] = [(obj, 1)]
    while stack:
        item, depth = stack.pop()
        children: list[object]
        if isinstance(item, list):
            children = item
        elif isinstance(item, dict):
            children = list(item.values())
        else:
            continue
        if depth > DEPTH_MAX:
            raise DecodeError(f"nesting deeper than {DEPTH_MAX}")
        stack.extend((child, depth + 1) for child in children)


def _decode_message(obj: object) -> WireMessage:
    if type(obj) is not list or len(obj) < 2:
        raise DecodeError("not a [type, version, ...] array")
    tag, version = obj[0], obj[1]
    decoder = _MESSAGE_DECODERS.get(tag) if type(tag) is str else None
    if decoder is None:
        raise DecodeError(f"unknown message type {tag!r}")
    if type(version) is not int or version != SCHEMA_VERSION:
        raise DecodeError(f"{tag}: schema version {version!r}, expected {SCHEMA_VERSION}")
    try:
        return cast(WireMessage, _COMPILED[tag](obj))
    except (compiled.Mismatch, *_DECODE_FAILURES):
        pass  # the closures below find the same fault, and name it
    return cast(WireMessage, decoder(obj[2:]))


# --- decoder construction (once, at import) ----------------------------------------------


def _fail(expected: str, value: object) -> DecodeError:
    return DecodeError(f"expected {expected}, got {type(value).__name__}")


def _decode_int(value: object) -> object:
    if type(value) is not int:  # bool is an int subclass; reject it
        raise _fail("int", value)
    return value


def _decode_float(value: object) -> object:
    if type(value) is float:
        return value
    if type(value) is int:
        return float(value)
    raise _fail("float", value)


def _exact(kind: type) -> Decoder:
    def decode_exact(value: object) -> object:
        if type(value) is not kind:
            raise _fail(kind.__name__, value)
        return value

    return decode_exact


def _fixed_tuple(items: list[Decoder]) -> Decoder:
    def decode_fixed(value: object) -> object:
        if type(value) is not list or len(value) != len(items):
            raise _fail(f"array of {len(items)}", value)
        return tuple(dec(v) for dec, v in zip(items, value, strict=True))

    return decode_fixed


def _var_tuple(item: Decoder) -> Decoder:
    def decode_var(value: object) -> object:
        if type(value) is not list:
            raise _fail("array", value)
        return tuple(item(v) for v in value)

    return decode_var


def _mapping(key: Decoder, item: Decoder) -> Decoder:
    def decode_mapping(value: object) -> object:
        if type(value) is not dict:
            raise _fail("map", value)
        return {key(k): item(v) for k, v in value.items()}

    return decode_mapping


def _union(options: tuple[object, ...]) -> Decoder:
    decoders = [_build(option) for option in options]

    def decode_union(value: object) -> object:
        # The first alternative in declared order wins, so `bool | int | float | str` keeps
        # an int an int; write unions narrowest first.
        for dec in decoders:
            try:
                return dec(value)
            except DecodeError:
                continue
        raise _fail(" | ".join(getattr(o, "__name__", str(o)) for o in options), value)

    return decode_union


def _dataclass(cls: type) -> Decoder:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    items = [_build(hints[name]) for name in names]

    def decode_dataclass(value: object) -> object:
        if type(value) is not list or len(value) != len(items):
            raise DecodeError(f"{cls.__name__}: expected {len(items)} fields")
        return cls(*(_field(cls, n, dec, v) for n, dec, v in zip(names, items, value, strict=True)))

    return decode_dataclass


def _field(cls: type, name: str, decoder: Decoder, value: object) -> object:
    try:
        return decoder(value)
    except DecodeError as exc:
        raise DecodeError(f"{cls.__name__}.{name}: {exc}") from None


_SCALARS: dict[object, Decoder] = {
    int: _decode_int,
    float: _decode_float,
    str: _exact(str),
    bool: _exact(bool),
    type(None): _exact(type(None)),
}


def _build(hint: object) -> Decoder:
    """Return a decoder for one type annotation; raise TypeError for an unsupported one."""
    if hint in _SCALARS:
        return _SCALARS[hint]
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _dataclass(hint)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return _var_tuple(_build(args[0]))
    if origin is tuple:
        return _fixed_tuple([_build(arg) for arg in args])
    if origin is Mapping or origin is dict:
        return _mapping(_build(args[0]), _build(args[1]))
    if origin is types.UnionType or origin is typing.Union:
        return _union(args)
    raise TypeError(f"codec: unsupported annotation {hint!r}")


_MESSAGE_DECODERS: dict[str, Decoder] = {tag: _dataclass(cls) for tag, cls in MESSAGE_TYPES.items()}
# The same rules compiled into one function per message (``wire.compiled``): the fast path.
_COMPILED = compiled.decoders(MESSAGE_TYPES, 2, _build)
_ENCODERS = compiled.encoders(MESSAGE_TYPES, SCHEMA_VERSION, _to_wire)
