"""quadopt.sweep.store: one JSON file per task row, written atomically (a reader never sees half a
file), read back only when it is the row of the asked key; the result table without solution
vectors, as Parquet or (without pyarrow) CSV, reading back to the same table."""

import builtins
import json
import math
import os

import pandas as pd
import pytest

from quadopt.sweep.store import FINISHED, OK, ResultStore


def _row(key, status="solved", **extra):
    return {"key": key, "vehicle.mass_kg": 0.3, "status": status, "objective": 1.5, **extra}


def test_the_folder_and_its_tasks_folder_are_made_and_a_second_store_reuses_them(tmp_path):
    out = tmp_path / "a" / "b"
    s = ResultStore(out)
    assert s.out == out and s.tasks_dir == out / "tasks" and s.tasks_dir.is_dir()
    s.write(_row("k1"))
    again = ResultStore(str(out))  # an existing folder (a rerun), given as a string
    assert again.out == out and again.read("k1") == _row("k1")


def test_a_row_is_the_json_file_of_its_key_and_reads_back_the_same(tmp_path):
    s = ResultStore(tmp_path)
    row = _row("abc123", w=[0.0, 1.5, -2.0], error="", iterations=12, nested={"a": [1, 2]})
    path = s.write(row)
    assert path == tmp_path / "tasks" / "abc123.json" == s.path("abc123")
    assert json.loads(path.read_text()) == row
    assert s.read("abc123") == row
    assert sorted(os.listdir(tmp_path / "tasks")) == ["abc123.json"]  # no temporary file left


def test_nan_is_stored_as_null_and_other_values_untouched(tmp_path):
    # JSON has no NaN (Python's json would write the non-standard token NaN)
    s = ResultStore(tmp_path)
    row = _row("k", status="error", objective=math.nan, energy_J=math.inf, zero=0.0, n=0, flag=False, text="nan")
    text = s.write(row).read_text()
    assert "NaN" not in text
    back = json.loads(text)
    assert back["objective"] is None
    assert back["energy_J"] == math.inf and back["zero"] == 0.0 and back["n"] == 0 and back["flag"] is False
    assert back["text"] == "nan" and back["status"] == "error" and back["key"] == "k"
    assert row["objective"] != row["objective"]  # the caller's row is not changed


def test_a_rewrite_replaces_the_row_whole(tmp_path):
    s = ResultStore(tmp_path)
    s.write(_row("k", status="lost", error="worker died", long="x" * 5000))
    s.write(_row("k"))
    assert s.read("k") == _row("k")


def test_a_failed_write_leaves_the_old_row_and_no_partial_file(tmp_path, monkeypatch):
    # a crash between writing and renaming (here: the rename fails) must not leave half a row
    s = ResultStore(tmp_path)
    s.write(_row("k"))

    def fail(*a):
        raise OSError("disk gone")
    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        s.write(_row("k", status="failed", big=list(range(10000))))
    monkeypatch.undo()
    assert s.read("k") == _row("k")
    assert sorted(os.listdir(tmp_path / "tasks")) == ["k.json"]
    with pytest.raises(TypeError):  # not JSON: nothing is written at all
        s.write(_row("j", obj=object()))
    assert not s.path("j").exists() and sorted(os.listdir(tmp_path / "tasks")) == ["k.json"]


@pytest.mark.parametrize("content", [b"", b'{"key": "k", "status": "sol', b"\xff\xfe not utf-8", b"[1, 2]",
                                     b'"k"', b"null", b'{"status": "solved"}', b'{"key": "other", "status": "solved"}',
                                     b'{"key": null}'],
                         # ids without backslashes (mutmut passes them back to pytest)
                         ids=["empty", "cut", "not-utf8", "list", "string", "null", "no-key", "other-key", "null-key"])
def test_a_half_written_foreign_or_unreadable_file_is_no_row(tmp_path, content):
    s = ResultStore(tmp_path)
    s.path("k").write_bytes(content)
    assert s.read("k") is None
    assert s.finished(["k"]) == {}


def test_a_missing_row_or_a_folder_in_its_place_is_no_row(tmp_path):
    s = ResultStore(tmp_path)
    assert s.read("missing") is None
    s.path("dir").mkdir()
    assert s.read("dir") is None


def test_finished_keeps_solved_tracked_failed_and_error_not_lost_or_unknown(tmp_path):
    assert set(OK) == {"solved", "tracked"} and set(FINISHED) == {"solved", "tracked", "failed", "error"}
    s = ResultStore(tmp_path)
    statuses = {"a": "solved", "b": "tracked", "c": "failed", "d": "error", "e": "lost", "f": "running"}
    for k, st in statuses.items():
        s.write(_row(k, status=st))
    s.write({"key": "g"})  # no status at all
    got = s.finished(iter(["a", "b", "c", "d", "e", "f", "g", "missing"]))  # any iterable of keys
    assert got == {k: _row(k, status=statuses[k]) for k in "abcd"}
    assert s.finished(["e", "b"]) == {"b": _row("b", status="tracked")}
    assert s.finished([]) == {}


def test_the_table_has_every_row_in_order_without_solution_vectors(tmp_path):
    s = ResultStore(tmp_path)
    rows = [_row("b", w=[1.0, 2.0], objective=2.0), _row("a", objective=1.0), _row("c", status="failed", w=[3.0])]
    df = s.table(rows)
    assert list(df["key"]) == ["b", "a", "c"] and list(df["objective"]) == [2.0, 1.0, 1.5]
    assert "w" not in df.columns and list(df.columns) == ["key", "vehicle.mass_kg", "status", "objective"]
    assert rows[0]["w"] == [1.0, 2.0]  # the rows keep theirs
    assert len(s.table([])) == 0


def _table():
    return pd.DataFrame({"key": ["b", "a"], "status": ["solved", "failed"], "objective": [2.5, float("nan")],
                         "iterations": [10, 3]})


def test_the_table_is_written_as_parquet_with_its_columns_only(tmp_path):
    import pyarrow.parquet as pq
    s = ResultStore(tmp_path)
    df = _table()
    path = s.write_table(df)
    assert path == tmp_path / "results.parquet" and not (tmp_path / "results.csv").exists()
    pd.testing.assert_frame_equal(pd.read_parquet(path), df)
    assert pq.read_table(path).column_names == list(df.columns)  # no index column for other readers
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.parquet", "tasks"]
    four = pd.concat([df, df.assign(key=["d", "c"], status=["solved", "solved"])], ignore_index=True)
    part = four[four["key"] != "a"]  # rows 0, 2, 3: an index that is no range, still no index column
    s.write_table(part)
    assert pq.read_table(path).column_names == list(df.columns)
    assert pd.read_parquet(path)["key"].tolist() == ["b", "d", "c"]


def test_without_pyarrow_the_table_is_written_as_csv(tmp_path, monkeypatch):
    s = ResultStore(tmp_path)
    df = _table()
    real_import = builtins.__import__

    def no_pyarrow(name, *args, **kwargs):  # the `import pyarrow` statement fails, as when not installed
        if name == "pyarrow":
            raise ImportError("No module named 'pyarrow'")
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    path = s.write_table(df)
    monkeypatch.undo()  # pandas' own string columns use pyarrow
    assert path == tmp_path / "results.csv" and not (tmp_path / "results.parquet").exists()
    assert path.read_text().splitlines()[0] == "key,status,objective,iterations"  # no index column
    pd.testing.assert_frame_equal(pd.read_csv(path), df)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv", "tasks"]
