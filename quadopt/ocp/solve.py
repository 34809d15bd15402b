"""The entry point: `build_problem(spec_or_name, ...) -> Problem`, `solve(...) -> Solution`.

A `Problem` is a model, a `Transcription` on a time grid (`quadopt.ocp.grid`: uniform for ordinary
problems, segmented for waypoint flights, whose grid and guess come from `quadopt.ocp.waypoints`)
and a backend below it (`quadopt.ocp.ipopt.IpoptBackend`, `quadopt.ocp.fatrop.FatropBackend`, each
`run(w0) -> RawResult`); `Problem.solve` turns the raw result into the `Solution` with the one
function that does it for every problem family (`quadopt.ocp.result.make_solution`). Nothing in
the package imports this module; it imports everything it assembles.
"""

from __future__ import annotations

import time

from ..dynamics import build_model
from ..errors import ProblemError
from ..vehicle import load_vehicle
from . import constraints, guess, objectives, waypoints
from .fatrop import FatropBackend
from .grid import UniformGrid
from .ipopt import IPOPT_OPTIONS, WAYPOINT_OVERRIDES, IpoptBackend
from .result import make_solution
from .solution import Solution
from .spec import ProblemSpec, load_problem
from .transcription import Transcription

SOLVERS = ("ipopt", "fatrop")


class Problem:
    """A built problem: model, transcription and backend, reusable for repeated solves. `plan` is
    the waypoint plan (point-mass flight, segmented grid, guess) of a waypoint flight, else None."""

    def __init__(self, spec: ProblemSpec, model, tr: Transcription, backend, build_time: float, plan=None):
        self.spec, self.model, self.tr, self.backend, self.plan = spec, model, tr, backend, plan
        self.solver_name = backend.name
        self.build_time = build_time
        self.terms = tr.objective_terms_function()

    @property
    def solver(self):
        """The casadi nlpsol of the backend (its stats() after a solve)."""
        return self.backend.solver

    @property
    def point_mass(self):
        return self.plan.point_mass if self.plan is not None else None

    @property
    def segment_nodes(self):
        return self.plan.segment_nodes if self.plan is not None else None

    def solve(self, w0=None) -> Solution:
        """Solve from w0 (a transcription vector; default the problem's initial guess)."""
        return make_solution(self, self.backend.run(self.tr.w0 if w0 is None else w0))


_PROBLEM_CACHE: dict = {}
_OPTIMUM_CACHE: dict = {}


def build_problem(spec: ProblemSpec | str, *, intervals: int | None = None, vehicle: str | None = None,
                  solver: str = "ipopt", progress: bool = False, ipopt_options: dict | None = None,
                  fatrop_options: dict | None = None, compiled: bool = True, cache: bool = True) -> Problem:
    """Model + transcription + backend for a spec (a ProblemSpec, a problem name or a file).
    Problems that do not fit fatrop's stage structure raise ProblemError with `solver="fatrop"`
    (which has no progress line)."""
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
    key = (spec, solver, progress, tuple(sorted((ipopt_options or {}).items())),
           tuple(sorted((fatrop_options or {}).items())), compiled)
    if cache and key in _PROBLEM_CACHE:
        return _PROBLEM_CACHE[key]
    t0 = time.perf_counter()
    model, tr, plan = transcribe(spec, compiled)
    if solver == "fatrop":
        backend = FatropBackend(tr, spec, fatrop_options)
    else:
        options = {**(WAYPOINT_OVERRIDES if plan is not None else {}), **(ipopt_options or {})}
        backend = IpoptBackend(tr, spec.name, options, progress)
    build_time = time.perf_counter() - t0 - (plan.point_mass_time_s if plan is not None else 0.0)
    prob = Problem(spec, model, tr, backend, build_time, plan)
    if cache:
        _PROBLEM_CACHE[key] = prob
    return prob


def transcribe(spec: ProblemSpec, compiled: bool = True, grid=None):
    """(model, Transcription, waypoint plan or None) of a spec: the grid (uniform, or the waypoint
    plan's segmented one; `grid` replaces it), bounds, every builder, the objectives and the guess."""
    veh = load_vehicle(spec.vehicle)
    constraints.check_rest_to_rest(veh, spec)  # before anything is compiled
    model = build_model(veh, spec.model, spec.inputs)
    T_fixed = None
    if not spec.free_time:
        T_fixed = spec.time_fixed_s if spec.time_fixed_s is not None else _fixed_from(spec, compiled)
    plan = None
    if spec.waypoints:  # a segmented grid, one free duration per waypoint segment
        plan = waypoints.plan_flight(spec, model, T_fixed)
        grid = grid or plan.grid
    elif grid is None:
        grid = UniformGrid(spec.intervals, T_fixed, spec.time_min_s, spec.time_max_s, spec.time_guess_s)
    tr = Transcription(model, grid, spec.integrator, spec.substeps, compiled, compile_rest=not grid.segmented)
    for builder in constraints.BUILDERS:
        builder(tr, spec)
    objectives.add_objectives(tr, spec)
    if plan is not None and grid is plan.grid:
        tr.w0 = tr.pack(*plan.guess)
    else:
        guess.initial_guess(tr, spec)
    return model, tr, plan


def build_transcription(spec: ProblemSpec, compiled: bool = True) -> tuple:
    """(model, Transcription) of a spec; no solver."""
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
    """Build (or reuse) the problem and solve it from its default initial guess."""
    return build_problem(spec, **kwargs).solve()
