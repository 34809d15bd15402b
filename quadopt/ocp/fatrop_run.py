"""One fatrop solve that Ctrl-C stops within a second, with a progress line: `run(solver, args, ...)`.

Fatrop (casadi's 'fatrop' nlpsol plugin) has no iteration callback and cannot be stopped mid-solve
(meco-group/fatrop#28). A KeyboardInterrupt raised inside one of its evaluations only fails that
evaluation: measured on the circuit, a SIGINT every 2 ms kept it going for 6.7 s more before the call
gave up with a RuntimeError and no iterate. So, on POSIX, from the main thread with no other thread
running, the solve runs in a fork()ed copy of this process: the same solver object in the same memory
(copy-on-write), so the same arithmetic and the same result bit for bit. The child ignores SIGINT
(a terminal's Ctrl-C reaches the whole process group), writes fatrop's output (`PRINT_LEVEL`, which
casadi routes through `sys.stdout`) into a pipe, and sends back x, f and the solver's stats, pickled;
it dies with its parent (PR_SET_PDEATHSIG). The parent waits on the pipes: fatrop's iteration lines
become the progress line, and a Ctrl-C (`quadopt.interrupt.requested()`) kills the child at once.

Fatrop exposes no iterate mid-solve, to the child either: an interrupted run has no point but the
start guess (`Outcome.interrupted`, `x` None). Elsewhere (another thread running, no `fork`, fork
failing) the solve runs in this process as before: fatrop's lines are still parsed for the progress
line, and a Ctrl-C is honoured when it returns (its final point is then a true last iterate).
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import pickle
import re
import select
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .. import interrupt

PRINT_LEVEL = 5  # fatrop prints its iteration table only at print level 5
PROGRESS_AFTER_S = 2.0  # as IPOPT's progress line (quadopt.ocp.ipopt)
PROGRESS_EVERY_S = 0.5
POLL_S = 0.05  # how often the parent looks at the Ctrl-C flag while it waits
# "iter objective inf_pr inf_du lg(mu) ..." rows of fatrop's table (an `r` marks restoration)
_ITER_LINE = re.compile(r"^\s*(\d+)r?\s+([-+]?\d\.\d+e[-+]\d+)\s+(\d\.\d+e[-+]\d+)\s+(\d\.\d+e[-+]\d+)\s")


@dataclass
class Outcome:
    """What one fatrop run gave: `x` (the solver's decision vector) and `f`, or None when
    `interrupted` (the child was killed; fatrop exposes no iterate mid-solve). `stats`: the solver's
    stats() of that run ({} when interrupted). `iterations`: the last iteration number fatrop printed.
    `in_child`: whether it ran in a forked child."""

    x: np.ndarray | None
    f: float | None
    stats: dict = field(default_factory=dict)
    interrupted: bool = False
    iterations: int = 0
    in_child: bool = False


class Progress:
    """Reads fatrop's printed lines; prints `iter objective infeasibility` to `stream` every
    `every_s` once the solve is `after_s` long (as IPOPT's progress line). inf_pr is fatrop's
    largest constraint violation."""

    def __init__(self, stream=sys.stderr, after_s: float = PROGRESS_AFTER_S, every_s: float = PROGRESS_EVERY_S):
        self.stream, self.after_s, self.every_s = stream, after_s, every_s
        self.t0, self.last_print, self.iterations = time.perf_counter(), -float("inf"), 0

    def line(self, text: str) -> None:
        m = _ITER_LINE.match(text)
        if m is None:
            return
        self.iterations = int(m.group(1))
        now = time.perf_counter() - self.t0
        if now >= self.after_s and now - self.last_print >= self.every_s:
            print(f"  iter {self.iterations:5d}  objective {float(m.group(2)): .6e}  infeasibility "
                  f"{float(m.group(3)):.2e}  ({now:.1f} s, fatrop)", file=self.stream, flush=True)
            self.last_print = now


class _LineSink(io.TextIOBase):
    """A text stream that hands each complete line to `progress.line` (fatrop's output in-process)."""

    def __init__(self, progress: Progress):
        self.progress, self.buf = progress, ""

    def writable(self):
        return True

    def write(self, s):
        self.buf += s
        *lines, self.buf = self.buf.split("\n")
        for ln in lines:
            self.progress.line(ln)
        return len(s)


def can_fork() -> bool:
    """True where `run` uses a child process: POSIX fork, the main thread, no other thread."""
    return (hasattr(os, "fork") and threading.current_thread() is threading.main_thread()
            and threading.active_count() == 1)


def run(solver, args: dict, progress: Progress | None = None, child: bool | None = None) -> Outcome:
    """Call the fatrop nlpsol `solver` with `args` (x0, lbx, ubx, lbg, ubg); in a forked child when
    `child` (default: `can_fork()`), else in this process. `progress` receives fatrop's lines."""
    progress = progress or Progress(after_s=float("inf"))
    if child is None:
        child = can_fork()
    if child:
        try:
            return _in_child(solver, args, progress)
        except OSError:  # fork or pipe refused (memory, process limits): as before, in this process
            pass
    return _in_process(solver, args, progress)


def _in_process(solver, args: dict, progress: Progress) -> Outcome:
    # fatrop cannot stop mid-solve here: a Ctrl-C is noted and honoured when it returns
    with interrupt.deferred("interrupt: fatrop cannot stop mid-solve here; stopping when it returns "
                            "(Ctrl-C again to exit at once)", second="exit"), \
            contextlib.redirect_stdout(_LineSink(progress)):
        r = solver(**args)
    return Outcome(np.asarray(r["x"]).ravel(), float(r["f"]), solver.stats(), interrupt.requested(),
                   progress.iterations)


def _in_child(solver, args: dict, progress: Progress) -> Outcome:
    out_r, out_w = os.pipe()
    try:
        res_r, res_w = os.pipe()
    except OSError:
        os.close(out_r)
        os.close(out_w)
        raise
    parent = os.getpid()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # the child: solve, send the result, never return into the caller's code
        code = 1
        try:
            os.close(out_r)
            os.close(res_r)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            _die_with_parent(parent)
            sys.stdout = open(out_w, "w", buffering=1, closefd=False)
            try:
                r = solver(**args)
                payload = ("ok", np.asarray(r["x"]).ravel(), float(r["f"]), solver.stats())
            except Exception as e:  # reported in the parent, as an in-process call would raise it
                payload = ("error", type(e).__name__, str(e))
            sys.stdout.flush()
            data = memoryview(pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL))
            while data:
                data = data[os.write(res_w, data):]
            code = 0
        finally:
            os._exit(code)
    os.close(out_w)
    os.close(res_w)
    with interrupt.deferred("interrupt: stopping fatrop now (it cannot stop mid-solve: its process is "
                            "ended; Ctrl-C again to abort at once)"):
        try:
            result = _wait(pid, out_r, res_r, progress)
        except BaseException:
            _kill(pid)
            raise
        finally:
            os.close(out_r)
            os.close(res_r)
    if result is None:
        return Outcome(None, None, {}, True, progress.iterations, True)
    if result[0] == "error":
        raise RuntimeError(f"{result[1]}: {result[2]}")
    _, x, f, stats = result
    return Outcome(x, f, stats, False, progress.iterations, True)


def _wait(pid: int, out_r: int, res_r: int, progress: Progress):
    """Forward the child's lines to `progress` and collect its pickled result; None if Ctrl-C came."""
    text, chunks, open_fds = "", [], {out_r, res_r}
    while open_fds:
        if interrupt.requested():
            _kill(pid)
            return None
        ready, _, _ = select.select(list(open_fds), [], [], POLL_S)
        for fd in ready:
            data = os.read(fd, 1 << 16)
            if not data:
                open_fds.discard(fd)
            elif fd == out_r:
                text += data.decode(errors="replace")
                *lines, text = text.split("\n")
                for ln in lines:
                    progress.line(ln)
            else:
                chunks.append(data)
    _, status = os.waitpid(pid, 0)
    if not chunks:
        why = (f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"exit code {os.WEXITSTATUS(status)}")
        raise RuntimeError(f"fatrop's solve process ended without a result ({why})")
    return pickle.loads(b"".join(chunks))


def _kill(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError, ChildProcessError):
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


def _die_with_parent(parent: int) -> None:
    """Linux: the child gets SIGKILL when the parent dies (an orphaned solve would run on for minutes)."""
    with contextlib.suppress(OSError, AttributeError):
        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
