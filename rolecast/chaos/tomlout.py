"""Plain data (what `tomllib` gives back) written as a TOML document, for generated scenarios."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any


def to_toml(data: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    """The document: comment lines first, then keys, tables and arrays of tables."""
    lines = [f"# {line}" if line else "#" for line in header]
    _table(lines, "", data)
    return "\n".join(lines).strip() + "\n"


def _is_tables(value: object) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write {value!r} in a scenario")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _table(lines: list[str], prefix: str, table: Mapping[str, Any]) -> None:
    nested = []
    for key, value in table.items():
        if isinstance(value, Mapping) or _is_tables(value):
            nested.append((key, value))
        else:
            lines.append(f"{key} = {_value(value)}")
    for key, value in nested:
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, Mapping):
            implicit = bool(value) and all(isinstance(v, Mapping) for v in value.values())
            lines += [] if implicit else ["", f"[{path}]"]  # [a.b] alone defines [a]
            _table(lines, path, value)
            continue
        for item in value:
            lines += ["", f"[[{path}]]"]
            _table(lines, path, item)
