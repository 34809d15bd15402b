"""Fatrop on a Transcription: the same problem, re-ordered strictly stage-wise.

Fatrop (the structure-exploiting interior-point OCP solver shipped in the casadi wheel) solves

    min  sum_k l_k(z_k, u_k)
    s.t. z_{k+1} - Phi_k(z_k, u_k) = 0                 k = 0..N-1   (gap closing)
         g_k(z_k, u_k) in [lb, ub]                       k = 0..N     (stage constraints)
         variable bounds on z_k, u_k

and needs the decision vector ordered [z_0, u_0, z_1, u_1, ..., z_N] and the constraints ordered
[gap_0, g_0, gap_1, g_1, ..., gap_{N-1}, g_{N-1}, g_N], every Jacobian row and every Hessian entry
inside one stage, and the x_{k+1} coefficient of each gap row exactly +1. We give casadi the structure
by hand (`structure_detection = "manual"`, `nx`, `nu`, `ng` per stage): 'auto' needs an
`equality` vector and reads the structure off the Jacobian's sparsity, manual states it and lets
casadi check it (an NLP that does not fit raises, which we turn into a ProblemError).

What does not fit the stage structure, and how it is made to fit:

- **The time grid's variables** (the free final time T, or one duration per segment) are shared by
  many intervals. The grid gives their stage-wise form (`quadopt.ocp.grid`): T as a state T_k with
  T_{k+1} = T_k; segment durations as a control per interval with a clock of two states. h_k is
  then a function of stage k's own variables.
- **Objectives** are the same terms (`quadopt.ocp.objectives`) evaluated on the stage-wise h_k and
  total time, so their Hessian (the h_k-u_k cross terms) stays inside each stage. At build time the
  stage-wise objective is compared with the Transcription's at the initial guess.
- **Integral constraints** (`[rotation]`: the trapezoid integral of a body rate) couple all nodes.
  Each gets an accumulator state a_k: a_0 + h_0 r_0 / 2 = 0 (stage 0), a_{k+1} = a_k + h_k r_k (gap),
  a_N + h_N r_N / 2 = total (stage N): exactly the trapezoid sum of `constraints.total_rotation`.
- **Every other constraint row** of the Transcription (boundary, quaternion end attitude, speed,
  obstacles, waypoints) is assigned to the one stage whose variables it uses (T -> T_k of that
  stage). A row that uses several stages, or decision variables added with `add_variables`, raises
  ProblemError: fatrop cannot take them.
- **The grid's own rows** (the total-time range of a segmented grid) are replaced by bounds on its
  stage-wise clock.

Derivatives are built as in transcription.py, with the same scatter (`scatter_step_jacobian`,
`scatter_step_hessian`) and the same compiled per-interval functions (`quadopt.ocp.interval`: the
step, its Jacobian, and the Hessian of lam . F with its gradient, which fatrop's `nlp_hess_l` must
return next to the full symmetric Hessian), mapped over the intervals and scattered into the
stage-wise jac_g / hess_lag; the rest (grid and accumulator gaps, stage constraints, objective)
symbolic SX. casadi's fatrop interface takes no `jac_g`/`hess_lag` options, so all seven functions
it asks its oracle for (`nlp`, `nlp_f`, `nlp_g`, `nlp_grad_f`, `nlp_jac_g`, `nlp_hess_l`,
`nlp_grad`) are generated into one C library and the oracle is `casadi.external("nlp", lib)`: an
External oracle hands out the library's functions instead of differentiating. That library calls
the per-interval functions as external symbols and is linked against their cached libraries
(`interval.library_path`), so only the per-problem part is compiled: the scatter's index arrays and
the SX rest (measured: hop 1.7 MB of C, 1.5 s of gcc; circuit 6.3 MB, 3.7 s at -O0, see
`GLUE_OPTIMISE_MAX_BYTES`; before, with the step compiled into it, 10 s and about 2 min). It is
cached on disk by its source and the linked libraries' paths (which are named by their own source).
Without a C compiler the plain SX NLP is used (`expand`, correct but about 10x slower).

Fatrop options (`FATROP_OPTIONS`): tol = constr_viol_tol = 1e-8 (as for IPOPT), max_iter 3000. A
solve that stalls (fatrop's endless inertia correction, ended by `quadopt.ocp.fatrop_run`) is run
once more with the LU pivot threshold `linsol_lu_fact_tol` = 1e-4 (`STALL_RETRY_OPTIONS`), which
removes the loop on the hop at N = 40-60.
Fatrop has no iteration callback, so the solve runs through `quadopt.ocp.fatrop_run` (in a forked
child where it can: Ctrl-C ends it within a second); its printed iteration table (print level
`fatrop_run.PRINT_LEVEL`) gives the progress line and the per-iteration history (objective, inf_pr,
inf_du, mu of every row, as IPOPT's).
"""

