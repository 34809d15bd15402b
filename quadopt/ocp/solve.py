"""The entry point: `build_problem(spec_or_name, ...) -> Problem`, `solve(...) -> Solution`.

A `Problem` is a model, a `Transcription` on a time grid (`quadopt.ocp.grid`: uniform for ordinary
problems, segmented for waypoint flights, whose grid and guess come from `quadopt.ocp.waypoints`)
and a backend below it (`quadopt.ocp.ipopt.IpoptBackend`, `quadopt.ocp.fatrop.FatropBackend`, each
`run(w0) -> RawResult`); `Problem.solve` turns the raw result into the `Solution` with the one
function that does it for every problem family (`quadopt.ocp.result.make_solution`). Nothing in
the package imports this module; it imports everything it assembles (the waypoint strategy,
`quadopt.ocp.strategy`, changes grids through `Problem.on_grid` and `Problem.with_intervals`).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from .. import interrupt, limits
from ..dynamics import build_model
from ..errors import ProblemError
from ..vehicle import load_vehicle
from . import constraints, guess, objectives, waypoints
from .acceptance import MISSED_STATUS, RESIM_FAILED_STATUS, RESIM_SUBSTEPS
from .backend import failed_attempt
from .fatrop import FatropBackend
from .grid import UniformGrid
from .ipopt import IPOPT_OPTIONS, WAYPOINT_OVERRIDES, IpoptBackend
from .result import make_solution
from .solution import Solution
from .spec import ProblemSpec, load_problem
from .transcription import Transcription

SOLVERS = ("auto", "ipopt", "fatrop")
# The default, chosen from `quadopt bench solvers` (every shipped problem with both solvers: the
# README's table): fatrop on uniform grids, where it is faster at the same optimum (the hop: over 10x
# the plain-Opti baseline, IPOPT about 6x); IPOPT on waypoint flights (segmented grids), where fatrop
# needs more iterations and a per-problem library whose compile alone would break the cold circuit's
# 20 s. A problem fatrop cannot take (coupled rows, extra variables) goes to IPOPT, and so does one
# built without compiled code (`compiled=False`: fatrop's fallback is its expanded SX NLP, slower than
# IPOPT in the VM); a fatrop failure (a stall included: `quadopt.ocp.fatrop_run`) is solved again by
# IPOPT from the same guess, with a notice on stderr and a `fallback` entry in the result.
DEFAULT_SOLVER = "auto"
REFINE_FACTOR = 2  # each refinement round splits every interval in two
REFINE_ROUNDS = 3  # default limit of `solve_refined`
REFINABLE = (RESIM_FAILED_STATUS, MISSED_STATUS)  # failures a finer grid can mend

# Peak memory per shooting interval, checked before building (quadopt.limits), rounded up from the
# hop: at N = 90 000 it had passed 2.66 GB (30 kB per interval) before its NLP functions were built;
# at N = 10^6 it peaked at 17.5 GB. Larger models and fatrop's stage-wise copy need more.
BYTES_PER_INTERVAL = 50_000
# A fixed cap as well: N = 10^6 ran 4 minutes without a line of output, N = 90 000 took 136 s to
# build; the circuit at N = 1200 already takes 32 s of IPOPT.
MAX_INTERVALS = 20_000


class Problem:
    """A built problem: model, transcription and backend, reusable for repeated solves. `plan` is
    the waypoint plan (point-mass flight, segmented grid, guess) of a waypoint flight, else None.
    `build_time` (s)."""

    def __init__(self, spec: ProblemSpec, model, tr: Transcription, backend, build_time: float, plan=None,
                 options: dict | None = None):
        self.spec, self.model, self.tr, self.backend, self.plan = spec, model, tr, backend, plan
        self.options = options or {}  # how the backend was built (solver, progress, its options)
        self.solver_name = backend.name
        self.build_time = build_time
        self.terms = tr.objective_terms_function()
        self._fallback = None  # the IPOPT backend a failed default-solver fatrop solve falls back to

    @property
    def solver(self):
        """The casadi nlpsol of the backend (its stats() after a solve)."""
        return self.backend.solver

    @property
    def point_mass(self):
        """The point-mass flight (`quadopt.ocp.pointmass.PointMassResult`: NED positions in m, times
        in s) that planned a waypoint flight's grid and guess, else None."""
        return self.plan.point_mass if self.plan is not None else None

    @property
    def segment_nodes(self):
        """Intervals per waypoint segment (integers) of a waypoint flight, else None."""
        return self.plan.segment_nodes if self.plan is not None else None

    def solve(self, w0=None) -> Solution:
        """Solve from w0 (a transcription vector; default the problem's initial guess): a Solution with
        times in s, states (NED position, body velocity, attitude, body rates) and inputs in SI. With the
        default solver ("auto"), a fatrop failure is solved again by IPOPT from the same w0, and
        stderr says so (the Solution's `solver` is then "ipopt")."""
        w0 = self.tr.w0 if w0 is None else w0
        raw = self.backend.run(w0)
        if self.options.get("solver") == "auto" and self.backend.name == "fatrop" and not raw.success \
                and raw.status not in interrupt.INTERRUPTED_STATUSES:
            print(f"quadopt: fatrop did not solve {self.spec.name} ({raw.status}, {raw.solve_time_s:.2f} s); "
                  f"solving it again with ipopt from the same guess (the default solver falls back; "
                  f"--solver fatrop keeps fatrop's result)", file=sys.stderr, flush=True)
            if self._fallback is None:
                self._fallback = _ipopt_backend(self.tr, self.spec, self.options)
            first = raw
            raw = self._fallback.run(w0)
            raw.fallback = failed_attempt(first.solver, first.status, first.iterations, first.solve_time_s)
            raw.solve_time_s += first.solve_time_s  # the caller waited for both
        return make_solution(self, raw)

    def on_grid(self, grid) -> "Problem":
        """This problem on another time grid (`problem_on_grid`), its interval lengths (s) the grid's."""
        return problem_on_grid(self, grid)

    def with_intervals(self, N: int) -> "Problem":
        """This problem built anew with N intervals, same solver and options, same total-time bounds
        (s); a waypoint problem gets its own plan (point mass, allocation, guess). Not cached."""
        o = self.options
        return build_problem(self.spec, intervals=N, solver=o["solver"], progress=o["progress"],
                             ipopt_options=o["ipopt_options"], fatrop_options=o["fatrop_options"],
                             compiled=self.tr.compiled, cache=False)


