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
