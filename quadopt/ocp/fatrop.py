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

- **The free final time** T is one variable shared by every interval. It becomes a state: z_k carries
  T_k with T_{k+1} = T_k, bounded only at k = 0; h_k = T_k / N.
- **Objectives** are rebuilt stage-wise (`STAGE_TERMS`): time -> T_0, energy/effort ->
  sum_k h_k l(u_k), so their Hessian (the T_k-u_k cross terms) stays inside each stage. At build time
  the stage-wise objective is compared with the Transcription's at the initial guess.
- **Integral constraints** (`[rotation]`: the trapezoid integral of a body rate) couple all nodes.
  Each gets an accumulator state a_k: a_0 + h_0 r_0 / 2 = 0 (stage 0), a_{k+1} = a_k + h_k r_k (gap),
  a_N + h_N r_N / 2 = total (stage N): exactly the trapezoid sum of `constraints.total_rotation`.
- **Every other constraint row** of the Transcription (boundary, quaternion end attitude, speed,
  obstacles, waypoints) is assigned to the one stage whose variables it uses (T -> T_k of that
  stage). A row that uses several stages, or decision variables added with `add_variables`, raises
  ProblemError: fatrop cannot take them.
- **Problem-specific couplings** are made stage-wise by an *extension* (`Stagewise(tr, spec,
  extension)`): more states appended to z_k, their gap rows and stage rows, the Transcription rows
  they replace, their bounds, their values from a Transcription w, and the objective. Waypoint
  flights use one (`quadopt.ocp.fatrop_waypoints.SegmentClock`: segment time scale and elapsed time
  as states, replacing `segment_time_equal` and `time_range`).

Derivatives are built as in transcription.py: the per-interval step Jacobian and Hessian (and here
the gradient of lam . F, which fatrop's `nlp_hess_l` must return next to the full symmetric
Hessian) mapped over the intervals and scattered into the stage-wise jac_g / hess_lag, the rest (T
and accumulator gaps, stage constraints, objective) symbolic SX. casadi's fatrop interface takes no
`jac_g`/`hess_lag` options, so all seven functions it asks its oracle for (`nlp`, `nlp_f`, `nlp_g`,
`nlp_grad_f`, `nlp_jac_g`, `nlp_hess_l`, `nlp_grad`) are generated into one C library (cached on disk
by its source, ~5-10 s to compile once) and the oracle is `casadi.external("nlp", lib)`: an External
oracle hands out the library's functions instead of differentiating. Without a C compiler the plain
SX NLP is used (`expand`, correct but about 10x slower).

Fatrop options (`FATROP_OPTIONS`): tol = constr_viol_tol = 1e-8 (as for IPOPT), max_iter 3000,
print_level 0. Fatrop has no iteration callback here, so there is no progress line and no
per-iteration history.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from ..errors import ProblemError
from ..naming import c_identifier
from . import objectives
from .transcription import _Scatter, step_functions

FATROP_OPTIONS = {"tol": 1e-8, "constr_viol_tol": 1e-8, "max_iter": 3000, "print_level": 0}
SOLVED_STATUS = "Solve_Succeeded"


def _stage_time(st) -> ca.SX:
    return st.T_row[0] if st.free_time else ca.SX(st.T)


def _stage_energy(st) -> ca.SX:
    P = objectives.rotor_power(st.model, st.U, objectives.ENERGY_SMOOTHING_N)
    return ca.sum2(st.h_row * P)


def _stage_effort(st) -> ca.SX:
    m = st.model
    scale = ca.DM(1.0 / np.maximum(m.u_ub - m.u_lb, 1e-12))
    return ca.sum2(st.h_row * ca.sum1((st.U * ca.repmat(scale, 1, st.N)) ** 2))


STAGE_TERMS = {"time": _stage_time, "energy": _stage_energy, "effort": _stage_effort}


