"""Explicit Runge-Kutta methods as self-checking Butcher tableaus, and discretisation of
continuous dynamics ``f(x, u[, p]) -> xdot`` into a one-step map ``F(x, u, h[, p]) -> x_next``.

Every method is data (a :class:`ButcherTableau`) run by one generic stage loop; a tableau checks
its consistency and its classical order conditions (rooted trees, any order) when it is built.
Time is in seconds; ``h`` is the step length of one call of ``F``.
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache

import casadi as ca
import numpy as np

__all__ = ["ButcherTableau", "TABLEAUS", "get_tableau", "discretise", "order_conditions"]

_TOL = 1e-12


# --------------------------------------------------------------------------------------------
# order conditions from rooted trees
# --------------------------------------------------------------------------------------------
# A rooted tree is the sorted tuple of its children's trees; the single node is ().
@lru_cache(maxsize=None)
def _trees(order: int) -> tuple:
    """All rooted trees with ``order`` nodes."""
    if order == 1:
        return ((),)
    found = set()
    for t in _trees(order - 1):         # every tree arises by adding a leaf to a smaller one
        found.update(_grow(t))
    return tuple(sorted(found))


def _grow(t: tuple) -> set:
    out = {tuple(sorted(t + ((),)))}            # new leaf at the root
    for i, child in enumerate(t):               # or inside one child
        for g in _grow(child):
            out.add(tuple(sorted(t[:i] + (g,) + t[i + 1:])))
    return out


def _size(t: tuple) -> int:
    return 1 + sum(_size(c) for c in t)


def _gamma(t: tuple) -> int:
    g = _size(t)
    for c in t:
        g *= _gamma(c)
    return g


def _weights(t: tuple, A: np.ndarray) -> np.ndarray:
    """Stage vector Phi with b @ Phi the elementary weight of t: product over children of A Phi_c."""
    phi = np.ones(A.shape[0])
    for c in t:
        phi = phi * (A @ _weights(c, A))
    return phi


def _describe(t: tuple) -> str:
    """Readable stage vector of t, e.g. 'c^2', 'c*(A c)', '(A (A c))'; '1' for the single node."""
    parts = {}
    for c in t:
        if c == ():
            s = "c"
        else:
            d = _describe(c)
            s = f"(A ({d}))" if "*" in d else f"(A {d})"
        parts[s] = parts.get(s, 0) + 1
    if not parts:
        return "1"
    return "*".join(s if k == 1 else f"{s}^{k}" for s, k in parts.items())


def order_conditions(order: int):
    """[(p, description, tree)] of the order conditions b @ Phi(t) = 1/gamma(t), all |t| <= order."""
    out = []
    for p in range(1, order + 1):
        for t in _trees(p):
            d = _describe(t)
            out.append((p, f"sum b{'' if d == '1' else '*' + d} = 1/{_gamma(t)}", t))
    return out


# --------------------------------------------------------------------------------------------
# tableaus
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge-Kutta method, checked on construction.

    ``a`` (s x s, strictly lower triangular), ``b`` (s), ``c`` (s) are stored as tuples of floats
    (entries may be given as Fractions or strings like "1/3"); ``order`` is the declared order.
    Raises ValueError, naming the failed check, if the table is not square and explicit, if a row
    of ``a`` does not sum to its ``c``, or if an order condition up to ``order`` fails.
    """

    name: str
    a: tuple
    b: tuple
    c: tuple
    order: int

    def __post_init__(self):
        def num(x):
            return float(Fraction(x)) if isinstance(x, str) else float(x)

        a = tuple(tuple(num(x) for x in row) for row in self.a)
        b = tuple(num(x) for x in self.b)
        c = tuple(num(x) for x in self.c)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "c", c)
        s = len(b)
        where = f"Butcher tableau {self.name!r}"
        if s == 0:
            raise ValueError(f"{where}: no stages")
        if len(a) != s or any(len(row) != s for row in a) or len(c) != s:
            raise ValueError(f"{where}: a must be {s}x{s} and c of length {s} (len(b) = {s})")
        if not isinstance(self.order, int) or self.order < 1:
            raise ValueError(f"{where}: order must be an integer >= 1, got {self.order!r}")
        A = np.array(a)
        if np.any(np.triu(A) != 0):
            i, j = np.argwhere(np.triu(A) != 0)[0]
            raise ValueError(f"{where}: not explicit: a[{i}][{j}] = {A[i, j]} must be 0 "
                             "(a must be strictly lower triangular)")
        for i in range(s):
            if abs(sum(a[i]) - c[i]) > _TOL:
                raise ValueError(f"{where}: row {i} of a sums to {sum(a[i])!r}, "
                                 f"but c[{i}] = {c[i]!r}")
        B = np.array(b)
        for p, text, t in order_conditions(self.order):
            got = float(B @ _weights(t, A))
            if abs(got - 1.0 / _gamma(t)) > _TOL:
                raise ValueError(f"{where}: order {p} condition {text} fails "
                                 f"(got {got!r}, want {1.0 / _gamma(t)!r}); declared order "
                                 f"{self.order}")

    @property
    def stages(self) -> int:
        """Number of stages s."""
        return len(self.b)


