"""Direct multiple shooting with explicitly structured NLP derivatives.

Decision vector (stage-wise, the order fatrop-like solvers want)::

    w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N, time variables of the grid, extras...]

Dynamics: x_{k+1} = F(x_k, u_k, h_k) with h_k from the time grid (`quadopt.ocp.grid`: h_k = T/N
with T fixed or free, or h_k = D_j / n_j on a segmented grid), F = RK (`quadopt.integrators.discretise`) with M
substeps; for the quaternion model F renormalises q after the step, so every node has |q| = 1 to
the dynamics tolerance without any extra constraint (a norm *equality* next to the dynamics would be
redundant and breaks LICQ, a drifting norm lets the solver scale the thrust direction).

Why the derivatives are built by hand. CasADi's generic route (an MX graph through `F.map(N)`, AD
by nlpsol) spends most of an IPOPT solve evaluating the MX-derived Hessian and Jacobian (measured on the hop:
1.8 s of 2.2 s). Here one interval gets three small Functions (`quadopt.ocp.interval`),

    step(x, u, h)          -> x_next
    step_jac(x, u, h)      -> (x_next, nonzeros of d x_next / d(x, u, h))
    step_hess(x, u, h, l)  -> (gradient of l . x_next, nonzeros of triu d2 (l . x_next) / d(x, u, h)^2)

compiled to C (cached; `quadopt.codegen`) and mapped over the N intervals. The NLP's
`jac_g` and `hess_lag` are then an affine scatter of those nonzeros (one constant sparse matrix times
the stacked nonzeros), plus the contribution of everything else (objective, boundary, path and
waypoint constraints), which is written in SX on the whole w and differentiated symbolically: it is
small, so its SX Functions are cheap (and compiled too when they are not tiny). IPOPT receives these
as the `grad_f`, `jac_g` and `hess_lag` options, so nlpsol does no AD of its own.

Extension point. Constraint/objective builders (see `constraints.py`, `objectives.py`) receive this
object and use only:

* `X`, `U` (SX nx x (N+1), nu x N), `T` (the total time, SX), `h_row` (SX 1 x N, interval lengths),
  `grid` (its `segment_ends`: the end node of each segment), `state(name)`, `model`, `N`;
* `add_variables(name, n, lb, ub, guess)` -> SX (n,) extra decision variables (e.g. waypoint
  progress), with their bounds and guess, index array in `layout.extras[name]`;
* `add_constraint(name, expr, lb, ub)` (any SX expression of the above) and `add_objective(name,
  expr, weight)`;
* `lbw`, `ubw`, `w0` with `layout.X`, `layout.U`, `layout.time` index arrays for variable bounds.

The Jacobian and Hessian of the per-interval step are scattered into an NLP by `scatter_step_jacobian`
and `scatter_step_hessian`, written once for both backends (IPOPT's upper triangle here, fatrop's
full stage-wise Hessian in `quadopt.ocp.fatrop`): the h column of interval k lands on the grid
variable h_k is proportional to, scaled by that constant (`grid.col`, `grid.scale`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .interval import MODEL_CACHE_SIZE, compile_functions, mapped, step_functions  # noqa: F401 (re-exported)

# The NLP's building blocks (step Functions, the scatter) are shared with quadopt.ocp.fatrop only.
__all__ = ["Layout", "Transcription"]

COMPILE_MIN_INSTRUCTIONS = 2000  # SX functions smaller than this run in the VM (compiling costs more)
# ... and larger than this too: gcc time grows faster than linearly with source size (a whole-NLP
# gradient at N = 1200 took minutes, measured); the VM evaluates these sparse, cheap terms fast enough.
COMPILE_MAX_INSTRUCTIONS = 50_000


def compile_function(f: ca.Function, derivatives: str = "none") -> ca.Function:
    """The cached C compile of `f` (`quadopt.codegen`), -O1, with derivatives up to `derivatives`."""
    return compile_functions({"f": (f, derivatives)})["f"]


@dataclass
class Layout:
    """Index arrays into w: X (nx, N+1) of the node states, U (nu, N) of the inputs, `time` of the
    grid's time variables in seconds (none, T, or one duration per segment), `extras` by name."""

    nx: int
    nu: int
    N: int
    X: np.ndarray  # (nx, N+1)
    U: np.ndarray  # (nu, N)
    time: np.ndarray  # indices of the grid's time variables (none, T, or one duration per segment)
    n_w: int
    extras: dict = field(default_factory=dict)

    def unpack(self, w) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(X (nx, N+1), U (nu, N), grid variables (s)) of a decision vector w; states in the model's
        order and SI units (NED position, body velocity, attitude, body rates)."""
        w = np.asarray(w, float).ravel()
        return w[self.X], w[self.U], w[self.time]


class _Scatter:
    """Sparse matrix = constant scatter of stacked nonzero vectors (duplicates summed, scaled)."""

    def __init__(self, nrow: int, ncol: int):
        self.nrow, self.ncol = nrow, ncol
        self.rows, self.cols, self.scale, self.values = [], [], [], []
        self.const_rows, self.const_cols, self.const_vals = [], [], []
        self.n = 0

    def add(self, rows, cols, values, scale=None):
        rows, cols = np.asarray(rows, int).ravel(), np.asarray(cols, int).ravel()
        if values.numel() != rows.size:
            raise ValueError("values and triplets differ in length")
        self.rows.append(rows)
        self.cols.append(cols)
        self.scale.append(np.ones(rows.size) if scale is None else np.asarray(scale, float).ravel())
        self.values.append(ca.vec(values))

    def add_constant(self, rows, cols, vals):
        self.const_rows.append(np.asarray(rows, int).ravel())
        self.const_cols.append(np.asarray(cols, int).ravel())
        self.const_vals.append(np.asarray(vals, float).ravel())

    def build(self):
        cat = lambda parts: np.concatenate(parts) if parts else np.zeros(0, int)
        r, c, s = cat(self.rows), cat(self.cols), cat(self.scale).astype(float) if self.scale else np.zeros(0)
        cr, cc, cv = cat(self.const_rows), cat(self.const_cols), cat(self.const_vals)
        n_var = r.size
        cols = np.nonzero(s != 0)[0]  # entries scaled by 0 are not even structural nonzeros
        key_all = np.concatenate([c[cols] * self.nrow + r[cols], cc * self.nrow + cr])
        uniq, inv = np.unique(key_all, return_inverse=True)
        sp = ca.Sparsity.triplet(self.nrow, self.ncol, (uniq % self.nrow).tolist(),
                                 (uniq // self.nrow).tolist())
        inv_var, inv_const = inv[:cols.size], inv[cols.size:]
        A = ca.DM(ca.Sparsity.triplet(uniq.size, n_var, inv_var.tolist(), cols.tolist()),
                  s[cols])
        b = np.zeros(uniq.size)
        np.add.at(b, inv_const, cv)
        vals = ca.vertcat(*self.values) if self.values else ca.MX(0, 1)
        nz = ca.mtimes(A, vals) + ca.DM(b)
        return ca.sparsity_cast(nz, sp)


def scatter_step_jacobian(J: _Scatter, jnz, jac_sp: ca.Sparsity, rows: np.ndarray, zmap: np.ndarray,
                          hscale: np.ndarray, sign: float) -> None:
    """Add the N per-interval step Jacobians (nonzeros `jnz`, pattern `jac_sp` in z = (x, u, h)) to
    J: entry (i, c) of interval k at row `rows[i, k]`, column `zmap[c, k]`, times `sign`, and the h
    column times `hscale[k]` (dh_k / d(its variable)); a column -1 (fixed h) is dropped."""
    jr, jc = (np.asarray(v, int) for v in jac_sp.get_triplet())
    iz = zmap.shape[0] - 1
    cols = zmap[jc, :]
    scale = sign * np.where((jc == iz)[:, None], hscale[None, :], 1.0) * (cols >= 0)
    J.add(rows[jr, :].ravel(order="F"), np.maximum(cols, 0).ravel(order="F"), jnz, scale.ravel(order="F"))


def scatter_step_hessian(H: _Scatter, hnz, hess_sp: ca.Sparsity, zmap: np.ndarray, hscale: np.ndarray,
                         sign: float, symmetric: bool) -> None:
    """Add the N per-interval upper-triangle Hessians (nonzeros `hnz`, pattern `hess_sp` in z) to H,
    an entry with n of its two indices on h scaled by `hscale[k]**n`; the upper triangle of the
    global matrix (`symmetric=False`) or both triangles (`symmetric=True`)."""
    hr, hc = (np.asarray(v, int) for v in hess_sp.get_triplet())
    iz = zmap.shape[0] - 1
    n_h = (hr == iz).astype(int) + (hc == iz).astype(int)
    gr, gc = zmap[hr, :], zmap[hc, :]
    s = sign * hscale[None, :] ** n_h[:, None] * ((gr >= 0) & (gc >= 0))
    gr, gc = np.maximum(gr, 0), np.maximum(gc, 0)
    if symmetric:
        H.add(gr.ravel(order="F"), gc.ravel(order="F"), hnz, s.ravel(order="F"))
        H.add(gc.ravel(order="F"), gr.ravel(order="F"), hnz, (s * (gr != gc)).ravel(order="F"))
    else:
        lo, hi = np.minimum(gr, gc), np.maximum(gr, gc)
        H.add(lo.ravel(order="F"), hi.ravel(order="F"), hnz, s.ravel(order="F"))


class Transcription:
    """Multiple-shooting NLP for `model` on a time grid (`quadopt.ocp.grid`; see the module docstring).

    `compile_rest=False` keeps the non-dynamics terms in the VM: on segmented grids (waypoint
    flights) they are sparse and cheap, but their compiled size grows with N and so does gcc's time
    (measured: nlp_grad_f alone took 8 s to compile at N = 300, the N = 1200 terms minutes, for no
    gain in IPOPT time); the per-interval step Functions (independent of N) are compiled anyway.
    `compiled=interval.RUNTIME_PARAMETERS`: those take the vehicle values at run time (one compile
    for every vehicle differing only in them; the NLP is the same)."""

    def __init__(self, model, grid, integrator: str = "rk4", substeps: int = 1, compiled: bool = True,
                 compile_rest: bool = True):
        N = grid.N
        self.model, self.grid, self.N, self.integrator, self.substeps = model, grid, N, integrator, substeps
        self.compiled, self.compile_rest = compiled, compile_rest
        self.free_time = grid.free
        nx, nu = model.nx, model.nu
        xs = [ca.SX.sym(f"x{k}", nx) for k in range(N + 1)]
        us = [ca.SX.sym(f"u{k}", nu) for k in range(N)]
        parts, X_idx, U_idx, pos = [], np.zeros((nx, N + 1), int), np.zeros((nu, N), int), 0
        for k in range(N + 1):
            parts.append(xs[k])
            X_idx[:, k] = np.arange(pos, pos + nx)
            pos += nx
            if k < N:
                parts.append(us[k])
                U_idx[:, k] = np.arange(pos, pos + nu)
                pos += nu
        self.time_vars = ca.SX.sym("time", grid.n_vars)
        parts.append(self.time_vars)
        time_idx = np.arange(pos, pos + grid.n_vars)
        pos += grid.n_vars
        self._parts = parts
        self.layout = Layout(nx, nu, N, X_idx, U_idx, time_idx, pos)
        self.X, self.U = ca.horzcat(*xs), ca.horzcat(*us)
        self.h_row = grid.h_row(self.time_vars)
        self.T = grid.total_time(self.time_vars)
        self.lbw, self.ubw = np.full(pos, -np.inf), np.full(pos, np.inf)
        self.lbw[time_idx], self.ubw[time_idx] = grid.lb, grid.ub
        self.w0 = np.zeros(pos)
        self.w0[time_idx] = grid.guess
        self.constraints: list[tuple[str, ca.SX, np.ndarray, np.ndarray]] = []
        self.objectives: list[tuple[str, ca.SX, float]] = []
        self._solver_parts = None
        self.grid_rows = []
        for name, expr, lb, ub in grid.rows(self.time_vars):
            self.add_constraint(name, expr, lb, ub)
            self.grid_rows.append(name)

    # ---- extension API --------------------------------------------------------------------------
    def state(self, name: str):
        """Row of X for the state `name` (SX 1 x (N+1)), in its SI unit (m NED, m/s body, rad, rad/s body)."""
        return self.X[self.model.index(name), :]

    def add_variables(self, name: str, n: int, lb, ub, guess) -> ca.SX:
        """Append `n` decision variables `name` with bounds `lb`, `ub` and `guess` (in whatever unit the
        caller gives them); their indices go to `layout.extras[name]`. Before the NLP is built only."""
        if self._solver_parts is not None:
            raise RuntimeError("add_variables after the NLP was built")
        v = ca.SX.sym(name, n)
        pos = self.layout.n_w
        self._parts.append(v)
        idx = np.arange(pos, pos + n)
        self.layout.extras[name] = idx
        self.layout.n_w = pos + n
        self.lbw = np.concatenate([self.lbw, np.broadcast_to(np.asarray(lb, float), (n,))])
        self.ubw = np.concatenate([self.ubw, np.broadcast_to(np.asarray(ub, float), (n,))])
        self.w0 = np.concatenate([self.w0, np.broadcast_to(np.asarray(guess, float), (n,))])
        return v

    def add_constraint(self, name: str, expr, lb=0.0, ub=0.0) -> None:
        """Add the general constraint lb <= `expr` <= ub (an SX expression of X, U, T, h_row and the
        extra variables, in its own units; default an equality to 0) under `name`."""
        expr = ca.vec(ca.SX(expr))
        n = expr.numel()
        lb = np.broadcast_to(np.asarray(lb, float), (n,)).copy()
        ub = np.broadcast_to(np.asarray(ub, float), (n,)).copy()
        if np.any(lb > ub):
            raise ValueError(f"constraint {name}: lower bound above upper bound")
        self.constraints.append((name, expr, lb, ub))

    def add_objective(self, name: str, expr, weight: float = 1.0) -> None:
        """Add `weight * expr` to the objective under `name` (e.g. "time": T (s), "energy" (J))."""
        self.objectives.append((name, ca.SX(expr), float(weight)))

    def bound_states(self, name: str, lb, ub, nodes=slice(None)) -> None:
        """Tighten the bounds of state `name` at `nodes` to [lb, ub], in the state's SI unit (m NED, m/s
        body, rad, rad/s body)."""
        idx = self.layout.X[self.model.index(name), nodes]
        self.lbw[idx] = np.maximum(self.lbw[idx], lb)
        self.ubw[idx] = np.minimum(self.ubw[idx], ub)

    def fix_state(self, name: str, value: float, node: int) -> None:
        """Fix state `name` at `node` to `value`, in the state's SI unit (m NED, m/s body, rad, rad/s body)."""
        i = self.layout.X[self.model.index(name), node]
        self.lbw[i] = self.ubw[i] = value

    # ---- values -----------------------------------------------------------------------------------
    def h_values(self, w) -> np.ndarray:
        """Interval lengths h_k (s, (N,)) at a decision vector w."""
        return self.grid.h_values(np.asarray(w, float).ravel()[self.layout.time])

    def pack(self, X: np.ndarray, U: np.ndarray, h) -> np.ndarray:
        """w from states (N+1, nx), inputs (N, nu) and interval lengths h (N,), clipped to the bounds
        (extra variables keep their guess)."""
        w = self.w0.copy()
        w[self.layout.X] = np.asarray(X, float).T
        w[self.layout.U] = np.asarray(U, float).T
        w[self.layout.time] = self.grid.values_from_h(h)
        return np.clip(w, self.lbw, self.ubw)

    # ---- NLP ------------------------------------------------------------------------------------
    @property
    def w(self) -> ca.SX:
        """The decision vector (SX): nodes x_k, u_k, the grid's time variables, then the extras."""
        return ca.vertcat(*self._parts)

    def constraint_slices(self) -> dict:
        """Name -> slice of g (the dynamics first, nx*N rows)."""
        out, pos = {"dynamics": slice(0, self.model.nx * self.N)}, self.model.nx * self.N
        for name, expr, _, _ in self.constraints:
            n = expr.numel()
            out[name] = slice(pos, pos + n) if name not in out else out[name]
            pos += n
        return out

    def bounds_g(self) -> tuple[np.ndarray, np.ndarray]:
        """(lbg, ubg) of g: zeros for the nx*N dynamics gaps, then each constraint's bounds in order."""
        n_dyn = self.model.nx * self.N
        lbg = [np.zeros(n_dyn)] + [c[2] for c in self.constraints]
        ubg = [np.zeros(n_dyn)] + [c[3] for c in self.constraints]
        return np.concatenate(lbg), np.concatenate(ubg)

    def objective_expr(self) -> ca.SX:
        """The weighted sum of the objective terms (SX)."""
        total = ca.SX(0)
        for _, expr, weight in self.objectives:
            total = total + weight * expr
        return total

    def objective_terms_function(self) -> ca.Function:
        """w -> each objective term (unweighted), for reporting."""
        names = [o[0] for o in self.objectives]
        return ca.Function("objective_terms", [self.w], [o[1] for o in self.objectives], ["w"], names)

    def _maybe_compile(self, f: ca.Function) -> ca.Function:
        if (self.compiled and self.compile_rest
                and COMPILE_MIN_INSTRUCTIONS <= f.n_instructions() <= COMPILE_MAX_INSTRUCTIONS):
            return compile_function(f)
        return f

    def h_mx(self, W: ca.MX) -> ca.MX:
        """(1, N) interval lengths (s) as an MX expression of the decision vector W."""
        g = self.grid
        if not g.free and g.n_vars == 0:
            return ca.MX(ca.DM(g.const).T)
        sel = W[ca.DM(self.layout.time[np.maximum(g.col, 0)].tolist())]
        return ca.reshape(sel * ca.DM(g.scale) + ca.DM(g.const), 1, self.N)

    def step_zmap(self) -> tuple[np.ndarray, np.ndarray]:
        """(zmap (nx+nu+1, N), hscale (N,)): the global index of z = (x_k, u_k, h_k) per interval (h:
        the grid variable h_k is proportional to, -1 when h_k is fixed) and dh_k / d(that variable)."""
        lay, g = self.layout, self.grid
        hcol = np.where(g.col >= 0, lay.time[np.maximum(g.col, 0)] if lay.time.size else -1, -1)
        return np.vstack([lay.X[:, :self.N], lay.U, hcol[None, :]]).astype(int), np.asarray(g.scale, float)

    def nlp_functions(self) -> dict:
        """The oracle and the IPOPT derivative Functions (built once)."""
        if self._solver_parts is not None:
            return self._solver_parts
        model, N, lay = self.model, self.N, self.layout
        nx, nu, n_w = model.nx, model.nu, lay.n_w
        w_sx = self.w
        f_sx = self.objective_expr()
        g_rest = ca.vertcat(*[c[1] for c in self.constraints]) if self.constraints else ca.SX(0, 1)
        n_rest = g_rest.numel()
        lam_f_sx, lam_r_sx = ca.SX.sym("lam_f"), ca.SX.sym("lam_r", n_rest)
        p_sx = ca.SX.sym("p", 0)
        J_rest = ca.jacobian(g_rest, w_sx)
        H_rest = ca.triu(ca.hessian(lam_f_sx * f_sx + ca.dot(lam_r_sx, g_rest), w_sx)[0])
        tag = "ocp_rest"  # fixed names: the compile cache keys on the generated source
        grad_f = ca.Function("nlp_grad_f", [w_sx, p_sx], [f_sx, ca.gradient(f_sx, w_sx)],
                             ["x", "p"], ["f", "grad_f_x"])
        rest_g = ca.Function(f"{tag}_g", [w_sx], [f_sx, g_rest])
        rest_jac = ca.Function(f"{tag}_jac", [w_sx], [ca.vertcat(*J_rest.nonzeros())])
        rest_hess = ca.Function(f"{tag}_hess", [w_sx, lam_f_sx, lam_r_sx], [ca.vertcat(*H_rest.nonzeros())])
        # rest_g stays in the VM: it is part of the oracle, which nlpsol differentiates once.
        grad_f, rest_jac, rest_hess = (self._maybe_compile(f) for f in (grad_f, rest_jac, rest_hess))

        W = ca.MX.sym("x", n_w)
        P = ca.MX.sym("p", 0)
        Xm = ca.reshape(W[ca.DM(lay.X.ravel(order="F").tolist())], nx, N + 1)
        Um = ca.reshape(W[ca.DM(lay.U.ravel(order="F").tolist())], nu, N)
        hm = self.h_mx(W)
        # compiled here, not in __init__ (a transcription for fatrop without a compiler uses the plain step)
        fns = step_functions(model, self.integrator, self.substeps, self.compiled)
        step_map = mapped(fns, "step", N)
        jac_map = mapped(fns, "jac", N)

        # oracle (f, g) -- also what nlpsol differentiates once for the final multipliers
        f_mx, g_rest_mx = rest_g(W)
        g_dyn = ca.vec(step_map(Xm[:, :N], Um, hm) - Xm[:, 1:])
        g_mx = ca.vertcat(g_dyn, g_rest_mx)

        # Jacobian: g_dyn_k = F(z_k) - x_{k+1}
        zmap, hscale = self.step_zmap()
        n_g = nx * N + n_rest
        J = _Scatter(n_g, n_w)
        xn, jnz = jac_map(Xm[:, :N], Um, hm)
        dyn_rows = np.arange(nx)[:, None] + nx * np.arange(N)[None, :]
        scatter_step_jacobian(J, jnz, fns["jac_sp"], dyn_rows, zmap, hscale, 1.0)
        J.add_constant(dyn_rows.ravel(order="F"), lay.X[:, 1:].ravel(order="F"), -np.ones(nx * N))
        jrr, jrc = J_rest.sparsity().get_triplet()
        if len(jrr):
            J.add(np.asarray(jrr) + nx * N, jrc, rest_jac(W))
        jac_g = ca.Function("nlp_jac_g", [W, P], [ca.vertcat(ca.vec(xn - Xm[:, 1:]), g_rest_mx), J.build()],
                            ["x", "p"], ["g", "jac_g_x"])

        # Hessian of the Lagrangian (upper triangle)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
        Hs = _Scatter(n_w, n_w)
        lam_dyn = ca.reshape(lam_g[:nx * N], nx, N)
        hnz = mapped(fns, "hess", N)(Xm[:, :N], Um, hm, lam_dyn)[1]
        scatter_step_hessian(Hs, hnz, fns["hess_sp"], zmap, hscale, 1.0, symmetric=False)
        hrr, hrc = H_rest.sparsity().get_triplet()
        if len(hrr):
            Hs.add(hrr, hrc, rest_hess(W, lam_f, lam_g[nx * N:]))
        hess_lag = ca.Function("nlp_hess_l", [W, P, lam_f, lam_g], [Hs.build()],
                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self._solver_parts = {"nlp": {"x": W, "p": P, "f": f_mx, "g": g_mx},
                              "grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag}
        return self._solver_parts