_PROBLEM_CACHE: dict = {}
_OPTIMUM_CACHE: dict = {}


def build_problem(spec: ProblemSpec | str, *, intervals: int | None = None, vehicle: str | None = None,
                  solver: str = DEFAULT_SOLVER, progress: bool = False, ipopt_options: dict | None = None,
                  fatrop_options: dict | None = None, compiled: bool = True, cache: bool = True) -> Problem:
    """Model + transcription + backend for a spec (a ProblemSpec, a problem name or a file).
    `solver`: "auto" (the default: fatrop on a uniform grid, IPOPT for waypoint flights and for
    problems fatrop cannot take, see `DEFAULT_SOLVER`), "ipopt" or "fatrop". Problems that do not
    fit fatrop's stage structure raise ProblemError with `solver="fatrop"`.
    `progress`: print a progress line to stderr once a solve takes over 2 s."""
    if not isinstance(spec, ProblemSpec):
        spec = load_problem(spec)
    if solver not in SOLVERS:
        raise ProblemError(f"{spec.path}: --solver: expected one of {', '.join(SOLVERS)}, got '{solver}'")
    changes = {}
    if intervals is not None:
        if intervals < 2:
            raise ProblemError(f"--intervals: expected an integer >= 2, got {intervals}")
        changes["intervals"] = int(intervals)
    if vehicle is not None:
        changes["vehicle"] = str(vehicle)
    if changes:
        spec = spec.with_changes(**changes)
    what = (f"--intervals {spec.intervals}" if intervals is not None else
            f"{spec.path}: key 'grid.intervals' = {spec.intervals}")
    if spec.intervals > MAX_INTERVALS:
        raise ProblemError(f"{what}: more than the limit of {MAX_INTERVALS} intervals (it would need about "
                           f"{limits.fmt_bytes(spec.intervals * BYTES_PER_INTERVAL)} of memory)")
    limits.check_memory(what, spec.intervals * BYTES_PER_INTERVAL)
    key = (spec, solver, progress, tuple(sorted((ipopt_options or {}).items())),
           tuple(sorted((fatrop_options or {}).items())), compiled)
    if cache and key in _PROBLEM_CACHE:
        return _PROBLEM_CACHE[key]
    options = {"solver": solver, "progress": progress, "ipopt_options": ipopt_options,
               "fatrop_options": fatrop_options}
    prob = _assemble(spec, compiled, None, options)
    if cache:
        _PROBLEM_CACHE[key] = prob
    return prob


