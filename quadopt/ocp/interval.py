"""The per-interval step of the multiple-shooting NLP and its derivatives, compiled once per model.

`step_functions(model, integrator, M)` returns, for one interval of length h (s) with M substeps,

    step(x, u, h)          -> x_next
    jac(x, u, h)           -> (x_next, nonzeros of d x_next / dz)              z = (x, u, h)
    hess(x, u, h, lam)     -> (d(lam . x_next)/dz (dense), nonzeros of triu d2(lam . x_next)/dz2)

with their sparsity patterns (`jac_sp`, `hess_sp`, in z) and the plain SX step (`plain_step`). IPOPT
uses the Hessian nonzeros, fatrop both outputs (its `nlp_hess_l` returns the Lagrangian gradient
too). For the quaternion the step ends by renormalising q (`quaternion_step`).

The step and its Jacobian are one SX expression each, differentiated symbolically (compiled C). The
Hessian is built one of two ways:

* **M = 1: one SX expression** (casadi's SX Hessian of lam . F).
* **M >= 2: chained over the substeps.** The SX Hessian of the M-substep composition grows with M
  (the circuit's quaternion RK4 x 3: 89k instructions, 2.7 MB of C, about 40 s of gcc in two
  parts, measured). Instead one substep phi (length h/M) gets its SX Jacobian and Hessian in one
  function (25k instructions for the circuit's), and an MX Function chains them in one reverse
  sweep (the renormalisation is a last stage of the same form):

      Q_i = [J_i; 0 I] = d(x_{i+1}, u, h) / d(x_i, u, h),   G_M = 0,  g_M = (lam, 0)
      G_i = Q_i^T G_{i+1} Q_i + H_i(x_i, u, h; mu_{i+1}),    g_i = Q_i^T g_{i+1},  mu_i = g_i[:nx]

  with H_i the Hessian of mu_{i+1} . phi_i in (x_i, u, h); G_0 and g_0 are the Hessian and gradient
  of lam . x_M in z. The generated C calls the substep's function (emitted once) M times; the result
  is projected on the exact sparsity of the composition, so the NLP is the same as with one
  expression (checked against casadi's AD in tests/test_ocp_transcription.py). Measured on the
  circuit's step (2 busy cores, alternating runs): the same evaluation time per interval (125-155
  against 133-143 us), about a quarter of the gcc time. The Jacobian is not chained: chained it
  evaluated 20-40 % slower, and as one expression it compiles beside the Hessian, in no more time.

Compilation: the three Functions are compiled to C (`quadopt.codegen`, cached on disk by their
source, -O1) without derivatives of their own: nlpsol is told not to differentiate its oracle
(`NO_ORACLE_DERIVATIVES` in ipopt.py), fatrop's oracle is a library of its own. Each compiled
library's path is kept (`library_path`) so that fatrop's per-problem library links against it
instead of compiling the step again (quadopt.ocp.fatrop).

Runtime vehicle parameters (`compiled=RUNTIME_PARAMETERS`): the three Functions are built from the
same model with its vehicle values as an input p (`build_model(..., symbolic_params=True)`: mass,
diagonal inertia, torque/thrust ratio, thrust coefficient) and cached by the C code they give, so
vehicles that differ only in those values share one compile; each model's values (`Model.p0`) are
bound at the call (`mapped`). For a parametric sweep's workers: one compile each, not one per task.
"""

from __future__ import annotations

import hashlib

import casadi as ca

from ..dynamics import INPUT_KINDS, build_model
from ..integrators import discretise
from ..naming import c_identifier

RUNTIME_PARAMETERS = "vehicle-parameters"  # `compiled` value: C code, vehicle values as runtime inputs
CHAIN_MIN_SUBSTEPS = 2  # from this many substeps on, the derivatives are chained per substep
OPT_FLAGS = ["-O1"]  # compute-bound code: -O2/-O3 measured no faster than -O1, and slower to build


def compile_functions(jobs: dict) -> dict:
    """{key: (Function, derivatives)} -> {key: compiled Function}, same inputs and outputs in the
    same units (here x in the model's state units, u in its input units, h (s)), built side by
    side (gcc runs in subprocesses; Ctrl-C kills them at once); the Functions themselves (the VM,
    identical results, slower) when no compiler is available."""
    return {k: f for k, (f, _) in compile_with_paths(jobs).items()}


def compile_with_paths(jobs: dict) -> dict:
    """As `compile_functions` (units unchanged: x, u in the model's units, h (s)), each value
    `(Function, its shared library's path or None)`."""
    try:
        from ..codegen.host import compile_functions as _cfs
    except ImportError:
        return {k: (f, None) for k, (f, _) in jobs.items()}
    return _cfs(jobs, opt_level=OPT_FLAGS[0], with_path=True)


