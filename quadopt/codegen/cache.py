"""On-disk cache of compiled shared libraries, safe under concurrent builders.

A library is stored as ``<cache_dir>/<key>.so`` (next to it ``<key>.c``, the source, for debugging),
where ``key`` is the sha256 of

* the generated C source,
* the compiler: the resolved path of the executable plus its size and mtime (so a compiler upgrade
  invalidates the cache without running the compiler on a cache hit), and the full command,
* the flags,
* the casadi version (the loader in ``casadi.external`` must match the code generator).

Concurrency: the compiler writes a temporary file in the cache directory itself, which is then moved
into place with :func:`os.replace` (atomic on POSIX within one file system). Two processes building
the same entry both compile and the last rename wins; both results are identical, readers never see a
half-written library, and no temporary files are left behind (they are removed on failure too).

Location: an explicit ``cache_dir`` argument, else ``$QUADOPT_CACHE_DIR``, else
``$XDG_CACHE_HOME/quadopt``, else ``~/.cache/quadopt``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import casadi

__all__ = [
    "CompileStats",
    "CompilerError",
    "compile_stats",
    "default_cache_dir",
    "resolve_compiler",
    "cache_key",
    "build_library",
]

LIB_SUFFIX = ".so"
_TMP_PREFIX = ".tmp-"


class CompilerError(RuntimeError):
    """The C compiler is missing or failed. Callers in quadopt catch it and fall back to the VM."""


@dataclasses.dataclass
class CompileStats:
    """Process-wide counters, so tests and benchmarks can tell a cache hit from a build without timing.

    ``compiles``: compiler invocations that produced a library. ``cache_hits``: libraries found on disk.
    ``failures``: compiler missing or failing (each such call fell back to the casadi VM).
    ``compile_seconds``: wall time spent in the compiler.
    """

    compiles: int = 0
    cache_hits: int = 0
    failures: int = 0
    compile_seconds: float = 0.0

    def snapshot(self) -> "CompileStats":
        return dataclasses.replace(self)

    def reset(self) -> None:
        self.compiles = self.cache_hits = self.failures = 0
        self.compile_seconds = 0.0


compile_stats = CompileStats()
_stats_lock = threading.Lock()


def default_cache_dir() -> Path:
    """``$QUADOPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/quadopt``, else ``~/.cache/quadopt``."""
    env = os.environ.get("QUADOPT_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg) / "quadopt"
    return Path.home() / ".cache" / "quadopt"


def resolve_compiler() -> tuple[list[str], str]:
    """The compiler command (``$CC`` if set, else ``cc``) and an identity string for the cache key.

    Raises :class:`CompilerError` if the executable cannot be found. Does not run the compiler.
    """
    cmd = shlex.split(os.environ.get("CC", "").strip() or "cc")
    if not cmd:
        cmd = ["cc"]
    exe = shutil.which(cmd[0])
    if exe is None:
        raise CompilerError(f"C compiler {cmd[0]!r} not found (set CC to a working compiler)")
    real = os.path.realpath(exe)
    st = os.stat(real)
    identity = f"{shlex.join(cmd)}|{real}|{st.st_size}|{int(st.st_mtime)}"
    return [exe, *cmd[1:]], identity


def cache_key(source: str, compiler_identity: str, flags: list[str]) -> str:
    h = hashlib.sha256()
    for part in (source, compiler_identity, "\0".join(flags), casadi.__version__):
        h.update(part.encode())
        h.update(b"\0\0")
    return h.hexdigest()


def build_library(source: str, flags: list[str], cache_dir: str | os.PathLike | None = None) -> Path:
    """Return the path of a shared library compiled from ``source``, building it if not cached.

    ``flags`` are the optimisation and code-generation flags (e.g. ``["-O2"]``); ``-fPIC -shared``
    and ``-lm`` are always added. Raises :class:`CompilerError` if the compiler is missing or fails.
    """
    try:
        cmd, identity = resolve_compiler()
    except CompilerError:
        with _stats_lock:
            compile_stats.failures += 1
        raise
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    key = cache_key(source, identity, flags)
    target = directory / f"{key}{LIB_SUFFIX}"
    if target.is_file():
        with _stats_lock:
            compile_stats.cache_hits += 1
        return target

    fd_c, tmp_c = tempfile.mkstemp(dir=directory, prefix=_TMP_PREFIX, suffix=".c")
    fd_so, tmp_so = tempfile.mkstemp(dir=directory, prefix=_TMP_PREFIX, suffix=LIB_SUFFIX)
    os.close(fd_so)
    try:
        with os.fdopen(fd_c, "w") as fh:
            fh.write(source)
        argv = [*cmd, *flags, "-fPIC", "-shared", tmp_c, "-o", tmp_so, "-lm"]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(argv, capture_output=True, text=True)
        except OSError as exc:
            raise CompilerError(f"could not run {argv[0]!r}: {exc}") from exc
        dt = time.perf_counter() - t0
        if proc.returncode != 0:
            raise CompilerError(
                f"{shlex.join(argv)} failed with exit code {proc.returncode}:\n{proc.stderr[-2000:]}"
            )
        os.chmod(tmp_so, 0o755)
        # Source first, library last: the library's presence is what marks the entry complete.
        os.replace(tmp_c, directory / f"{key}.c")
        os.replace(tmp_so, target)
        with _stats_lock:
            compile_stats.compiles += 1
            compile_stats.compile_seconds += dt
        return target
    except BaseException:
        with _stats_lock:
            compile_stats.failures += 1
        raise
    finally:
        for p in (tmp_c, tmp_so):
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass
