"""Build and solve a problem: `solve(spec_or_name, ...) -> Solution`.

IPOPT settings, chosen on purpose (`IPOPT_OPTIONS`):

- `hessian_approximation = exact`: the exact Hessian of the Lagrangian comes cheaply from the
  compiled per-interval Hessian (see transcription.py); L-BFGS needs many more iterations here.
- `linear_solver = mumps`: the casadi wheel has MUMPS and SPRAL (no HSL); on the hop, SPRAL took
  8x longer per solve at the same iteration count.
- `mu_strategy = monotone` (IPOPT's default, Fiacco-McCormick): on the hop it needs 45 iterations
  against 60 for `adaptive`; `adaptive` is offered for hard problems via `ipopt_options`
  (DESIGN §5 saw it rescue N = 800 waypoint flights).
- `tol = 1e-8`, `constr_viol_tol = 1e-8`: dynamics residuals of 1e-8 m are far below the 1 cm
  re-simulation check; `acceptable_*` keep their defaults, and an "acceptable" exit counts as solved.
- `max_iter = 3000`; `print_level = 0`, `sb = yes`: quadopt prints its own progress line.
- `min_refinement_steps = 0` (default 1): no iterative refinement of a MUMPS solve whose residual is
  already small (IPOPT still refines, up to `max_refinement_steps`, when it is not). Measured: the
  same iterates and optima on every shipped problem, about 10 % less time on the hop (one backsolve
  per iteration saved), 288 -> 255 iterations on the flip.

Measured and *not* adopted (hop, N = 100, 39 iterations, default guess; see bench_ocp.py):
`mu_init = 0.01` gives 33 iterations on the hop but 36 / 351 / 245 instead of 30 / 288 / 140 on climb /
flip / recover (a per-problem tuning, not a setting); `mu_strategy adaptive` 34; MUMPS orderings,
`mumps_scaling`, `mumps_permuting_scaling`, `mumps_pivtol` no measurable change; `neg_curv_test_tol`
(inertia-free) 84; `constr_mult_init_max = 0` 43; `bound_relax_factor = 0`,
`fixed_variable_treatment` no change. A coarse-grid (N = 25) solve interpolated to N = 100, with its
multipliers, mu_init 1e-6..1e-4 and `warm_start_init_point`: the fine solve still needs 20-24
iterations, so coarse + fine is slower than the cold solve. A kinematically consistent (smoothstep,
attitude from the thrust direction) guess: 42 iterations. So the time left is MUMPS (about 47
factorizations of the 2,789-row KKT system, ~1 ms each) and the compiled Hessian/Jacobian
(0.6 / 0.3 ms per evaluation, compute-bound: -O2/-O3 no faster than -O1).

Why IPOPT stops near 7x the plain-Opti baseline on the hop (`quadopt bench hop` prints the bound):
IPOPT's own time, the solve minus every NLP function evaluation, is about 0.10 s, so even free
functions would give only about 8x. Of it, MUMPS takes about 1.35 ms per numerical factorization,
and there are 59 factorizations in 39 iterations: 19 are inertia-correction retries on the
indefinite Lagrangian Hessian. Measured and not adopted: starting from the converged optimum itself
(primal only, mu_init 1e-4) still needs 29 iterations; variable/constraint scaling of positions,
velocities and rates 35-48 iterations; `mu_oracle quality-function` 34 iterations, same time;
SPRAL tuned (no scaling, nemin, one OpenMP thread, orderings) 3-9x slower than MUMPS; OpenBLAS /
OpenMP thread counts no change; a threaded map of the per-interval derivatives slower. casadi's own
sparse LDL factorizes the same KKT matrix in 0.43 ms, but IPOPT can only use MUMPS, SPRAL or HSL,
and the wheel has no HSL (DESIGN §5).

`solver="fatrop"` (`quadopt.ocp.fatrop`) solves the same transcription re-ordered stage-wise.
"""

from __future__ import annotations

import math
import sys
import time

import casadi as ca
import numpy as np

from ..dynamics import build_model
from ..errors import ProblemError
from ..vehicle import load_vehicle
from ..naming import c_identifier
from . import constraints, guess, objectives
from .solution import Solution, max_position_error, resimulate, RESIM_SUBSTEPS
from .spec import ProblemSpec, load_problem
from .transcription import Transcription

