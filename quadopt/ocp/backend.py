"""What every solver backend returns: `RawResult`, the solver's point and statistics before any
check (`quadopt.ocp.result.make_solution` turns it into the `Solution`).

A backend (`quadopt.ocp.ipopt.IpoptBackend`, `quadopt.ocp.fatrop.FatropBackend`) is built from a
`Transcription` and has `run(w0) -> RawResult`, `name`, `lbg`, `ubg`; `w` is always the
transcription's decision vector, whatever order the solver works in.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RawResult:
    """A solver's last iterate `w` (the transcription's decision vector), objective `f`, its own
    status and success flag, iterations, `solve_time_s` (s, wall time of the solver call), history and
    `fallback`."""
    w: np.ndarray  # the transcription's decision vector at the solver's last iterate
    f: float  # objective
    status: str  # the solver's own return status
    success: bool  # the solver reports success (solved or acceptable)
    iterations: int
    solve_time_s: float  # wall time of the solver call
    solver: str
    history: dict = field(default_factory=dict)  # per-iteration obj, inf_pr, inf_du, mu (IPOPT)
    # set when this result replaces a failed solve (the default's fallback to IPOPT, or fatrop's retry
    # after a stall): {"from": solver, "status", "iterations", "solve_time_s" (s) of the failed solve}
    fallback: dict | None = None


def failed_attempt(solver: str, status: str, iterations: int, solve_time_s: float, **extra) -> dict:
    """The `fallback` entry of a result that replaces a failed solve: the failed solver, its status,
    iterations and wall time (s), and `extra` (e.g. the options of the retry)."""
    return {"from": solver, "status": status, "iterations": iterations, "solve_time_s": solve_time_s, **extra}