def quaternion_step(F: ca.Function, model) -> ca.Function:
    """F(x, u, h) -> x_next (h in s) followed by renormalising the attitude when it lives on the
    unit sphere (the quaternion, body to NED, `AttitudeKind.unit_norm`); F itself otherwise."""
    kind = model.attitude_kind
    if not kind.unit_norm:
        return F
    args = [ca.SX.sym(F.name_in(i), F.sparsity_in(i).shape) for i in range(F.n_in())]  # x, u, h[, p]
    return ca.Function(F.name() + "_qn", args, [_renormalised(F(*args), model)], F.name_in(), ["x_next"])


def _renormalised(x, model):
    kind, a = model.attitude_kind, model.layout.attitude
    return ca.vertcat(x[:a.start], kind.normalised(x[a]), x[a.stop:])


_STEP_CACHE: dict = {}
MODEL_CACHE_SIZE = 16  # models kept by the per-model caches here and in acceptance (~1.7 MB each)
_LIBRARIES: dict = {}  # compiled Function name -> its shared library


def library_path(f: ca.Function):
    """The shared library a compiled per-interval Function of x, u and h (s) was loaded from (None:
    not compiled)."""
    return _LIBRARIES.get(f.name())


BUILDS = {"runtime": 0}  # parametric step builds in this process (a sweep's test counts them per worker)


def step_functions(model, integrator: str, substeps: int, compiled: bool | str = True) -> dict:
    """The per-interval Functions of one interval of length h (s) with `substeps` RK substeps of
    `integrator` (x, u in the model's units: NED position m, body velocity m/s, attitude, body
    rates rad/s; see the module docstring), compiled if `compiled`; cached per model. With
    `compiled=RUNTIME_PARAMETERS` they take the vehicle values p as a last input, bound to `p0`
    (the model's) by `mapped`, and are cached by their code: one build for every such vehicle."""
    if compiled == RUNTIME_PARAMETERS:
        return _runtime_step_functions(model, integrator, substeps)
    key = (id(model.f), model.attitude, integrator, substeps, compiled)
    hit = _STEP_CACHE.get(key)
    if hit is not None and hit[0] is model.f:
        return hit[1]
    F = quaternion_step(discretise(model.f, integrator, substeps), model)
    fns = _build(model, F, integrator, substeps, compiled)
    _STEP_CACHE[key] = (model.f, fns)
    _trim()
    return fns


def mapped(fns: dict, name: str, N: int) -> ca.Function:
    """`fns[name]` (a `step_functions` entry) mapped over N intervals: inputs x, u, h (s)[, lam]
    of shape (n, N); with runtime vehicle parameters, the model's values bound to every interval."""
    if "p0" not in fns:
        return fns[name].map(N)
    f = fns[name]
    fmap = f.map(f"{f.name()}_map{N}", "serial", N, [f.n_in() - 1], [])  # p: one value for all N
    args = [ca.MX.sym(f.name_in(i), f.sparsity_in(i).size1(), N) for i in range(f.n_in() - 1)]
    return ca.Function(f"{f.name()}_at", args, fmap.call([*args, ca.MX(ca.DM(fns["p0"]))]), f.name_in()[:-1],
                       f.name_out())


def _runtime_step_functions(model, integrator: str, substeps: int) -> dict:
    if model.inputs not in INPUT_KINDS:  # a derived model (waypoint time scaling): its own numbers
        return step_functions(model, integrator, substeps, True)
    pm = build_model(model.vehicle, model.attitude, model.inputs, symbolic_params=True)
    F = quaternion_step(discretise(pm.f, integrator, substeps), pm)
    key = ("runtime", hashlib.sha256(F.serialize().encode()).hexdigest(), integrator, substeps)
    hit = _STEP_CACHE.get(key)
    if hit is None:
        BUILDS["runtime"] += 1
        hit = _STEP_CACHE[key] = (None, _build(pm, F, integrator, substeps, True))
        _trim()
    return {**hit[1], "p0": pm.p0}


def _trim():
    while len(_STEP_CACHE) > MODEL_CACHE_SIZE:  # the oldest go: a sweep builds a new model per task
        del _STEP_CACHE[next(iter(_STEP_CACHE))]