from __future__ import annotations

import sys
import time

import casadi as ca
import numpy as np

from ..errors import ProblemError
from .. import interrupt
from ..naming import c_identifier
from . import fatrop_run, objectives
from .backend import RawResult, failed_attempt
from .interval import OPT_FLAGS, library_path, step_functions
from .transcription import _Scatter, scatter_step_hessian, scatter_step_jacobian

FATROP_OPTIONS = {"tol": 1e-8, "constr_viol_tol": 1e-8, "max_iter": 3000, "print_level": 0}
# After a stall, the solve is run once more with these options. `linsol_lu_fact_tol` (fatrop's default
# 1e-5) is the absolute pivot threshold of the rank-revealing LU with which fatrop's Riccati recursion
# eliminates equality rows (here the fixed final state) backwards through the controls. With the
# default, fatrop 1.1.8 looped for ever early in the hop at N = 40, 50, 60 and hop-energy at N = 30:
# the factorization reported an indefinite reduced Hessian at every inertia correction delta_w = 1e-4,
# 1e-2, ..., 1e300, inf (read with gdb), and fatrop puts no upper limit on delta_w. 1e-7 made the hop
# loop at N = 100 too; 1e-4 and 1e-3 solved it at every N from 30 to 200. It is not the first choice:
# on the flip 1e-4 needs 322 iterations at N = 100 against 127 (48 against 120 at N = 30). My
# explanation, not proven: a pivot just above the threshold (an input's effect on the final position a
# few intervals later, O(h^3)) makes the null-space basis so large that rounding swamps delta_w.
STALL_RETRY_OPTIONS = {"linsol_lu_fact_tol": 1e-4}
SOLVED_STATUS = "Solve_Succeeded"
# The per-problem library (the scatter of the per-interval nonzeros, whose compiled step it calls,
# and the SX terms of the rest) is compiled at -O1 up to this size, at -O0 above. Measured (gcc CPU
# time): hop 1.7 MB, 1.5 s at -O1; circuit 6.3 MB (its waypoint rows on 300 nodes), 18 s at -O1,
# 3.7 s at -O0 (the data arrays alone, 5.5 MB of it, 1.5 s).
GLUE_OPTIMISE_MAX_BYTES = 2_500_000


