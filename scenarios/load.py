"""Load and validate scenario files, turning every problem into one line that names its field.

The TOML document is converted to JSON and validated in pydantic's strict JSON mode: arrays
become tuples, integers are accepted where numbers are expected, but a string is never taken for
a number. Structural errors are reported first; only a structurally valid scenario goes on to
the checks of `scenarios.checks` (overlaps, references, ids).
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from pydantic_core import ErrorDetails

from scenarios.checks import check_scenario
from scenarios.schema import Scenario

_UNION_TAGS = {"polygon", "disc", "box"}


class ScenarioError(ValueError):
    """A scenario is invalid; `problems` holds one line per problem."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        super().__init__("\n".join(f"{source}: {p}" for p in problems))


def _path(loc: tuple[int | str, ...]) -> str:
    parts: list[str] = []
    previous: int | str | None = None
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        elif isinstance(previous, int) and item in _UNION_TAGS:
            pass  # pydantic names the union member it tried; the user never wrote it
        else:
            parts.append(f".{item}" if parts else item)
        previous = item
    return "".join(parts) or "(top level)"


_BOUNDS = {
    "greater_than": ("gt", ">"),
    "greater_than_equal": ("ge", ">="),
    "less_than": ("lt", "<"),
    "less_than_equal": ("le", "<="),
}
_PLAIN = {
    "missing": "required, but missing",
    "extra_forbidden": "unknown key",
    "float_type": "must be a number",
    "float_parsing": "must be a number",
    "finite_number": "must be a finite number",
    "int_type": "must be an integer",
    "int_from_float": "must be an integer",
    "int_parsing": "must be an integer",
    "string_type": "must be a string",
    "bool_type": "must be true or false",
    "tuple_type": "must be an array",
    "list_type": "must be an array",
    "dict_type": "must be a table",
    "model_type": "must be a table",
    "model_attributes_type": "must be a table",
}


def _message(err: ErrorDetails) -> str:
    kind, ctx = err["type"], err.get("ctx") or {}
    if kind in _BOUNDS:
        key, op = _BOUNDS[kind]
        bound = ctx[key]
        return f"must be {op} {bound:g}" if isinstance(bound, float) else f"must be {op} {bound}"
    if kind in _PLAIN:
        return _PLAIN[kind]
    if kind in ("literal_error", "enum"):
        return f"must be {ctx.get('expected', 'one of the allowed values')}"
    if kind == "union_tag_invalid":
        return f"shape must be one of {ctx['expected_tags']}, not {ctx['tag']!r}"
    if kind == "union_tag_not_found":
        return "needs a shape"
    if kind in ("too_short", "too_long"):
        bound = "at least" if kind == "too_short" else "at most"
        limit = ctx.get("min_length", ctx.get("max_length"))
        return f"must have {bound} {limit} items, not {ctx.get('actual_length')}"
    if kind == "string_pattern_mismatch":
        return "must be 1-32 letters, digits, '-' or '_'"
    return str(err["msg"]).removeprefix("Value error, ")


def validation_problems(error: ValidationError) -> list[str]:
    """One `path: message` line per pydantic error, duplicates removed."""
    lines = [f"{_path(e['loc'])}: {_message(e)}" for e in error.errors()]
    return list(dict.fromkeys(lines))


TOO_DEEP = "(top level): nested too deeply (arrays or tables within each other)"


def scenario_from_dict(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario given as plain data (as TOML or JSON would give it)."""
    try:
        text = json.dumps(data, default=str)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(source, [f"(top level): not plain data ({exc})"]) from None
    except RecursionError:
        raise ScenarioError(source, [TOO_DEEP]) from None
    try:
        scenario = Scenario.model_validate_json(text, strict=True)
    except ValidationError as exc:
        raise ScenarioError(source, validation_problems(exc)) from None
    problems = check_scenario(scenario)
    if problems:
        raise ScenarioError(source, problems)
    return scenario


def parse_scenario(text: str, source: str = "<scenario>") -> Scenario:
    """Parse and validate scenario TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, [f"TOML syntax error: {exc}"]) from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise ScenarioError(source, [TOO_DEEP]) from None
    return scenario_from_dict(data, source)


def load_scenario(path: str | Path) -> Scenario:
    """Read, parse and validate a scenario file; raise ScenarioError listing every problem."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(source, ["no such file"]) from None
    except IsADirectoryError:
        raise ScenarioError(source, ["is a directory, not a scenario file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(source, [f"cannot read: {exc}"]) from None
    return parse_scenario(text, source)
