"""A solved waypoint flight carried onto another segmented grid: the warm start of a re-allocation or
of the next grid of a continuation (`quadopt.ocp.strategy`).

Segment j keeps its solved duration D_j (s) and is cut into the new grid's n_j equal intervals. The
state at a new node, time tau inside old interval k, comes from the node-restarted re-simulation of
that interval (`Solution.resim_X`, `quadopt.ocp.acceptance.RESIM_SUBSTEPS` fine RK4 steps from
x_k under u_k, linear between the fine samples): a point the dynamics reach, so the new defects are
the interpolation error only. The quaternion is renormalised. A new interval's input is the time
average of the old (piecewise-constant) inputs over it. Segment ends map onto segment ends, so
every waypoint keeps its node.
"""

from __future__ import annotations

import numpy as np


def segment_durations(sol, grid) -> np.ndarray:
    """Solved duration of every segment of `grid` (s, (M,)) from a Solution on it."""
    return grid.values_from_h(np.diff(sol.t))


def node_times(durations, segment_nodes) -> np.ndarray:
    """Node times (s, (N+1,)) of a segmented grid: segment j of n_j intervals of D_j / n_j each."""
    d = np.asarray(durations, float).ravel()
    n = np.asarray(segment_nodes, int).ravel()
    return np.concatenate([[0.0], np.cumsum(np.repeat(d / n, n))])


def onto_grid(sol, old_grid, new_grid, model) -> tuple:
    """(states (N'+1, nx), inputs (N', nu), interval lengths (s, (N',))) of `sol` (a Solution on
    `old_grid`, with its node-restarted re-simulation) on `new_grid` (as many segments)."""
    if old_grid.n_vars != new_grid.n_vars:
        raise ValueError("a warm start needs the same segments on both grids")
    D = segment_durations(sol, old_grid)
    t_old = np.asarray(sol.t, float)
    N = len(sol.U)
    M = (np.asarray(sol.resim_X).shape[0] - 1) // N - 1  # fine steps per interval
    path = np.asarray(sol.resim_X)[:N * (M + 1)].reshape(N, M + 1, -1)
    tau = node_times(D, new_grid.segment_nodes)
    tau[-1] = t_old[-1]
    k = np.clip(np.searchsorted(t_old, tau, side="right") - 1, 0, N - 1)
    h_old = np.diff(t_old)
    s = np.clip((tau - t_old[k]) / np.maximum(h_old[k], 1e-300), 0.0, 1.0) * M
    i = np.minimum(np.floor(s).astype(int), M - 1)
    f = (s - i)[:, None]
    X = (1 - f) * path[k, i] + f * path[k, i + 1]
    ends = np.concatenate([[0], np.cumsum(new_grid.segment_nodes)])
    old_ends = np.concatenate([[0], np.cumsum(old_grid.segment_nodes)])
    X[ends] = sol.X[old_ends]  # the waypoint nodes and both ends exactly
    att = model.layout.attitude
    X[:, att] = model.attitude_kind.normalised(X[:, att])
    # the time average of the old inputs over each new interval: the same impulse, so the rates
    # (driven linearly by the rotor thrusts) change over it as on the old path; the old input at
    # the new midpoint left defects of 4 rad/s in r where a new interval straddled a switch
    C = np.vstack([np.zeros((1, sol.U.shape[1])), np.cumsum(sol.U * h_old[:, None], axis=0)])
    Ct = np.column_stack([np.interp(tau, t_old, C[:, j]) for j in range(C.shape[1])])
    U = np.diff(Ct, axis=0) / np.maximum(np.diff(tau), 1e-300)[:, None]
    return X, U, np.diff(tau)