class Stagewise:
    """The stage-wise NLP of a Transcription (see the module docstring). `Z[:, k]`, `Uz[:, k]` index
    z_k = (x_k, e_k, a_k) and u_k = (u_k, v_k) in the fatrop decision vector: e_k (`E[k]`, rows
    `Z[e_rows]`) and v_k (`V[k]`, rows `Uz[v_rows]`) are the grid's stage-wise states and controls,
    a_k the rotation accumulators (rad). `h_row` (s), `T` (s), `U`, `model`, `N` are what the objective terms
    read (`quadopt.ocp.objectives`)."""

    def __init__(self, tr, spec):
        if tr.layout.extras:
            raise ProblemError(f"{spec.path}: --solver fatrop cannot solve this problem: its extra decision "
                               f"variables ({', '.join(tr.layout.extras)}) couple all stages; use ipopt")
        self.tr, self.spec, self.model, self.grid = tr, spec, tr.model, tr.grid
        m, N, grid = tr.model, tr.N, tr.grid
        nx, nu = m.nx, m.nu
        self.N = N
        self.n_e, self.n_v = grid.n_stage_states, grid.n_stage_controls
        self.n_a = len(spec.rotation_rad)
        nz, nuz = nx + self.n_e + self.n_a, nu + self.n_v
        self.nz, self.nuz = nz, nuz
        self.e_rows, self.v_rows = slice(nx, nx + self.n_e), slice(nu, nuz)

        # ---- variables: x_k and u_k are the Transcription's own symbols; the rest are new ----
        self.E = [ca.SX.sym(f"e{k}", self.n_e) for k in range(N + 1)]
        self.V = [ca.SX.sym(f"v{k}", self.n_v) for k in range(N)]
        a_syms = [ca.SX.sym(f"a{k}", self.n_a) for k in range(N + 1)]
        parts, Z, Uz, pos = [], np.zeros((nz, N + 1), int), np.zeros((nuz, N), int), 0
        for k in range(N + 1):
            parts += [tr.X[:, k], self.E[k], a_syms[k]]
            Z[:, k] = np.arange(pos, pos + nz)
            pos += nz
            if k < N:
                parts += [tr.U[:, k], self.V[k]]
                Uz[:, k] = np.arange(pos, pos + nuz)
                pos += nuz
        self.Z, self.Uz, self.n_w = Z, Uz, pos
        self.w = ca.vertcat(*parts)
        self.X, self.U = tr.X, tr.U
        self.h_row = ca.horzcat(*[ca.SX(grid.stagewise_h(self.E, self.V, k)) for k in range(N)])
        self.T = grid.stagewise_total_time(self.E, self.V)

        self.lbw, self.ubw = np.full(pos, -np.inf), np.full(pos, np.inf)
        self._map_bounds()

        # ---- rows: the grid's gaps and stage rows, the accumulators, then the constraints ----
        gap_extra, stage_rows = grid.stagewise_rows(self.E, self.V)
        gap_extra, stage_rows = [list(g) for g in gap_extra], [list(r) for r in stage_rows]
        if spec.rotation_rad:
            if grid.segmented:
                raise ProblemError(f"{spec.path}: --solver fatrop: [rotation] needs a uniform time grid; use ipopt")
            hk = lambda k: grid.stagewise_h(self.E, self.V, k)
        for i, (rate, total) in enumerate(spec.rotation_rad):
            r = tr.state(rate)
            stage_rows[0].append((a_syms[0][i] + hk(0) * r[0] / 2, np.zeros(1), np.zeros(1)))
            for k in range(N):
                gap_extra[k].append(a_syms[k + 1][i] - a_syms[k][i] - hk(k) * r[k])
            stage_rows[N].append((a_syms[N][i] + hk(N) * r[N] / 2, np.full(1, total), np.full(1, total)))
        skip = {f"rotation_{rate}" for rate, _ in spec.rotation_rad} | set(tr.grid_rows)
        self._assign_constraints(stage_rows, skip)

        # ---- g ordering: [x-gap_k, extra-gap_k, g_k]_k, g_N ----
        row_x = np.zeros((nx, N), int)
        rest, rest_rows, lbg, ubg, ng = [], [], [], [], []
        pos = 0

        def put(expr, lb, ub):
            nonlocal pos
            n = expr.numel()
            rest.append(expr)
            rest_rows.append(np.arange(pos, pos + n))
            lbg.append(np.broadcast_to(lb, (n,)))
            ubg.append(np.broadcast_to(ub, (n,)))
            pos += n
            return n

        for k in range(N + 1):
            if k < N:
                row_x[:, k] = np.arange(pos, pos + nx)
                lbg.append(np.zeros(nx))
                ubg.append(np.zeros(nx))
                pos += nx
                for e in gap_extra[k]:
                    put(ca.vec(ca.SX(e)), 0.0, 0.0)
            ng.append(sum(put(ca.vec(ca.SX(e)), lb, ub) for e, lb, ub in stage_rows[k]))
        self.row_x, self.n_g = row_x, pos
        # lbg/ubg were appended in g order (x-gaps interleaved), so they concatenate directly
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.g_rest = ca.vertcat(*rest) if rest else ca.SX(0, 1)
        self.rest_rows = np.concatenate(rest_rows) if rest_rows else np.zeros(0, int)
        self.structure = {"N": N, "nx": [nz] * (N + 1), "nu": [nuz] * N + [0], "ng": ng}

        # ---- objective: the same terms on the stage-wise h_k and T ----
        self.f = ca.SX(0)
        for name, expr, weight in objectives.spec_terms(self, spec):
            self.f = self.f + weight * expr
        self._check_objective()

    # ---- mapping between the Transcription's w and the stage-wise one ---------------------------
    def _map_bounds(self):
        tr, lay, nx, nu = self.tr, self.tr.layout, self.model.nx, self.model.nu
        self.lbw[self.Z[:nx]] = tr.lbw[lay.X]
        self.ubw[self.Z[:nx]] = tr.ubw[lay.X]
        self.lbw[self.Uz[:nu]] = tr.lbw[lay.U]
        self.ubw[self.Uz[:nu]] = tr.ubw[lay.U]
        (elb, eub), (vlb, vub) = self.grid.stagewise_bounds()
        self.lbw[self.Z[self.e_rows]], self.ubw[self.Z[self.e_rows]] = elb, eub
        self.lbw[self.Uz[self.v_rows]], self.ubw[self.Uz[self.v_rows]] = vlb, vub

    def from_transcription(self, w) -> np.ndarray:
        """The Transcription's w -> the stage-wise vector (the rotation accumulators a_k, rad, from the
        trapezoid rule on the body rates)."""
        X, U, v = self.tr.layout.unpack(w)
        nx, nu = self.model.nx, self.model.nu
        z = np.zeros(self.n_w)
        z[self.Z[:nx]] = X
        z[self.Uz[:nu]] = U
        E, V = self.grid.stagewise_values(v)
        z[self.Z[self.e_rows]] = E
        z[self.Uz[self.v_rows]] = V
        h = self.grid.h_values(v)
        for i, (rate, _) in enumerate(self.spec.rotation_rad):
            r = X[self.model.index(rate)]
            a = np.concatenate([[-h[0] * r[0] / 2], -h[0] * r[0] / 2 + np.cumsum(h * r[:-1])])
            z[self.Z[nx + self.n_e + i]] = a
        return z

    def to_transcription(self, z) -> np.ndarray:
        """The stage-wise vector z -> the Transcription's w: node states and inputs as they are (SI), the
        grid's time variables (s) from its stage-wise states and controls; the accumulators are dropped."""
        z = np.asarray(z, float).ravel()
        lay, nx, nu = self.tr.layout, self.model.nx, self.model.nu
        w = np.zeros(lay.n_w)
        w[lay.X] = z[self.Z[:nx]]
        w[lay.U] = z[self.Uz[:nu]]
        w[lay.time] = self.grid.from_stagewise(z[self.Z[self.e_rows]], z[self.Uz[self.v_rows]])
        return w

    # ---- constraint rows -> stages --------------------------------------------------------------
    def _assign_constraints(self, stage_rows, skip):
        tr, lay, N = self.tr, self.tr.layout, self.N
        col_stage = np.full(lay.n_w, -1)
        col_stage[lay.X] = np.arange(N + 1)[None, :]
        col_stage[lay.U] = np.arange(N)[None, :]
        w_old = tr.w
        for name, expr, lb, ub in tr.constraints:
            if name in skip:
                continue
            rr, cc = ca.jacobian_sparsity(expr, w_old).get_triplet()
            rr, cc = np.asarray(rr, int), np.asarray(cc, int)
            stage = np.zeros(expr.numel(), int)
            for r in range(expr.numel()):
                s = set(col_stage[cc[rr == r]].tolist()) - {-1}
                if len(s) > 1:
                    raise ProblemError(f"{self.spec.path}: --solver fatrop cannot solve this problem: "
                                       f"constraint '{name}' couples the nodes {sorted(s)}; use ipopt")
                stage[r] = s.pop() if s else 0
            for k in np.unique(stage):
                rows = np.nonzero(stage == k)[0]
                e = expr[rows.tolist()]
                old, new = self.grid.stagewise_substitute(tr.time_vars, self.E, self.V, int(k))
                if old:
                    e = ca.substitute([e], old, new)[0]
                if ca.depends_on(e, tr.time_vars):
                    raise ProblemError(f"{self.spec.path}: --solver fatrop cannot solve this problem: "
                                       f"constraint '{name}' uses a time variable outside its stage; use ipopt")
                stage_rows[int(k)].append((e, lb[rows], ub[rows]))

    def _check_objective(self):
        w0 = self.tr.w0
        f_tr = float(ca.Function("f_tr", [self.tr.w], [self.tr.objective_expr()])(w0))
        f_st = float(ca.Function("f_st", [self.w], [self.f])(self.from_transcription(w0)))
        if not abs(f_tr - f_st) <= 1e-9 * max(1.0, abs(f_tr)):
            raise RuntimeError(f"stage-wise objective {f_st} differs from the transcription's {f_tr}")

    # ---- NLP functions --------------------------------------------------------------------------
    def sx_nlp(self) -> dict:
        """The plain SX NLP (no hand-built derivatives): the fallback without a C compiler."""
        tr, N = self.tr, self.N
        F = step_functions(self.model, tr.integrator, tr.substeps, compiled=False)["plain_step"]
        gx = tr.X[:, 1:] - F.map(N)(tr.X[:, :N], tr.U, self.h_row)
        g = ca.vertcat(ca.vec(gx), self.g_rest)[self._g_order().tolist()]
        return {"x": self.w, "f": self.f, "g": g}

    def _g_order(self) -> np.ndarray:
        return np.argsort(np.concatenate([self.row_x.ravel(order="F"), self.rest_rows]))

    def _step_zmap(self) -> tuple[np.ndarray, np.ndarray]:
        """As `Transcription.step_zmap`, in the stage-wise vector: h_k's variable is stage k's own."""
        N, nx, nu = self.N, self.model.nx, self.model.nu
        hcol, hscale = np.full(N, -1), np.zeros(N)
        for k in range(N):
            c = self.grid.stagewise_col(k)
            if c is not None:
                part, i, hscale[k] = c
                hcol[k] = self.Z[nx + i, k] if part == "state" else self.Uz[nu + i, k]
        return np.vstack([self.Z[:nx, :N], self.Uz[:nu], hcol[None, :]]).astype(int), hscale

    def nlp_functions(self, fns: dict) -> list:
        """The oracle `nlp` and the functions fatrop asks its oracle for (`nlp_f`, `nlp_g`,
        `nlp_grad_f`, `nlp_jac_g`, `nlp_hess_l`, `nlp_grad`), with casadi's I/O names, built from the
        per-interval functions `fns` (`quadopt.ocp.interval.step_functions`, compiled or not: the
        caller generates C for all of these at once, calling into the compiled ones)."""
        tr, m, N = self.tr, self.model, self.N
        nx, nu, n_w, n_g = m.nx, m.nu, self.n_w, self.n_g
        w_sx, f_sx, g_rest = self.w, self.f, self.g_rest
        n_rest = g_rest.numel()
        lam_f_sx, lam_r_sx = ca.SX.sym("lam_f"), ca.SX.sym("lam_r", n_rest)
        J_rest = ca.jacobian(g_rest, w_sx)
        H_rest, G_rest = ca.hessian(lam_f_sx * f_sx + ca.dot(lam_r_sx, g_rest), w_sx)
        grad_f = ca.Function("fatrop_grad_f", [w_sx], [ca.densify(ca.gradient(f_sx, w_sx))])
        rest_g = ca.Function("fatrop_rest_g", [w_sx], [f_sx, g_rest])
        rest_jac = ca.Function("fatrop_rest_jac", [w_sx], [ca.vertcat(*J_rest.nonzeros())])
        rest_hess = ca.Function("fatrop_rest_hess", [w_sx, lam_f_sx, lam_r_sx],
                                [ca.densify(G_rest), ca.vertcat(*H_rest.nonzeros())])
        W, P = ca.MX.sym("x", n_w), ca.MX.sym("p", 0)
        idx = lambda a: ca.DM(np.asarray(a).ravel(order="F").tolist())
        Xm = ca.reshape(W[idx(self.Z[:nx])], nx, N + 1)
        Um = ca.reshape(W[idx(self.Uz[:nu])], nu, N)
        h_fn = ca.Function("fatrop_h", [self.w], [self.h_row])
        hm = h_fn(W)
        f_mx, g_rest_mx = rest_g(W)
        order = idx(self._g_order())

        def in_g_order(g_x):
            return ca.vertcat(ca.vec(g_x), g_rest_mx)[order]

        # Jacobian: x-gaps x_{k+1} - F(z_k) from the step Jacobian (sign -1), +I, the rest
        zmap, hscale = self._step_zmap()
        J = _Scatter(n_g, n_w)
        xn, jnz = fns["jac"].map(N)(Xm[:, :N], Um, hm)
        scatter_step_jacobian(J, jnz, fns["jac_sp"], self.row_x, zmap, hscale, -1.0)
        J.add_constant(self.row_x.ravel(order="F"), self.Z[:nx, 1:].ravel(order="F"), np.ones(nx * N))
        jrr, jrc = J_rest.sparsity().get_triplet()
        if len(jrr):
            J.add(self.rest_rows[np.asarray(jrr, int)], jrc, rest_jac(W))
        J_mx = J.build()
        g_mx = in_g_order(Xm[:, 1:] - xn)

        # Hessian of the Lagrangian (full symmetric) and the Lagrangian's gradient, both from one
        # per-interval function (the gradient lam . dF/dz comes with the Hessian almost for free)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
        lam_x = ca.reshape(lam_g[idx(self.row_x)], nx, N)
        gnz, hnz = fns["hess"].map(N)(Xm[:, :N], Um, hm, lam_x)
        Hs = _Scatter(n_w, n_w)
        scatter_step_hessian(Hs, hnz, fns["hess_sp"], zmap, hscale, -1.0, symmetric=True)
        lam_rest = lam_g[idx(self.rest_rows)]
        grad_rest, hess_rest = rest_hess(W, lam_f, lam_rest)
        hrr, hrc = H_rest.sparsity().get_triplet()
        if len(hrr):
            Hs.add(hrr, hrc, hess_rest)
        H_mx = Hs.build()
        self._check_hessian_blocks(H_mx.sparsity())
        Gs = _Scatter(n_w, 1)  # d/dw of lam_x . (x_{k+1} - F_k): -lam . dF/dz_k, +lam at x_{k+1}
        gscale = -np.vstack([np.ones((nx + nu, N)), hscale[None, :]]) * (zmap >= 0)
        Gs.add(np.maximum(zmap, 0).ravel(order="F"), np.zeros(zmap.size), gnz, gscale.ravel(order="F"))
        Gs.add(self.Z[:nx, 1:].ravel(order="F"), np.zeros(nx * N), lam_x)
        grad_lag = ca.densify(grad_rest + Gs.build())
        gf = grad_f(W)
        g_step = in_g_order(Xm[:, 1:] - fns["step"].map(N)(Xm[:, :N], Um, hm))
        xp, xpl = ["x", "p"], ["x", "p", "lam_f", "lam_g"]
        return [
            ca.Function("nlp", [W, P], [f_mx, g_step], xp, ["f", "g"]),
            ca.Function("nlp_f", [W, P], [f_mx], xp, ["f"]),
            ca.Function("nlp_g", [W, P], [g_step], xp, ["g"]),
            ca.Function("nlp_grad_f", [W, P], [gf], xp, ["grad_f_x"]),
            ca.Function("nlp_jac_g", [W, P], [g_mx, J_mx], xp, ["g", "jac_g_x"]),
            ca.Function("nlp_hess_l", [W, P, lam_f, lam_g], [grad_lag, H_mx], xpl, ["grad_gamma_x", "hess_gamma_x_x"]),
            ca.Function("nlp_grad", [W, P, lam_f, lam_g], [f_mx, g_step, grad_lag, ca.MX(0, 1)], xpl,
                        ["f", "g", "grad_gamma_x", "grad_gamma_p"]),
        ]

    def _check_hessian_blocks(self, sp: ca.Sparsity) -> None:
        """Fatrop keeps only the stage blocks of the Hessian: anything outside would be dropped."""
        stage = np.zeros(self.n_w, int)
        stage[self.Z] = np.arange(self.N + 1)[None, :]
        stage[self.Uz] = np.arange(self.N)[None, :]
        r, c = (np.asarray(v, int) for v in sp.get_triplet())
        if np.any(stage[r] != stage[c]):
            raise ProblemError(f"{self.spec.path}: --solver fatrop cannot solve this problem: its Lagrangian "
                               f"couples stages; use ipopt")


