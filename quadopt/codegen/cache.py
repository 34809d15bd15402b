"""On-disk cache of compiled shared libraries: verified before loading, safe under concurrent builders.

Layout. An entry is three files in the cache directory, named by its ``key``:

* ``<key>.so``, the library;
* ``<key>.json``, its manifest: the library's size in bytes and sha256, the casadi version;
* ``<key>.c``, the source (for debugging).

``key`` is the sha256 of the generated C source; of the compiler (the resolved path of the
executable plus its size and mtime, so a compiler upgrade invalidates the cache without running
the compiler on a hit; and the full command); of the flags; and of the casadi version (the loader in
``casadi.external`` must match the code generator).

Verification. A library is loaded only after :func:`verify_entry` passed: its manifest is present,
its size and sha256 match the manifest, and :func:`quadopt.codegen.elfcheck.check_shared_library`
finds a complete ELF shared object for this machine. A library that fails (cut short by a full disk
or a killed copy, emptied, overwritten, or without a manifest) is never handed to ``dlopen``, where
it could crash the process (SIGBUS); it is removed and rebuilt, with a one-line notice on stderr.

Building and publishing. A build runs in a private directory ``.tmp-<pid>@<host>-XXXX/`` inside the
cache (see :mod:`quadopt.codegen.compiler` for how the compiler runs there, and how an interrupt
stops it). Its output is checked like a cached library, then published under an exclusive ``flock``
on ``<cache>/.lock``: if a valid entry appeared meanwhile (a concurrent builder won) it is kept and
this build discarded, else source, manifest and library are moved into place with :func:`os.replace`
(atomic on POSIX within one file system), library last. A reader whose unlocked check fails checks
again under the lock before it calls the entry corrupt, so a publication in progress is never
mistaken for corruption. The build directory is removed on success, failure and interrupt alike;
one that outlives a killed process is removed by the next process that uses the cache
(:mod:`quadopt.codegen.leftovers`, which never touches a live builder's files).

Location: an explicit ``cache_dir`` argument, else ``$QUADOPT_CACHE_DIR``, else
``$XDG_CACHE_HOME/quadopt``, else ``~/.cache/quadopt``. A location that cannot be used (a file, a
directory without write permission) raises :class:`CompilerError` naming it: callers fall back to
the casadi VM with the one warning of :func:`warn_unavailable`. Cached entries in a read-only cache
are still loaded.

Size: a hit refreshes the library's mtime, so mtime is the last use; after every build the cache is
pruned, least recently used first, to ``$QUADOPT_CACHE_MAX_MB`` (default ``DEFAULT_MAX_MB``). A
build whose source exceeds ``NOTICE_SOURCE_BYTES`` says so on stderr first (the circuit's step
Hessian takes gcc about a minute), so a long first solve is never silent.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import re
import shlex
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import casadi

from .compiler import BuildCancelled, CompilerError, resolve_compiler, run_compiler, warn_unavailable
from .elfcheck import check_shared_library
from .leftovers import TMP_PREFIX, build_dir_prefix, clean_leftovers, clean_once

__all__ = [
    "CompileStats",
    "CompilerError",
    "BuildCancelled",
    "compile_stats",
    "default_cache_dir",
    "resolve_compiler",
    "cache_key",
    "build_library",
    "verify_entry",
    "warn_unavailable",
    "cache_entries",
    "prune_cache",
    "max_cache_bytes",
    "clear_cache",
    "clean_leftovers",
]

LIB_SUFFIX = ".so"
MANIFEST_SUFFIX = ".json"
_LOCK_NAME = ".lock"
_MANIFEST_FORMAT = 1
DEFAULT_MAX_MB = 1024
NOTICE_SOURCE_BYTES = 200_000


@dataclasses.dataclass
class CompileStats:
    """Process-wide counters, so tests and benchmarks can tell a cache hit from a build without timing.

    ``compiles``: compiler invocations that produced a library. ``cache_hits``: verified libraries
    found on disk. ``rebuilt``: entries found corrupt (each was removed and built again).
    ``failures``: compiler missing or failing, or no usable cache directory (each such call fell back
    to the casadi VM). ``compile_seconds``: wall time spent in the compiler.
    """

    compiles: int = 0
    cache_hits: int = 0
    rebuilt: int = 0
    failures: int = 0
    compile_seconds: float = 0.0

    def snapshot(self) -> "CompileStats":
        """A copy of the counters now (compare two snapshots to see what a call did)."""
        return dataclasses.replace(self)

    def reset(self) -> None:
        """Set every counter to zero."""
        self.compiles = self.cache_hits = self.rebuilt = self.failures = 0
        self.compile_seconds = 0.0


compile_stats = CompileStats()
_stats_lock = threading.Lock()


def _count(field: str, by: float = 1) -> None:
    with _stats_lock:
        setattr(compile_stats, field, getattr(compile_stats, field) + by)


def default_cache_dir() -> Path:
    """``$QUADOPT_CACHE_DIR``, else ``$XDG_CACHE_HOME/quadopt``, else ``~/.cache/quadopt``."""
    env = os.environ.get("QUADOPT_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg) / "quadopt"
    return Path.home() / ".cache" / "quadopt"


def describe_dir(directory: Path) -> str:
    """The directory as a user would recognise it: with the variable that chose it, if any."""
    env = os.environ.get("QUADOPT_CACHE_DIR")
    if env and os.path.abspath(env) == os.path.abspath(directory):
        return f"QUADOPT_CACHE_DIR={directory}"
    return str(directory)


def cache_key(source: str, compiler_identity: str, flags: list[str]) -> str:
    """The entry name: sha256 (hex) of the C source, the compiler identity, the flags and the casadi
    version, so a change in any of them builds a new library."""
    h = hashlib.sha256()
    for part in (source, compiler_identity, "\0".join(flags), casadi.__version__):
        h.update(part.encode())
        h.update(b"\0\0")
    return h.hexdigest()


def _sha256(path: Path) -> tuple[int, str]:
    h, n = hashlib.sha256(), 0
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            h.update(chunk)
            n += len(chunk)
    return n, h.hexdigest()


def verify_entry(directory: str | os.PathLike, key: str) -> str | None:
    """None if the entry ``key`` may be loaded; else why not (``"missing"`` if there is no library).

    Checks, in order: the library exists; the manifest exists and parses; the library's size and
    sha256 match it; the ELF sanity check passes.
    """
    directory = Path(directory)
    lib = directory / f"{key}{LIB_SUFFIX}"
    try:
        if not lib.is_file():
            return "missing"
    except OSError as exc:
        return f"an unreadable library ({exc.strerror or exc})"
    try:
        manifest = json.loads((directory / f"{key}{MANIFEST_SUFFIX}").read_text())
        want_size, want_hash = int(manifest["bytes"]), str(manifest["sha256"])
    except FileNotFoundError:
        return "no manifest to verify it"
    except (OSError, ValueError, KeyError, TypeError):
        return "an unreadable manifest"
    try:
        size, digest = _sha256(lib)
    except OSError as exc:
        return f"an unreadable library ({exc.strerror or exc})"
    if size == 0:
        return f"empty, the manifest says {want_size} bytes"
    if size < want_size:
        return f"cut short: {size} of {want_size} bytes"
    if size != want_size:
        return f"{size} bytes, the manifest says {want_size}"
    if digest != want_hash:
        return "its content differs from the recorded sha256"
    return check_shared_library(lib)


@contextlib.contextmanager
def _cache_lock(directory: Path):
    """An exclusive flock on ``<directory>/.lock`` (none if it cannot be opened: a read-only cache,
    where nothing is published anyway)."""
    try:
        import fcntl
        fd = os.open(directory / _LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    except (ImportError, OSError):
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def build_library(source: str, flags: list[str], cache_dir: str | os.PathLike | None = None,
                  label: str = "library", cancel: threading.Event | None = None) -> Path:
    """Return the path of a verified shared library compiled from ``source``, building it if it is
    not cached (or rebuilding it, with a notice, if the cached entry is corrupt).

    ``flags`` are the optimisation and code-generation flags (e.g. ``["-O2"]``); ``-fPIC -shared``
    and ``-lm`` are always added. ``label`` names the library in the notices. ``cancel``: when set,
    a running build is killed and :class:`BuildCancelled` raised. Raises :class:`CompilerError` if
    the compiler is missing or fails or the cache directory cannot be used (and counts a failure).
    """
    try:
        cmd, identity = resolve_compiler()
    except CompilerError:
        _count("failures")
        raise
    # absolute: the compiler runs in the build directory, and casadi.external resolves relative paths itself
    directory = Path(os.path.abspath(cache_dir if cache_dir is not None else default_cache_dir()))
    key = cache_key(source, identity, flags)
    target = directory / f"{key}{LIB_SUFFIX}"
    try:
        found = directory.is_dir()
    except OSError as exc:
        _count("failures")
        raise CompilerError(f"cannot read the cache directory {describe_dir(directory)}: "
                            f"{exc.strerror or exc}") from None
    if found:
        clean_once(directory)
        problem = verify_entry(directory, key)
        if problem is None:
            return _hit(target)
        if problem != "missing":
            with _cache_lock(directory):
                problem = verify_entry(directory, key)  # a publication may just have finished
                if problem is None:
                    return _hit(target)
                if problem != "missing":
                    print(f"quadopt: cache entry {key[:12]} ({label}) in {directory} is unusable ({problem}); "
                          "rebuilding it", file=sys.stderr, flush=True)
                    _count("rebuilt")
                    with contextlib.suppress(OSError):
                        _remove_entry(directory, key)
    try:
        return _build(source, cmd, flags, directory, key, label, cancel)
    except CompilerError:
        _count("failures")
        raise


def _hit(target: Path) -> Path:
    _touch(target)
    _count("cache_hits")
    return target


def _prepare_dir(directory: Path) -> Path:
    """A private build directory inside ``directory``; CompilerError if the cache cannot be used."""
    where = describe_dir(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise CompilerError(f"the cache directory {where} is not a directory") from None
    except OSError as exc:
        raise CompilerError(f"cannot create the cache directory {where}: {exc.strerror or exc}") from None
    if not directory.is_dir():
        raise CompilerError(f"the cache directory {where} is not a directory")
    try:
        return Path(tempfile.mkdtemp(prefix=build_dir_prefix(), dir=directory))
    except OSError as exc:
        raise CompilerError(f"cannot write in the cache directory {where}: {exc.strerror or exc}") from None


def _build(source: str, cmd: list[str], flags: list[str], directory: Path, key: str, label: str,
           cancel: threading.Event | None) -> Path:
    if cancel is not None and cancel.is_set():
        raise BuildCancelled(label)
    work = _prepare_dir(directory)
    try:
        return _compile_and_publish(source, cmd, flags, directory, work, key, label, cancel)
    except OSError as exc:  # a full disk, a file another user owns: no compiled code, no traceback
        raise CompilerError(f"cannot write in the cache directory {describe_dir(directory)}: "
                            f"{exc.strerror or exc}") from None
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _compile_and_publish(source: str, cmd: list[str], flags: list[str], directory: Path, work: Path,
                         key: str, label: str, cancel: threading.Event | None) -> Path:
    src, lib, log = work / f"{key}.c", work / f"{key}{LIB_SUFFIX}", work / "compiler.log"
    src.write_text(source)
    argv = [*cmd, *flags, "-fPIC", "-shared", str(src), "-o", str(lib), "-lm"]
    notice = len(source) > NOTICE_SOURCE_BYTES
    if notice:
        print(f"quadopt: compiling {label} ({len(source) / 1e6:.1f} MB of C), once per machine; "
              f"cached in {directory}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    returncode = run_compiler(argv, work, log, cancel, label)
    dt = time.perf_counter() - t0
    if returncode != 0:
        tail = log.read_text(errors="replace")[-2000:] if log.is_file() else ""
        how = f"exit code {returncode}" if returncode > 0 else f"signal {-returncode}"
        last = next((ln.strip() for ln in reversed(tail.splitlines()) if ln.strip()), "")
        raise CompilerError(f"{cmd[0]} failed with {how} compiling {label}" + (f": {last}" if last else "")
                            + f"\n{shlex.join(argv)}\n{tail}")
    bad = check_shared_library(lib) if lib.is_file() else "no output file"
    if bad is not None:
        raise CompilerError(f"{shlex.join(argv)} did not produce a shared library: {bad}")
    if notice:
        print(f"quadopt: compiled {label} in {dt:.0f} s", file=sys.stderr, flush=True)
    os.chmod(lib, 0o755)
    size, digest = _sha256(lib)
    manifest = work / "manifest.json"
    manifest.write_text(json.dumps({"format": _MANIFEST_FORMAT, "bytes": size, "sha256": digest,
                                    "casadi": casadi.__version__, "label": label}) + "\n")
    with _cache_lock(directory):
        if verify_entry(directory, key) is None:
            pass  # a concurrent builder published first: keep its entry, discard this one
        else:
            os.replace(src, directory / f"{key}.c")
            os.replace(manifest, directory / f"{key}{MANIFEST_SUFFIX}")
            os.replace(lib, directory / f"{key}{LIB_SUFFIX}")  # last: completes the entry
    _count("compiles")
    _count("compile_seconds", dt)
    with contextlib.suppress(OSError):  # e.g. another user's entry in a shared cache
        prune_cache(max_cache_bytes(), directory, keep=(key,))
    return directory / f"{key}{LIB_SUFFIX}"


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


_ENTRY_SUFFIXES = (LIB_SUFFIX, MANIFEST_SUFFIX, ".c")  # library first: without it the entry is gone
_KEY_FILE = re.compile(r"^[0-9a-f]{64}\.(c|json)$")


def cache_entries(cache_dir: str | os.PathLike | None = None) -> list[dict]:
    """The entries (a library present), least recently used first: ``{key, bytes, last_used}``
    (bytes of the library, its manifest and its source together, last_used a POSIX time)."""
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    if not directory.is_dir():
        return []
    out = []
    for lib in directory.glob(f"*{LIB_SUFFIX}"):
        if lib.name.startswith(TMP_PREFIX):
            continue
        try:
            st = lib.stat()
        except FileNotFoundError:  # removed meanwhile by another process
            continue
        size = st.st_size
        for suffix in _ENTRY_SUFFIXES[1:]:
            with contextlib.suppress(OSError):
                size += lib.with_suffix(suffix).stat().st_size
        out.append({"key": lib.stem, "bytes": size, "last_used": st.st_mtime})
    return sorted(out, key=lambda e: e["last_used"])


def _remove_entry(directory: Path, key: str) -> None:
    for suffix in _ENTRY_SUFFIXES:
        try:
            (directory / f"{key}{suffix}").unlink()
        except FileNotFoundError:
            pass


def prune_cache(max_bytes: int, cache_dir: str | os.PathLike | None = None,
                keep: tuple[str, ...] = ()) -> list[str]:
    """Remove least recently used entries until the cache holds at most ``max_bytes``; never the
    keys in ``keep``. Returns the removed keys. A library already loaded stays usable (POSIX).
    Raises OSError if an entry cannot be removed (a read-only cache)."""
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
    """Remove every entry and the leftovers of builders that are gone; returns the number of entries
    removed. Raises OSError if something cannot be removed (a read-only cache)."""
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    n = len(prune_cache(-1, directory))
    if directory.is_dir():
        for stray in directory.iterdir():  # sources and manifests whose library is gone
            if _KEY_FILE.match(stray.name):
                with contextlib.suppress(FileNotFoundError):
                    stray.unlink()
        clean_leftovers(directory)
    return n