IPOPT_OPTIONS = {
    "hessian_approximation": "exact",
    "linear_solver": "mumps",
    "mu_strategy": "monotone",
    "tol": 1e-8,
    "constr_viol_tol": 1e-8,
    "max_iter": 3000,
    "print_level": 0,
    "sb": "yes",
    "min_refinement_steps": 0,
}
SOLVED_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
SOLVERS = ("ipopt", "fatrop")
PROGRESS_AFTER_S = 2.0


class _Progress(ca.Callback):
    """IPOPT iteration callback: prints `iter objective infeasibility` once a solve is long."""

    def __init__(self, n_w, n_g, lbg, ubg, stream=sys.stderr, after_s=PROGRESS_AFTER_S):
        ca.Callback.__init__(self)
        self.n_w, self.n_g, self.lbg, self.ubg = n_w, n_g, lbg, ubg
        self.stream, self.after_s = stream, after_s
        self.iter, self.t0, self.last_print = 0, time.perf_counter(), 0.0
        self.construct("quadopt_progress", {})

    def reset(self):
        self.iter, self.t0, self.last_print = 0, time.perf_counter(), 0.0

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.n_w)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.n_g)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        now = time.perf_counter() - self.t0
        if now >= self.after_s and now - self.last_print >= 0.5:
            g = np.asarray(arg[ca.nlpsol_out().index("g")]).ravel()
            inf = float(np.max(np.concatenate([[0.0], self.lbg - g, g - self.ubg])))
            f = float(arg[ca.nlpsol_out().index("f")])
            print(f"  iter {self.iter:5d}  objective {f: .6e}  infeasibility {inf:.2e}  ({now:.1f} s)",
                  file=self.stream, flush=True)
            self.last_print = now
        self.iter += 1
        return [0]


class Problem:
    """A built problem: model, transcription and IPOPT solver, reusable for repeated solves."""

    def __init__(self, spec: ProblemSpec, model, tr: Transcription, solver: str, progress: bool,
                 ipopt_options: dict | None, build_time: float):
        self.spec, self.model, self.tr = spec, model, tr
        self.solver_name = solver
        parts = tr.nlp_functions()
        self.lbg, self.ubg = tr.bounds_g()
        opts = {"grad_f": parts["grad_f"], "jac_g": parts["jac_g"], "hess_lag": parts["hess_lag"],
                "print_time": False, "error_on_fail": False}
        opts.update({f"ipopt.{k}": v for k, v in {**IPOPT_OPTIONS, **(ipopt_options or {})}.items()})
        self.progress = None
        if progress:
            self.progress = _Progress(tr.layout.n_w, len(self.lbg), self.lbg, self.ubg)
            opts["iteration_callback"] = self.progress
        t0 = time.perf_counter()
        self.solver = ca.nlpsol(c_identifier(f"ocp_{spec.name}"), solver, parts["nlp"], opts)
        self.build_time = build_time + time.perf_counter() - t0
        self.terms = tr.objective_terms_function()

    def solve(self, w0=None) -> Solution:
        tr, model, spec = self.tr, self.model, self.spec
        if self.progress is not None:
            self.progress.reset()
        t0 = time.perf_counter()
        r = self.solver(x0=tr.w0 if w0 is None else w0, lbx=tr.lbw, ubx=tr.ubw, lbg=self.lbg, ubg=self.ubg)
        solve_time = time.perf_counter() - t0
        stats = self.solver.stats()
        w = np.asarray(r["x"]).ravel()
        return make_solution(self, w, float(r["f"]), stats, solve_time)


