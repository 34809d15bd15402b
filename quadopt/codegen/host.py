"""Host-side C code generation: a casadi.Function in, a compiled casadi.Function out.

``compile_function(f)`` generates C for ``f`` *and for the derivatives callers will ask of it*,
compiles it into a shared library (cached on disk, see :mod:`quadopt.codegen.cache`), and loads it
with ``casadi.external(f.name(), path)``. The result has the same name, inputs, outputs and
sparsity as ``f``; it can be called, mapped (``.map(N)``) and differentiated like ``f``.

How casadi.external finds derivatives (casadi 3.8, ``casadi/core/external.cpp``)
---------------------------------------------------------------------------------
An external function ``F`` looks for more symbols *by name* in the same library:

* ``fwd<n>_F`` (forward sensitivities, n directions) and ``adj<n>_F`` (reverse). They are used
  directly only when ``n`` is a power of two and the symbol exists; for any other ``n`` casadi
  maps ``fwd1_F`` / ``adj1_F`` serially ``n`` times. So ``fwd1_F`` and ``adj1_F`` serve every
  number of directions in compiled code.
* ``jac_F`` (the full Jacobian, used by ``F.jacobian()``), and ``jac_F_sparsity_out`` for the
  Jacobian sparsity pattern (``CodeGenerator.add(f, with_jac_sparsity=True)`` emits it), which casadi
  uses for sparsity propagation through the external.
* The derivative externals are themselves externals and look up *their* derivatives the same
  way: ``fwd1_adj1_F`` is the forward derivative of ``adj1_F``, and so on. Names compose because
  casadi names ``f.forward(1)`` ``"fwd1_" + f.name()`` and ``f.reverse(1)`` ``"adj1_" + f.name()``.
* If a derivative is not in the library, casadi raises "Derivatives cannot be calculated for
  <name>"; it does not silently fall back to finite differences (``enable_fd`` is off by default).
  A successful exact-Hessian IPOPT solve on an external therefore proves that compiled
  derivatives were used.

What is generated, per ``derivatives`` level
--------------------------------------------
``"none"``:  ``F``.
``"first"``: ``F``, ``fwd1_F``, ``adj1_F``, ``jac_F`` (+ Jacobian sparsity of each).
``"nlp"`` (default): ``"first"`` plus the second-order functions ``fwd1_fwd1_F``, ``adj1_fwd1_F``,
``fwd1_adj1_F``, ``adj1_adj1_F``.

Why "nlp" is what IPOPT needs: in an MX multiple-shooting NLP that calls ``F.map(N)``, the constraint
Jacobian is built by forward sweeps through the map (``map(fwd1_F)``), the objective/Lagrangian
gradient by reverse sweeps (``adj1_F``), and the exact Lagrangian Hessian by forward-over-reverse
(``fwd1_adj1_F``, observed with IPOPT in casadi 3.8.2). ``adj1_fwd1_F``, ``fwd1_fwd1_F`` and
``adj1_adj1_F`` cover the other orders casadi may choose (e.g. ``casadi.hessian`` of an MX
expression, or another sweep direction). Third-order derivatives, and derivatives of ``jac_F``, are
*not* generated: asking for them raises casadi's "Derivatives cannot be calculated" error.

Fallback
--------
If the compiler is missing or fails, or the cache directory cannot be used, ``compile_function``
says so once per process on stderr (the reason, and what the VM costs) and returns ``f`` itself
(the casadi VM): every result is unchanged, only slower.

Several at once
---------------
``compile_functions`` builds several libraries side by side (the compiler runs in subprocesses).
A KeyboardInterrupt while it waits kills every running compiler, drops the queued builds and
propagates at once: nothing is reported compiled, no fallback is announced.
"""

from __future__ import annotations

import concurrent.futures
import os
import threading
from typing import Hashable, Sequence

import casadi

from .cache import CompilerError, build_library, warn_unavailable
from .compiler import POLL_SECONDS

__all__ = [
    "DERIVATIVE_LEVELS",
    "OPT_LEVELS",
    "derivative_functions",
    "generate_source",
    "compile_function",
    "compile_functions",
]

DERIVATIVE_LEVELS = ("none", "first", "nlp")
OPT_LEVELS = ("-O0", "-O1", "-O2", "-O3", "-Os")

def derivative_functions(f: casadi.Function, derivatives: str = "nlp") -> list[casadi.Function]:
    """``f`` and the derivative Functions generated with it at level ``derivatives``.

    Each has the name ``casadi.external`` will look up (``fwd1_<name>``, ``adj1_<name>``, ...).
    """
    if derivatives not in DERIVATIVE_LEVELS:
        raise ValueError(f"unknown derivatives={derivatives!r}; valid: {', '.join(DERIVATIVE_LEVELS)}")
    name = f.name()
    funcs = [f]
    if derivatives == "none":
        return funcs
    fwd = _named(f.forward(1), f"fwd1_{name}")
    adj = _named(f.reverse(1), f"adj1_{name}")
    funcs += [fwd, adj, _named(f.jacobian(), f"jac_{name}")]
    if derivatives == "nlp":
        for d in (fwd, adj):
            funcs += [_named(d.forward(1), f"fwd1_{d.name()}"), _named(d.reverse(1), f"adj1_{d.name()}")]
    return funcs


