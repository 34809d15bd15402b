"""Ctrl-C inside a native solver call: stop cleanly, keep the last iterate, then raise KeyboardInterrupt.

Python's own SIGINT handling raises KeyboardInterrupt inside whatever casadi is evaluating when the
signal arrives. IPOPT then aborts with `NonIpopt_Exception_Thrown` (reported as an ordinary solver
failure), and fatrop treats the failed evaluation as a bad trial step and carries on to a different,
"solved" result. So around each solver call `deferred()` replaces the handler: the first Ctrl-C only
sets a flag (`requested()`). The IPOPT iteration callback reads the flag and asks IPOPT to stop
after the current iteration. Fatrop has no callback: it runs in a forked child process that the
waiting parent kills when the flag is set (`quadopt.ocp.fatrop_run`); fatrop exposes no iterate
mid-solve, so the result is then the start guess, marked `INTERRUPTED_GUESS_STATUS`. The solver
code otherwise marks the result with `INTERRUPTED_STATUS`, builds the Solution at the last iterate
and raises `SolveInterrupted` (a KeyboardInterrupt carrying it). A second Ctrl-C within the block
raises KeyboardInterrupt at once, as Python would; inside an in-process fatrop solve (no fork: see
fatrop_run), where a raised KeyboardInterrupt would only fail one evaluation, it ends the process
with exit code 130 (`second="exit"`; nothing is written then).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import contextmanager

INTERRUPTED_STATUS = "Interrupted_By_User"  # the point is the solver's last iterate
INTERRUPTED_GUESS_STATUS = "Interrupted_By_User_Start_Guess"  # no iterate was available: the start guess
INTERRUPTED_STATUSES = (INTERRUPTED_STATUS, INTERRUPTED_GUESS_STATUS)


class SolveInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a solve. `solution`: the Solution at the solver's last iterate (status
    `INTERRUPTED_STATUS`, not a success), at its start guess when the solver exposed no iterate
    (`INTERRUPTED_GUESS_STATUS`), or None when there is nothing to save."""

    def __init__(self, solution=None):
        super().__init__("interrupted")
        self.solution = solution


_state = {"depth": 0, "requested": False}


def requested() -> bool:
    """True once Ctrl-C was pressed inside the current `deferred()` block."""
    return _state["requested"]


@contextmanager
def deferred(notice: str = "interrupt: stopping after the current iteration (Ctrl-C again to abort at once)",
             second: str = "raise"):
    """Within the block the first SIGINT sets `requested()` and prints `notice` to stderr instead of
    raising; the next one raises KeyboardInterrupt (`second="raise"`) or ends the process at once
    with exit code 130 (`second="exit"`). Nested blocks share the outer one's flag. Outside
    the main thread (signal handlers cannot be set there) the block changes nothing. The caller reads
    `requested()` inside the block and decides what to raise."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    outer = _state["depth"] > 0
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        if _state["requested"]:
            if second == "exit":
                print("interrupted again: exiting now, nothing saved", file=sys.stderr, flush=True)
                os._exit(130)
            raise KeyboardInterrupt
        _state["requested"] = True
        print(notice, file=sys.stderr, flush=True)

    if not outer:
        _state["requested"] = False
    _state["depth"] += 1
    signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        _state["depth"] -= 1
        signal.signal(signal.SIGINT, previous)


def mark(stats: dict) -> dict:
    """Call at the end of a `deferred()` block: the solver stats with `return_status` replaced by
    `INTERRUPTED_STATUS` if Ctrl-C was pressed during the block (the solver's own status, e.g.
    `User_Requested_Stop`, kept as `solver_return_status`)."""
    if requested():
        stats = {**stats, "solver_return_status": stats.get("return_status"), "return_status": INTERRUPTED_STATUS}
    return stats


def raise_if_interrupted(solution):
    """`solution` unchanged, or SolveInterrupted(solution) if its status is one of `INTERRUPTED_STATUSES`."""
    if getattr(solution, "return_status", None) in INTERRUPTED_STATUSES:
        raise SolveInterrupted(solution)
    return solution
