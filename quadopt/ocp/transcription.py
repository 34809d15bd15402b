"""Direct multiple shooting with explicitly structured NLP derivatives.

Decision vector (stage-wise, the order fatrop-like solvers want)::

    w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N, (T if the final time is free), extras...]

Dynamics: x_{k+1} = F(x_k, u_k, h) with h = T/N, F = RK (`quadopt.integrators.discretise`) with M
substeps; for the quaternion model F renormalises q after the step, so every node has |q| = 1 to
the dynamics tolerance without any extra constraint (a norm *equality* next to the dynamics would be
redundant and breaks LICQ, a drifting norm lets the solver scale the thrust direction).

Why the derivatives are built by hand. CasADi's generic route (an MX graph through `F.map(N)`, AD
by nlpsol) spends most of an IPOPT solve evaluating the MX-derived Hessian and Jacobian (DESIGN §5:
1.8 s of 2.2 s). Here one interval gets three small SX Functions,

    step(x, u, h)          -> x_next
    step_jac(x, u, h)      -> (x_next, nonzeros of d x_next / d(x, u, h))
    step_hess(x, u, h, l)  -> nonzeros of triu d2 (l . x_next) / d(x, u, h)^2

compiled to C (cached; `quadopt.codegen.compile_function`) and mapped over the N intervals. The NLP's
`jac_g` and `hess_lag` are then an affine scatter of those nonzeros (one constant sparse matrix times
the stacked nonzeros), plus the contribution of everything else (objective, boundary, path and
waypoint constraints), which is written in SX on the whole w and differentiated symbolically: it is
small, so its SX Functions are cheap (and compiled too when they are not tiny). IPOPT receives these
as the `grad_f`, `jac_g` and `hess_lag` options, so nlpsol does no AD of its own.

Extension point. Constraint/objective builders (see `constraints.py`, `objectives.py`) receive this
object and use only:

* `X`, `U` (SX nx x (N+1), nu x N), `T` (SX scalar or float), `h`, `state(name)`, `model`, `N`;
* `add_variables(name, n, lb, ub, guess)` -> SX (n,) extra decision variables (e.g. waypoint
  progress), with their bounds and guess, index array in `layout.extras[name]`;
* `add_constraint(name, expr, lb, ub)` (any SX expression of the above) and `add_objective(name,
  expr, weight)`;
* `lbw`, `ubw`, `w0` with `layout.X`, `layout.U`, `layout.T` index arrays for variable bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..integrators import discretise
from ..naming import c_identifier

COMPILE_MIN_INSTRUCTIONS = 2000  # SX functions smaller than this run in the VM (compiling costs more)
# ... and larger than this too: gcc time grows faster than linearly with source size (a whole-NLP
# gradient at N = 1200 took minutes, DESIGN §5); the VM evaluates these sparse, cheap terms fast enough.
COMPILE_MAX_INSTRUCTIONS = 50_000


def compile_function(f: ca.Function, derivatives: str = "none") -> ca.Function:
    """The cached C compile of `f` (`quadopt.codegen`), -O1, with derivatives up to `derivatives`."""
    return compile_functions({"f": (f, derivatives)})["f"]


def compile_functions(jobs: dict) -> dict:
    """{key: (Function, derivatives)} -> {key: compiled Function}, built side by side (gcc runs in
    subprocesses; a cold circuit build is gcc-bound, about a minute for its step Hessian alone)."""
    try:
        from ..codegen import compile_functions as _cfs
    except ImportError:  # codegen not available: the VM gives identical results, slower
        return {k: f for k, (f, _) in jobs.items()}
    return _cfs(jobs, opt_level="-O1")  # Ctrl-C kills the running compilers at once


@dataclass
class Layout:
    """Index arrays into w."""

    nx: int
    nu: int
    N: int
    X: np.ndarray  # (nx, N+1)
    U: np.ndarray  # (nu, N)
    T: int | None  # index of the final time, None when fixed
    n_w: int
    extras: dict = field(default_factory=dict)

    def unpack(self, w) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = np.asarray(w, float).ravel()
        return w[self.X], w[self.U], (w[self.T] if self.T is not None else None)


def quaternion_step(F: ca.Function, model) -> ca.Function:
    """F followed by renormalising q (quaternion models); identity otherwise."""
    if model.attitude != "quaternion":
        return F
    x, u, h = (ca.SX.sym(n, F.sparsity_in(i).shape) for i, n in enumerate(("x", "u", "h")))
    xn = F(x, u, h)
    q = xn[6:10]
    xn = ca.vertcat(xn[:6], q / ca.norm_2(q), xn[10:])
    return ca.Function(F.name() + "_qn", [x, u, h], [xn], ["x", "u", "h"], ["x_next"])


def step_functions(model, integrator: str, substeps: int, compiled: bool = True) -> dict:
    """The three per-interval Functions (plain and, if `compiled`, their C versions); cached."""
    key = (id(model.f), model.attitude, integrator, substeps, compiled)
    hit = _STEP_CACHE.get(key)
    if hit is not None and hit[0] is model.f:
        return hit[1]
    F = quaternion_step(discretise(model.f, integrator, substeps), model)
    x, u, h = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("h")
    lam = ca.SX.sym("lam", model.nx)
    z = ca.vertcat(x, u, h)
    xn = F(x, u, h)
    J = ca.jacobian(xn, z)
    H = ca.triu(ca.hessian(ca.dot(lam, xn), z)[0])
    tag = c_identifier(f"{model.vehicle.name}_{model.attitude}_{model.inputs}_{integrator}{substeps}")
    fns = {
        "step": ca.Function(f"ocp_step_{tag}", [x, u, h], [xn], ["x", "u", "h"], ["x_next"]),
        "jac": ca.Function(f"ocp_step_jac_{tag}", [x, u, h], [xn, ca.vertcat(*J.nonzeros())],
                           ["x", "u", "h"], ["x_next", "jac_nz"]),
        "hess": ca.Function(f"ocp_step_hess_{tag}", [x, u, h, lam], [ca.vertcat(*H.nonzeros())],
                            ["x", "u", "h", "lam"], ["hess_nz"]),
        "jac_sp": J.sparsity(),
        "hess_sp": H.sparsity(),
        "plain_step": F,
    }
    fns["hess_parts"] = _split_outputs(fns["hess"], HESS_PART_INSTRUCTIONS) if compiled else [fns["hess"]]
    if compiled:
        # the oracle's step: nlpsol differentiates the oracle once (final multipliers) -> first order;
        # the largest jobs first, so the two cores finish together
        jobs = {("hess_parts", i): (f, "none") for i, f in enumerate(fns["hess_parts"])}
        jobs.update({("jac",): (fns["jac"], "none"), ("step",): (fns["step"], "first")})
        done = compile_functions(jobs)
        fns["hess_parts"] = [done[("hess_parts", i)] for i in range(len(fns["hess_parts"]))]
        fns["jac"], fns["step"] = done[("jac",)], done[("step",)]
    _STEP_CACHE[key] = (model.f, fns)
    return fns


# gcc's register allocation grows faster than linearly with a function's size: the circuit's step
# Hessian (RK4 x 3 substeps, quaternion renormalised; 103k instructions) took 54 s at -O1 in one
# piece, its two halves (64k + 50k) 21 s and 24 s side by side; the cold circuit build went from
# about 80 s to 40 s. Each part recomputes the shared subexpressions: two parts cost +11 %
# instructions, three +20-25 % evaluation time for no faster build (jac and step fill the 2 cores).
HESS_PART_INSTRUCTIONS = 60_000


def _split_outputs(f: ca.Function, max_instructions: int) -> list:
    """`f` (one column output) as consecutive row blocks, each a Function of the same inputs, so that
    each has about `max_instructions` or fewer; `[f]` when it is small already. The blocks' outputs
    stacked are f's output."""
    n_parts = math.ceil(f.n_instructions() / max_instructions)
    if n_parts <= 1:
        return [f]
    args = f.sx_in()
    out = f.call(args)[0]
    cuts = np.linspace(0, out.numel(), n_parts + 1).round().astype(int)
    return [ca.Function(f"{f.name()}_part{i + 1}of{n_parts}", args, [out[int(a):int(b)]], f.name_in(),
                        f.name_out()) for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:]))]


