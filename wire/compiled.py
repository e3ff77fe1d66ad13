"""Straight-line decoders and encoders for the wire's dataclasses, generated once at import.

``wire.codec`` builds, per field type, a tree of small closures that checks and converts one
value each (``_build``): clear and easy to extend, but every field of every message costs a
few Python calls, a State with its ``heard`` pairs about 60 of them (29 µs a State, against
msgpack's 1.2 µs to parse it). A robot decodes every peer's State and the world every robot's
commands and reports, so that was the larger part of a team process's own Python time.

Here the same rules are written out as one function per dataclass (Python source generated
from the annotations, then compiled), with the checks inline: the same types accepted, the
same conversions (an int where a float is declared becomes a float; in a union of scalars the
first alternative in declared order wins), the same dataclass constructed, so that its
``__post_init__`` range checks run as before. A compiled decoder does not say *why* a value
is wrong: on any failure it raises, and the codec decodes the message again with the
closures, which name the field (hostile input pays twice; well-formed input never does). A
field type this module does not know is decoded by the codec's closure from inside the
compiled function, so a new field type cannot make the two disagree;
``tests/test_codec.py`` checks that they agree on fuzzed messages.

Encoders are generated the same way: msgpack packs tuples and dicts itself, so a message's
wire array is its fields in order with nested dataclasses as arrays of their fields, which is
what the codec's ``_to_wire`` makes by walking every value.
"""

from __future__ import annotations

import dataclasses
import itertools
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

Decoder = Callable[[object], object]
Encoder = Callable[[Any], list[object]]
_SCALARS = (int, float, str, bool, type(None))
_NAMES = {int: "int", str: "str", bool: "bool"}


class Mismatch(Exception):
    """A compiled decoder met a value its rules reject (the codec then says which and why)."""


_MISMATCH = Mismatch()


def _to_float(value: object) -> float:
    if type(value) is int:
        return float(value)
    raise _MISMATCH


def _as_float(value: Any) -> object:
    return float(value)


def _is_dataclass(hint: object) -> bool:
    return isinstance(hint, type) and dataclasses.is_dataclass(hint)


