"""Wandering detection: stop an IPOPT solve that has lost the flight, with a one-line reason.

Seen on waypoint flights (issue 14: the circuit-like track at N = 800): for ~880 iterations the
total time sat at its upper bound with the infeasibility up to 1.5e3, and the solve found the
flight only after 1,138 iterations and 143 s. A solve that converges does neither for long
(measured, N = 300: circuit, race and the circuit with a free start yaw; their infeasibility came
back within 10x its best after at most ~20 iterations away, the time far from its bound). Made to
wander here: the circuit from its guess squeezed into 5 % of its time, which found the flight
(8.76 s) at iteration ~280, then left it at infeasibility 3e2 and took 580 iterations in all;
watched, it stops at iteration 357, and the continuation (N = 150 from its own point mass, then
300) solves in 115 more: 8.7569 s, 22 s CPU in all. `Watch` stops the solve when, after `GRACE`
iterations,

- the total time has been within `BOUND_SHARE` of its upper bound for `STUCK_ITERATIONS`
  consecutive iterations while infeasible (above `FEASIBLE`); or
- the infeasibility (the largest bound violation of g) has not come within `GROWTH` of its best
  value for `STUCK_ITERATIONS` consecutive iterations while above `FEASIBLE`: it grows or wanders
  high instead of falling.

Used through the IPOPT iteration callback (`quadopt.ocp.ipopt._Progress.watch`); the strategy
(`quadopt.ocp.strategy`) then falls back to a continuation from a coarser grid.
"""

from __future__ import annotations

import numpy as np

WANDERING_STATUS = "Stopped_Wandering"
GRACE = 30  # iterations before anything is judged (IPOPT's first steps may raise infeasibility)
STUCK_ITERATIONS = 60
BOUND_SHARE = 0.995  # "at the bound": T >= 0.995 T_max
FEASIBLE = 1e-2  # infeasibility below which nothing is judged (m, m/s, rad: dynamics defects)
GROWTH = 10.0  # "not coming back": infeasibility above 10 x its best so far


class Watch:
    """Callable for `_Progress.watch`: (iteration, x, g) -> reason or None. `total_time(x)` gives
    the total time (s) at a decision vector, `T_max` its upper bound (s), `lbg`, `ubg` the bounds of
    g."""

    def __init__(self, total_time, T_max: float, lbg, ubg, grace: int | None = None,
                 stuck: int | None = None):
        self.total_time, self.T_max = total_time, float(T_max)
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self.grace = GRACE if grace is None else grace
        self.stuck = STUCK_ITERATIONS if stuck is None else stuck
        self.best = np.inf
        self.at_bound = 0
        self.high = 0

    def __call__(self, iteration: int, x: np.ndarray, g: np.ndarray) -> str | None:
        inf = float(np.max(np.concatenate([[0.0], self.lbg - g, g - self.ubg])))
        self.best = min(self.best, inf)
        T = float(self.total_time(x))
        infeasible = inf > FEASIBLE
        self.at_bound = self.at_bound + 1 if (infeasible and np.isfinite(self.T_max)
                                              and T >= BOUND_SHARE * self.T_max) else 0
        self.high = self.high + 1 if (infeasible and inf > GROWTH * self.best) else 0
        if iteration < self.grace:
            return None
        if self.at_bound >= self.stuck:
            return (f"wandering: the total time sat at its bound {self.T_max:g} s for {self.at_bound} "
                    f"iterations with infeasibility {inf:.1e} (iteration {iteration})")
        if self.high >= self.stuck:
            return (f"wandering: infeasibility {inf:.1e} stayed above {GROWTH:g} x its best {self.best:.1e} "
                    f"for {self.high} iterations (iteration {iteration})")
        return None


def watch_for(prob) -> Watch | None:
    """A Watch for a built Problem's IPOPT backend, on its total time (s) and the bound of it (s);
    None for a backend without an iteration callback."""
    progress = getattr(prob.backend, "progress", None)
    if not hasattr(progress, "stop_reason"):  # no callback, or one without the watch hook
        return None
    tr = prob.tr
    grid = tr.grid
    T_max = grid.T_max if grid.segmented else (float(grid.ub[0]) if grid.free else np.inf)
    idx = tr.layout.time
    w = Watch(lambda x: np.sum(grid.h_values(x[idx])), T_max, prob.backend.lbg, prob.backend.ubg)
    return w