class FatropBackend:
    """Fatrop on a Transcription, re-ordered stage-wise; `run(w0) -> RawResult` like every backend."""

    name = "fatrop"

    def __init__(self, tr, spec, options: dict | None = None, progress: bool = False):
        self.tr, self.spec, self.show_progress = tr, spec, progress
        self.stage = Stagewise(tr, spec)
        opts = {"structure_detection": "manual", **self.stage.structure,
                "fatrop": {**FATROP_OPTIONS, "print_level": fatrop_run.PRINT_LEVEL, **(options or {})},
                "print_time": False,
                "error_on_fail": False}
        nlp = self._compiled_oracle() if tr.compiled else None
        if nlp is None:
            nlp, opts["expand"] = self.stage.sx_nlp(), True
        self._name = c_identifier(f"ocp_fatrop_{spec.name}")
        try:
            self.solver = ca.nlpsol(self._name, "fatrop", nlp, opts)
        except RuntimeError as e:
            raise ProblemError(f"{spec.path}: --solver fatrop: the NLP does not fit fatrop's stage structure "
                               f"({str(e).strip().splitlines()[-1][:300]}); use ipopt") from None
        # the solver for a second try after a stall, built on first use (same oracle); none when the
        # caller chose these options already
        self._nlp, self._opts, self._retry = nlp, opts, None
        self.can_retry = any(opts["fatrop"].get(k) != v for k, v in STALL_RETRY_OPTIONS.items())
        self.progress = None
        self.lbg, self.ubg = self.stage.lbg, self.stage.ubg

    def _run(self, solver, args) -> tuple:
        progress = fatrop_run.Progress(after_s=fatrop_run.PROGRESS_AFTER_S if self.show_progress else float("inf"))
        return fatrop_run.run(solver, args, progress), progress

    def _retry_solver(self):
        if self._retry is None:
            opts = {**self._opts, "fatrop": {**self._opts["fatrop"], **STALL_RETRY_OPTIONS}}
            self._retry = ca.nlpsol(self._name + "_retry", "fatrop", self._nlp, opts)
        return self._retry

    def _compiled_oracle(self):
        """All NLP functions generated into one C library (cached on disk by its source): casadi's
        External oracle then hands fatrop these functions instead of differentiating anything."""
        try:
            from ..codegen.cache import CompilerError, build_library, warn_unavailable
            from ..codegen.host import generate_source
        except ImportError:
            return None
        tr = self.tr
        fns = step_functions(tr.model, tr.integrator, tr.substeps, compiled=True)
        link = [library_path(fns[k]) for k in ("step", "jac", "hess")]
        if None in link:  # the step is not compiled (no compiler): one library of everything
            fns, link = step_functions(tr.model, tr.integrator, tr.substeps, compiled=False), []
        source = generate_source(self.stage.nlp_functions(fns), with_jac_sparsity=False)
        try:
            flags = OPT_FLAGS if len(source) <= GLUE_OPTIMISE_MAX_BYTES else ["-O0"]
            lib = build_library(source, flags, label=f"the fatrop NLP of {self.spec.name}", link=link)
            return ca.external("nlp", str(lib))
        except (CompilerError, RuntimeError) as e:
            warn_unavailable(str(e))  # once per process, with the other compiled functions' fallback
            return None

    def run(self, w0) -> RawResult:
        """One fatrop solve from a Transcription vector w0; the result in the Transcription's w, with
        solve_time_s (s) the wall time of the solver call. A Ctrl-C ends it within a second where it
        runs in a worker process (`quadopt.ocp.fatrop_run`): fatrop exposes no iterate mid-solve, so
        the result is then the start guess w0, with status `interrupt.INTERRUPTED_GUESS_STATUS`. A
        stalled worker (a fatrop hang, `fatrop_run.StallWatch`) is ended the same way and the solve run
        once more with `STALL_RETRY_OPTIONS` (said on stderr); a second stall fails with status
        `fatrop_run.STALLED_STATUS`."""
        st = self.stage
        z0 = st.from_transcription(w0)
        args = dict(x0=z0, lbx=st.lbw, ubx=st.ubw, lbg=st.lbg, ubg=st.ubg)
        t0 = time.perf_counter()
        out, progress = self._run(self.solver, args)
        if out.stalled and self.can_retry:
            told = ", ".join(f"{k} = {v:g}" for k, v in STALL_RETRY_OPTIONS.items())
            print(f"quadopt: fatrop stalled in iteration {out.iterations} of {self.spec.name} (its inertia "
                  f"correction loops); solving it again with {told}", file=sys.stderr, flush=True)
            first = failed_attempt(self.name, fatrop_run.STALLED_STATUS, out.iterations, time.perf_counter() - t0,
                                   retry_options=dict(STALL_RETRY_OPTIONS))
            out, progress = self._run(self._retry_solver(), args)
        else:
            first = None
        secs = time.perf_counter() - t0
        if out.x is None:  # killed mid-solve (Ctrl-C, or stalled): the start guess is all there is
            f = float(ca.Function("f", [st.w], [st.f])(z0))
            status = fatrop_run.STALLED_STATUS if out.stalled else interrupt.INTERRUPTED_GUESS_STATUS
            return RawResult(w=np.asarray(w0, float).ravel().copy(), f=f, status=status,
                             success=False, iterations=out.iterations, solve_time_s=secs, solver=self.name,
                             history=progress.history, fallback=first)
        raw = out.stats
        flag = raw.get("fatrop", {}).get("return_flag", "?")
        ok = bool(raw.get("success"))
        status = SOLVED_STATUS if ok else f"fatrop_{raw.get('unified_return_status', 'failed')}_flag_{flag}"
        if out.interrupted:
            status, ok = interrupt.INTERRUPTED_STATUS, False
        return RawResult(w=st.to_transcription(out.x), f=out.f, status=status,
                         success=ok, iterations=int(raw.get("iter_count", 0)), solve_time_s=secs,
                         solver=self.name, history=progress.history, fallback=first)
