"""wire.codec: round trips, limits, and a fuzz test that decode raises only DecodeError."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wire import codec, compiled
from wire.body import NO_OBJECT, Command, ObjectSeen, Observation, ObstacleSeen, RobotSeen
from wire.codec import (
    DEPTH_MAX,
    MESSAGE_TYPES,
    SIZE_MAX_BYTES,
    DecodeError,
    EncodeError,
    WireMessage,
    decode,
    encode,
)
from wire.messages import BROADCAST, ID_MAX, SCHEMA_VERSION, SEQ_MAX, Ack, Event, State

FUZZ = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# --- strategies for valid messages ----------------------------------------------------------

ids = st.integers(0, ID_MAX)
counts = st.integers(0, SEQ_MAX)
finite = st.floats(allow_nan=False, allow_infinity=False)
# A float field may hold an int (the dataclasses allow it); the codec must give back a float.
numbers = st.one_of(finite, st.integers(-(2**53), 2**53))
names = st.text(min_size=1, max_size=64)
scalars = st.one_of(st.booleans(), st.integers(-(2**63), 2**63 - 1), finite, st.text(max_size=256))
data = st.dictionaries(names, scalars, max_size=8)


def vectors(size: int) -> st.SearchStrategy[tuple[Any, ...]]:
    """Tuples of `size` finite numbers."""
    return st.tuples(*([numbers] * size))


heard = st.lists(st.tuples(ids, numbers), max_size=20).map(tuple)
states = st.builds(State, ids, counts, numbers, names, counts, vectors(3), vectors(3), data, heard)
events = st.builds(
    Event,
    ids,
    counts,
    numbers,
    dest=st.one_of(st.just(BROADCAST), ids),
    name=names,
    term=counts,
    data=data,
    incarnation=counts,
    rseq=st.just(0),
) | st.builds(
    Event, ids, counts, numbers, ids, names, counts, data, counts, st.integers(1, SEQ_MAX)
)
acks = st.builds(Ack, ids, counts, numbers, ids, counts, st.integers(1, SEQ_MAX))
seen_robots = st.builds(RobotSeen, ids, vectors(3))
seen_objects = st.builds(ObjectSeen, ids, numbers, numbers, counts, numbers, st.booleans())
seen_obstacles = st.builds(ObstacleSeen, ids, numbers, numbers, numbers)
observations = st.builds(
    Observation,
    ids,
    counts,
    numbers,
    ids,
    vectors(3),
    vectors(3),
    vectors(4),
    st.one_of(st.just(NO_OBJECT), ids),
    st.lists(seen_obstacles, max_size=4).map(tuple),
    st.lists(seen_objects, max_size=4).map(tuple),
    st.lists(seen_robots, max_size=4).map(tuple),
    st.none() | vectors(4),
    st.lists(names, max_size=4).map(tuple),
)
commands = st.builds(Command, ids, counts, numbers, vectors(3), st.one_of(st.just(NO_OBJECT), ids))
messages: st.SearchStrategy[WireMessage] = st.one_of(states, events, acks, observations, commands)


def wire_list(msg: WireMessage) -> list[Any]:
    """The decoded msgpack array of an encoded message."""
    result: list[Any] = msgpack.unpackb(encode(msg))
    return result


def ack_wire(**changes: Any) -> list[Any]:
    """The wire array of a valid Ack, with some positions replaced."""
    fields = {"tag": "ack", "version": SCHEMA_VERSION, "sender": 1, "seq": 2, "t_s": 0.5}
    fields |= {"dest": 3, "incarnation": 0, "rseq": 1} | changes
    return list(fields.values())


def assert_floats_are_floats(msg: object) -> None:
    """Every field declared float (possibly nested) holds a float after decoding."""
    for f in dataclasses.fields(msg):  # type: ignore[arg-type]
        value = getattr(msg, f.name)
        if f.type == "float":
            assert type(value) is float, f.name
        elif isinstance(value, tuple):
            for item in value:
                if dataclasses.is_dataclass(item):
                    assert_floats_are_floats(item)
                elif f.name == "heard":  # (robot, t_s) pairs
                    assert type(item[0]) is int and type(item[1]) is float, f.name
                elif "float" in str(f.type):
                    assert type(item) is float, f.name


# --- round trips ------------------------------------------------------------------------------


@settings(max_examples=150, deadline=None)
@given(messages)
def test_round_trip_every_type(msg: WireMessage) -> None:
    decoded = decode(encode(msg))
    assert type(decoded) is type(msg)
    assert decoded == msg
    assert_floats_are_floats(decoded)


def test_registry_names_every_type_by_its_tag() -> None:
    assert set(MESSAGE_TYPES) == {"state", "event", "ack", "obs", "cmd"}
    for tag, cls in MESSAGE_TYPES.items():
        assert tag == getattr(cls, "TYPE", None)


def test_wire_form_is_tag_version_then_fields_in_order() -> None:
    msg = Observation(
        0, 7, 1.5, 2, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), robots=(RobotSeen(4, (1, 2, 3)),)
    )
    wire = wire_list(msg)
    assert wire[:6] == ["obs", SCHEMA_VERSION, 0, 7, 1.5, 2]
    assert wire[-3] == [[4, [1, 2, 3]]]  # nested dataclass as an array of its fields
    assert wire[-2] is None


def test_mapping_values_keep_their_scalar_type() -> None:
    msg = State(1, 1, 0.0, "lead", data={"i": 1, "b": True, "f": 1.0, "s": "x"})
    decoded = decode(encode(msg))
    assert isinstance(decoded, State)
    assert [type(v) for v in decoded.data.values()] == [int, bool, float, str]


# --- fuzz: decode returns a valid message or raises DecodeError, nothing else -----------------

wire_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),
    st.floats(),
    st.text(max_size=20),
    st.binary(max_size=20),
)
wire_objects = st.recursive(
    wire_scalars,
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=16,
)


def decode_or_reject(data: bytes) -> None:
    """Assert decode either gives a registered message or raises DecodeError."""
    try:
        msg = decode(data)
    except DecodeError:
        return
    assert type(msg) in MESSAGE_TYPES.values()


@FUZZ
@given(st.binary(max_size=300))
def test_fuzz_arbitrary_bytes(data: bytes) -> None:
    decode_or_reject(data)


@FUZZ
@given(wire_objects)
def test_fuzz_arbitrary_msgpack_objects(obj: object) -> None:
    decode_or_reject(msgpack.packb(obj))


@FUZZ
@given(
    st.sampled_from([*MESSAGE_TYPES, "nope", ""]),
    # Fields are mostly scalars or short arrays of them; that shape reaches the field checks.
    st.lists(wire_scalars | st.lists(wire_scalars, max_size=5), max_size=14),
)
def test_fuzz_message_shaped_arrays(tag: str, fields: list[object]) -> None:
    decode_or_reject(msgpack.packb([tag, SCHEMA_VERSION, *fields]))


@FUZZ
@given(messages, st.data())
def test_fuzz_one_field_replaced(msg: WireMessage, draw: st.DataObject) -> None:
    wire = wire_list(msg)
    index = draw.draw(st.integers(0, len(wire) - 1))
    wire[index] = draw.draw(wire_objects)
    decode_or_reject(msgpack.packb(wire))


@FUZZ
@given(messages, st.data())
def test_fuzz_mutated_bytes(msg: WireMessage, draw: st.DataObject) -> None:
    data = bytearray(encode(msg))
    for _ in range(draw.draw(st.integers(1, 4))):
        data[draw.draw(st.integers(0, len(data) - 1))] = draw.draw(st.integers(0, 255))
    cut = draw.draw(st.integers(0, len(data)))
    decode_or_reject(bytes(data[:cut]))


# --- limits and specific rejections ------------------------------------------------------------


def test_oversize_input_is_rejected_before_parsing(monkeypatch: pytest.MonkeyPatch) -> None:
    def must_not_parse(*args: object, **kwargs: object) -> object:
        raise AssertionError("parsed an oversize input")

    monkeypatch.setattr(msgpack, "unpackb", must_not_parse)
    with pytest.raises(DecodeError, match="limit"):
        decode(b"\x00" * (SIZE_MAX_BYTES + 1))


def test_input_at_the_size_limit_is_parsed() -> None:
    padded = encode(Ack(1, 2, 0.5, 3, 0, 1)).ljust(SIZE_MAX_BYTES, b"\x00")
    with pytest.raises(DecodeError, match="extra data"):
        decode(padded)


def nested(depth: int) -> object:
    """A list nested `depth` levels deep."""
    obj: object = []
    for _ in range(depth - 1):
        obj = [obj]
    return obj


@pytest.mark.parametrize("depth", [DEPTH_MAX, DEPTH_MAX + 5, 5000])
def test_deep_nesting_is_rejected(depth: int) -> None:
    # Top array (1) + data map (2) + the nested lists: deeper than DEPTH_MAX in every case.
    wire = ["state", SCHEMA_VERSION, 1, 1, 0.0, "r", 0, [0, 0, 0], [0, 0, 0], {"k": nested(depth)}]
    if depth < 500:
        with pytest.raises(DecodeError, match="nesting deeper"):
            decode(msgpack.packb(wire))
    else:  # beyond msgpack's own parser stack
        with pytest.raises(DecodeError):
            decode(b"\x91" * depth + b"\x90")


def test_nesting_just_inside_the_limit_gets_past_the_depth_check() -> None:
    wire = ack_wire(dest=nested(DEPTH_MAX - 1))
    with pytest.raises(DecodeError, match="expected int"):
        decode(msgpack.packb(wire))


@pytest.mark.parametrize(
    ("wire", "reason"),
    [
        (ack_wire(tag="nack"), "unknown message type"),
        (ack_wire(tag=7), "unknown message type"),
        (ack_wire(version=SCHEMA_VERSION + 1), "schema version"),
        (ack_wire(version=True), "schema version"),
        (ack_wire(t_s=math.nan), "t_s"),
        (ack_wire(t_s=math.inf), "t_s"),
        (ack_wire(sender=ID_MAX + 1), "sender"),
        (ack_wire(sender=-2), "sender"),
        (ack_wire(seq=True), "Ack.seq: expected int"),
        (ack_wire(seq=1.0), "Ack.seq: expected int"),
        (ack_wire(t_s="0.5"), "Ack.t_s: expected float"),
        (ack_wire(rseq=0), "rseq"),
        (ack_wire()[:-1], "expected 6 fields"),
        ([*ack_wire(), 0], "expected 6 fields"),
        ({"tag": "ack"}, "not a"),
        ("ack", "not a"),
    ],
)
def test_malformed_message_is_rejected(wire: object, reason: str) -> None:
    with pytest.raises(DecodeError, match=reason):
        decode(msgpack.packb(wire))


def test_extra_trailing_bytes_are_rejected() -> None:
    with pytest.raises(DecodeError):
        decode(encode(Ack(1, 2, 0.5, 3, 0, 1)) + b"\xc0")


def test_non_string_map_keys_are_rejected() -> None:
    wire = ["state", SCHEMA_VERSION, 1, 1, 0.0, "r", 0, [0, 0, 0], [0, 0, 0], {1: 2}]
    with pytest.raises(DecodeError, match="map key"):
        decode(msgpack.packb(wire))


def test_long_strings_and_arrays_are_rejected_by_the_unpacker() -> None:
    with pytest.raises(DecodeError, match="max_str_len"):
        decode(msgpack.packb(ack_wire(tag="x" * 5000)))
    with pytest.raises(DecodeError, match="max_array_len"):
        decode(msgpack.packb(ack_wire(dest=[0] * 1000)))


def test_decode_rejects_non_bytes() -> None:
    with pytest.raises(DecodeError, match="expected bytes"):
        decode("not bytes")  # type: ignore[arg-type]


def test_encode_rejects_what_the_wire_cannot_carry() -> None:
    with pytest.raises(EncodeError, match="registered"):
        encode(RobotSeen(1, (0.0, 0.0, 0.0)))  # type: ignore[arg-type]
    with pytest.raises(EncodeError):
        encode(State(1, 1, 0.0, "r", data={"big": 2**70}))


# --- the compiled fast path against the closures (wire.compiled) ------------------------------


def both_decoders(obj: Any) -> tuple[object, object]:
    """(compiled, closures) on one wire array of a known tag: each a message or "rejected"."""
    results: list[object] = []
    for decoder in (codec._COMPILED[obj[0]], lambda o: codec._MESSAGE_DECODERS[o[0]](o[2:])):
        try:
            results.append(decoder(obj))
        except (compiled.Mismatch, DecodeError, ValueError, TypeError):
            results.append("rejected")
    return results[0], results[1]


def typed(value: object) -> object:
    """A value with the type of every part spelled out, so that 1 and 1.0 differ."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (
            type(value).__name__,
            *(typed(getattr(value, f.name)) for f in dataclasses.fields(value)),
        )
    if isinstance(value, tuple | list):
        return (type(value).__name__, *map(typed, value))
    if isinstance(value, dict):
        return {k: typed(v) for k, v in value.items()}
    return (type(value).__name__, value)


