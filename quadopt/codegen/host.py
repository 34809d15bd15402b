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
If the compiler is missing or fails, ``compile_function`` warns once per process and returns ``f``
itself (the casadi VM): every result is unchanged, only slower.
"""

from __future__ import annotations

import threading
import warnings
from typing import Sequence

import casadi

from .cache import CompilerError, build_library

__all__ = [
    "DERIVATIVE_LEVELS",
    "OPT_LEVELS",
    "derivative_functions",
    "generate_source",
    "compile_function",
]

DERIVATIVE_LEVELS = ("none", "first", "nlp")
OPT_LEVELS = ("-O0", "-O1", "-O2", "-O3", "-Os")

_warn_lock = threading.Lock()
_warned = False


def _warn_fallback(reason: str) -> None:
    """Warn once per process that compiled code is unavailable."""
    global _warned
    with _warn_lock:
        if _warned:
            return
        _warned = True
    warnings.warn(
        "quadopt.codegen: C compilation unavailable, using the (slower) casadi virtual machine "
        f"instead; results are unchanged. Reason: {reason}",
        RuntimeWarning,
        stacklevel=3,
    )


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
) -> casadi.Function:
    """Compiled equivalent of ``f`` (same name and signature), with derivatives per ``derivatives``.

    ``opt_level``: one of ``OPT_LEVELS``. ``cache_dir``: overrides the default cache location.
    Falls back to ``f`` itself, with a one-time warning, if no working C compiler is available.
    """
    if opt_level not in OPT_LEVELS:
        raise ValueError(f"unknown opt_level={opt_level!r}; valid: {', '.join(OPT_LEVELS)}")
    if not isinstance(f, casadi.Function):
        raise TypeError(f"compile_function needs a casadi.Function, got {type(f).__name__}")
    funcs = derivative_functions(f, derivatives)
    source = generate_source(funcs, with_jac_sparsity=derivatives != "none")
    try:
        path = build_library(source, [opt_level], cache_dir, label=f.name())
        compiled = casadi.external(f.name(), str(path))
    except (CompilerError, RuntimeError) as exc:
        _warn_fallback(str(exc))
        return f
    _check_signature(f, compiled)
    return compiled


def _check_signature(f: casadi.Function, g: casadi.Function) -> None:
    ok = (f.n_in() == g.n_in() and f.n_out() == g.n_out()
          and f.name_in() == g.name_in() and f.name_out() == g.name_out()
          and all(f.sparsity_in(i) == g.sparsity_in(i) for i in range(f.n_in()))
          and all(f.sparsity_out(i) == g.sparsity_out(i) for i in range(f.n_out())))
    if not ok:  # a library that does not belong to f: a bug, never expected
        raise RuntimeError(f"compiled library for {f.name()!r} does not match its signature")
