"""The IPOPT backend: `IpoptBackend(tr, ...)`, the transcription's NLP with its hand-built derivatives.

IPOPT settings, chosen on purpose (`IPOPT_OPTIONS`):

- `hessian_approximation = exact`: the exact Hessian of the Lagrangian comes cheaply from the
  compiled per-interval Hessian (see transcription.py); L-BFGS needs many more iterations here.
- `linear_solver = mumps`: the casadi wheel has MUMPS and SPRAL (no HSL); on the hop, SPRAL took
  8x longer per solve at the same iteration count.
- `mu_strategy = monotone` (IPOPT's default, Fiacco-McCormick): on the hop it needs 45 iterations
  against 60 for `adaptive`; waypoint flights use `adaptive` (`WAYPOINT_OVERRIDES`).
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
and the wheel has no HSL (measured here; README, Benchmarks).

Waypoint flights (`WAYPOINT_OVERRIDES`, the adaptive barrier). Measured on the circuit (iterations,
IPOPT s): adaptive N=300 68, 2.5 s; N=600 117, 8.8 s; N=1200 170, 32 s, all solved. monotone:
N=200 hit 3000 iterations (failed), N=300 103, 4.0 s, N=1200 2345 iterations, 399 s.
"""

from __future__ import annotations

import math
import sys
import time

import casadi as ca
import numpy as np

from .. import interrupt
from ..naming import c_identifier
from .backend import RawResult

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
WAYPOINT_OVERRIDES = {"mu_strategy": "adaptive"}
NO_ORACLE_DERIVATIVES = {"no_nlp_grad": True, "calc_f": False, "calc_g": False, "calc_lam_x": False,
                         "calc_lam_p": False}
SOLVED_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
PROGRESS_AFTER_S = 2.0


class _Progress(ca.Callback):
    """IPOPT iteration callback: prints `iter objective infeasibility` once a solve is long."""

    def __init__(self, n_w, n_g, lbg, ubg, stream=sys.stderr, after_s=PROGRESS_AFTER_S):
        ca.Callback.__init__(self)
        self.n_w, self.n_g, self.lbg, self.ubg = n_w, n_g, lbg, ubg
        self.stream, self.after_s = stream, after_s
        self.iter, self.t0, self.last_print = 0, time.perf_counter(), 0.0
        # watch(iteration, x, g) -> a one-line reason to stop, or None (quadopt.ocp.wandering)
        self.watch, self.stop_reason = None, None
        self.construct("quadopt_progress", {})

    def reset(self):
        self.iter, self.t0, self.last_print = 0, time.perf_counter(), 0.0
        self.stop_reason = None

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
        if self.watch is not None and self.stop_reason is None:
            names = ca.nlpsol_out()
            self.stop_reason = self.watch(self.iter, np.asarray(arg[names.index("x")]).ravel(),
                                          np.asarray(arg[names.index("g")]).ravel())
        self.iter += 1
        stop = interrupt.requested() or self.stop_reason is not None
        return [1 if stop else 0]  # nonzero: IPOPT stops (User_Requested_Stop)


class IpoptBackend:
    """IPOPT on a Transcription's NLP (`grad_f`, `jac_g`, `hess_lag` given: nlpsol does no AD)."""

    name = "ipopt"

    def __init__(self, tr, label: str, options: dict | None = None, progress: bool = False):
        self.tr = tr
        parts = tr.nlp_functions()
        self.lbg, self.ubg = tr.bounds_g()
        # no `nlp_grad`: nlpsol would build it by differentiating the oracle, which needs derivatives
        # of the compiled step that are never generated; f, g and the multipliers come from IPOPT
        opts = {"grad_f": parts["grad_f"], "jac_g": parts["jac_g"], "hess_lag": parts["hess_lag"],
                "print_time": False, "error_on_fail": False, **NO_ORACLE_DERIVATIVES}
        opts.update({f"ipopt.{k}": v for k, v in {**IPOPT_OPTIONS, **(options or {})}.items()})
        # always there: it is how Ctrl-C stops IPOPT (quadopt.interrupt); it prints only if `progress`
        self.progress = _Progress(tr.layout.n_w, len(self.lbg), self.lbg, self.ubg,
                                  after_s=PROGRESS_AFTER_S if progress else math.inf)
        opts["iteration_callback"] = self.progress
        self.solver = ca.nlpsol(c_identifier(f"ocp_{label}"), "ipopt", parts["nlp"], opts)

    def run(self, w0) -> RawResult:
        """One IPOPT solve from the transcription vector w0: a RawResult with solve_time_s (s) the wall
        time of the solver call."""
        tr = self.tr
        if self.progress is not None:
            self.progress.reset()
        t0 = time.perf_counter()
        with interrupt.deferred():  # Ctrl-C: stop at the next iteration, keep the iterate
            r = self.solver(x0=w0, lbx=tr.lbw, ubx=tr.ubw, lbg=self.lbg, ubg=self.ubg)
        secs = time.perf_counter() - t0
        stats = interrupt.mark(self.solver.stats())
        it = stats.get("iterations", {})
        status = stats.get("return_status", "unknown")
        return RawResult(w=np.asarray(r["x"]).ravel(), f=float(r["f"]), status=status,
                         success=status in SOLVED_STATUSES, iterations=int(stats.get("iter_count", 0)),
                         solve_time_s=secs, solver=self.name,
                         history={k: list(it.get(k, [])) for k in ("obj", "inf_pr", "inf_du", "mu")})

    def function_time(self) -> float:
        """Wall time (s) the last solve spent in NLP function evaluations (casadi's per-function stats)."""
        return sum(v for k, v in self.solver.stats().items() if k.startswith("t_wall_nlp_"))