def _var_item(hint: object) -> object | None:
    """X for ``tuple[X, ...]``, else None."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and len(args) == 2 and args[1] is Ellipsis:
        item: object = args[0]
        return item
    return None


def _first_accepting(hint: object) -> dict[type, Callable[[object], object] | None] | None:
    """For a scalar or a union of scalars: per value type, the conversion of the first
    alternative in declared order that takes it (None: taken as it is), as the codec's
    union decoder does; None if `hint` is not made of scalars."""
    options = typing.get_args(hint) if typing.get_origin(hint) in _UNIONS else (hint,)
    if not all(option in _SCALARS for option in options):
        return None
    table: dict[type, Callable[[object], object] | None] = {}
    for option in options:
        for kind in _SCALARS:
            if kind not in table and kind is option:
                table[kind] = None
            elif kind not in table and option is float and kind is int:
                table[kind] = _as_float
    return table


_UNIONS = (types.UnionType, typing.Union)


class _Source:
    """The source of generated functions, and the objects they refer to by name."""

    def __init__(self) -> None:
        self.env: dict[str, Any] = {"_M": _MISMATCH, "_f": _to_float, "_dict": dict}
        self.lines: list[str] = []
        self._ids = itertools.count(1)

    def fresh(self, prefix: str) -> str:
        return f"_{prefix}{next(self._ids)}"

    def bind(self, prefix: str, value: object) -> str:
        name = self.fresh(prefix)
        self.env[name] = value
        return name

    def function(self, name: str, param: str, body: list[str], result: str) -> None:
        self.lines.append(f"def {name}({param}):")
        self.lines.extend("    " + line for line in [*body, f"return {result}"])

    def compile(self) -> dict[str, Any]:
        exec(compile("\n".join(self.lines), "<wire.compiled>", "exec"), self.env)
        return self.env


class _Decoders:
    def __init__(self, slow_build: Callable[[object], Decoder]) -> None:
        self.src = _Source()
        self.slow_build = slow_build
        self._of: dict[tuple[type, int], str] = {}

    def dataclass(self, cls: type, header: int = 0) -> str:
        """The name of a function decoding `cls` from a list of its fields, after `header`
        leading items (which it skips)."""
        name = self._of.get((cls, header))
        if name is not None:
            return name
        name = self._of[(cls, header)] = self.src.fresh(f"dec_{cls.__name__}_")
        hints = typing.get_type_hints(cls)
        fields = [f.name for f in dataclasses.fields(cls)]
        args = [f"a{i}" for i in range(len(fields))]
        body = [
            f"if type(v) is not list or len(v) != {len(fields) + header}: raise _M",
            f"{', '.join(['_'] * header + args)}, = v",
        ]
        values = [self.value(hints[f], a, body) for f, a in zip(fields, args, strict=True)]
        made = f"{self.src.bind('cls', cls)}({', '.join(values)})"
        self.src.function(name, "v", body, made)
        return name

    def value(self, hint: object, var: str, body: list[str]) -> str:
        """Append the checks of `var` against `hint` to `body`; the expression of its value."""
        if hint is float:
            return f"({var} if type({var}) is float else _f({var}))"
        if hint in _NAMES:
            body.append(f"if type({var}) is not {_NAMES[hint]}: raise _M")
            return var
        if hint is type(None):
            body.append(f"if {var} is not None: raise _M")
            return var
        if _is_dataclass(hint):
            return f"{self.dataclass(typing.cast(type, hint))}({var})"
        origin, args = typing.get_origin(hint), typing.get_args(hint)
        item = _var_item(hint)
        if item is not None:
            body.append(f"if type({var}) is not list: raise _M")
            if item in _NAMES:
                body += [f"for x in {var}:", f"    if type(x) is not {_NAMES[item]}: raise _M"]
                return f"tuple({var})"
            return f"tuple([{self.item(item)}(x) for x in {var}])"
        if origin is tuple:
            parts = [f"{var}_{i}" for i in range(len(args))]
            body += [
                f"if type({var}) is not list or len({var}) != {len(args)}: raise _M",
                f"{', '.join(parts)}, = {var}",
            ]
            values = [self.value(a, p, body) for a, p in zip(args, parts, strict=True)]
            return f"({', '.join(values)},)"
        table = _first_accepting(args[1]) if origin in (Mapping, dict) else None
        if table is not None and args[0] is str:
            name = self.src.bind("u", table)
            body += [
                f"if type({var}) is not dict: raise _M",
                f"for k, x in {var}.items():",
                f"    if type(k) is not str or type(x) not in {name}: raise _M",
            ]
            if all(conv is None for conv in table.values()):
                return var  # msgpack's own fresh dict, every value already of its type
            conv = f"(x if {name}[type(x)] is None else {name}[type(x)](x))"
            return f"{{k: {conv} for k, x in {var}.items()}}"
        if origin in _UNIONS and len(args) == 2 and type(None) in args:
            other = args[0] if args[1] is type(None) else args[1]
            inner = self.item(other)
            return f"(None if {var} is None else {inner}({var}))"
        return f"{self.src.bind('slow', self.slow_build(hint))}({var})"  # the codec's own

    def item(self, hint: object) -> str:
        """The name of a function decoding one value of type `hint`."""
        if _is_dataclass(hint):
            return self.dataclass(typing.cast(type, hint))
        body: list[str] = []
        result = self.value(hint, "v", body)
        name = self.src.fresh("item")
        self.src.function(name, "v", body, result)
        return name


def decoders(
    classes: Mapping[str, type], header: int, slow_build: Callable[[object], Decoder]
) -> dict[str, Decoder]:
    """Per tag, a decoder of a whole wire array (its `header` leading items skipped) into its
    class; it raises ``Mismatch``, or what the class's own checks raise, on anything else."""
    gen = _Decoders(slow_build)
    names = {tag: gen.dataclass(cls, header) for tag, cls in classes.items()}
    env = gen.src.compile()
    return {tag: env[name] for tag, name in names.items()}


def encoders(
    classes: Mapping[str, type], version: int, to_wire: Callable[[object], object]
) -> dict[type, Encoder]:
    """Per class, a function giving a message's wire array: ``[TYPE, version, fields...]``."""
    src = _Source()
    done: dict[type, str] = {}

    def fields(cls: type, var: str) -> str:
        hints = typing.get_type_hints(cls)
        return ", ".join(wire(hints[f.name], f"{var}.{f.name}") for f in dataclasses.fields(cls))

    def nested(cls: type) -> str:
        if cls not in done:
            done[cls] = src.fresh(f"enc_{cls.__name__}_")
            src.function(done[cls], "m", [], f"[{fields(cls, 'm')}]")
        return done[cls]

    def wire(hint: object, expr: str) -> str:
        if _is_dataclass(hint):
            return f"{nested(typing.cast(type, hint))}({expr})"
        item = _var_item(hint)
        if item is not None and _is_dataclass(item):
            return f"[{nested(typing.cast(type, item))}(x) for x in {expr}]"
        origin, args = typing.get_origin(hint), typing.get_args(hint)
        if origin in (Mapping, dict) and _first_accepting(args[1]) is not None:
            return f"({expr} if type({expr}) is _dict else _dict({expr}))"
        if _plain(hint):
            return expr  # msgpack packs scalars, None and tuples of them as they are
        return f"{src.bind('wire', to_wire)}({expr})"

    names: dict[type, str] = {}
    for tag, cls in classes.items():
        names[cls] = src.fresh(f"encode_{cls.__name__}_")
        src.function(names[cls], "m", [], f"[{tag!r}, {version}, {fields(cls, 'm')}]")
    env = src.compile()
    return {cls: env[name] for cls, name in names.items()}


def _plain(hint: object) -> bool:
    """Scalars, None, and tuples and unions of them."""
    if hint in _SCALARS:
        return True
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple or origin in _UNIONS:
        return all(_plain(a) for a in args if a is not Ellipsis)
    return False