def assert_agree(obj: Any) -> None:
    fast, slow = both_decoders(obj)
    assert typed(fast) == typed(slow)


def replace_somewhere(wire: Any, draw: st.DataObject) -> Any:
    """The array with one value, at any depth, replaced by an arbitrary wire object."""
    if not isinstance(wire, list | dict) or not wire or draw.draw(st.integers(0, 3)) == 0:
        return draw.draw(wire_objects | wire_scalars)
    if isinstance(wire, dict):
        key = draw.draw(st.sampled_from(sorted(wire, key=repr)))
        return {**wire, key: replace_somewhere(wire[key], draw)}
    index = draw.draw(st.integers(0, len(wire) - 1))
    return [*wire[:index], replace_somewhere(wire[index], draw), *wire[index + 1 :]]


@FUZZ
@given(messages)
def test_compiled_and_closures_give_the_same_message(msg: WireMessage) -> None:
    assert_agree(wire_list(msg))
    assert codec._COMPILED[msg.TYPE](wire_list(msg)) == msg


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(messages, st.data())
def test_compiled_and_closures_accept_and_reject_alike(
    msg: WireMessage, draw: st.DataObject
) -> None:
    wire = wire_list(msg)
    index = draw.draw(st.integers(2, len(wire) - 1))
    wire[index] = replace_somewhere(wire[index], draw)
    assert_agree(wire)


