"""One fatrop solve that Ctrl-C stops within a second, with a progress line: `run(solver, args, ...)`.

Fatrop (casadi's 'fatrop' nlpsol plugin) has no iteration callback and cannot be stopped mid-solve
(meco-group/fatrop#28). A KeyboardInterrupt raised inside one of its evaluations only fails that
evaluation: measured on the circuit, a SIGINT every 2 ms kept it going for 6.7 s more before the call
gave up with a RuntimeError and no iterate. So, on POSIX, from the main thread with no other thread
running, the solve runs in a worker: a fork()ed copy of this process, made at the solver's first
solve and kept for its next ones (at most one worker, the last solver's). It has the same solver
object in the same memory (copy-on-write), so the same arithmetic and the same result bit for bit.
It ignores SIGINT (a terminal's Ctrl-C reaches the whole process group), writes fatrop's output
(`PRINT_LEVEL`, which casadi routes through `sys.stdout`) into a pipe, and sends back x, f and the
solver's stats, pickled; it dies with its parent (PR_SET_PDEATHSIG). The parent waits on the pipes:
fatrop's iteration lines become the progress line, and a Ctrl-C (`quadopt.interrupt.requested()`)
kills the worker at once (the next solve forks a new one).

Fatrop exposes no iterate mid-solve, to the worker either: an interrupted run has no point but the
start guess (`Outcome.interrupted`, `x` None). Elsewhere (another thread running, no `fork`, fork
failing) the solve runs in this process as before: fatrop's lines are still parsed for the progress
line, and a Ctrl-C is honoured when it returns (its final point is then a true last iterate).
"""

from __future__ import annotations

import atexit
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
# Fatrop 1.1.8 can loop inside one iteration and never return, max_iter or not: its inertia correction
# (IpSearchDirImpl::compute_search_dir) raises delta_w without bound (1e-4, 1e-2, ... inf) while the
# Riccati factorization keeps reporting an indefinite reduced Hessian (see quadopt/ocp/fatrop.py,
# `linsol_lu_fact_tol`). At print level 5 fatrop writes a row per iteration, so a worker that stays
# silent is stalled: it is ended and the solve reported as failed, with the start guess. Silence is
# measured in the worker's CPU time (Linux /proc), which a loaded machine does not stretch: the limit
# is the larger of STALL_FLOOR_S and STALL_FACTOR times the longest CPU time per iteration seen so far
# in this solve (before the first row: STALL_FIRST_S). Measured on the shipped uniform-grid problems:
# 4-10 ms of CPU per iteration, the longest at most 2x the median, the first row after about 5 ms.
STALL_FLOOR_S = 0.5  # s of worker CPU time
STALL_FACTOR = 50.0
STALL_FIRST_S = 5.0  # s of worker CPU time before the first iteration row (initialisation)
# Wall-time backstop (s), and the only rule where the worker's CPU time cannot be read.
STALL_S = 30.0
STALLED_STATUS = "fatrop_stalled"
# "iter objective inf_pr inf_du lg(mu) ..." rows of fatrop's table (an `r` marks restoration)
_ITER_LINE = re.compile(r"^\s*(\d+)r?\s+([-+]?\d\.\d+e[-+]\d+)\s+(\d\.\d+e[-+]\d+)\s+(\d\.\d+e[-+]\d+)"
                        r"\s+([-+]?\d+\.\d+)\s")


@dataclass
class Outcome:
    """What one fatrop run gave: `x` (the solver's decision vector) and `f`, or None when
    `interrupted` (the child was killed; fatrop exposes no iterate mid-solve). `stats`: the solver's
    stats() of that run ({} when interrupted). `iterations`: the last iteration number fatrop printed.
    `pid`: the worker process that solved, None in this process."""

    x: np.ndarray | None
    f: float | None
    stats: dict = field(default_factory=dict)
    interrupted: bool = False
    iterations: int = 0
    pid: int | None = None
    stalled: bool = False  # the worker stayed silent past its StallWatch limit and was ended

    @property
    def in_child(self) -> bool:
        """True when a worker process solved (`pid` set)."""
        return self.pid is not None


class Progress:
    """Reads fatrop's printed lines; prints `iter objective infeasibility` to `stream` every
    `every_s` once the solve is `after_s` long (as IPOPT's progress line), and keeps each row's
    objective, inf_pr (fatrop's largest constraint violation), inf_du and mu in `history`."""

    def __init__(self, stream=sys.stderr, after_s: float = PROGRESS_AFTER_S, every_s: float = PROGRESS_EVERY_S):
        self.stream, self.after_s, self.every_s = stream, after_s, every_s
        self.t0, self.last_print, self.iterations = time.perf_counter(), -float("inf"), 0
        self.rows = 0  # iteration rows read (restoration rows included)
        # per row: objective, inf_pr, inf_du, mu (from lg(mu)), as IPOPT's `RawResult.history`
        self.history = {"obj": [], "inf_pr": [], "inf_du": [], "mu": []}

    def line(self, text: str) -> None:
        """One line of fatrop's output; an iteration row updates `iterations` (and may print)."""
        m = _ITER_LINE.match(text)
        if m is None:
            return
        self.rows += 1
        self.iterations = int(m.group(1))
        for key, text in zip(self.history, m.groups()[1:]):
            self.history[key].append(10.0 ** float(text) if key == "mu" else float(text))
        now = time.perf_counter() - self.t0
        if now >= self.after_s and now - self.last_print >= self.every_s:
            print(f"  iter {self.iterations:5d}  objective {float(m.group(2)): .6e}  infeasibility "
                  f"{float(m.group(3)):.2e}  ({now:.1f} s, fatrop)", file=self.stream, flush=True)
            self.last_print = now


