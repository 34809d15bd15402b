"""The compile cache: last use recorded on a hit, least-recently-used pruning to a size limit,
clearing, the notice before a long build, `quadopt cache`; and its robustness: every entry verified
before it is loaded (a cut, emptied or overwritten library is rebuilt with a notice, in a fresh
process, where loading it would have crashed), Ctrl-C during a cold build, the leftovers of killed
builds, a missing compiler, and an unusable cache directory."""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import quadopt
from quadopt.codegen import cache as cc
from quadopt.codegen import leftovers
from quadopt.codegen import compile_function
from quadopt.codegen.elfcheck import check_shared_library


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


# ---------------------------------------------------------------------------------------------
# Robustness. Subprocesses run a small compile (compile_function -> build_library, the path every
# compiled function of a solve takes) so that a crash in dlopen shows as a dead process, not a dead
# test session.

ROOT = str(Path(quadopt.__file__).resolve().parents[1])
SMALL = ("import casadi as ca\n"
         "a = ca.SX.sym('a', 2)\n"
         "G = ca.Function('Gcache', [a], [ca.sin(a) * a[0]])\n")


def _env(cache, **extra):
    env = dict(os.environ, QUADOPT_CACHE_DIR=str(cache), PYTHONPATH=ROOT + os.pathsep +
               os.environ.get("PYTHONPATH", ""))
    env.update(extra)
    return env


def _run_small(cache, *, timeout=120, cwd=None, **extra):
    """A fresh process that compiles the small function (-O1, value only), evaluates it at
    (0.3, -0.7) and prints the value and the class of the Function it got."""
    code = SMALL + ("from quadopt.codegen import compile_function, compile_stats\n"
                    "Gc = compile_function(G, derivatives='none', opt_level='-O1')\n"
                    "print(float(Gc([0.3, -0.7])[0]), float(Gc([0.3, -0.7])[1]), Gc.class_name(),"
                    " compile_stats.rebuilt)\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=_env(cache, **extra), timeout=timeout, cwd=cwd)


def _expected_small():
    x = np.array([0.3, -0.7])
    return np.sin(x) * x[0]


def _key_of_only_entry(cache):
    (lib,) = [p for p in Path(cache).glob("*.so")]
    return lib.stem


@pytest.fixture(scope="module")
def small_entry(tmp_path_factory):
    """A cache directory holding the small function's verified entry (built in this process)."""
    cache = tmp_path_factory.mktemp("small_entry")
    ns = {}
    exec(SMALL, ns)
    compile_function(ns["G"], derivatives="none", opt_level="-O1", cache_dir=cache)
    return cache


def _corrupt(lib: Path, how: str) -> None:
    data = lib.read_bytes()
    if how == "half":
        lib.write_bytes(data[: len(data) // 2])
    elif how == "empty":
        lib.write_bytes(b"")
    elif how == "random":
        lib.write_bytes(np.random.default_rng(8).bytes(len(data)))
    elif how == "no manifest":  # e.g. an entry of an older quadopt: nothing to verify it against
        lib.with_suffix(".json").unlink()


@pytest.mark.parametrize("how, reason", [("half", "cut short"), ("empty", "empty"),
                                         ("random", "sha256"), ("no manifest", "no manifest")])
def test_a_bad_entry_is_rebuilt_with_a_notice_and_the_next_run_succeeds(small_entry, tmp_path, how, reason):
    cache = tmp_path / "cache"
    shutil.copytree(small_entry, cache)
    key = _key_of_only_entry(cache)
    lib = cache / f"{key}.so"
    good = lib.read_bytes()
    _corrupt(lib, how)
    r = _run_small(cache)
    assert r.returncode == 0, r.stderr  # a cut library used to kill the process (SIGBUS) in dlopen
    notices = [ln for ln in r.stderr.splitlines() if ln.startswith("quadopt:")]
    assert len(notices) == 1 and key[:12] in notices[0] and reason in notices[0] and "rebuilding" in notices[0]
    got = r.stdout.split()
    np.testing.assert_allclose([float(got[0]), float(got[1])], _expected_small(), rtol=1e-14)
    assert got[2:] == ["External", "1"]
    # the rebuilt entry verifies, and is a hit from now on
    assert cc.verify_entry(cache, key) is None and len(lib.read_bytes()) > len(good) // 2
    ns = {}
    exec(SMALL, ns)
    before = cc.compile_stats.snapshot()
    compile_function(ns["G"], derivatives="none", opt_level="-O1", cache_dir=cache)
    assert (cc.compile_stats.cache_hits, cc.compile_stats.compiles) == (before.cache_hits + 1, before.compiles)


def test_a_relative_cache_dir_works(tmp_path):
    for _ in range(2):  # a build, then a hit
        r = _run_small("rel/cache", cwd=tmp_path)
        assert r.returncode == 0 and r.stderr == "" and r.stdout.split()[2] == "External", r.stderr
    assert cc.verify_entry(tmp_path / "rel/cache", _key_of_only_entry(tmp_path / "rel/cache")) is None


def test_the_elf_check_finds_cut_and_foreign_files(small_entry, tmp_path):
    lib = small_entry / f"{_key_of_only_entry(small_entry)}.so"
    assert check_shared_library(lib) is None
    data = lib.read_bytes()
    bad = tmp_path / "bad.so"
    for content, phrase in ((data[: len(data) // 2], "the file has"), (data[:-1], "the file has"),
                            (b"", "empty"), (b"#!/bin/sh\n" * 10, "not an ELF")):
        bad.write_bytes(content)
        assert phrase in (check_shared_library(bad) or ""), len(content)
    # an ELF executable-or-library header with another e_type (ET_REL = 1, an object file)
    bad.write_bytes(data[:16] + (1).to_bytes(2, sys.byteorder) + data[18:])
    assert "not a shared object" in check_shared_library(bad)


def _slow_cc(tmp_path, seconds=60):
    """A compiler that sleeps before compiling (so a cold build lasts as long as we need, without
    using the CPU) and records its pid."""
    script = tmp_path / "slowcc"
    script.write_text(f"#!/bin/sh\necho $$ >> {tmp_path}/cc.pids\nsleep {seconds}\nexec cc \"$@\"\n")
    script.chmod(0o755)
    return script


def _wait_for(pred, timeout=60.0):
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out")
        time.sleep(0.05)


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead too
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _cc_pids(tmp_path):
    f = tmp_path / "cc.pids"
    return [int(x) for x in f.read_text().split()] if f.is_file() else []


def _interrupt_when(proc, ready):
    """SIGINT to `proc` once `ready()` holds: (stdout, stderr, seconds from the signal to its exit)."""
    try:
        _wait_for(ready)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        return out, err, time.monotonic() - t0
    finally:
        proc.kill()


@pytest.mark.parametrize("parallel", [False, True])
def test_sigint_during_a_cold_build_stops_at_once_and_leaves_nothing(tmp_path, parallel):
    """One build (compile_function) and several side by side (compile_functions, what a solve uses):
    Ctrl-C kills the compilers at once, claims nothing, and the KeyboardInterrupt propagates."""
    cache = tmp_path / "cache"
    cc_script = _slow_cc(tmp_path)
    code = SMALL + (
        "from quadopt.codegen import compile_function, compile_functions\n"
        "b = ca.SX.sym('b', 3)\n"
        "jobs = {i: (ca.Function(f'H{i}', [b], [ca.cos(b) * (i + 1)]), 'none') for i in range(5)}\n"
        + ("compile_functions(jobs, opt_level='-O1')\n" if parallel else
           "compile_function(G, derivatives='none', opt_level='-O1')\n")
        + "print('finished')\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=_env(cache, CC=str(cc_script)))
    out, err, elapsed = _interrupt_when(
        proc, lambda: len(_cc_pids(tmp_path)) >= (min(2, os.cpu_count() or 1) if parallel else 1))
    assert proc.returncode == -signal.SIGINT and "KeyboardInterrupt" in err, err  # not swallowed
    assert elapsed < 2.0  # the compilers sleep 60 s: nobody waited for them
    assert "finished" not in out and "compiled" not in err and "unavailable" not in err
    assert [p.name for p in cache.iterdir() if p.name.startswith(".tmp-")] == []
    assert list(cache.glob("*.so")) == []
    pids = _cc_pids(tmp_path)
    assert pids and not any(_alive(p) for p in pids)  # killed, with their children (sleep)
    # the queued jobs never started a compiler
    assert len(pids) <= (os.cpu_count() or 1)


def test_ctrl_c_while_a_solve_compiles_exits_130_at_once(tmp_path):
    """`quadopt solve hop` on a cold cache (its step functions build side by side): exit 130 within
    a second or two, no false "compiled" line or fallback warning, nothing left in the cache."""
    cache = tmp_path / "cache"
    cc_script = _slow_cc(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "quadopt", "solve", "hop", "--out", str(tmp_path / "out")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_env(cache, CC=str(cc_script)))
    out, err, elapsed = _interrupt_when(proc, lambda: _cc_pids(tmp_path))
    assert proc.returncode == 130 and "Traceback" not in err, err
    assert elapsed < 2.0
    assert "compiled" not in err and "unavailable" not in err
    assert [p.name for p in cache.iterdir() if p.name.startswith(".tmp-")] == []
    assert not any(_alive(p) for p in _cc_pids(tmp_path))


def test_a_killed_build_leaves_files_that_the_next_run_removes(tmp_path):
    cache = tmp_path / "cache"
    cc_script = _slow_cc(tmp_path)
    code = SMALL + ("from quadopt.codegen import compile_function\n"
                    "compile_function(G, derivatives='none', opt_level='-O1')\n")
    proc = subprocess.Popen([sys.executable, "-c", code], env=_env(cache, CC=str(cc_script)))
    try:
        _wait_for(lambda: _cc_pids(tmp_path))
    finally:
        proc.kill()  # SIGKILL: no chance to clean up
        proc.wait()
    for pid in _cc_pids(tmp_path):  # the compiler runs in its own process group: stop it here
        os.killpg(pid, signal.SIGKILL)
    debris = [p.name for p in cache.iterdir() if p.name.startswith(".tmp-")]
    assert debris  # the build directory of the dead process
    r = _run_small(cache)
    assert r.returncode == 0 and r.stdout.split()[2] == "External", r.stderr
    assert [p.name for p in cache.iterdir() if p.name.startswith(".tmp-")] == []


def test_leftovers_rule_removes_dead_builders_files_and_keeps_live_ones(tmp_path):
    host = leftovers._host_tag()
    dead = subprocess.Popen(["true"])
    dead.wait()
    live = subprocess.Popen(["sleep", "60"])
    old = time.time() - 2 * leftovers.STALE_TMP_SECONDS
    try:
        names = {
            f".tmp-{dead.pid}@{host}-a": True,     # this host, the builder is gone
            f".tmp-{live.pid}@{host}-b": False,    # this host, the builder runs: never touched
            f".tmp-{os.getpid()}@{host}-c": False,  # this very process
            ".tmp-1@otherhost-d": False,           # another host, recent: it may be building
            ".tmp-2@otherhost-e": True,            # another host, untouched for 2 h
            ".tmp-legacy-new.c": False,            # an older quadopt's temporary, recent
            ".tmp-legacy-old.so": True,            # ... and untouched for 2 h
        }
        for name, _ in names.items():
            p = tmp_path / name
            if name.endswith((".c", ".so")):
                p.write_bytes(b"x")
            else:
                p.mkdir()
                (p / "part.c").write_bytes(b"x")
            if name.endswith(("-e", "-old.so")):
                for q in (p, *(p.iterdir() if p.is_dir() else ())):
                    os.utime(q, (old, old))
        removed = leftovers.clean_leftovers(tmp_path)
        assert sorted(removed) == sorted(n for n, gone in names.items() if gone)
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(n for n, gone in names.items() if not gone)
    finally:
        live.kill()
        live.wait()


def test_concurrent_cold_builders_share_one_cache_and_agree(tmp_path):
    """Two processes build the same entry at once: both succeed with the same values, one entry
    remains, it verifies, and no temporary is left (the second publisher keeps the first's entry)."""
    cache = tmp_path / "cache"
    procs = [subprocess.Popen([sys.executable, "-c", SMALL + (
        "from quadopt.codegen import compile_function\n"
        "Gc = compile_function(G, derivatives='none', opt_level='-O1')\n"
        "print(float(Gc([0.3, -0.7])[0]), float(Gc([0.3, -0.7])[1]), Gc.class_name())\n")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(cache)) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0 and err == "", err
        got = out.split()
        np.testing.assert_allclose([float(got[0]), float(got[1])], _expected_small(), rtol=1e-14)
        assert got[2] == "External"
    key = _key_of_only_entry(cache)
    assert cc.verify_entry(cache, key) is None
    assert [p.name for p in cache.iterdir() if p.name.startswith(".tmp-")] == []


def test_no_compiler_warns_once_with_the_reason_and_the_cost(tmp_path):
    """Through the OCP layer's parallel compile (where a filtered warning used to vanish) and a
    single compile afterwards: one line, naming the compiler and the VM's cost."""
    code = SMALL + ("from quadopt.ocp.transcription import compile_functions\n"
                    "from quadopt.codegen import compile_function\n"
                    "b = ca.SX.sym('b', 3)\n"
                    "jobs = {i: (ca.Function(f'H{i}', [b], [ca.cos(b) * (i + 1)]), 'first') for i in range(3)}\n"
                    "out = compile_functions(jobs)\n"
                    "Gc = compile_function(G, derivatives='none')\n"
                    "print(sorted({f.class_name() for f in out.values()}), Gc.class_name())\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=_env(tmp_path, CC="nosuchcc"), timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    assert "C compilation unavailable" in lines[0] and "'nosuchcc' not found" in lines[0]
    assert "slower" in lines[0] and " s instead of " in lines[0]
    assert r.stdout.split() == ["['SXFunction']", "SXFunction"]


def test_a_cache_dir_that_is_a_file_falls_back_with_a_warning_and_cache_cli_says_so(tmp_path):
    f = tmp_path / "not_a_dir"
    f.write_text("x")
    r = _run_small(f)
    assert r.returncode == 0 and "Traceback" not in r.stderr
    (line,) = r.stderr.splitlines()
    assert f"QUADOPT_CACHE_DIR={f} is not a directory" in line and "virtual machine" in line
    got = r.stdout.split()
    np.testing.assert_allclose([float(got[0]), float(got[1])], _expected_small(), rtol=1e-14)
    assert got[2] == "SXFunction"
    for action in ("info", "clear"):
        r = _cli(action, cache=f)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert r.stderr.strip() == f"error: the cache directory QUADOPT_CACHE_DIR={f} is not a directory"
    assert f.read_text() == "x"


def _as_unprivileged():
    """A command prefix that runs the child as a user who cannot write a 0555 directory (root can:
    then as nobody, through util-linux's setpriv), or None if that is not possible here."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        return None
    who = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"]
    # a checkout inside a private folder (mktemp -d is 0700) is out of that user's reach altogether
    probe = subprocess.run([*who, sys.executable, "-c", "import quadopt"], capture_output=True, cwd="/")
    return who if probe.returncode == 0 else None


def test_a_read_only_cache_loads_its_entries_and_falls_back_for_new_ones(small_entry, tmp_path):
    who = _as_unprivileged()
    if who is None:
        pytest.skip("no unprivileged user who can run this interpreter and import quadopt "
                    f"({sys.executable})")
    base = Path(tempfile.mkdtemp(prefix="quadopt-ro-test-"))  # pytest's tmp_path: not traversable by nobody
    base.chmod(0o755)
    cache = base / "ro"
    shutil.copytree(small_entry, cache)
    lock = cache / ".lock"
    if lock.exists():
        lock.unlink()
    for p in cache.iterdir():
        p.chmod(0o644 if p.suffix != ".so" else 0o755)
    cache.chmod(0o555)
    try:
        code = SMALL + ("from quadopt.codegen import compile_function\n"
                        "Gc = compile_function(G, derivatives='none', opt_level='-O1')\n"
                        "Hc = compile_function(ca.Function('Hnew', [a], [ca.cos(a)]), derivatives='none')\n"
                        "print(Gc.class_name(), Hc.class_name(), float(Hc([0.3, -0.7])[1]))\n")
        env = _env(cache, HOME=str(base), MPLCONFIGDIR=str(base))
        r = subprocess.run([*who, sys.executable, "-c", code], capture_output=True, text=True, env=env,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        got = r.stdout.split()
        assert got[:2] == ["External", "SXFunction"]  # the cached entry is used, the new one falls back
        assert float(got[2]) == pytest.approx(np.cos(-0.7), rel=1e-14)
        (line,) = r.stderr.splitlines()
        assert f"cannot write in the cache directory QUADOPT_CACHE_DIR={cache}" in line and "slower" in line
        r = subprocess.run([*who, sys.executable, "-m", "quadopt", "cache", "clear"], capture_output=True,
                           text=True, env=env, timeout=60)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert r.stderr.startswith(f"error: cannot clear the cache directory QUADOPT_CACHE_DIR={cache}")
        assert len(list(cache.glob("*.so"))) == 1
        # a cache the user cannot even look into (tmp_path's parents are private to root)
        hidden = tmp_path / "hidden"
        r = subprocess.run([*who, sys.executable, "-c", code], capture_output=True, text=True,
                           env=dict(env, QUADOPT_CACHE_DIR=str(hidden)), timeout=120)
        if os.geteuid() == 0:
            assert r.returncode == 0 and r.stdout.split()[:2] == ["SXFunction", "SXFunction"], r.stderr
            (line,) = r.stderr.splitlines()
            assert f"QUADOPT_CACHE_DIR={hidden}: Permission denied" in line
    finally:
        cache.chmod(0o755)
        shutil.rmtree(base)


@pytest.mark.slow
def test_hop_solve_rebuilds_cut_emptied_and_overwritten_entries(tmp_path):
    """The issue's own case: `quadopt solve hop` on a cache with one library cut in half, one
    emptied and one overwritten with random bytes solves as before, after three notices."""
    cache, out = tmp_path / "cache", tmp_path / "out"

    def solve():
        return subprocess.run([sys.executable, "-m", "quadopt", "solve", "hop", "--out", str(out), "--json"],
                              capture_output=True, text=True, env=_env(cache), timeout=600)

    first = solve()
    assert first.returncode == 0, first.stderr
    libs = sorted(cache.glob("*.so"), key=lambda p: p.stat().st_size)
    assert len(libs) >= 3
    for lib, how in zip(libs[-3:], ("half", "empty", "random")):
        _corrupt(lib, how)
    again = solve()
    assert again.returncode == 0, again.stderr
    assert sum("rebuilding" in ln for ln in again.stderr.splitlines()) == 3
    a, b = json.loads(first.stdout), json.loads(again.stdout)
    assert a["status"] == b["status"] == "solved"
    assert b["objective"] == pytest.approx(a["objective"], rel=1e-9)
    assert all(cc.verify_entry(cache, p.stem) is None for p in cache.glob("*.so"))
