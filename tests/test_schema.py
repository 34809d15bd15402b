"""The schema checker shared by the data-file loaders: the expectation texts, the bounds, the
conversions and the one-line message `FILE: key 'KEY': expected WHAT[, got VALUE]` (the file format's
error contract, docs/CONTRACTS.md)."""

import math

import pytest

from quadopt.schema import REQUIRED, Checker, Field, defaults, is_number


class Bad(Exception):
    pass


C = Checker("f.toml", Bad)


def _raises(fn, *args) -> str:
    with pytest.raises(Bad) as err:
        fn(*args)
    return str(err.value)


@pytest.mark.parametrize("field, text", [
    (Field("k", "number", what="a mass", unit="kg"), "a mass (kg)"),
    (Field("k", "string", choices=("a", "b")), "one of a, b"),
    (Field("k", "vector", length=3), "a list of 3 numbers"),
    (Field("k", "vector", length=2, free_ok=True, unit="m"), 'a list of 2 numbers (or "free") (m)'),
    (Field("k", "number", lo=0, lo_open=True), "a positive finite number"),
    (Field("k", "number", lo=0, lo_open=True, hi=1), "a finite number in (0, 1]"),
    (Field("k", "number", lo=0, hi=0.5, hi_open=True), "a finite number in [0, 0.5)"),
    (Field("k", "number", lo=0), "a finite number >= 0"),
    (Field("k", "number", lo=1, lo_open=True), "a finite number > 1"),
    (Field("k", "number", hi=2), "a finite number <= 2"),
    (Field("k", "number", hi=2, hi_open=True), "a finite number < 2"),
    (Field("k", "integer", lo=2), "an integer >= 2"),
    (Field("k", "number"), "a finite number"),
    (Field("k", "string"), "a non-empty string"),
    (Field("k", "bool"), "true or false"),
    (Field("k", "table"), "a table"),
    (Field("k", "array", unit="x"), "an array of tables (x)"),
])
def test_expectation_texts(field, text):
    assert field.expectation() == text


@pytest.mark.parametrize("field, inside, outside", [
    (Field("k", "number", lo=0), [0.0, 1e300], [-1e-300]),
    (Field("k", "number", lo=0, lo_open=True), [5e-324], [0.0, -1.0]),
    (Field("k", "number", hi=1), [1.0, -1e300], [1.0 + 2**-52]),
    (Field("k", "number", hi=1, hi_open=True), [1.0 - 2**-53], [1.0]),
    (Field("k", "number", lo=-1, hi=1), [-1.0, 0.0, 1.0], [-1.5, 1.5]),
    (Field("k", "number", lo=-1, lo_open=True, hi=1, hi_open=True), [0.0], [-1.0, 1.0]),
    (Field("k", "number"), [-1e308, 0.0, 1e308], []),
])
def test_bounds_are_inclusive_unless_open(field, inside, outside):
    assert all(field.in_bounds(v) for v in inside)
    assert not any(field.in_bounds(v) for v in outside)


def test_is_number_means_a_finite_int_or_float():
    assert all(is_number(v) for v in (0, -3, 2.5, 1e308))
    assert not any(is_number(v) for v in (True, False, math.nan, math.inf, -math.inf, "1", None, [1.0]))


def test_the_message_names_file_key_expectation_and_what_was_found():
    assert str(C.fail("a.b", "a thing")) == "f.toml: key 'a.b': expected a thing"
    assert str(C.fail("a.b", "a thing", 0)) == "f.toml: key 'a.b': expected a thing, got 0"  # a falsy value too
    assert str(C.fail("a.b", "a thing", "")) == "f.toml: key 'a.b': expected a thing, got "
    assert isinstance(C.fail("k", "x"), Bad)
    C.check(True, "k", "never")
    assert _raises(C.check, False, "k", "a match", "'x'") == "f.toml: key 'k': expected a match, got 'x'"
    assert _raises(C.check, False, "k", "a match") == "f.toml: key 'k': expected a match"


def test_long_values_are_cut_to_sixty_characters():
    f = Field("k", "number")
    exactly = "x" * 58  # repr adds the two quotes: 60 characters, kept whole
    assert _raises(C.convert, exactly, f, "k").endswith(f", got {exactly!r}")
    longer = "y" * 59  # 61 characters: 57 of them and "..."
    msg = _raises(C.convert, longer, f, "k")
    assert msg.endswith(", got '" + "y" * 56 + "...")
    assert len(msg.split(", got ", 1)[1]) == 60


