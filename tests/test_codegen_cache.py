"""The compile cache's housekeeping: last use recorded on a hit, least-recently-used pruning to a
size limit, clearing, the notice before a long build, and `quadopt cache`."""

import json
import os
import subprocess
import sys
import time

import casadi as ca

from quadopt.codegen import cache as cc
from quadopt.codegen import compile_function


def _entry(directory, key, nbytes, age_s):
    """A fake complete entry: library + source, nbytes in total, last used age_s ago."""
    lib, src = directory / f"{key}.so", directory / f"{key}.c"
    lib.write_bytes(b"x" * (nbytes // 2))
    src.write_bytes(b"y" * (nbytes - nbytes // 2))
    t = time.time() - age_s
    os.utime(lib, (t, t))


def _small():
    a = ca.SX.sym("a", 2)
    return ca.Function("Gcache", [a], [ca.sin(a) * a[0]])


def test_entries_are_listed_least_recently_used_first(tmp_path):
    _entry(tmp_path, "new", 100, 10)
    _entry(tmp_path, "old", 300, 1000)
    _entry(tmp_path, "mid", 200, 100)
    (tmp_path / ".tmp-half.so").write_bytes(b"z")  # a build in progress is not an entry
    got = cc.cache_entries(tmp_path)
    assert [e["key"] for e in got] == ["old", "mid", "new"]
    assert [e["bytes"] for e in got] == [300, 200, 100]


def test_prune_drops_least_recently_used_until_under_the_limit(tmp_path):
    for key, age in (("a", 400), ("b", 300), ("c", 200), ("d", 100)):
        _entry(tmp_path, key, 100, age)
    removed = cc.prune_cache(250, tmp_path, keep=("a",))
    assert removed == ["b", "c"]  # "a" is the oldest but kept; stop once 200 <= 250
    assert sorted(e["key"] for e in cc.cache_entries(tmp_path)) == ["a", "d"]
    assert not (tmp_path / "b.c").exists() and not (tmp_path / "b.so").exists()
    assert cc.prune_cache(10_000, tmp_path) == []


def test_a_hit_records_the_use_and_protects_the_entry(tmp_path):
    G = _small()
    compile_function(G, derivatives="none", opt_level="-O1", cache_dir=tmp_path)
    (key,) = [e["key"] for e in cc.cache_entries(tmp_path)]
    t_old = time.time() - 10_000
    os.utime(tmp_path / f"{key}.so", (t_old, t_old))
    _entry(tmp_path, "other", 10, 5000)  # used more recently than G's stale mtime
    compile_function(G, derivatives="none", opt_level="-O1", cache_dir=tmp_path)  # a hit
    assert (tmp_path / f"{key}.so").stat().st_mtime > t_old + 5000
    size = sum(e["bytes"] for e in cc.cache_entries(tmp_path))
    assert cc.prune_cache(size - 1, tmp_path) == ["other"]


def test_clear_removes_everything(tmp_path):
    _entry(tmp_path, "a", 10, 1)
    _entry(tmp_path, "b", 10, 2)
    assert cc.clear_cache(tmp_path) == 2
    assert cc.cache_entries(tmp_path) == []


def test_a_long_build_is_announced(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cc, "NOTICE_SOURCE_BYTES", 0)
    compile_function(_small(), derivatives="none", opt_level="-O1", cache_dir=tmp_path)
    err = capsys.readouterr().err
    assert "compiling Gcache" in err and "compiled Gcache in" in err
    compile_function(_small(), derivatives="none", opt_level="-O1", cache_dir=tmp_path)
    assert capsys.readouterr().err == ""  # a hit is silent


def test_max_cache_bytes_reads_the_environment(monkeypatch):
    monkeypatch.setenv("QUADOPT_CACHE_MAX_MB", "2.5")
    assert cc.max_cache_bytes() == 2_500_000
    monkeypatch.setenv("QUADOPT_CACHE_MAX_MB", "lots")
    assert cc.max_cache_bytes() == cc.DEFAULT_MAX_MB * 1_000_000


def _cli(*args, cache):
    env = dict(os.environ, QUADOPT_CACHE_DIR=str(cache))
    return subprocess.run([sys.executable, "-m", "quadopt", "cache", *args], capture_output=True,
                          text=True, env=env)


def test_cli_cache_info_prune_clear(tmp_path):
    for key, age in (("a", 300), ("b", 200), ("c", 100)):
        _entry(tmp_path, key, 1_000_000, age)
    info = json.loads(_cli("--json", cache=tmp_path).stdout)
    assert info["entries"] == 3 and info["megabytes"] == 3.0 and info["directory"] == str(tmp_path)
    r = _cli("prune", "--max-mb", "2", "--json", cache=tmp_path)
    assert json.loads(r.stdout)["removed"] == 1
    assert sorted(e["key"] for e in cc.cache_entries(tmp_path)) == ["b", "c"]
    r = _cli("clear", cache=tmp_path)
    assert r.returncode == 0 and "removed 2 entries" in r.stdout
    r = _cli("prune", "--max-mb", "-3", cache=tmp_path)
    assert r.returncode == 2 and "--max-mb" in r.stderr and "Traceback" not in r.stderr