def make_solution(prob: "Problem", w, f, stats, solve_time) -> Solution:
    tr, model, spec = prob.tr, prob.model, prob.spec
    X, U, T = tr.layout.unpack(w)
    T = float(T) if T is not None else float(tr.T)
    N = tr.N
    h = T / N
    terms_out = prob.terms(w)
    terms_out = terms_out if isinstance(terms_out, (list, tuple)) else [terms_out]
    terms = {o[0]: float(v) for o, v in zip(tr.objectives, terms_out)}
    thrust = np.array(model.rotor_thrust.map(N)(U)).T
    t_fine, X_fine = resimulate(model, X[:, 0], U.T, h)
    it = stats.get("iterations", {})
    history = {k: list(it.get(k, [])) for k in ("obj", "inf_pr", "inf_du", "mu")}
    status = stats.get("return_status", "unknown")
    return Solution(
        problem=spec.name, model_file=str(model.vehicle.path), attitude=model.attitude,
        state_names=tuple(model.state_names), input_names=tuple(model.input_names),
        t=np.linspace(0.0, T, N + 1), X=X.T.copy(), U=U.T.copy(), rotor_thrust_N=thrust,
        u_lb=model.u_lb, u_ub=model.u_ub,
        thrust_limits_N=(model.vehicle.thrust_min_N, model.vehicle.thrust_max_N),
        objective=f, objective_terms=terms, energy_J=objectives.energy_J(model, U.T, h),
        success=status in SOLVED_STATUSES, return_status=status,
        iterations=int(stats.get("iter_count", 0)), solve_time_s=solve_time, build_time_s=prob.build_time,
        history=history, solver=prob.solver_name, resim_t=t_fine, resim_X=X_fine,
        max_resimulation_error_m=max_position_error(X.T, X_fine, RESIM_SUBSTEPS),
        waypoints=spec.waypoints, obstacles=spec.obstacles)


_PROBLEM_CACHE: dict = {}
_OPTIMUM_CACHE: dict = {}


def build_problem(spec: ProblemSpec | str, *, intervals: int | None = None, vehicle: str | None = None,
                  solver: str = "ipopt", progress: bool = False, ipopt_options: dict | None = None,
                  fatrop_options: dict | None = None, compiled: bool = True, cache: bool = True) -> Problem:
    """Model + transcription + solver for a spec (a ProblemSpec, a problem name or a file).

    `solver="fatrop"` gives a `quadopt.ocp.fatrop.FatropProblem` (same interface; no progress line),
    or for waypoint problems a fatrop `WaypointFlight`; problems that do not fit fatrop's stage
    structure raise ProblemError."""
    if not isinstance(spec, ProblemSpec):
        spec = load_problem(spec)
    if solver not in SOLVERS:
        raise ProblemError(f"unknown solver '{solver}'; valid: {', '.join(SOLVERS)}")
    changes = {}
    if intervals is not None:
        if intervals < 2:
            raise ProblemError(f"--intervals: expected an integer >= 2, got {intervals}")
        changes["intervals"] = int(intervals)
    if vehicle is not None:
        changes["vehicle"] = str(vehicle)
    if changes:
        spec = spec.with_changes(**changes)
    if spec.waypoints:  # fixed node per waypoint, free segment times: quadopt.ocp.waypoints
        from .waypoints import build_waypoint_problem
        return build_waypoint_problem(spec, solver=solver, progress=progress, ipopt_options=ipopt_options,
                                      compiled=compiled, fatrop_options=fatrop_options)
    key = (spec, solver, progress, tuple(sorted((ipopt_options or {}).items())),
           tuple(sorted((fatrop_options or {}).items())), compiled)
    if cache and key in _PROBLEM_CACHE:
        return _PROBLEM_CACHE[key]
    t0 = time.perf_counter()
    model, tr = build_transcription(spec, compiled)
    if solver == "fatrop":
        from .fatrop import FatropProblem
        prob = FatropProblem(spec, model, tr, fatrop_options, time.perf_counter() - t0)
    else:
        prob = Problem(spec, model, tr, solver, progress, ipopt_options, time.perf_counter() - t0)
    if cache:
        _PROBLEM_CACHE[key] = prob
    return prob


def build_transcription(spec: ProblemSpec, compiled: bool = True) -> tuple:
    """(model, Transcription) of a spec: bounds, every builder, the objectives and the guess; no solver."""
    veh = load_vehicle(spec.vehicle)
    constraints.check_rest_to_rest(veh, spec)  # before anything is compiled
    model = build_model(veh, spec.model, spec.inputs)
    T_fixed = None
    if not spec.free_time:
        T_fixed = spec.time_fixed_s if spec.time_fixed_s is not None else _fixed_from(spec, compiled)
    tr = Transcription(model, spec.intervals, spec.integrator, spec.substeps, spec.free_time, T_fixed, compiled)
    if spec.free_time:
        tr.lbw[tr.layout.T], tr.ubw[tr.layout.T] = spec.time_min_s, spec.time_max_s
    for builder in constraints.BUILDERS:
        builder(tr, spec)
    objectives.add_objectives(tr, spec)
    guess.initial_guess(tr, spec)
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
