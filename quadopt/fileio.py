"""Writing results: atomically (nothing half written, nothing lost) and into checked folders.

`atomic_write(path, data)` writes bytes, or whatever a `writer(fh)` callable writes to a binary file
handle, to a temporary file in the target's folder, fsyncs it, gives it the mode a plain `open`
would (0666 minus the umask; `tempfile.mkstemp` alone gives 0600), then `os.replace`s it into place.
`output_dir(path, option)` creates a results folder up front, so a bad `--out` is reported before
a solve, not after.

A command's output folder is written as one set (`check_result_dir` up front, then `result_set`):
every file goes into a staging folder beside the target (`.NAME.tmp-PID-*`), which then replaces the
target in one step (Linux `renameat2(RENAME_EXCHANGE)`; elsewhere two renames with SIGINT blocked
in between), so the folder always holds either the previous set or the new one, never a mix and
nothing stale. A hidden `.quadopt-result.json` in each set records the command and the source file;
a folder holding a set from another source, or files quadopt did not write, is refused unless
forced. Staging folders left by a killed process are removed by the next run.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fnmatch
import json
import shutil
import signal
import os
import tempfile
from pathlib import Path
from typing import Callable, Iterable

from .errors import QuadoptError

MARKER = ".quadopt-result.json"

_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write(path: str | os.PathLike, data: bytes | Callable) -> Path:
    """Write `data` (bytes, or a callable taking a binary file handle) to `path` atomically."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            if callable(data):
                data(fh)
            else:
                fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def save_figure(fig, path: str | os.PathLike, dpi: int = 110) -> Path:
    """A matplotlib figure saved atomically, in the format its suffix names (png, pdf, svg)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    return atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi))


def output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Create the folder `path` (and its parents) and check it is writable; QuadoptError if not."""
    path = Path(path)
    try:
        if path.exists() and not path.is_dir():
            raise QuadoptError(f"{option} {path}: expected a folder, but it is an existing file")
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise QuadoptError(f"{option} {path}: cannot create the folder ({e.strerror or e})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise QuadoptError(f"{option} {path}: the folder is not writable")
    return path


# ---- result sets ----------------------------------------------------------------------------------
def _staging_prefix(path: Path) -> str:
    return f".{path.name[:100]}.tmp-"


def read_marker(path: str | os.PathLike) -> dict | None:
    """The `.quadopt-result.json` record of the result set in folder `path`, or None."""
    try:
        return json.loads((Path(path) / MARKER).read_text())
    except (OSError, ValueError):
        return None


def check_result_dir(path: str | os.PathLike, *, source: str, force: bool = False, option: str = "--out",
                     known: Iterable[str] = ()) -> Path:
    """Check, before any long work, that folder `path` may receive a result set made from `source`
    (a resolved file path, recorded in the set): it is new, empty, a set from the same source, or
    (`force`) any earlier quadopt set. Without a record, a folder whose entries all match the glob
    patterns `known` is taken as a set written by an older quadopt. Creates the parent folder, removes
    staging folders of dead processes, and raises QuadoptError (one line) otherwise."""
    try:
        return _check_result_dir(Path(path), source, force, option, known)
    except OSError as e:  # a name too long, a folder we may not list, ...
        raise QuadoptError(f"{option} {path}: cannot use the folder ({e.strerror or e})") from None


def _check_result_dir(path: Path, source: str, force: bool, option: str, known: Iterable[str]) -> Path:
    path = path.resolve()  # the real folder (through symlinks), never "." itself
    if path.exists() and not path.is_dir():
        raise QuadoptError(f"{option} {path}: expected a folder, but it is an existing file")
    output_dir(path.parent, option)
    _remove_stale_staging(path)
    if not path.is_dir():
        return path
    if not os.access(path, os.W_OK | os.X_OK):
        raise QuadoptError(f"{option} {path}: the folder is not writable")
    entries = sorted(p.name for p in path.iterdir())
    if not entries:
        return path
    marker = read_marker(path)
    if marker is None:
        foreign = [e for e in entries if not any(fnmatch.fnmatch(e, k) for k in known)]
        if foreign:
            raise QuadoptError(f"{option} {path}: the folder holds files quadopt did not write "
                               f"(e.g. '{foreign[0]}'); choose a new or empty folder")
        return path
    if marker.get("source") != str(source) and not force:
        raise QuadoptError(f"{option} {path}: the folder holds the result of {marker.get('source')}, not of "
                           f"{source}; choose another --out, or pass --force to replace it")
    return path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_staging(path: Path) -> None:
    prefix = _staging_prefix(path)
    try:
        siblings = list(path.parent.iterdir())
    except OSError:
        return
    for p in siblings:
        if p.name.startswith(prefix) and p.is_dir():
            pid = p.name[len(prefix):].split("-", 1)[0]
            if pid.isdigit() and not _pid_alive(int(pid)):
                shutil.rmtree(p, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths atomically (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    fn = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if fn is None:
        return False
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def result_set(path: str | os.PathLike, *, source: str, command: str, complete: bool = True):
    """Yield a fresh staging folder beside `path`; write the whole set into it. When the block ends
    normally the set (with its `.quadopt-result.json`: command, source, complete) replaces `path`
    in one step and the previous set is deleted; when it raises (Ctrl-C included) the staging folder
    is deleted and `path` is untouched. Check `path` first with `check_result_dir`."""
    path = Path(path).resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f"{_staging_prefix(path)}{os.getpid()}-"))
    try:
        os.chmod(tmp, 0o777 & ~_UMASK)
        yield tmp
        record = {"command": command, "source": str(source), "complete": bool(complete)}
        atomic_write(tmp / MARKER, (json.dumps(record, indent=2) + "\n").encode())
        _fsync_dir(tmp)
        _swap_in(tmp, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # the staging folder, or after the swap the old set


def _swap_in(tmp: Path, path: Path) -> None:
    """Put folder `tmp` at `path`; afterwards `tmp` holds the previous set (or nothing)."""
    if not path.exists():
        os.rename(tmp, path)
    elif not _exchange(tmp, path):
        old = tmp.with_name(tmp.name + "-old")
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # no Ctrl-C between the renames
        try:
            os.rename(path, old)
            os.rename(tmp, path)
            os.rename(old, tmp)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    _fsync_dir(path.parent)