_STEP_CACHE: dict = {}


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


class Transcription:
    """Multiple-shooting NLP for `model` on N intervals (see the module docstring)."""

    def __init__(self, model, N: int, integrator: str = "rk4", substeps: int = 1,
                 free_time: bool = True, T_fixed: float | None = None, compiled: bool = True):
        if not free_time and (T_fixed is None or T_fixed <= 0):
            raise ValueError("a fixed final time needs T_fixed > 0")
        self.model, self.N, self.integrator, self.substeps = model, N, integrator, substeps
        self.free_time, self.compiled = free_time, compiled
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
        T_idx = None
        if free_time:
            self._T_sym = ca.SX.sym("T")
            parts.append(self._T_sym)
            T_idx, pos = pos, pos + 1
            self.T = self._T_sym
        else:
            self.T = float(T_fixed)
        self._parts = parts
        self.layout = Layout(nx, nu, N, X_idx, U_idx, T_idx, pos)
        self.X, self.U = ca.horzcat(*xs), ca.horzcat(*us)
        self.h = self.T / N
        self.lbw, self.ubw = np.full(pos, -np.inf), np.full(pos, np.inf)
        self.w0 = np.zeros(pos)
        self.constraints: list[tuple[str, ca.SX, np.ndarray, np.ndarray]] = []
        self.objectives: list[tuple[str, ca.SX, float]] = []
        self._solver_parts = None

    # ---- extension API --------------------------------------------------------------------------
    def state(self, name: str):
        """Row of X for the state `name` (SX 1 x (N+1))."""
        return self.X[self.model.index(name), :]

    def add_variables(self, name: str, n: int, lb, ub, guess) -> ca.SX:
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
        expr = ca.vec(ca.SX(expr))
        n = expr.numel()
        lb = np.broadcast_to(np.asarray(lb, float), (n,)).copy()
        ub = np.broadcast_to(np.asarray(ub, float), (n,)).copy()
        if np.any(lb > ub):
            raise ValueError(f"constraint {name}: lower bound above upper bound")
        self.constraints.append((name, expr, lb, ub))

    def add_objective(self, name: str, expr, weight: float = 1.0) -> None:
        self.objectives.append((name, ca.SX(expr), float(weight)))

    def bound_states(self, name: str, lb, ub, nodes=slice(None)) -> None:
        idx = self.layout.X[self.model.index(name), nodes]
        self.lbw[idx] = np.maximum(self.lbw[idx], lb)
        self.ubw[idx] = np.minimum(self.ubw[idx], ub)

    def fix_state(self, name: str, value: float, node: int) -> None:
        i = self.layout.X[self.model.index(name), node]
        self.lbw[i] = self.ubw[i] = value

    # ---- NLP ------------------------------------------------------------------------------------
    @property
    def w(self) -> ca.SX:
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
        n_dyn = self.model.nx * self.N
        lbg = [np.zeros(n_dyn)] + [c[2] for c in self.constraints]
        ubg = [np.zeros(n_dyn)] + [c[3] for c in self.constraints]
        return np.concatenate(lbg), np.concatenate(ubg)

    def objective_expr(self) -> ca.SX:
        total = ca.SX(0)
        for _, expr, weight in self.objectives:
            total = total + weight * expr
        return total

    def objective_terms_function(self) -> ca.Function:
        """w -> each objective term (unweighted), for reporting."""
        names = [o[0] for o in self.objectives]
        return ca.Function("objective_terms", [self.w], [o[1] for o in self.objectives], ["w"], names)

    def _maybe_compile(self, f: ca.Function) -> ca.Function:
        if self.compiled and COMPILE_MIN_INSTRUCTIONS <= f.n_instructions() <= COMPILE_MAX_INSTRUCTIONS:
            return compile_function(f)
        return f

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
        hm = W[lay.T] / N if self.free_time else ca.MX(self.T / N)
        # compiled here, not in __init__: fatrop builds its own library from the plain Functions
        fns = step_functions(model, self.integrator, self.substeps, self.compiled)
        step_map = fns["step"].map(N)
        jac_map = fns["jac"].map(N)

        # oracle (f, g) -- also what nlpsol differentiates once for the final multipliers
        f_mx, g_rest_mx = rest_g(W)
        g_dyn = ca.vec(step_map(Xm[:, :N], Um, hm) - Xm[:, 1:])
        g_mx = ca.vertcat(g_dyn, g_rest_mx)

        # Jacobian
        zmap = self._zmap()
        jr, jc = fns["jac_sp"].get_triplet()
        jr, jc = np.asarray(jr), np.asarray(jc)
        n_g = nx * N + n_rest
        J = _Scatter(n_g, n_w)
        xn, jnz = jac_map(Xm[:, :N], Um, hm)
        k = np.arange(N)[None, :]
        rows = jr[:, None] + nx * k
        cols = zmap[jc, :]
        scale = np.where(jc == nx + nu, 1.0 / N if self.free_time else 0.0, 1.0)[:, None] * np.ones((1, N))
        J.add(rows.ravel(order="F"), np.where(cols < 0, 0, cols).ravel(order="F"), jnz,
              scale.ravel(order="F"))
        eye_rows = (np.arange(nx)[:, None] + nx * k).ravel(order="F")
        J.add_constant(eye_rows, lay.X[:, 1:].ravel(order="F"), -np.ones(nx * N))
        jrr, jrc = J_rest.sparsity().get_triplet()
        if len(jrr):
            J.add(np.asarray(jrr) + nx * N, jrc, rest_jac(W))
        jac_g = ca.Function("nlp_jac_g", [W, P], [ca.vertcat(ca.vec(xn - Xm[:, 1:]), g_rest_mx), J.build()],
                            ["x", "p"], ["g", "jac_g_x"])

        # Hessian of the Lagrangian (upper triangle)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
        hr, hc = fns["hess_sp"].get_triplet()
        hr, hc = np.asarray(hr), np.asarray(hc)
        Hs = _Scatter(n_w, n_w)
        lam_dyn = ca.reshape(lam_g[:nx * N], nx, N)
        hnz = ca.vertcat(*[part.map(N)(Xm[:, :N], Um, hm, lam_dyn) for part in fns["hess_parts"]])
        iz = nx + nu
        n_h = (hr == iz).astype(int) + (hc == iz).astype(int)
        if self.free_time:
            hscale = (1.0 / N) ** n_h
        else:
            hscale = np.where(n_h > 0, 0.0, 1.0)
        gr, gc = zmap[hr, :], zmap[hc, :]
        gr, gc = np.where(gr < 0, 0, gr), np.where(gc < 0, 0, gc)
        lo, hi = np.minimum(gr, gc), np.maximum(gr, gc)
        Hs.add(lo.ravel(order="F"), hi.ravel(order="F"), hnz, np.repeat(hscale[:, None], N, 1).ravel(order="F"))
        hrr, hrc = H_rest.sparsity().get_triplet()
        if len(hrr):
            Hs.add(hrr, hrc, rest_hess(W, lam_f, lam_g[nx * N:]))
        hess_lag = ca.Function("nlp_hess_l", [W, P, lam_f, lam_g], [Hs.build()],
                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        self._solver_parts = {"nlp": {"x": W, "p": P, "f": f_mx, "g": g_mx},
                              "grad_f": grad_f, "jac_g": jac_g, "hess_lag": hess_lag}
        return self._solver_parts

    def _zmap(self) -> np.ndarray:
        """(nx+nu+1, N): global index of z = (x_k, u_k, h) per interval; -1 for h at fixed time."""
        lay = self.layout
        t = np.full((1, self.N), lay.T if lay.T is not None else -1)
        return np.vstack([lay.X[:, :self.N], lay.U, t]).astype(int)
