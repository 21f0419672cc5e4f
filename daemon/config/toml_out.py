"""Writing a config back as TOML (``foveate calibrate head --out``): a small serializer for
the values a foveate config holds (tables, ``[[axes]]`` arrays of tables, strings, numbers,
booleans, arrays and inline tables)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise ValueError(f"cannot write {v!r} to TOML")


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


def _table(name: str, table: Mapping[str, Any], out: list[str]) -> None:
    scalars = {
        k: v for k, v in table.items() if not isinstance(v, Mapping) and not _is_table_array(v)
    }
    if name and (scalars or not table):
        out += ["", f"[{name}]"]
    out += [f"{_key(k)} = {_value(v)}" for k, v in scalars.items()]
    for k, v in table.items():
        full = f"{name}.{_key(k)}" if name else _key(k)
        if isinstance(v, Mapping):
            _table(full, v, out)
        elif _is_table_array(v):
            for item in v:
                out += ["", f"[[{full}]]"]
                out += [f"{_key(a)} = {_value(b)}" for a, b in item.items()]


def dumps(doc: Mapping[str, Any], header: str = "") -> str:
    """``doc`` (a parsed TOML document) as TOML text, with ``header`` comment lines first."""
    out = [f"# {line}" if line else "#" for line in header.splitlines()]
    _table("", doc, out)
    return "\n".join(out).lstrip("\n") + "\n"
