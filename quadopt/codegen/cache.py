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

Size: a hit refreshes the entry's mtime, so mtime is the last use; after every build the cache is
pruned, least recently used first, to ``$QUADOPT_CACHE_MAX_MB`` (default ``DEFAULT_MAX_MB``). A
build whose source exceeds ``NOTICE_SOURCE_BYTES`` says so on stderr first (the circuit's step
Hessian takes gcc about a minute), so a long first solve is never silent.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shlex
import shutil
import subprocess
import sys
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
    "cache_entries",
    "prune_cache",
    "max_cache_bytes",
    "clear_cache",
]

LIB_SUFFIX = ".so"
_TMP_PREFIX = ".tmp-"
DEFAULT_MAX_MB = 1024
NOTICE_SOURCE_BYTES = 200_000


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


def build_library(source: str, flags: list[str], cache_dir: str | os.PathLike | None = None,
                  label: str = "library") -> Path:
    """Return the path of a shared library compiled from ``source``, building it if not cached.

    ``flags`` are the optimisation and code-generation flags (e.g. ``["-O2"]``); ``-fPIC -shared``
    and ``-lm`` are always added. ``label`` names the library in the notice printed before a long
    build. Raises :class:`CompilerError` if the compiler is missing or fails.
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
        _touch(target)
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
        notice = len(source) > NOTICE_SOURCE_BYTES
        if notice:
            print(f"quadopt: compiling {label} ({len(source) / 1e6:.1f} MB of C), once per machine; "
                  f"cached in {directory}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(argv, capture_output=True, text=True)
        except OSError as exc:
            raise CompilerError(f"could not run {argv[0]!r}: {exc}") from exc
        dt = time.perf_counter() - t0
        if notice:
            print(f"quadopt: compiled {label} in {dt:.0f} s", file=sys.stderr, flush=True)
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
        prune_cache(max_cache_bytes(), directory, keep=(key,))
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


def _touch(path: Path) -> None:
    try:
        os.utime(path)
    except OSError:  # a read-only cache still works, it just cannot record use
        pass


def max_cache_bytes() -> int:
    """The prune limit: ``$QUADOPT_CACHE_MAX_MB`` (MB) or ``DEFAULT_MAX_MB``; bad values mean the default."""
    raw = os.environ.get("QUADOPT_CACHE_MAX_MB", "").strip()
    try:
        mb = float(raw) if raw else DEFAULT_MAX_MB
    except ValueError:
        mb = DEFAULT_MAX_MB
    return int(max(mb, 0.0) * 1e6)


def cache_entries(cache_dir: str | os.PathLike | None = None) -> list[dict]:
    """The complete entries, least recently used first: ``{key, bytes, last_used}`` (bytes of the
    library and its source together, last_used a POSIX time)."""
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    if not directory.is_dir():
        return []
    out = []
    for lib in directory.glob(f"*{LIB_SUFFIX}"):
        if lib.name.startswith(_TMP_PREFIX):
            continue
        try:
            st = lib.stat()
            src = lib.with_suffix(".c")
            size = st.st_size + (src.stat().st_size if src.is_file() else 0)
        except FileNotFoundError:  # removed meanwhile by another process
            continue
        out.append({"key": lib.stem, "bytes": size, "last_used": st.st_mtime})
    return sorted(out, key=lambda e: e["last_used"])


def _remove_entry(directory: Path, key: str) -> None:
    # library first: without it the entry is incomplete and a reader rebuilds it
    for suffix in (LIB_SUFFIX, ".c"):
        try:
            (directory / f"{key}{suffix}").unlink()
        except FileNotFoundError:
            pass


def prune_cache(max_bytes: int, cache_dir: str | os.PathLike | None = None,
                keep: tuple[str, ...] = ()) -> list[str]:
    """Remove least recently used entries until the cache holds at most ``max_bytes``; never the
    keys in ``keep``. Returns the removed keys. A library already loaded stays usable (POSIX)."""
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    entries = cache_entries(directory)
    total = sum(e["bytes"] for e in entries)
    removed = []
    for e in entries:
        if total <= max_bytes:
            break
        if e["key"] in keep:
            continue
        _remove_entry(directory, e["key"])
        total -= e["bytes"]
        removed.append(e["key"])
    return removed


def clear_cache(cache_dir: str | os.PathLike | None = None) -> int:
    """Remove every entry (and stale temporaries); returns the number of entries removed."""
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    n = len(prune_cache(-1, directory))
    for tmp in directory.glob(f"{_TMP_PREFIX}*") if directory.is_dir() else ():
        try:
            if time.time() - tmp.stat().st_mtime > 3600:  # a builder dead for an hour, not a live one
                tmp.unlink()
        except FileNotFoundError:
            pass
    return n
