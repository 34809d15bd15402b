"""Result files: atomic writes with ordinary permissions, nothing left behind on failure, and
output folders checked before any work."""

import os
import stat

import pytest

from quadopt.errors import QuadoptError
from quadopt.fileio import atomic_write, output_dir


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


def test_atomic_write_gives_the_mode_open_would(tmp_path):
    p = atomic_write(tmp_path / "a.bin", b"abc")
    assert p.read_bytes() == b"abc"
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~_umask()
    with open(tmp_path / "plain.bin", "wb") as fh:  # the reference: a plain open
        fh.write(b"x")
    assert stat.S_IMODE(p.stat().st_mode) == stat.S_IMODE((tmp_path / "plain.bin").stat().st_mode)


def test_atomic_write_with_a_writer_and_failure_leaves_the_old_file(tmp_path):
    p = tmp_path / "b.txt"
    atomic_write(p, lambda fh: fh.write(b"old"))

    def broken(fh):
        fh.write(b"half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        atomic_write(p, broken)
    assert p.read_bytes() == b"old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["b.txt"]  # no temporary left


def test_output_dir_creates_and_rejects(tmp_path):
    d = output_dir(tmp_path / "x" / "y")
    assert d.is_dir()
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(QuadoptError, match="--out .*existing file"):
        output_dir(f)
    with pytest.raises(QuadoptError, match="cannot create"):
        output_dir(f / "sub")


# ---- result sets: one set swapped in, nothing stale, nothing foreign overwritten -----------------
from quadopt.fileio import MARKER, check_result_dir, read_marker, result_set  # noqa: E402


def _staging(parent):
    return [p.name for p in parent.iterdir() if ".tmp-" in p.name]


def test_result_set_replaces_the_whole_folder_and_leaves_nothing_stale(tmp_path):
    out = tmp_path / "res"
    with result_set(out, source="/a.toml", command="solve") as tmp:
        (tmp / "data.csv").write_text("1")
        (tmp / "old.png").write_text("png")
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "data.csv", "old.png"])
    with result_set(out, source="/a.toml", command="solve") as tmp:  # a rerun without the plot
        (tmp / "data.csv").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "data.csv"])
    assert (out / "data.csv").read_text() == "2"
    assert read_marker(out) == {"command": "solve", "source": "/a.toml", "complete": True}
    assert _staging(tmp_path) == []


def test_result_set_interrupted_leaves_the_previous_set_byte_identical(tmp_path):
    out = tmp_path / "res"
    with result_set(out, source="/a.toml", command="solve") as tmp:
        (tmp / "data.csv").write_bytes(b"previous")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(KeyboardInterrupt):
        with result_set(out, source="/a.toml", command="solve") as tmp:
            (tmp / "data.csv").write_bytes(b"half")
            raise KeyboardInterrupt
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _staging(tmp_path) == []


def test_check_result_dir_refuses_foreign_files_and_another_source(tmp_path):
    mine = tmp_path / "mine"
    with result_set(mine, source="/a.toml", command="solve") as tmp:
        (tmp / "x.csv").write_text("1")
    assert check_result_dir(mine, source="/a.toml") == mine.resolve()
    with pytest.raises(QuadoptError, match=r"holds the result of /a.toml, not of /b.toml.*--force"):
        check_result_dir(mine, source="/b.toml")
    check_result_dir(mine, source="/b.toml", force=True)
    foreign = tmp_path / "project"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(QuadoptError, match="files quadopt did not write .*'notes.txt'"):
        check_result_dir(foreign, source="/a.toml", force=True)  # --force never deletes foreign files
    legacy = tmp_path / "legacy"  # written by an older quadopt: no record, only known names
    legacy.mkdir()
    (legacy / "states.csv").write_text("t")
    check_result_dir(legacy, source="/a.toml", known=("states.csv", "*.png"))
    assert check_result_dir(tmp_path / "new" / "deeper", source="/a.toml").parent.is_dir()


def test_staging_folders_of_dead_processes_are_removed(tmp_path):
    import subprocess
    import sys
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()  # a pid that has exited
    stale = tmp_path / f".res.tmp-{dead}-abc"
    stale.mkdir()
    (stale / "half.csv").write_text("x")
    alive = tmp_path / f".res.tmp-{os.getpid()}-def"  # this process's: may be in use, kept
    alive.mkdir()
    check_result_dir(tmp_path / "res", source="/a.toml")
    assert not stale.exists() and alive.exists()