class Stagewise:
    """The stage-wise NLP of a Transcription (see the module docstring). `Z[:, k]`, `Uz[:, k]` index
    z_k = (x_k, T_k?, a_k, e_k) and u_k in the fatrop decision vector; e_k (`E[k]`, rows `Z[e_rows]`)
    are the states of `extension`, if any.

    An extension has `n_states`, `replaces` (names of Transcription constraints it stands for) and
    `rows(st) -> (gaps, stage_rows)` (per interval k a list of SX gap rows e_{k+1} - phi(z_k, u_k),
    n_states in all, in the order of e; per node k a list of (expr, lb, ub)), `bounds(st) -> (lb, ub)`
    (n_states, N+1), `values(st, w) -> (n_states, N+1)` at a Transcription w, `objective(st) -> SX`
    (replacing the spec's objective terms)."""

    def __init__(self, tr, spec, extension=None):
        if tr.layout.extras:
            raise ProblemError(f"{spec.path}: --solver fatrop cannot solve this problem: its extra decision "
                               f"variables ({', '.join(tr.layout.extras)}) couple all stages; use ipopt")
        self.tr, self.spec, self.model = tr, spec, tr.model
        m, N, lay = tr.model, tr.N, tr.layout
        nx, nu = m.nx, m.nu
        self.N, self.free_time, self.T = N, tr.free_time, tr.T
        rotation_names = {f"rotation_{rate}" for rate, _ in spec.rotation_rad}
        self.n_T = 1 if tr.free_time else 0
        self.n_a = len(spec.rotation_rad)
        self.ext = extension
        self.n_e = extension.n_states if extension is not None else 0
        nz = nx + self.n_T + self.n_a + self.n_e
        self.nz, self.e_rows = nz, slice(nz - self.n_e, nz)

        # ---- variables: x_k and u_k are the Transcription's own symbols; T_k and a_k are new ----
        T_syms = [ca.SX.sym(f"T{k}") for k in range(N + 1)] if tr.free_time else []
        a_syms = [ca.SX.sym(f"a{k}", self.n_a) for k in range(N + 1)]
        self.E = [ca.SX.sym(f"e{k}", self.n_e) for k in range(N + 1)]
        xs = [tr.X[:, k] for k in range(N + 1)]
        us = [tr.U[:, k] for k in range(N)]
        parts, Z, Uz, pos = [], np.zeros((nz, N + 1), int), np.zeros((nu, N), int), 0
        for k in range(N + 1):
            parts += [xs[k]] + ([T_syms[k]] if tr.free_time else []) + [a_syms[k], self.E[k]]
            Z[:, k] = np.arange(pos, pos + nz)
            pos += nz
            if k < N:
                parts.append(us[k])
                Uz[:, k] = np.arange(pos, pos + nu)
                pos += nu
        self.Z, self.Uz, self.n_w = Z, Uz, pos
        self.w = ca.vertcat(*parts)
        self.X, self.U = tr.X, tr.U
        self.T_row = ca.horzcat(*T_syms) if tr.free_time else None
        self.h_row = self.T_row[0, :N] / N if tr.free_time else ca.SX(tr.T / N)

        # bounds and guess mapped from the Transcription's
        self.lbw, self.ubw = np.full(pos, -np.inf), np.full(pos, np.inf)
        self._map_bounds()

        # ---- rows: per interval the gap of T and the accumulators; per stage the constraints ----
        gap_extra = [[] for _ in range(N)]
        stage_rows = [[] for _ in range(N + 1)]  # (expr, lb, ub)
        for k in range(N):
            if tr.free_time:
                gap_extra[k].append(T_syms[k + 1] - T_syms[k])
        hk = (lambda k: T_syms[k] / N) if tr.free_time else (lambda k: tr.T / N)
        for i, (rate, total) in enumerate(spec.rotation_rad):
            r = tr.state(rate)
            stage_rows[0].append((a_syms[0][i] + hk(0) * r[0] / 2, np.zeros(1), np.zeros(1)))
            for k in range(N):
                gap_extra[k].append(a_syms[k + 1][i] - a_syms[k][i] - hk(k) * r[k])
            stage_rows[N].append((a_syms[N][i] + hk(N) * r[N] / 2, np.full(1, total), np.full(1, total)))
        skip = set(rotation_names)
        if extension is not None:
            gaps, rows = extension.rows(self)
            for k in range(N):
                if sum(ca.SX(e).numel() for e in gaps[k]) != self.n_e:
                    raise RuntimeError(f"extension: interval {k} has not {self.n_e} gap rows")
                gap_extra[k] += gaps[k]
            for k in range(N + 1):
                stage_rows[k] += rows[k]
            skip |= set(extension.replaces)
        self._assign_constraints(stage_rows, T_syms, skip)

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
                    put(ca.vec(e), 0.0, 0.0)
            ng.append(sum(put(e, lb, ub) for e, lb, ub in stage_rows[k]))
        self.row_x, self.n_g = row_x, pos
        # lbg/ubg were appended in g order (x-gaps interleaved), so they concatenate directly
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.g_rest = ca.vertcat(*rest) if rest else ca.SX(0, 1)
        self.rest_rows = np.concatenate(rest_rows) if rest_rows else np.zeros(0, int)
        self.structure = {"N": N, "nx": [nz] * (N + 1), "nu": [nu] * N + [0], "ng": ng}

        # ---- objective, stage-wise ----
        self.f = extension.objective(self) if extension is not None else self._spec_objective()
        self._check_objective()

    def _spec_objective(self) -> ca.SX:
        spec, f = self.spec, ca.SX(0)
        for name, weight in spec.objective:
            if weight > 0:
                if name not in STAGE_TERMS:
                    raise ProblemError(f"{spec.path}: --solver fatrop: objective term '{name}' has no "
                                       f"stage-wise form; use ipopt")
                f = f + weight * STAGE_TERMS[name](self)
        return f

    # ---- mapping between the Transcription's w and the stage-wise one ---------------------------
    def _map_bounds(self):
        tr, lay, N, nx = self.tr, self.tr.layout, self.N, self.model.nx
        self.lbw[self.Z[:nx]] = tr.lbw[lay.X]
        self.ubw[self.Z[:nx]] = tr.ubw[lay.X]
        self.lbw[self.Uz] = tr.lbw[lay.U]
        self.ubw[self.Uz] = tr.ubw[lay.U]
        if self.free_time:  # T_0 carries the bounds, the gaps copy it
            self.lbw[self.Z[nx, 0]], self.ubw[self.Z[nx, 0]] = tr.lbw[lay.T], tr.ubw[lay.T]
        if self.ext is not None:
            self.lbw[self.Z[self.e_rows]], self.ubw[self.Z[self.e_rows]] = self.ext.bounds(self)

    def from_transcription(self, w) -> np.ndarray:
        """The Transcription's w -> the stage-wise vector (accumulators from the trapezoid rule)."""
        X, U, T = self.tr.layout.unpack(w)
        N, nx = self.N, self.model.nx
        z = np.zeros(self.n_w)
        z[self.Z[:nx]] = X
        z[self.Uz] = U
        h = (T if self.free_time else self.T) / N
        if self.free_time:
            z[self.Z[nx]] = T
        for i, (rate, _) in enumerate(self.spec.rotation_rad):
            r = X[self.model.index(rate)]
            a = np.concatenate([[-h * r[0] / 2], -h * r[0] / 2 + h * np.cumsum(r[:-1])])
            z[self.Z[nx + self.n_T + i]] = a
        if self.ext is not None:
            z[self.Z[self.e_rows]] = self.ext.values(self, w)
        return z

    def to_transcription(self, z) -> np.ndarray:
        z = np.asarray(z, float).ravel()
        lay, nx = self.tr.layout, self.model.nx
        w = np.zeros(lay.n_w)
        w[lay.X] = z[self.Z[:nx]]
        w[lay.U] = z[self.Uz]
        if self.free_time:
            w[lay.T] = z[self.Z[nx, 0]]
        return w

    # ---- constraint rows -> stages --------------------------------------------------------------
    def _assign_constraints(self, stage_rows, T_syms, skip):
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
                                       f"constraint '{name}' couples the nodes {sorted(s)[:4]}...; use ipopt")
                stage[r] = s.pop() if s else 0
            for k in np.unique(stage):
                rows = np.nonzero(stage == k)[0]
                e = expr[rows.tolist()]
                if self.free_time:
                    e = ca.substitute(e, tr.T, T_syms[int(k)])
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

    def nlp_functions(self) -> list:
        """The oracle `nlp` and the functions fatrop asks its oracle for (`nlp_f`, `nlp_g`,
        `nlp_grad_f`, `nlp_jac_g`, `nlp_hess_l`, `nlp_grad`), with casadi's I/O names, built from the
        plain SX step functions and derivatives (the caller generates C for all of them at once)."""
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
        fns = step_functions(m, tr.integrator, tr.substeps, compiled=False)

        W, P = ca.MX.sym("x", n_w), ca.MX.sym("p", 0)
        idx = lambda a: ca.DM(np.asarray(a).ravel(order="F").tolist())
        Xm = ca.reshape(W[idx(self.Z[:nx])], nx, N + 1)
        Um = ca.reshape(W[idx(self.Uz)], nu, N)
        hm = ca.reshape(W[idx(self.Z[nx, :N])], 1, N) / N if self.free_time else ca.MX(tr.T / N)
        f_mx, g_rest_mx = rest_g(W)
        order = idx(self._g_order())

        def in_g_order(g_x):
            return ca.vertcat(ca.vec(g_x), g_rest_mx)[order]

        # Jacobian: x-gaps from the step Jacobian (sign -1, h column / N), +I, the rest
        zmap = np.vstack([self.Z[:nx, :N], self.Uz,
                          self.Z[nx:nx + 1, :N] if self.free_time else np.full((1, N), -1)]).astype(int)
        jr, jc = (np.asarray(v) for v in fns["jac_sp"].get_triplet())
        J = _Scatter(n_g, n_w)
        xn, jnz = fns["jac"].map(N)(Xm[:, :N], Um, hm)
        cols = zmap[jc, :]
        hcol = 1.0 / N if self.free_time else 0.0
        scale = -np.where(jc == nx + nu, hcol, 1.0)[:, None] * np.ones((1, N))
        J.add(self.row_x[jr, :].ravel(order="F"), np.maximum(cols, 0).ravel(order="F"), jnz,
              scale.ravel(order="F"))
        J.add_constant(self.row_x.ravel(order="F"), self.Z[:nx, 1:].ravel(order="F"), np.ones(nx * N))
        jrr, jrc = J_rest.sparsity().get_triplet()
        if len(jrr):
            J.add(self.rest_rows[np.asarray(jrr, int)], jrc, rest_jac(W))
        J_mx = J.build()
        g_mx = in_g_order(Xm[:, 1:] - xn)

        # Hessian of the Lagrangian (full symmetric) and the Lagrangian's gradient, both from one
        # per-interval function (the gradient lam . dF/dz comes with the Hessian almost for free)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
        lag = self._interval_lagrangian(fns)
        hr, hc = (np.asarray(v) for v in lag["hess_sp"].get_triplet())
        lam_x = ca.reshape(lam_g[idx(self.row_x)], nx, N)
        gnz, hnz = lag["fn"].map(N)(Xm[:, :N], Um, hm, lam_x)
        iz = nx + nu
        n_h = (hr == iz).astype(int) + (hc == iz).astype(int)
        hscale = -((1.0 / N) ** n_h if self.free_time else np.where(n_h > 0, 0.0, 1.0))
        gr, gc = np.maximum(zmap[hr, :], 0), np.maximum(zmap[hc, :], 0)
        s_all = np.repeat(hscale[:, None], N, 1)
        Hs = _Scatter(n_w, n_w)
        Hs.add(gr.ravel(order="F"), gc.ravel(order="F"), hnz, s_all.ravel(order="F"))
        Hs.add(gc.ravel(order="F"), gr.ravel(order="F"), hnz, (s_all * (gr != gc)).ravel(order="F"))
        lam_rest = lam_g[idx(self.rest_rows)]
        grad_rest, hess_rest = rest_hess(W, lam_f, lam_rest)
        hrr, hrc = H_rest.sparsity().get_triplet()
        if len(hrr):
            Hs.add(hrr, hrc, hess_rest)
        H_mx = Hs.build()
        self._check_hessian_blocks(H_mx.sparsity())
        Gs = _Scatter(n_w, 1)  # d/dw of lam_x . (x_{k+1} - F_k): -lam . dF/dz_k, +lam at x_{k+1}
        gscale = -np.where(np.arange(iz + 1) == iz, hcol, 1.0)[:, None] * np.ones((1, N))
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

    def _interval_lagrangian(self, fns) -> dict:
        """(x, u, h, lam) -> (d(lam . F)/dz, triu nonzeros of d2(lam . F)/dz2), z = (x, u, h), SX."""
        m = self.model
        F = fns["plain_step"]
        x, u, h, lam = ca.SX.sym("x", m.nx), ca.SX.sym("u", m.nu), ca.SX.sym("h"), ca.SX.sym("lam", m.nx)
        z = ca.vertcat(x, u, h)
        H, g = ca.hessian(ca.dot(lam, F(x, u, h)), z)
        H = ca.triu(H)
        fn = ca.Function("fatrop_interval_lag", [x, u, h, lam], [ca.densify(g), ca.vertcat(*H.nonzeros())],
                         ["x", "u", "h", "lam"], ["grad", "hess_nz"])
        return {"fn": fn, "hess_sp": H.sparsity()}

    def _check_hessian_blocks(self, sp: ca.Sparsity) -> None:
        """Fatrop keeps only the stage blocks of the Hessian: anything outside would be dropped."""
        stage = np.zeros(self.n_w, int)
        stage[self.Z] = np.arange(self.N + 1)[None, :]
        stage[self.Uz] = np.arange(self.N)[None, :]
        r, c = (np.asarray(v, int) for v in sp.get_triplet())
        if np.any(stage[r] != stage[c]):
            raise ProblemError(f"{self.spec.path}: --solver fatrop cannot solve this problem: its Lagrangian "
                               f"couples stages; use ipopt")


