"""One schema checker for the data files (vehicles, scenarios, problems).

A table's keys are declared as `Field`s: name, type, unit, bounds, choices, default (or required).
`Checker(path, error).table(data, fields, prefix)` refuses unknown keys, fills defaults, and checks
types and bounds; every mistake is `error("FILE: key 'KEY': expected WHAT[, got VALUE]")`, one line.
The loaders add only the checks that relate several keys (physics, consistency). The defaults of a
file format live in its fields, and nowhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

REQUIRED = object()  # a Field default: the key must be given

_ARTICLE = {"number": "a finite number", "integer": "an integer", "string": "a non-empty string",
            "bool": "true or false", "table": "a table", "array": "an array of tables"}


_PLAIN_KINDS = {"bool": bool, "table": dict, "array": list}


@dataclass(frozen=True)
class Field:
    """One key. `kind`: number | integer | string | bool | table | array | vector (a list of
    `length` numbers, `free_ok`: entries may be "free"). Bounds `lo`/`hi` are inclusive unless
    `lo_open`/`hi_open`; `choices` lists the allowed strings; `what` replaces the generated
    expectation text; `unit` is appended to it."""

    key: str
    kind: str
    default: Any = REQUIRED
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple | None = None
    length: int | None = None
    free_ok: bool = False
    what: str = ""

    @property
    def required(self) -> bool:
        """True when the key has no default (it must be in the file)."""
        return self.default is REQUIRED

    def expectation(self) -> str:
        """The "expected ..." part of the error message: the choices, the length, or the kind with its
        bounds and unit."""
        if self.what:
            text = self.what
        elif self.choices is not None:
            text = f"one of {', '.join(self.choices)}"
        elif self.kind == "vector":
            text = f"a list of {self.length} numbers" + (' (or "free")' if self.free_ok else "")
        elif self.kind == "number" and self.lo == 0 and self.lo_open and self.hi is None:
            text = "a positive finite number"
        else:
            text = _ARTICLE[self.kind] + _bounds_text(self)
        return f"{text} ({self.unit})" if self.unit else text

    def in_bounds(self, v: float) -> bool:
        """`v` within `lo`/`hi`, each inclusive unless `lo_open`/`hi_open` (the bounds are in the field unit)."""
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return not (self.hi is not None and (v >= self.hi if self.hi_open else v > self.hi))


def _bounds_text(f: Field) -> str:
    lo, hi = f.lo, f.hi
    if lo is None and hi is None:
        return ""
    if hi is None:
        return f" {'>' if f.lo_open else '>='} {lo:g}"
    if lo is None:
        return f" {'<' if f.hi_open else '<='} {hi:g}"
    return f" in {'(' if f.lo_open else '['}{lo:g}, {hi:g}{')' if f.hi_open else ']'}"


def is_number(v) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


class Checker:
    """Checks tables of one file and builds its error messages."""

    def __init__(self, path: str, error: type[Exception]):
        self.path, self.error = path, error

    def fail(self, key: str, expected: str, got: Any = None) -> Exception:
        """The one-line error `FILE: key 'KEY': expected EXPECTED[, got GOT]` (to raise)."""
        return self.error(f"{self.path}: key '{key}': expected {expected}" + ("" if got is None else f", got {got}"))

    def keys(self, table: Any, allowed, prefix: str = "") -> dict:
        """`table` must be a table whose keys are all in `allowed`."""
        if not isinstance(table, dict):
            raise self.fail(prefix, f"a table [{prefix}]" if prefix else "a table", _got(table))
        for k in table:
            if k not in allowed:
                raise self.fail(f"{prefix}.{k}" if prefix else k, f"one of {sorted(allowed)} (unknown key)")
        return table

    def table(self, data: Any, fields: tuple[Field, ...], prefix: str = "", extra=()) -> dict:
        """key -> checked value (defaults filled in) for the `fields` of `data`; `extra` keys are
        allowed and left to the caller."""
        self.keys(data, {f.key for f in fields} | set(extra), prefix)
        return {f.key: self.value(data, f, prefix) for f in fields}

    def value(self, data: dict, f: Field, prefix: str = ""):
        """The checked value of field `f` in `data` (its default when absent and optional)."""
        key = f"{prefix}.{f.key}" if prefix else f.key
        if f.key not in data:
            if f.required:
                raise self.fail(key, f"{f.expectation()} (missing key)")
            return f.default
        return self.convert(data[f.key], f, key)

    def convert(self, v: Any, f: Field, key: str):
        """`v` checked against `f` (numbers become float, vectors tuples; "free" becomes None)."""
        bad = self.fail(key, f.expectation(), _got(v))
        if f.kind == "number":
            if not is_number(v) or not f.in_bounds(v):
                raise bad
            return float(v)
        if f.kind == "integer":
            if isinstance(v, bool) or not isinstance(v, int) or not f.in_bounds(v):
                raise bad
            return v
        if f.kind == "string":
            if not isinstance(v, str) or not v or (f.choices is not None and v not in f.choices):
                raise bad
            return v
        if f.kind in _PLAIN_KINDS:  # taken as given once the TOML type is right
            if not isinstance(v, _PLAIN_KINDS[f.kind]):
                raise bad
            return v
        if f.kind == "vector":
            if not isinstance(v, list) or len(v) != f.length:
                raise bad
            out = []
            for i, e in enumerate(v):
                if f.free_ok and e == "free":
                    out.append(None)
                elif is_number(e):
                    out.append(float(e))
                else:
                    raise self.fail(f"{key}[{i}]", "a number" + (' or "free"' if f.free_ok else ""), _got(e))
            return tuple(out)
        raise ValueError(f"unknown field kind {f.kind!r}")  # a programming error, not a user one

    def check(self, ok: bool, key: str, expected: str, got: Any = None) -> None:
        """Raise `fail(key, expected, got)` unless `ok`: for the checks that relate several keys."""
        if not ok:
            raise self.fail(key, expected, got)


def _got(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def defaults(fields: tuple[Field, ...]) -> dict:
    """key -> default of the optional fields (for dataclass defaults that must agree with the files)."""
    return {f.key: f.default for f in fields if not f.required}

