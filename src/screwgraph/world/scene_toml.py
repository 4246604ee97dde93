"""A small TOML writer for scene files (the standard library reads TOML but cannot write it).

It writes what :func:`screwgraph.world.scene_io.scene_to_dict` produces: tables whose values are
numbers, strings, booleans, lists of those, nested tables and lists of tables.
"""

from __future__ import annotations

import json
import math


def _scalar(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"TOML scene files hold finite numbers only, got {value}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string uses the same escapes
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_scalar(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _is_table_list(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _lines(table: dict, path: str) -> list[str]:
    lines = [f"{k} = {_scalar(v)}" for k, v in table.items() if not isinstance(v, dict) and not _is_table_list(v)]
    for key, value in table.items():
        child = f"{path}.{key}" if path else key
        if isinstance(value, dict):
            lines += ["", f"[{child}]"] + _lines(value, child)
        elif _is_table_list(value):
            for item in value:
                lines += ["", f"[[{child}]]"] + _lines(item, child)
    return lines


def dumps_toml(data: dict) -> str:
    """``data`` as TOML text."""
    return "\n".join(_lines(data, "")).lstrip("\n") + "\n"