def _tab(name, a, b, c, order):
    return name, ButcherTableau(name, a, b, c, order)


TABLEAUS: dict[str, ButcherTableau] = dict([
    _tab("euler", [[0]], [1], [0], 1),
    _tab("heun", [[0, 0], [1, 0]], ["1/2", "1/2"], [0, 1], 2),
    _tab("midpoint", [[0, 0], ["1/2", 0]], [0, 1], [0, "1/2"], 2),
    _tab("ralston", [[0, 0], ["2/3", 0]], ["1/4", "3/4"], [0, "2/3"], 2),
    _tab("kutta3", [[0, 0, 0], ["1/2", 0, 0], [-1, 2, 0]], ["1/6", "2/3", "1/6"],
         [0, "1/2", 1], 3),
    _tab("ralston3", [[0, 0, 0], ["1/2", 0, 0], [0, "3/4", 0]], ["2/9", "1/3", "4/9"],
         [0, "1/2", "3/4"], 3),
    _tab("ssprk3", [[0, 0, 0], [1, 0, 0], ["1/4", "1/4", 0]], ["1/6", "1/6", "2/3"],
         [0, 1, "1/2"], 3),
    _tab("rk4", [[0, 0, 0, 0], ["1/2", 0, 0, 0], [0, "1/2", 0, 0], [0, 0, 1, 0]],
         ["1/6", "1/3", "1/3", "1/6"], [0, "1/2", "1/2", 1], 4),
    _tab("rk38", [[0, 0, 0, 0], ["1/3", 0, 0, 0], ["-1/3", 1, 0, 0], [1, -1, 1, 0]],
         ["1/8", "3/8", "3/8", "1/8"], [0, "1/3", "2/3", 1], 4),
])
"""Registry of explicit Runge-Kutta methods by name ("rk38" is Kutta's 3/8 rule)."""


def get_tableau(name) -> ButcherTableau:
    """The registered tableau ``name`` (a ButcherTableau is returned as is).

    Unknown names raise ValueError listing the valid ones.
    """
    if isinstance(name, ButcherTableau):
        return name
    try:
        return TABLEAUS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown integration method {name!r}; valid: "
                         f"{', '.join(TABLEAUS)}") from None


# --------------------------------------------------------------------------------------------
# discretisation
# --------------------------------------------------------------------------------------------
def discretise(f: ca.Function, method="rk4", substeps: int = 1) -> ca.Function:
    """One-step map of ``xdot = f(x, u[, p])`` with the explicit RK ``method``.

    Returns the casadi.Function ``F(x, u, h[, p]) -> x_next`` (SX, inputs named x, u, h[, p]):
    u and p are held constant over the step of length h [s], which is split into ``substeps``
    equal RK steps. ``method`` is a name in TABLEAUS or a ButcherTableau.
    """
    tab = get_tableau(method)
    if not isinstance(f, ca.Function):
        raise TypeError(f"f must be a casadi.Function, got {type(f).__name__}")
    if f.n_in() not in (2, 3):
        raise ValueError(f"f must have inputs (x, u) or (x, u, p), it has {f.n_in()}: "
                         f"{f.name_in()}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    x = ca.SX.sym("x", f.sparsity_in(0).shape)
    u = ca.SX.sym("u", f.sparsity_in(1).shape)
    h = ca.SX.sym("h")
    extra = [ca.SX.sym("p", f.sparsity_in(2).shape)] if f.n_in() == 3 else []

    def rhs(xs):
        return f.call([xs, u] + extra)[0]

    dt = h / int(substeps)
    xk = x
    for _ in range(int(substeps)):
        k = []
        for i in range(tab.stages):
            xi = xk
            for j in range(i):
                if tab.a[i][j] != 0:
                    xi = xi + (dt * tab.a[i][j]) * k[j]
            k.append(rhs(xi))
        incr = 0
        for i in range(tab.stages):
            if tab.b[i] != 0:
                incr = incr + tab.b[i] * k[i]
        xk = xk + dt * incr
    names = ["x", "u", "h"] + (["p"] if extra else [])
    return ca.Function(f"{f.name()}_{tab.name}", [x, u, h] + extra, [xk], names, ["x_next"])
