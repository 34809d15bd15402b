"""quadopt.sweep.toml_writer: what it writes is TOML that tomllib reads back to the same values, of
the same types, for every kind of value it claims; what TOML cannot hold is refused by name."""

import math
import tomllib

import numpy as np
import pytest

from quadopt.sweep.toml_writer import dumps


def same(a, b):
    """Equal values of equal types (True is not 1, 1 is not 1.0), NaN equal to NaN, -0.0 not 0.0."""
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):  # TOML's one array type: a tuple reads back as a list
        return (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b)
                and all(same(x, y) for x, y in zip(a, b)))
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):  # a TOML table has no key order
        return set(a) == set(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    return a == b


def back(data):
    return tomllib.loads(dumps(data))


SCALARS = {"yes": True, "no": False, "zero": 0, "neg": -7, "big": 2**63 - 1, "small": -2**63,
           "half": 0.5, "third": 1 / 3, "neg_zero": -0.0, "tiny": 5e-324, "huge": 1.7976931348623157e308,
           "whole": 3.0, "exp": 1e-5, "exp_big": 1e16, "nan": math.nan, "inf": math.inf, "minf": -math.inf,
           "empty": "", "text": "hop", "quote": 'say "hi"', "backslash": "a\\b\\", "newline": "a\nb\r\tc",
           "controls": "".join(map(chr, range(32))) + "\x7f", "accent": "Zürich → 2 m/s²",
           "astral": "rotor 😀 𝔸", "c1": "\x80\x9f"}


@pytest.mark.parametrize("name", sorted(SCALARS))
def test_every_scalar_reads_back_the_same_with_its_type(name):
    v = SCALARS[name]
    assert same(back({name: v}), {name: v})
    assert same(back({"t": {name: v}}), {"t": {name: v}})  # inside a [table]
    assert same(back({"a": [{name: v}]}), {"a": [{name: v}]})  # inside an [[array of tables]]


def test_arrays_inline_tables_and_their_nesting_read_back():
    data = {"ints": [1, 2, 3], "floats": (0.1, -2.5), "mixed": [1, "a", 2.0, True], "empty": [],
            "nested": [[1, 2], [], ["x"]], "inline": {"a": 1, "b": [0.5, {"c": "d"}]},
            "matrix": [[1.0, 0.0], [0.0, 1.0]],
            "rotors": [{"position_m": [0.1, -0.1, 0.0], "spin": -1, "name": "front"},
                       {"position_m": [-0.1, 0.1, 0.0], "spin": 1, "name": "back", "extra": {"k": 2, "m": [1, {"n": 0.5, "o": "p"}]}}],
            "table": {"x": 1.5, "sub": {"y": [1, 2], "z": {"a": -1, "b": "c", "nan": math.nan}}, "list": [{"a": 1}], "s": "v"}}
    out = back(data)
    assert same(out, data)
    assert same(out["rotors"], data["rotors"]) and same(out["table"], data["table"])


def test_scalars_written_after_a_table_still_belong_to_the_top_level():
    # TOML keys after a [table] header belong to that table: the writer must put the scalars first
    data = {"t": {"x": 1}, "s": 2, "arr": [{"a": 1}], "u": "last", "t2": {"y": 2.5}}
    out = back(data)
    assert out == {"t": {"x": 1}, "s": 2, "arr": [{"a": 1}], "u": "last", "t2": {"y": 2.5}}
    assert same(out["t"], {"x": 1}) and same(out["t2"], {"y": 2.5}) and out["s"] == 2


def test_a_list_of_tables_keeps_every_item_in_order():
    data = {"a": [{"i": i, "sq": float(i * i)} for i in range(4)], "b": [{"j": "x"}]}
    assert same(back(data), data)
    assert dumps(data).count("[[") == 5  # one [[...]] header per item


def test_keys_that_need_quoting_read_back():
    data = {"a.b": 1, "with space": 2, "": 3, 'q"uote': 4, "ünï": 5, "😀": 6,
            "t.x": {"k.y": 7, "[z]": [{"=": 8}]}, "arr.x": [{"i j": 9}]}
    assert same(back(data), data)


def test_an_empty_table_and_an_empty_dict_read_back():
    assert back({}) == {}
    assert same(back({"t": {}}), {"t": {}})
    assert same(back({"t": {"inner": {}}}), {"t": {"inner": {}}})


def test_a_numpy_float_is_written_as_its_value():
    out = back({"x": np.float64(0.1), "l": [np.float64(-2.5)], "t": {"y": np.float64(1e300)}})
    assert same(out, {"x": 0.1, "l": [-2.5], "t": {"y": 1e300}})


@pytest.mark.parametrize("value, message", [
    (None, "cannot write NoneType as TOML"),
    (b"bytes", "cannot write bytes as TOML"),
    ({1, 2}, "cannot write set as TOML"),
    (np.int64(3), "cannot write int64 as TOML"),
    (1 + 2j, "cannot write complex as TOML"),
])
def test_values_toml_has_no_type_for_are_refused_by_type(value, message):
    for data in ({"x": value}, {"t": {"x": value}}, {"a": [{"x": value}]}, {"l": [1, value]}, {"d": {"e": {"x": value}}}):
        with pytest.raises(TypeError) as e:
            dumps(data)
        assert str(e.value) == message


@pytest.mark.parametrize("v", [2**63, -2**63 - 1, 10**30])
def test_integers_beyond_64_bits_are_refused(v):
    for data in ({"x": v}, {"t": {"x": v}}, {"l": [v]}):
        with pytest.raises(ValueError) as e:
            dumps(data)
        assert str(e.value) == f"cannot write {v} as TOML: integers are 64-bit"


@pytest.mark.parametrize("key", [1, 1.5, None, True, ("a",)])
def test_keys_that_are_not_strings_are_refused(key):
    # TOML keys are strings: 1 would come back as "1", 1.5 as the dotted key {"1": {"5": ...}}
    for data in ({key: 1}, {key: {"x": 1}}, {key: [{"x": 1}]}, {"t": {key: 1}}, {"a": [{key: 1}]}, {"i": {key: 1, "b": 2}}, {"i": {"s": {key: 2}}}):
        with pytest.raises(TypeError) as e:
            dumps(data)
        assert str(e.value) == f"cannot write the key {key!r} as TOML: keys are strings"


def test_a_lone_surrogate_is_refused():
    for data in ({"x": "a\ud800"}, {"\udfff": 1}, {"t": {"x": ["\ud83d"]}}):
        with pytest.raises(ValueError) as e:
            dumps(data)
        assert "as TOML: not valid Unicode (a lone surrogate)" in str(e.value)
    with pytest.raises(ValueError) as e:
        dumps({"x": "a\ud800"})
    assert str(e.value) == "cannot write 'a\\ud800' as TOML: not valid Unicode (a lone surrogate)"


def test_the_text_ends_with_one_newline_and_tables_are_separated():
    text = dumps({"a": 1, "t": {"b": 2}})
    assert text.endswith("\n") and not text.endswith("\n\n")
    assert text.splitlines() == ['"a" = 1', "", '["t"]', '"b" = 2']
