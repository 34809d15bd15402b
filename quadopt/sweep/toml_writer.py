"""A minimal TOML writer for vehicle dicts (tables of numbers, strings, lists and inline tables, and
arrays of tables): enough to hand a modified vehicle to the loaders, which read files. The output
is checked by parsing it back (`tomllib`) in the tests."""

from __future__ import annotations

import json

INT64 = (-2**63, 2**63 - 1)  # TOML's integers (a parser must refuse what it cannot hold losslessly)


def _string(s: str) -> str:
    # JSON's escapes are TOML basic-string escapes, but JSON writes a character beyond the BMP as a
    # surrogate pair, which TOML refuses: keep those whole; DEL must be escaped in TOML, not in JSON
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        raise ValueError(f"cannot write {s!r} as TOML: not valid Unicode (a lone surrogate)") from None
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _key(k) -> str:
    if not isinstance(k, str):  # a number would be read back as a string, 1.5 as a dotted key
        raise TypeError(f"cannot write the key {k!r} as TOML: keys are strings")
    return _string(k)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        if not INT64[0] <= v <= INT64[1]:
            raise ValueError(f"cannot write {v} as TOML: integers are 64-bit")
        return str(v)
    if isinstance(v, float):  # Python's nan, inf, -inf are TOML's too; float(): numpy's float64 has another repr
        return repr(float(v))
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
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
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in tables:
        lines += ["", f"[{_key(k)}]"] + [f"{_key(a)} = {_value(b)}" for a, b in v.items()]
    for k, items in arrays:
        for item in items:
            lines += ["", f"[[{_key(k)}]]"] + [f"{_key(a)} = {_value(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"
