"""Running the C compiler: finding it, running it so that it can be stopped at once, and saying
once per process when compiled code is unavailable.

The compiler runs in its own process group with its ``TMPDIR`` in the build directory: a
KeyboardInterrupt or a ``cancel`` event kills the whole group (the driver and its cc1, as, ld) with
SIGKILL at once, and every file it wrote is inside the build directory its caller removes.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

__all__ = ["CompilerError", "BuildCancelled", "resolve_compiler", "run_compiler", "warn_unavailable",
           "VM_SLOWDOWN_NOTE"]

POLL_SECONDS = 0.05  # how often a running build looks at its cancel event

# What the fallback costs, measured: `quadopt solve hop --json` solve_time_s, medians of 3 (idle) and 5 (loaded) on a 2-core
# x86-64 machine, compiled (gcc -O1) vs CC=nosuchcc (the casadi VM): 0.17 s vs 0.65 s when idle,
# 0.76 s vs 2.43 s with the machine loaded (load average 14).
VM_SLOWDOWN_NOTE = "3-4x slower (the hop's IPOPT solve: 0.65 s instead of 0.17 s)"


class CompilerError(RuntimeError):
    """Compiled code is unavailable: the compiler is missing or failed, or the cache directory cannot
    be used. Callers in quadopt catch it and fall back to the VM."""


class BuildCancelled(Exception):
    """A build stopped because its ``cancel`` event was set (not a compiler failure)."""


_warn_lock = threading.Lock()
_warned = False


def warn_unavailable(reason: str) -> None:
    """Say once per process, on one stderr line, that compiled code is unavailable, why (the first
    line of ``reason``), and what the casadi VM costs. A plain line, not a Python warning: the OCP
    layer filters its RuntimeWarnings, and a warning would print two lines."""
    global _warned
    with _warn_lock:
        if _warned:
            return
        _warned = True
    reason = " ".join(str(reason).strip().split("\n")[0].split())  # the first line: the full log stays out
    if len(reason) > 300:
        reason = reason[:297] + "..."
    print(f"quadopt: warning: C compilation unavailable ({reason}); using the casadi virtual machine "
          f"instead: results are unchanged, {VM_SLOWDOWN_NOTE}", file=sys.stderr, flush=True)


def resolve_compiler() -> tuple[list[str], str]:
    """The compiler command (``$CC`` if set, else ``cc``) and an identity string for the cache key.

    Raises :class:`CompilerError` if the executable cannot be found. Does not run the compiler.
    """
    cmd = shlex.split(os.environ.get("CC", "").strip() or "cc")
    if not cmd:
        cmd = ["cc"]
    exe = shutil.which(cmd[0])
    if exe is None:
        raise CompilerError(f"C compiler {cmd[0]!r} not found; set CC to a working compiler")
    real = os.path.realpath(exe)
    st = os.stat(real)
    identity = f"{shlex.join(cmd)}|{real}|{st.st_size}|{int(st.st_mtime)}"
    return [exe, *cmd[1:]], identity


def run_compiler(argv: list[str], work: Path, log: Path, cancel: threading.Event | None,
                  label: str) -> int:
    """Run the compiler in its own process group (its TMPDIR the build directory); kill the group at
    once on ``cancel`` or any exception (KeyboardInterrupt) and re-raise. Returns the exit code."""
    env = dict(os.environ, TMPDIR=str(work))
    with open(log, "wb") as out:
        try:
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                    env=env, cwd=work, start_new_session=True)
        except OSError as exc:
            raise CompilerError(f"could not run {argv[0]!r}: {exc.strerror or exc}") from None
    try:
        while True:
            try:
                return proc.wait(timeout=POLL_SECONDS)
            except subprocess.TimeoutExpired:
                if cancel is not None and cancel.is_set():
                    raise BuildCancelled(label) from None
    except BaseException:
        _kill_group(proc)
        raise


def _kill_group(proc: subprocess.Popen) -> None:
    with contextlib.suppress(OSError):
        if hasattr(os, "killpg"):
            os.killpg(proc.pid, signal.SIGKILL)  # the compiler's own children (cc1, as, ld) too
        else:
            proc.kill()
    with contextlib.suppress(Exception):
        proc.wait(timeout=5)