def _named(g: casadi.Function, name: str) -> casadi.Function:
    """``g`` under the name casadi.external looks up (casadi names e.g. a Map's Jacobian
    ``jac_wrap_<name>``, which the loader would not find)."""
    if g.name() == name:
        return g
    args = g.mx_in()
    return casadi.Function(name, args, g.call(args), g.name_in(), g.name_out())


def generate_source(funcs: Sequence[casadi.Function], *, with_jac_sparsity: bool = True) -> str:
    """C source of one library holding all ``funcs`` (each under its own name)."""
    cg = casadi.CodeGenerator("quadopt_host", {"with_header": False, "verbose": False})
    names = {g.name() for g in funcs}
    for g in funcs:
        # with_jac_sparsity emits jac_<name>_sparsity_in/out; if jac_<name> itself is in the library
        # its own I/O sparsity functions have the same symbol names (and the same meaning for
        # casadi.external), so emit them once only.
        cg.add(g, with_jac_sparsity and f"jac_{g.name()}" not in names)
    return cg.dump()


def compile_function(
    f: casadi.Function,
    *,
    derivatives: str = "nlp",
    opt_level: str = "-O2",
    cache_dir=None,
    cancel: threading.Event | None = None,
    with_path: bool = False,
):
    """Compiled equivalent of ``f`` (same name and signature), with derivatives per ``derivatives``.

    ``opt_level``: one of ``OPT_LEVELS``. ``cache_dir``: overrides the default cache location.
    ``cancel``: when set, a build in progress is killed (:class:`~quadopt.codegen.cache.BuildCancelled`).
    Falls back to ``f`` itself, with a one-time notice on stderr, if compiled code is unavailable.
    ``with_path``: return ``(function, library path or None)`` (another library can link against it).
    """
    if opt_level not in OPT_LEVELS:
        raise ValueError(f"unknown opt_level={opt_level!r}; valid: {', '.join(OPT_LEVELS)}")
    if not isinstance(f, casadi.Function):
        raise TypeError(f"compile_function needs a casadi.Function, got {type(f).__name__}")
    funcs = derivative_functions(f, derivatives)
    source = generate_source(funcs, with_jac_sparsity=derivatives != "none")
    try:
        path = build_library(source, [opt_level], cache_dir, label=f.name(), cancel=cancel)
        compiled = casadi.external(f.name(), str(path))  # verified by build_library first
    except (CompilerError, RuntimeError) as exc:
        warn_unavailable(str(exc))
        return (f, None) if with_path else f
    _check_signature(f, compiled)
    return (compiled, path) if with_path else compiled


def compile_functions(
    jobs: dict[Hashable, tuple[casadi.Function, str]],
    *,
    opt_level: str = "-O2",
    cache_dir=None,
    with_path: bool = False,
) -> dict:
    """``{key: (f, derivatives)}`` -> ``{key: compile_function(f, derivatives=...)}``, built side by
    side (one thread per core, each waiting on its compiler subprocess; jobs start in the given order).
    ``with_path``: each value is ``(function, library path or None)`` as in ``compile_function``.

    A KeyboardInterrupt (or any exception) kills the running compilers, cancels the queued jobs and
    propagates within a fraction of a second; the builds' temporary files are removed first.
    """
    if not jobs:
        return {}
    cancel = threading.Event()
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, min(len(jobs), os.cpu_count() or 1)))
    futures = {k: pool.submit(compile_function, f, derivatives=d, opt_level=opt_level, cache_dir=cache_dir,
                              cancel=cancel, with_path=with_path) for k, (f, d) in jobs.items()}
    try:
        # wait in short slices: a Ctrl-C the kernel hands to a build thread, not the main one, does not
        # wake a plain lock wait, and would be honoured only when every build had finished
        pending = set(futures.values())
        while pending:
            _, pending = concurrent.futures.wait(pending, timeout=POLL_SECONDS)
        out = {k: fut.result() for k, fut in futures.items()}
    except BaseException:
        cancel.set()
        pool.shutdown(wait=False, cancel_futures=True)
        # the running builds notice within 50 ms, kill their compiler and remove their files
        # (a future cancelled by shutdown() never counts as done for wait(): leave those out)
        concurrent.futures.wait([f for f in futures.values() if not f.cancelled()], timeout=5)
        raise
    pool.shutdown()
    return out


def _check_signature(f: casadi.Function, g: casadi.Function) -> None:
    ok = (f.n_in() == g.n_in() and f.n_out() == g.n_out()
          and f.name_in() == g.name_in() and f.name_out() == g.name_out()
          and all(f.sparsity_in(i) == g.sparsity_in(i) for i in range(f.n_in()))
          and all(f.sparsity_out(i) == g.sparsity_out(i) for i in range(f.n_out())))
    if not ok:  # a library that does not belong to f: a bug, never expected
        raise RuntimeError(f"compiled library for {f.name()!r} does not match its signature")
