"""Writing results: atomically (nothing half written, nothing lost) and into checked folders.

`atomic_write(path, data)` writes bytes, or whatever a `writer(fh)` callable writes to a binary file
handle, to a temporary file in the target's folder, fsyncs it, gives it the mode a plain `open`
would (0666 minus the umask; `tempfile.mkstemp` alone gives 0600), then `os.replace`s it into place.
`output_dir(path, option)` creates a results folder up front, so a bad `--out` is reported before
a solve, not after.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable

from .errors import QuadoptError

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