def _assemble(spec: ProblemSpec, compiled: bool, grid, options: dict) -> Problem:
    t0 = time.perf_counter()
    model, tr, plan = transcribe(spec, compiled, grid)
    solver = options["solver"]
    if solver == "auto":  # fatrop in the VM (no compiled code) is its expanded SX NLP: slower than IPOPT's
        solver = "ipopt" if tr.grid.segmented or not compiled else "fatrop"
    backend = None
    if solver == "fatrop":
        try:
            backend = FatropBackend(tr, spec, options["fatrop_options"], options["progress"])
        except ProblemError:
            if options["solver"] != "auto":
                raise
    if backend is None:  # ipopt, or the default on a problem fatrop cannot take
        backend = _ipopt_backend(tr, spec, options)
    build_time = time.perf_counter() - t0 - (plan.point_mass_time_s if plan is not None else 0.0)
    return Problem(spec, model, tr, backend, build_time, plan, options)


def _ipopt_backend(tr: Transcription, spec: ProblemSpec, options: dict) -> IpoptBackend:
    ipopt = {**(WAYPOINT_OVERRIDES if tr.grid.segmented else {}), **(options["ipopt_options"] or {})}
    return IpoptBackend(tr, spec.name, ipopt, options["progress"])


def transcribe(spec: ProblemSpec, compiled: bool = True, grid=None):
    """(model, Transcription, waypoint plan or None) of a spec: the grid (uniform, or the waypoint
    plan's segmented one), bounds, every builder, the objectives and the guess. A given `grid`
    replaces that choice (and with it the plan: the guess is then the straight-line one). The
    variables are in the model's SI units (NED position, body velocity), interval lengths in s."""
    veh = load_vehicle(spec.vehicle)
    constraints.check_rest_to_rest(veh, spec)  # before anything is compiled
    model = build_model(veh, spec.attitude, spec.inputs)
    plan = None
    if grid is None:
        T_fixed = None
        if not spec.free_time:
            T_fixed = spec.time_fixed_s if spec.time_fixed_s is not None else _fixed_from(spec, compiled)
        if spec.waypoints:  # a segmented grid, one free duration per waypoint segment
            plan = waypoints.plan_flight(spec, model, T_fixed)
            grid = plan.grid
        else:
            grid = UniformGrid(spec.intervals, T_fixed, spec.time_min_s, spec.time_max_s, spec.time_guess_s)
    tr = Transcription(model, grid, spec.integrator, spec.substeps, compiled, compile_rest=not grid.segmented)
    for builder in constraints.BUILDERS:
        builder(tr, spec)
    objectives.add_objectives(tr, spec)
    if plan is not None:
        tr.w0 = tr.pack(*plan.guess)
    else:
        guess.initial_guess(tr, spec)
    return model, tr, plan