def test_keys_refuses_what_is_not_a_table_and_unknown_keys():
    assert C.keys({"a": 1}, {"a", "b"}, "t") == {"a": 1}
    assert _raises(C.keys, [1], {"a"}, "t") == "f.toml: key 't': expected a table [t], got [1]"
    assert _raises(C.keys, 3, {"a"}) == "f.toml: key '': expected a table, got 3"
    assert _raises(C.keys, {"c": 1}, {"b", "a"}, "t") == "f.toml: key 't.c': expected one of ['a', 'b'] (unknown key)"
    assert _raises(C.keys, {"c": 1}, {"a"}) == "f.toml: key 'c': expected one of ['a'] (unknown key)"


def test_table_fills_defaults_checks_required_keys_and_allows_the_extra_ones():
    fields = (Field("n", "integer"), Field("x", "number", default=2.5), Field("s", "string", default=None))
    assert C.table({"n": 3}, fields) == {"n": 3, "x": 2.5, "s": None}
    assert C.table({"n": 3, "x": 1, "more": {}}, fields, "t", extra=("more",)) == {"n": 3, "x": 1.0, "s": None}
    assert _raises(C.table, {"n": 3, "more": 1}, fields, "t") == (
        "f.toml: key 't.more': expected one of ['n', 's', 'x'] (unknown key)")
    assert _raises(C.table, {"x": 1.0}, fields, "t") == "f.toml: key 't.n': expected an integer (missing key)"
    assert _raises(C.table, {}, fields) == "f.toml: key 'n': expected an integer (missing key)"
    assert _raises(C.table, {"n": 1.5}, fields, "t") == "f.toml: key 't.n': expected an integer, got 1.5"
    assert C.value({}, fields[1]) == 2.5 and C.value({"x": 4}, fields[1], "t") == 4.0
    assert Field("n", "integer").required and not fields[1].required and not fields[2].required
    assert Field("n", "integer").default is REQUIRED


@pytest.mark.parametrize("field, good, bad", [
    (Field("k", "number", lo=0), [(3, 3.0), (0, 0.0), (2.5, 2.5)], [True, -1, "3", math.nan, None]),
    (Field("k", "integer", lo=1), [(1, 1), (7, 7)], [True, 0, 2.0, "1"]),
    (Field("k", "string"), [("a", "a")], ["", 3, None]),
    (Field("k", "string", choices=("x", "y")), [("y", "y")], ["z", "X"]),
    (Field("k", "bool"), [(True, True), (False, False)], [1, 0, "true"]),
    (Field("k", "table"), [({"a": 1}, {"a": 1}), ({}, {})], [[], "t", 1]),
    (Field("k", "array"), [([{}], [{}]), ([], [])], [{}, "a", 1]),
    (Field("k", "vector", length=2), [([1, 2.5], (1.0, 2.5))], [[1.0], [1, 2, 3], (1, 2), "12"]),
])
def test_convert_each_kind(field, good, bad):
    for value, expected in good:
        out = C.convert(value, field, "t.k")
        assert out == expected and type(out) is type(expected)
    for value in bad:
        assert _raises(C.convert, value, field, "t.k") == (
            f"f.toml: key 't.k': expected {field.expectation()}, got {value!r}")


def test_vector_entries_are_named_by_index_and_free_only_where_allowed():
    free = Field("k", "vector", length=3, free_ok=True)
    assert C.convert([1, "free", 2.0], free, "p") == (1.0, None, 2.0)
    assert _raises(C.convert, [1, "x", 2.0], free, "p") == "f.toml: key 'p[1]': expected a number or \"free\", got 'x'"
    fixed = Field("k", "vector", length=3)
    assert _raises(C.convert, [1, 2, "free"], fixed, "p") == "f.toml: key 'p[2]': expected a number, got 'free'"
    assert _raises(C.convert, [math.inf, 2, 3], fixed, "p") == "f.toml: key 'p[0]': expected a number, got inf"
    assert _raises(C.convert, [1, True, 3], fixed, "p") == "f.toml: key 'p[1]': expected a number, got True"


def test_an_unknown_kind_is_a_programming_error():
    with pytest.raises(ValueError, match="unknown field kind 'colour'"):
        C.convert(1, Field("k", "colour", what="a colour"), "k")


def test_defaults_lists_the_optional_fields_only():
    fields = (Field("a", "number"), Field("b", "number", default=1.0), Field("c", "string", default=None))
    assert defaults(fields) == {"b": 1.0, "c": None}


def test_a_checker_reports_in_its_own_file_and_error_type():
    other = Checker("g.toml", KeyError)
    err = other.fail("k", "x", 1)
    assert type(err) is KeyError and err.args == ("g.toml: key 'k': expected x, got 1",)
    # value() without a prefix names the bare key, for a missing key and for a bad value
    assert _raises(C.value, {}, Field("n", "integer")) == "f.toml: key 'n': expected an integer (missing key)"
    assert _raises(C.value, {"n": 1.5}, Field("n", "integer")) == "f.toml: key 'n': expected an integer, got 1.5"