class FatropProblem:
    """A built problem solved by fatrop; the same interface as `solve.Problem`. `extension`: see
    `Stagewise` (waypoint flights use `run`, which returns the raw result, not a `Solution`)."""

    solver_name = "fatrop"

    def __init__(self, spec, model, tr, fatrop_options: dict | None, build_time: float, extension=None):
        self.spec, self.model, self.tr = spec, model, tr
        t0 = time.perf_counter()
        self.stage = Stagewise(tr, spec, extension)
        opts = {"structure_detection": "manual", **self.stage.structure,
                "fatrop": {**FATROP_OPTIONS, **(fatrop_options or {})}, "print_time": False,
                "error_on_fail": False}
        nlp = self._compiled_oracle() if tr.compiled else None
        if nlp is None:
            nlp, opts["expand"] = self.stage.sx_nlp(), True
        try:
            self.solver = ca.nlpsol(c_identifier(f"ocp_fatrop_{spec.name}"), "fatrop", nlp, opts)
        except RuntimeError as e:
            raise ProblemError(f"{spec.path}: --solver fatrop: the NLP does not fit fatrop's stage structure "
                               f"({str(e).strip().splitlines()[-1][:300]}); use ipopt") from None
        self.progress = None
        self.lbg, self.ubg = self.stage.lbg, self.stage.ubg
        self.build_time = build_time + time.perf_counter() - t0
        self.terms = tr.objective_terms_function()

    def _compiled_oracle(self):
        """All NLP functions generated into one C library (cached on disk by its source): casadi's
        External oracle then hands fatrop these functions instead of differentiating anything."""
        try:
            from ..codegen.cache import CompilerError, build_library, warn_unavailable
            from ..codegen.host import generate_source
        except ImportError:
            return None
        source = generate_source(self.stage.nlp_functions(), with_jac_sparsity=False)
        try:
            lib = build_library(source, ["-O1"], label=f"the fatrop NLP of {self.spec.name}")
            return ca.external("nlp", str(lib))
        except (CompilerError, RuntimeError) as e:
            warn_unavailable(str(e))  # once per process, with the other compiled functions' fallback
            return None

    def solve(self, w0=None):
        from .solve import make_solution
        return make_solution(self, *self.run(w0))

    def run(self, w0=None) -> tuple:
        """One fatrop solve from a Transcription vector w0 (default `tr.w0`) -> (w, f, stats, seconds):
        the Transcription's w at the result, the objective, IPOPT-like stats, the solve wall time."""
        st = self.stage
        z0 = st.from_transcription(self.tr.w0 if w0 is None else w0)
        t0 = time.perf_counter()
        r = self.solver(x0=z0, lbx=st.lbw, ubx=st.ubw, lbg=st.lbg, ubg=st.ubg)
        solve_time = time.perf_counter() - t0
        raw = self.solver.stats()
        flag = raw.get("fatrop", {}).get("return_flag", "?")
        stats = {"return_status": SOLVED_STATUS if raw.get("success") else
                 f"fatrop_{raw.get('unified_return_status', 'failed')}_flag_{flag}",
                 "iter_count": raw.get("iter_count", 0), "iterations": {}, "fatrop": raw.get("fatrop", {})}
        w = st.to_transcription(np.asarray(r["x"]).ravel())
        return w, float(r["f"]), stats, solve_time
