"""How a waypoint flight is solved: stages from the point-mass start to the final grid.

`solve_flight(problem)` runs, and reports, these stages (each a `Stage`, listed in the Solution's
`stages` and in summary.json):

1. **point mass**: the plan's point-mass flight gives the node allocation and the guess
   (`quadopt.ocp.waypoints`), already done when the problem was built;
2. **first solve** on that grid, watched for wandering (`quadopt.ocp.wandering`); with `starts` > 1
   also from other guesses on the same grid (`START_YAWS_DEG`: the guess's heading turned, or a
   free start yaw started level at those headings); the best accepted one is kept;
3. **continuation**, only when the first solve failed (wandered, or did not converge): the same
   problem at N/4, then N/2, then N, each grid allocated from the previous solve's segment
   durations and warm-started from it (`quadopt.ocp.warmstart`); a coarse flight whose NLP
   converged but which failed the acceptance check is still the next grid's warm start;
4. **re-allocation** (`reallocate` rounds at most): the N intervals re-allocated to the segments in
   proportion to their solved durations (what the point mass only guessed), warm-started from the
   interpolated solution and re-solved, until the objective changes by less than `SETTLED` (0.01 %)
   or the allocation no longer changes. A round that fails or is worse is reported and dropped.

The best solution that passes the acceptance check is returned (else the last failure), so a
stage can only improve it. Measured: see `quadopt bench race` (`quadopt.bench_waypoints`).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .acceptance import MISSED_STATUS, RESIM_FAILED_STATUS
from .grid import SegmentedGrid
from .pointmass import MIN_PER_SEGMENT, allocate_nodes
from .wandering import WANDERING_STATUS, watch_for
from .warmstart import onto_grid, segment_durations
from .waypoints import H_MIN_S, MIN_INTERVALS_PER_SEGMENT, guess_at_yaw, initial_yaw

SETTLED = 1e-4  # relative objective change below which re-allocation stops (0.01 %)
# Default: no re-allocation. Measured at N = 300 (load ~8 on 2 cores): circuit first solve 77
# iterations, lap 4.2227 s; one re-allocation 24 more iterations and +58 % time for -0.0135 % in
# the final time, the lap unchanged; race 69 iterations, then 30 more (+95 % time) for -0.020 %.
# The point-mass allocation is already within 0.03 % of the settled one; `--reallocate R` asks for it.
REALLOCATE_ROUNDS = 0
# Guess headings tried with starts > 1 (deg, relative to the initial yaw; at most these 4). Measured
# on the circuit, N = 300 (`quadopt solve circuit --starts 4`): final times 8.7612 / 8.7591 /
# 8.7685 / 8.7562 s (laps 4.2227 / 4.2217 / 4.2226 / 4.2211 s), 15.6 s CPU against 5.2 s for one;
# race, N = 300: 12.1303 / 12.1253 / 12.1339 / 12.1262 s. Measured and not used: a start from the
# point mass re-solved through its passing points mirrored inside their tolerance balls (w - d for
# a pass at w + d; every |d| was 0.28 m, the planning tolerance): circuit 8.7578 s (-0.040 %, 129
# iterations against 74), race 12.1364 s (+0.051 %); through the ball centres: circuit stopped
# as wandering at iteration 66 (infeasibility 1.6e5), race 12.1308 s (+0.004 %). The +90 deg
# heading does better as a second start on average (circuit -0.024 %, race -0.041 %), and no
# mirrored start beats the best of the four headings (circuit 8.7562 s, race 12.1253 s).
START_YAWS_DEG = (0.0, 90.0, 180.0, -90.0)
CONTINUATION = (4, 2)  # coarse grids N/4, N/2, then N
# A coarse grid of the continuation is only a warm start: its NLP converged but its flight failed
# the acceptance check (RK4 too coarse for the re-simulation, or a pass missed between nodes) is
# still carried on to the next grid. Seen on race at N = 800 with one RK4 step per interval: the
# N = 200 stage converged (12.1460 s) but failed the re-simulation check, and the fallback stopped.
WARM_START_ONLY = (RESIM_FAILED_STATUS, MISSED_STATUS)


@dataclasses.dataclass
class Stage:
    """One stage of a waypoint solve: its name, intervals N, status, final time and last flying lap
    (s; no lap for the point mass), objective, iterations, wall time `time_s` (s) and a note."""

    name: str
    intervals: int
    status: str
    final_time_s: float
    lap_s: float | None
    objective: float
    iterations: int
    time_s: float  # wall time of the stage: building its problem (if any) and solving (s)
    note: str = ""

    def as_dict(self) -> dict:
        """The stage as a JSON-ready dict, times (s), as listed under `stages` in summary.json."""
        return dataclasses.asdict(self)

    def line(self) -> str:
        """One progress line: stage, N, status, final time and lap (s), iterations, wall time (s)."""
        lap = f", lap {self.lap_s:.4f} s" if self.lap_s is not None else ""
        return (f"stage {self.name}: N = {self.intervals}, {self.status}, final time {self.final_time_s:.4f} s"
                f"{lap}, {self.iterations} iterations, {self.time_s:.2f} s" + (f"; {self.note}" if self.note else ""))


def _stage(name, sol, seconds, note="") -> Stage:
    lap = float(sol.lap_times_s[-1]) if sol.lap_times_s else None
    return Stage(name, len(sol.U), sol.return_status if not sol.success else "solved", sol.final_time_s, lap,
                 float(sol.objective), int(sol.iterations), float(seconds), note)


def _solve_watched(prob, w0, watch: bool):
    """prob.solve(w0) with the wandering watch on the IPOPT callback; (Solution, reason or None)."""
    w = watch_for(prob) if watch else None
    progress = getattr(prob.backend, "progress", None)
    if w is not None:
        progress.watch = w
    try:
        sol = prob.solve(w0)
    finally:
        if w is not None:
            progress.watch = None
    reason = progress.stop_reason if w is not None else None
    if reason is not None:
        sol.return_status, sol.success = WANDERING_STATUS, False
    return sol, reason


def _better(a, b) -> bool:
    """Is solution a better than b (accepted beats failed; then the lower objective)?"""
    if b is None:
        return True
    if a.success != b.success:
        return a.success
    return a.objective < b.objective


def _reallocated(prob, sol, N: int):
    """(problem on a grid of N intervals allocated from sol's segment durations, its warm start)."""
    grid = prob.tr.grid
    D = segment_durations(sol, grid)
    nodes = allocate_nodes(D, N, MIN_INTERVALS_PER_SEGMENT)
    new_grid = SegmentedGrid(nodes, grid.T_min, grid.T_max, D_min=H_MIN_S * nodes, D_max=grid.T_max, guess=D)
    new = prob.on_grid(new_grid)
    return new, new.tr.pack(*onto_grid(sol, grid, new_grid, prob.model))


def solve_flight(prob, *, reallocate: int = REALLOCATE_ROUNDS, starts: int = 1, watch: bool = True,
                 report=None):
    """Solve a built waypoint Problem by the stages of the module docstring; the best accepted
    Solution (else the last one), with `stages` (a list of `Stage.as_dict()`, times in s) and
    `solve_time_s` the wall time of all stages (s). `report(stage)` is called after every stage
    (e.g. to print `stage.line()`)."""
    if prob.plan is None:
        raise ValueError("solve_flight needs a waypoint problem (built with its point-mass plan)")
    stages = []

    def done(stage):
        stages.append(stage)
        if report is not None:
            report(stage)

    pm = prob.plan.point_mass
    done(Stage("point mass", int(pm.segment_nodes.sum()), "solved" if pm.success else pm.status, pm.total_time,
               None, pm.total_time, pm.iterations, prob.plan.point_mass_time_s, "lower bound, guess and allocation"))
    best, best_prob = None, prob
    yaw0 = initial_yaw(prob.spec)
    for i in range(min(max(1, starts), len(START_YAWS_DEG))):
        t0 = time.perf_counter()
        if i == 0:
            w0, name = prob.tr.w0, "first solve"
        else:
            yaw = yaw0 + np.radians(START_YAWS_DEG[i])
            w0 = prob.tr.pack(*guess_at_yaw(prob.spec, prob.model, prob.plan, yaw))
            name = f"start {i + 1}: guess heading {np.degrees(yaw - yaw0):+.0f} deg"
        sol, reason = _solve_watched(prob, w0, watch)
        done(_stage(name, sol, time.perf_counter() - t0, reason or ""))
        if _better(sol, best):
            best = sol
    if not best.success:
        best, best_prob = _continuation(prob, best, watch, done)
    if best.success:
        for r in range(1, reallocate + 1):
            grid = best_prob.tr.grid
            nodes = allocate_nodes(segment_durations(best, grid), grid.N, MIN_INTERVALS_PER_SEGMENT)
            if np.array_equal(nodes, grid.segment_nodes):
                break
            t0 = time.perf_counter()
            new_prob, w0 = _reallocated(best_prob, best, grid.N)
            sol, reason = _solve_watched(new_prob, w0, watch)
            change = (sol.objective - best.objective) / abs(best.objective)
            note = reason or f"objective {100 * change:+.4f} %"
            kept = sol.success and sol.objective < best.objective
            done(_stage(f"re-allocation {r}", sol, time.perf_counter() - t0, note + ("" if kept else ", dropped")))
            if not kept:
                break
            best, best_prob = sol, new_prob
            if abs(change) < SETTLED:
                break
    best.stages = [s.as_dict() for s in stages]
    best.solve_time_s = float(sum(s.time_s for s in stages))
    return best


def _continuation(prob, failed, watch: bool, done):
    """N/4 -> N/2 -> N from the plan of the coarsest grid; (best Solution, its Problem)."""
    N, M = prob.tr.N, prob.tr.grid.n_vars
    least = M * max(MIN_INTERVALS_PER_SEGMENT, MIN_PER_SEGMENT)  # the coarse point mass allocates by distance
    sizes = [N // c for c in CONTINUATION if N // c >= least] + [N]
    if len(sizes) == 1:
        return failed, prob
    t0 = time.perf_counter()
    cur = prob.with_intervals(sizes[0])
    sol, reason = _solve_watched(cur, None, watch)
    done(_stage("continuation", sol, time.perf_counter() - t0, _note(reason, sol, "coarse grid from its own point mass")))
    for n in sizes[1:]:
        if not (sol.success or sol.return_status in WARM_START_ONLY):
            break
        t0 = time.perf_counter()
        cur, w0 = _reallocated(cur, sol, n)
        sol, reason = _solve_watched(cur, w0, watch)
        done(_stage("continuation", sol, time.perf_counter() - t0, _note(reason, sol, "allocated from the coarser solve")))
    if sol.success and len(sol.U) == N:
        return sol, cur
    return failed, prob


def _note(reason, sol, what: str) -> str:
    """A continuation stage's one-line note: the wandering reason, or what the grid came from (and,
    for a coarse flight that failed only its acceptance check, that it is used as a warm start)."""
    if reason:
        return reason
    return what + ("; failed its acceptance check, used as a warm start only" if sol.return_status in WARM_START_ONLY
                   else "")