class StallWatch:
    """Decides when a silent worker is stalled (see STALL_FLOOR_S): `heard(rows)` after output arrived
    (`rows` the iteration rows read so far), `stalled()` at each poll. `cpu()` gives the worker's CPU
    time (s) or None (then only the wall-time backstop STALL_S applies)."""

    def __init__(self, cpu, clock=time.monotonic):
        self.cpu, self.clock = cpu, clock
        self.rows, self.longest = 0, 0.0
        self.wall, self.cpu_at = clock(), cpu()
        self.row_cpu = self.cpu_at

    def limit(self) -> float:
        """CPU seconds of silence allowed now."""
        if self.rows == 0:
            return STALL_FIRST_S
        return max(STALL_FLOOR_S, STALL_FACTOR * self.longest)

    def heard(self, rows: int) -> None:
        """Output arrived: the silence restarts; `rows` (the count of iteration rows read so far)
        updates the longest CPU time (s) per iteration."""
        self.wall, self.cpu_at = self.clock(), self.cpu()
        if rows > self.rows and self.cpu_at is not None and self.row_cpu is not None:
            if self.rows > 0:  # rows read in one poll share its CPU time
                self.longest = max(self.longest, (self.cpu_at - self.row_cpu) / (rows - self.rows))
            self.row_cpu = self.cpu_at
        self.rows = max(self.rows, rows)

    def stalled(self) -> bool:
        """True when the worker has been silent longer than `limit()` s of its CPU time, or STALL_S s
        of wall time."""
        if self.clock() - self.wall > STALL_S:
            return True
        now = self.cpu()
        return now is not None and self.cpu_at is not None and now - self.cpu_at > self.limit()


_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 0.01


def cpu_seconds(pid: int | None) -> float | None:
    """User + system CPU time (s) of process `pid` from /proc (Linux), or None."""
    if pid is None:
        return None
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) * _TICK_S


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
    """True where `run` can start a child process: POSIX fork, the main thread, no other thread."""
    return (hasattr(os, "fork") and threading.current_thread() is threading.main_thread()
            and threading.active_count() == 1)


def run(solver, args: dict, progress: Progress | None = None, child: bool | None = None) -> Outcome:
    """Call the fatrop nlpsol `solver` with `args` (x0, lbx, ubx, lbg, ubg); in its worker, a forked
    child, when `child` (default: a worker for `solver` exists, or `can_fork()`; True forks even
    with other threads running), else in this process. `progress` receives fatrop's lines."""
    progress = progress or Progress(after_s=float("inf"))
    if child is None:
        child = (_WORKER is not None and _WORKER.solver is solver) or can_fork()
    if child:
        try:
            worker = _worker_for(solver) if hasattr(os, "fork") else None
        except OSError:  # fork or pipe refused (memory, process limits): as before, in this process
            worker = None
        if worker is not None:
            return worker.solve(args, progress)
    return _in_process(solver, args, progress)


def _in_process(solver, args: dict, progress: Progress) -> Outcome:
    # fatrop cannot stop mid-solve here: a Ctrl-C is noted and honoured when it returns
    with interrupt.deferred("interrupt: fatrop cannot stop mid-solve here; stopping when it returns "
                            "(Ctrl-C again to exit at once)", second="exit"), \
            contextlib.redirect_stdout(_LineSink(progress)):
        r = solver(**args)
    return Outcome(np.asarray(r["x"]).ravel(), float(r["f"]), solver.stats(), interrupt.requested(),
                   progress.iterations)


# ---- the worker: one forked child serving the solves of one solver ------------------------------
# Forking per solve cost about 25 ms of CPU (page tables, copy-on-write faults, teardown) on the hop's
# 150 ms solve; a worker kept for the solver pays it once. At most one is kept (the last solver's), so
# a sweep over many problems does not leave a process per problem; `close()` ends it.
_WORKER = None
_HEADER = 8  # bytes of the length prefix of each pickled message