def build_transcription(spec: ProblemSpec, compiled: bool = True) -> tuple:
    """(model, Transcription) of a spec, its variables in the model's SI units (NED position, body
    velocity, attitude, body rates; interval lengths in s); no solver."""
    model, tr, _ = transcribe(spec, compiled)
    return model, tr


def _fixed_from(spec: ProblemSpec, compiled: bool) -> float:
    other_name, factor = spec.time_fixed_from
    other = load_problem(other_name).with_changes(vehicle=spec.vehicle, intervals=spec.intervals)
    if not other.free_time:
        raise ProblemError(f"{spec.path}: key 'time.fixed_from.problem': expected a free-time problem "
                           f"('{other_name}' has a fixed time)")
    if other not in _OPTIMUM_CACHE:
        sol = build_problem(other, compiled=compiled).solve()
        if not sol.success:
            raise ProblemError(f"{spec.path}: key 'time.fixed_from': the reference problem '{other_name}' "
                               f"did not solve ({sol.return_status})")
        _OPTIMUM_CACHE[other] = sol.final_time_s
    return factor * _OPTIMUM_CACHE[other]


def solve(spec: ProblemSpec | str, **kwargs) -> Solution:
    """Build (or reuse) the problem and solve it from its default initial guess: a Solution, times in
    s, positions in m (NED), body velocities in m/s, attitude in rad (or a quaternion), rates in rad/s."""
    return build_problem(spec, **kwargs).solve()


def problem_on_grid(prob: Problem, grid) -> Problem:
    """The same problem (spec, solver, options) on another time grid (`quadopt.ocp.grid`: interval
    lengths (s)), N = grid.N; its guess is the straight-line one: warm-start it (`refined_problem`,
    `quadopt.ocp.strategy`)."""
    return _assemble(prob.spec.with_changes(intervals=grid.N), prob.tr.compiled, grid, prob.options)


# ---- refinement ---------------------------------------------------------------------------------
def refined_problem(prob: Problem, sol: Solution, factor: int = REFINE_FACTOR) -> tuple:
    """(the problem on a grid `factor` times finer, its warm start from `sol`). Every interval is
    split in `factor` (segment j keeps its segment, so its waypoint its node); the states at the new
    nodes are taken from `sol`'s re-simulation restarted at every node (states the dynamics reach
    under the same inputs), the inputs repeated, the interval lengths (s) divided."""
    if RESIM_SUBSTEPS % factor:
        raise ValueError(f"the refinement factor must divide {RESIM_SUBSTEPS}")
    new = problem_on_grid(prob, prob.tr.grid.refined(factor))
    N, M = len(sol.U), RESIM_SUBSTEPS
    path = np.asarray(sol.resim_X)[:N * (M + 1)].reshape(N, M + 1, -1)
    X = np.vstack([path[:, 0:M:M // factor].reshape(N * factor, -1), sol.X[-1:]])
    U = np.repeat(sol.U, factor, axis=0)
    h = np.repeat(np.diff(sol.t) / factor, factor)
    return new, new.tr.pack(X, U, h)


def solve_refined(prob: Problem, rounds: int = REFINE_ROUNDS, report=None) -> Solution:
    """Solve; while the acceptance check fails (`REFINABLE`: a per-interval re-simulation error above
    RESIM_TOL_M (m), or a missed waypoint), re-solve on a grid `REFINE_FACTOR` times finer
    warm-started from the interpolated solution, at most `rounds` times. `report(round, problem,
    solution)` is called after every solve (round 0 is the first). The last solution is returned,
    solved or not."""
    sol = prob.solve()
    if report is not None:
        report(0, prob, sol)
    for r in range(1, rounds + 1):
        if sol.success or sol.return_status not in REFINABLE:
            break
        prob, w0 = refined_problem(prob, sol)
        sol = prob.solve(w0)
        if report is not None:
            report(r, prob, sol)
    return sol
