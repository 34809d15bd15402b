"""The leftovers of builds: naming a build's private directory so that its owner can be told, and
removing those whose owner is gone.

A build directory is ``.tmp-<pid>@<host>-XXXX`` in the cache directory. It outlives its builder only
if the process was killed outright (SIGKILL, a crash, a power cut). :func:`clean_leftovers` removes
a ``.tmp-*`` entry when its builder is gone: on this host, the process id no longer exists (or the
entry is untouched for ``LIVE_TMP_SECONDS``: the id may have been reused); otherwise (another host
sharing the cache, or a name without a pid, as older quadopt versions wrote) when it is untouched for
``STALE_TMP_SECONDS``. A live builder's directory is never removed, so processes may share a cache.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import threading
import time
from pathlib import Path

__all__ = ["TMP_PREFIX", "build_dir_prefix", "clean_leftovers", "clean_once"]

TMP_PREFIX = ".tmp-"
STALE_TMP_SECONDS = 3600.0  # a build leftover of a process we cannot see (another host) after this
LIVE_TMP_SECONDS = 86400.0  # ... and of a live process id (it may be a reused pid) after this


def _host_tag() -> str:
    return re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:32] or "host"


def build_dir_prefix() -> str:
    """The name prefix of this process's build directories."""
    return f"{TMP_PREFIX}{os.getpid()}@{_host_tag()}-"


_TMP_NAME = re.compile(r"^\.tmp-(\d+)@([A-Za-z0-9]*)-")
_cleaned: set[str] = set()
_cleaned_lock = threading.Lock()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except OSError:
        return True
    return True


def _last_touched(path: Path) -> float:
    t = path.lstat().st_mtime
    if path.is_dir():
        for child in path.iterdir():
            with contextlib.suppress(OSError):
                t = max(t, child.lstat().st_mtime)
    return t


def clean_leftovers(directory: str | os.PathLike, now: float | None = None) -> list[str]:
    """Remove the temporary files and build directories in ``directory`` of builders that are gone
    (see the module docstring for the rule); returns their names. Never touches a live builder's."""
    directory = Path(directory)
    now = time.time() if now is None else now
    removed = []
    host = _host_tag()
    try:
        candidates = [p for p in directory.iterdir() if p.name.startswith(TMP_PREFIX)]
    except OSError:
        return removed
    for p in candidates:
        m = _TMP_NAME.match(p.name)
        try:
            age = now - _last_touched(p)
        except OSError:  # removed meanwhile
            continue
        if m and m.group(2) == host:
            gone = not _pid_alive(int(m.group(1))) or age > LIVE_TMP_SECONDS
        else:
            gone = age > STALE_TMP_SECONDS
        if not gone:
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            removed.append(p.name)
        except FileNotFoundError:
            pass
        except OSError:  # read-only cache: nothing we can do, and nothing is harmed
            pass
    return removed


def clean_once(directory: Path) -> None:
    """:func:`clean_leftovers` on the first call for ``directory`` in this process; later calls do nothing."""
    name = os.path.realpath(directory)
    with _cleaned_lock:
        if name in _cleaned:
            return
        _cleaned.add(name)
    clean_leftovers(directory)