def _build(model, F, integrator: str, substeps: int, compiled) -> dict:
    # the name carries a digest of the step itself: two models under one vehicle name (a parameter
    # sweep) must not share a C symbol when fatrop's library links against these
    digest = hashlib.sha256(F.serialize().encode()).hexdigest()[:10]
    tag = c_identifier(f"{model.vehicle.name}_{model.attitude}_{model.inputs}_{integrator}{substeps}_{digest}")
    x, u, h, _, ps = _symbols(model)
    z = ca.vertcat(x, u, h)
    xn = F(x, u, h, *ps)
    names = ["x", "u", "h"] + ["p"] * len(ps)
    J = ca.jacobian(xn, z)
    chained = substeps >= CHAIN_MIN_SUBSTEPS
    grad, hess_nz, hess_sp = (_chained_hessian if chained else _direct_hessian)(model, F, integrator, substeps, tag)
    fns = {
        "step": ca.Function(f"ocp_step_{tag}", [x, u, h, *ps], [xn], names, ["x_next"]),
        "jac": ca.Function(f"ocp_step_jac_{tag}", [x, u, h, *ps], [xn, ca.vertcat(*J.nonzeros())], names,
                           ["x_next", "jac_nz"]),
        "hess": ca.Function(f"ocp_step_hess_{tag}", hess_nz[1], [grad, hess_nz[0]], [*names[:3], "lam", *names[3:]],
                            ["grad", "hess_nz"]),
        "jac_sp": J.sparsity(), "hess_sp": hess_sp,
    }
    fns["plain_step"] = F
    if compiled:
        done = compile_with_paths({k: (fns[k], "none") for k in ("hess", "jac", "step")})  # largest first
        for k, (f, path) in done.items():
            fns[k] = f
            if path is not None:
                _LIBRARIES[f.name()] = path
    return fns


def _symbols(model):
    """x, u, h, lam and [p] (the vehicle values of a parametric model) or []."""
    x, u, h = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("h")
    n_p = len(model.parameter_names)
    return x, u, h, ca.SX.sym("lam", model.nx), [ca.SX.sym("p", n_p)] if n_p else []


def _direct_hessian(model, F, integrator, substeps, tag):
    """(gradient, (triu Hessian nonzeros, inputs), pattern) of lam . F as one SX expression."""
    x, u, h, lam, ps = _symbols(model)
    z = ca.vertcat(x, u, h)
    H, g = ca.hessian(ca.dot(lam, F(x, u, h, *ps)), z)
    H = ca.triu(H)
    return ca.densify(g), (ca.vertcat(*H.nonzeros()), [x, u, h, lam, *ps]), H.sparsity()


def _chained_hessian(model, F, integrator, substeps, tag):
    """As `_direct_hessian`, chained over the M substeps (and the renormalisation) in MX: one
    reverse sweep (module docstring)."""
    nx, nu = model.nx, model.nu
    nz = nx + nu + 1
    x, u, h, mu, ps = _symbols(model)
    z = ca.vertcat(x, u, h)
    stage_out = [discretise(model.f, integrator, 1)(x, u, h / substeps, *ps)]
    if model.attitude_kind.unit_norm:
        stage_out.append(_renormalised(x, model))
    kinds = []
    for i, xn in enumerate(stage_out):
        name = f"ocp_sub{i}_{tag}"
        kinds.append({"f": ca.Function(name, [x, u, h, *ps], [xn]),
                      "jh": ca.Function(f"{name}_jh", [x, u, h, mu, *ps],
                                        [ca.jacobian(xn, z), ca.hessian(ca.dot(mu, xn), z)[0]])})
    chain = [kinds[0]] * substeps + kinds[1:]
    # the exact pattern of the composition's Hessian (sparsity only: cheap)
    hess_sp = ca.triu(ca.jacobian_sparsity(ca.gradient(ca.dot(mu, F(x, u, h, *ps)), z), z))

    X, U, Hh, L = ca.MX.sym("x", nx), ca.MX.sym("u", nu), ca.MX.sym("h"), ca.MX.sym("lam", nx)
    Ps = [ca.MX.sym("p", p.shape) for p in ps]
    at = [X]  # the state each stage starts from
    for stage in chain[:-1]:
        at.append(stage["f"](at[-1], U, Hh, *Ps))
    # Q_i = [J_i; 0 I] = d(x_{i+1}, u, h) / d(x_i, u, h); G_M = 0, g_M = (lam, 0);
    # G_i = Q_i^T G_{i+1} Q_i + H_i(mu_{i+1}), g_i = Q_i^T g_{i+1}, mu_{i+1} = g_{i+1}[:nx]
    tail = ca.MX(ca.DM(ca.Sparsity.triplet(nu + 1, nz, list(range(nu + 1)), list(range(nx, nz))), 1.0))
    G, g = None, ca.vertcat(L, ca.MX(nu + 1, 1))
    for i in reversed(range(len(chain))):
        Ji, Hi = chain[i]["jh"](at[i], U, Hh, g[:nx], *Ps)
        Q = ca.vertcat(Ji, tail)
        G = Hi if G is None else ca.mtimes([Q.T, G, Q]) + Hi
        g = ca.mtimes(Q.T, g)
    # projected on the composition's exact pattern: the NLP is the one of the direct route
    hess_nz = ca.sparsity_cast(ca.project(ca.triu(G), hess_sp), ca.Sparsity.dense(hess_sp.nnz(), 1))
    return ca.densify(g), (hess_nz, [X, U, Hh, L, *Ps]), hess_sp
