"""A minimal TOML writer for vehicle dicts (tables of numbers, strings, lists and inline tables, and
arrays of tables): enough to hand a modified vehicle to the loaders, which read files. The output
is checked by parsing it back (`tomllib`) in the tests."""

from __future__ import annotations

import json
import math


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON string escapes are valid TOML basic-string escapes
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def dumps(data: dict) -> str:
    """TOML text of `data`: scalars first, then one [table] per dict, one [[name]] per list of dicts."""
    lines, tables, arrays = [], [], []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{json.dumps(k)} = {_value(v)}")
    for k, v in tables:
        lines += ["", f"[{json.dumps(k)}]"] + [f"{json.dumps(a)} = {_value(b)}" for a, b in v.items()]
    for k, items in arrays:
        for item in items:
            lines += ["", f"[[{json.dumps(k)}]]"] + [f"{json.dumps(a)} = {_value(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"