class _Worker:
    def __init__(self, solver):
        self.solver = solver  # the parent's reference keeps id(solver) from being reused
        req_r, self.req_w = os.pipe()
        self.out_r, out_w = os.pipe()
        self.res_r, res_w = os.pipe()
        parent = os.getpid()
        sys.stdout.flush()
        sys.stderr.flush()
        self.pid = os.fork()
        if self.pid == 0:  # the child: serve solves until the request pipe closes; never return
            code = 1
            try:
                for fd in (self.req_w, self.out_r, self.res_r):
                    os.close(fd)
                signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides; it kills us
                _die_with_parent(parent)
                sys.stdout = open(out_w, "w", buffering=1, closefd=False)
                _serve(solver, req_r, res_w)
                code = 0
            finally:
                os._exit(code)
        for fd in (req_r, out_w, res_w):
            os.close(fd)
        os.set_blocking(self.out_r, False)
        self.text = ""

    def solve(self, args: dict, progress: Progress) -> Outcome:
        with interrupt.deferred("interrupt: stopping fatrop now (it cannot stop mid-solve: its process is "
                                "ended; Ctrl-C again to abort at once)"):
            try:
                _send(self.req_w, args)
                result = self._wait(progress)
            except BaseException:
                self.close()
                raise
        pid = self.pid
        if result is None:  # Ctrl-C: the worker is gone, with fatrop's iterate
            self.close()
            return Outcome(None, None, {}, True, progress.iterations, pid)
        if result == "stalled":
            self.close()
            return Outcome(None, None, {}, False, progress.iterations, pid, stalled=True)
        if result[0] == "error":
            raise RuntimeError(f"{result[1]}: {result[2]}")
        _, x, f, stats = result
        return Outcome(x, f, stats, False, progress.iterations, pid)

    def _wait(self, progress: Progress):
        """Forward the worker's lines to `progress` until its pickled result; None on Ctrl-C,
        "stalled" when the worker stays silent past its `StallWatch` limit."""
        buf = b""
        watch = StallWatch(lambda: cpu_seconds(self.pid))
        while len(buf) < _HEADER or len(buf) < _HEADER + int.from_bytes(buf[:_HEADER], "little"):
            if interrupt.requested():
                return None
            if watch.stalled():
                return "stalled"
            # woken by the result or every POLL_S, not by each of fatrop's lines (which would cost
            # a context switch per line); the lines wait in the pipe (about 100 bytes per iteration)
            ready, _, _ = select.select([self.res_r], [], [], POLL_S)
            if self._lines(progress) or ready:
                watch.heard(progress.rows)
            if ready:
                data = os.read(self.res_r, 1 << 20)
                if not data:
                    raise RuntimeError(f"fatrop's solve process ended without a result ({self._ended()})")
                buf += data
        self._lines(progress)  # the worker flushed its output before the result: all of it is here
        return pickle.loads(buf[_HEADER:])

    def _lines(self, progress: Progress) -> bool:
        got = False
        while True:
            try:
                data = os.read(self.out_r, 1 << 16)
            except BlockingIOError:
                return got
            if not data:
                return got
            got = True
            self.text += data.decode(errors="replace")
            *lines, self.text = self.text.split("\n")
            for ln in lines:
                progress.line(ln)

    def _ended(self) -> str:
        _, status = os.waitpid(self.pid, 0)
        self.pid = None
        return f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status) else f"exit code {os.WEXITSTATUS(status)}"

    def close(self) -> None:
        global _WORKER
        if self.pid is not None:
            with contextlib.suppress(ProcessLookupError, ChildProcessError):
                os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
            self.pid = None
        for fd in (self.req_w, self.out_r, self.res_r):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.req_w = self.out_r = self.res_r = -1
        if _WORKER is self:
            _WORKER = None


def _worker_for(solver) -> _Worker:
    global _WORKER
    if _WORKER is not None and _WORKER.solver is solver and _WORKER.pid is not None:
        return _WORKER
    close()
    _WORKER = _Worker(solver)
    return _WORKER


def close() -> None:
    """End the worker process, if any (also done at exit, and by a solve of another solver)."""
    if _WORKER is not None:
        _WORKER.close()


atexit.register(close)


def _serve(solver, req_r: int, res_w: int) -> None:
    """The worker's loop: read args, solve, flush fatrop's output, send the result."""
    while True:
        args = _receive(req_r)
        if args is None:
            return
        try:
            r = solver(**args)
            payload = ("ok", np.asarray(r["x"]).ravel(), float(r["f"]), solver.stats())
        except Exception as e:  # reported in the parent, as an in-process call would raise it
            payload = ("error", type(e).__name__, str(e))
        sys.stdout.flush()
        _send(res_w, payload)


def _send(fd: int, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(len(data).to_bytes(_HEADER, "little") + data)
    while view:
        view = view[os.write(fd, view):]


def _read_exactly(fd: int, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        data = os.read(fd, n - len(buf))
        if not data:
            return None
        buf += data
    return buf


def _receive(fd: int):
    head = _read_exactly(fd, _HEADER)
    if head is None:
        return None
    body = _read_exactly(fd, int.from_bytes(head, "little"))
    return None if body is None else pickle.loads(body)


def _die_with_parent(parent: int) -> None:
    """Linux: the child gets SIGKILL when the parent dies (an orphaned solve would run on for minutes)."""
    with contextlib.suppress(OSError, AttributeError):
        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)