@pytest.mark.parametrize(
    "change",
    [
        {"pose": [1, 2, 3]},  # ints where floats are declared: floats out
        {"pose": [1.0, True, 3.0]},  # a bool is not a number
        {"t_s": 2},
        {"term": 1.0},  # a float is not an int
        {"heard": [[1, 2]]},
        {"heard": [[1, 2.0, 3]]},
        {"heard": [[True, 2.0]]},
        {"data": {"a": 1, "b": 1.5, "c": True, "d": "x"}},  # each keeps its type
        {"data": {"a": None}},
        {"data": {"": 1}},
        {"pose": [1.0, math.nan, 0.0]},  # the dataclass's own check
        {"role": ""},
    ],
)
def test_compiled_and_closures_agree_on_edge_cases(change: dict[str, Any]) -> None:
    fields = [f.name for f in dataclasses.fields(State)]
    wire = wire_list(State(1, 2, 0.5, "r", heard=((3, 0.25),)))
    for name, value in change.items():
        wire[2 + fields.index(name)] = value
    assert_agree(wire)


@FUZZ
@given(messages)
def test_compiled_encoders_write_what_the_field_walk_writes(msg: WireMessage) -> None:
    walked = [msg.TYPE, SCHEMA_VERSION, *codec._field_values(msg)]
    assert msgpack.packb(codec._ENCODERS[type(msg)](msg)) == msgpack.packb(walked)
