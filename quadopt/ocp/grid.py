"""Time grids of a multiple-shooting transcription: the length h_k of every interval k.

A grid owns the time decision variables (none, the final time T, or one duration per segment) and
says how each h_k depends on them; every h_k is one variable times a constant (or a constant):

    h_k = scale_k * v[col_k]       (col_k >= 0)        h_k = const_k     (col_k = -1)

so the per-interval derivatives w.r.t. h are scattered into the NLP by the same rule for every grid
(`quadopt.ocp.transcription`). The grids (after rockit's `UniformGrid` / `FreeGrid`):

- `UniformGrid(N, T_fixed)`: h_k = T / N, T fixed (no variable);
- `UniformGrid(N, None, T_min, T_max, T_guess)`: h_k = T / N, T one free variable;
- `SegmentedGrid(segment_nodes, T_min, T_max)`: segment j has n_j intervals of length D_j / n_j,
  D_j a free duration; the total time sum_j D_j lies in [T_min, T_max] (a general row, equal
  bounds for a fixed total time). The end node of each segment is `segment_ends[j]` (waypoint
  flights put waypoint j there).

The stage-wise form (fatrop needs every row and Hessian entry inside one stage,
`quadopt.ocp.fatrop`), also given by the grid (`stagewise_*`):

- uniform, free T: one more state T_k per node, T_{k+1} = T_k (gap), bounds at k = 0, h_k = T_k / N;
- segmented: one more control d_k per interval (the duration of interval k's segment, with the
  segment's bounds) and two states, s_k (the previous interval's d) and a_k (elapsed time, s):
  s_{k+1} = d_k, a_{k+1} = a_k + d_k / n_j (gaps), d_k - s_k = 0 at every interval that does not
  start a segment (and at k = 0, where it only fixes s_0), a_0 = 0, T_min <= a_N <= T_max.
  Eliminating s and a gives back the segment durations and the total-time row exactly.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class UniformGrid:
    """N intervals of equal length T / N; T (s) fixed (`T_fixed`) or free in [T_min, T_max] (s)."""

    segmented = False

    def __init__(self, N: int, T_fixed: float | None = None, T_min: float = 0.0, T_max: float = np.inf,
                 T_guess: float | None = None):
        if T_fixed is not None and not T_fixed > 0:
            raise ValueError("a fixed final time needs T_fixed > 0")
        self.N = int(N)
        self.T_fixed = None if T_fixed is None else float(T_fixed)
        self.free = T_fixed is None
        self.n_vars = 1 if self.free else 0
        self.lb = np.array([T_min] if self.free else [], float)
        self.ub = np.array([T_max] if self.free else [], float)
        self.guess = np.array([T_guess if T_guess is not None else max(T_min, 1.0)] if self.free else [], float)
        self.col = np.zeros(N, int) if self.free else np.full(N, -1)
        self.scale = np.full(N, 1.0 / N) if self.free else np.zeros(N)
        self.const = np.zeros(N) if self.free else np.full(N, self.T_fixed / N)
        self.segment_nodes = np.array([N])
        self.segment_ends = np.array([N])

    # ---- symbolic ----
    def h_row(self, v) -> ca.SX:
        """(1, N) interval lengths (s) from the grid variables v (SX, n_vars)."""
        return ca.repmat(v[0] / self.N, 1, self.N) if self.free else ca.SX(ca.DM.ones(1, self.N) * self.const[0])

    def total_time(self, v):
        """The final time T (s) from the grid variables v: v[0] when T is free, else T_fixed."""
        return v[0] if self.free else ca.SX(self.T_fixed)

    def rows(self, v) -> list:
        """General rows (name, expr, lb, ub) the grid needs; none for a uniform grid (the final time T (s) is a
        bounded variable)."""
        return []

    # ---- numeric ----
    def h_values(self, v) -> np.ndarray:
        """Numeric interval lengths h (N,) (s) at grid variables v (the final time T in s, or none)."""
        v = np.asarray(v, float).ravel()
        return np.where(self.col >= 0, self.scale * (v[np.maximum(self.col, 0)] if v.size else 0.0), self.const)

    def values_from_h(self, h) -> np.ndarray:
        """Grid variables that give interval lengths h (N,) (for warm starts; the mean per segment)."""
        return np.array([float(np.sum(h))]) if self.free else np.zeros(0)

    def refined(self, factor: int):
        """The same grid with `factor` times as many intervals (the same time bounds and guess (s))."""
        return UniformGrid(self.N * factor, self.T_fixed, float(self.lb[0]) if self.free else 0.0,
                           float(self.ub[0]) if self.free else np.inf,
                           float(self.guess[0]) if self.free else None)

    # ---- stage-wise form (fatrop) ----
    n_stage_states = property(lambda self: 1 if self.free else 0,
                              doc="Grid states per stage: the time state T_k (s) for a free T, else none.")
    n_stage_controls = 0

    def stagewise_h(self, E, V, k):
        """h_k (s) at stage k from its grid states E[k] and controls V[k] (k = N too: uniform only)."""
        return E[k][0] / self.N if self.free else ca.SX(self.const[0])

    def stagewise_col(self, k):
        """(which part, index, scale) of the variable h_k (s) is proportional to: ("state", 0, 1/N), the
        time state T_k (s); None for a fixed T."""
        return ("state", 0, 1.0 / self.N) if self.free else None

    def stagewise_total_time(self, E, V):
        """The final time T (s) in the stage-wise form: the time state T_0 (or T_fixed)."""
        return E[0][0] if self.free else ca.SX(self.T_fixed)

    def stagewise_rows(self, E, V):
        """(gaps, stage rows) the grid adds to the stage-wise form: T_{k+1} - T_k (s) per interval when T
        is free; no stage rows."""
        N = self.N
        gaps = [[E[k + 1][0] - E[k][0]] if self.free else [] for k in range(N)]
        return gaps, [[] for _ in range(N + 1)]

    def stagewise_bounds(self):
        """(state lb, state ub) (n_states, N+1) and (control lb, ub) (n_controls, N): T_min <= T_0 <= T_max
        (s) for a free T."""
        N = self.N
        lb, ub = np.full((self.n_stage_states, N + 1), -np.inf), np.full((self.n_stage_states, N + 1), np.inf)
        if self.free:
            lb[0, 0], ub[0, 0] = self.lb[0], self.ub[0]
        return (lb, ub), (np.zeros((0, N)), np.zeros((0, N)))

    def stagewise_values(self, v):
        """Grid states (n_states, N+1) and controls (n_controls, N) at grid variables v: T_k = T (s) at every
        node for a free T."""
        v = np.asarray(v, float).ravel()
        E = np.full((self.n_stage_states, self.N + 1), v[0]) if self.free else np.zeros((0, self.N + 1))
        return E, np.zeros((0, self.N))

    def from_stagewise(self, E, V) -> np.ndarray:
        """Grid variables (the final time T (s), or none) from stage-wise states E and controls V."""
        return np.array([E[0, 0]]) if self.free else np.zeros(0)

    def stagewise_substitute(self, v, E, V, k):
        """(symbols, replacements) turning grid variables v into stage k's own, for a row of stage k: the
        final time T (s) into the time state T_k."""
        return ([v[0]], [E[k][0]]) if self.free else ([], [])


class SegmentedGrid:
    """Segments of n_j intervals each, segment j lasting a free D_j (s): h_k = D_j / n_j in
    segment j; the total time sum D_j within [T_min, T_max] (T_min = T_max: a fixed total time)."""

    segmented = True
    free = True

    def __init__(self, segment_nodes, T_min: float, T_max: float, D_min=1e-3, D_max=np.inf, guess=None):
        """segment_nodes: intervals per segment; T_min, T_max: total time bounds (s); D_min, D_max:
        bounds of each segment's duration (s, scalars or one per segment); guess: durations (s)."""
        n = np.asarray(segment_nodes, int).ravel()
        if n.size == 0 or n.min() < 1:
            raise ValueError("every segment needs at least one interval")
        self.segment_nodes = n
        self.segment_ends = np.cumsum(n)
        self.N = int(n.sum())
        self.T_min, self.T_max = float(T_min), float(T_max)
        self.n_vars = M = n.size
        self.lb = np.broadcast_to(np.asarray(D_min, float), (M,)).copy()
        self.ub = np.broadcast_to(np.asarray(D_max, float), (M,)).copy()
        self.guess = (np.full(M, max(T_min, 1.0) / M) if guess is None else np.asarray(guess, float).ravel())
        self.seg_of = np.repeat(np.arange(M), n)
        self.col = self.seg_of.copy()
        self.scale = 1.0 / n[self.seg_of]
        self.const = np.zeros(self.N)
        self.starts = np.concatenate([[0], self.segment_ends[:-1]])

    @property
    def T_fixed(self):
        """The total time (s) when T_min = T_max (a fixed total time), else None."""
        return self.T_min if self.T_min == self.T_max else None

    def h_row(self, v) -> ca.SX:
        """(1, N) interval lengths (s): D_j / n_j for each interval of segment j, from the durations v (SX)."""
        return ca.horzcat(*[v[int(j)] * float(s) for j, s in zip(self.seg_of, self.scale)])

    def total_time(self, v):
        """The total time (s): the sum of the segment durations v (s)."""
        return ca.sum1(v)

    def rows(self, v) -> list:
        """The general row "time_range": T_min <= sum_j D_j <= T_max (s)."""
        return [("time_range", ca.sum1(v), np.array([self.T_min]), np.array([self.T_max]))]

    def h_values(self, v) -> np.ndarray:
        """Numeric interval lengths h (N,) (s) at segment durations v (M,) (s)."""
        return self.scale * np.asarray(v, float).ravel()[self.col]

    def values_from_h(self, h) -> np.ndarray:
        """Segment durations (M,) (s) that give interval lengths h (N,) (s): the sum over each segment."""
        h = np.asarray(h, float).ravel()
        return np.array([h[self.seg_of == j].sum() for j in range(self.n_vars)])

    def refined(self, factor: int):
        """The same segments with `factor` times as many intervals each; the lower duration bounds (s) times
        `factor`, so the shortest interval length (s) stays the same; upper bounds and guess kept."""
        return SegmentedGrid(self.segment_nodes * factor, self.T_min, self.T_max, self.lb * factor, self.ub,
                             self.guess)

    # ---- stage-wise form (fatrop) ----
    n_stage_states = 2  # s_k (previous d), a_k (elapsed time)
    n_stage_controls = 1  # d_k (duration of interval k's segment)

    def stagewise_h(self, E, V, k):
        """h_k (s) at stage k < N: the control d_k (the segment duration, s) divided by n_j."""
        if k >= self.N:
            raise ValueError("a segmented grid has no interval at the last node")
        return V[k][0] * float(self.scale[k])

    def stagewise_col(self, k):
        """("control", 0, 1 / n_j): h_k (s) is the control d_k (s) times 1 / n_j."""
        return ("control", 0, float(self.scale[k]))

    def stagewise_total_time(self, E, V):
        """The total time (s): the elapsed-time state a_N."""
        return E[self.N][1]

    def stagewise_rows(self, E, V):
        """(gaps, stage rows): s_{k+1} = d_k and a_{k+1} = a_k + d_k / n_j (s) per interval; d_k - s_k = 0
        at k = 0 and at every interval that does not start a segment."""
        N = self.N
        gaps = [[E[k + 1][0] - V[k][0], E[k + 1][1] - E[k][1] - V[k][0] * float(self.scale[k])] for k in range(N)]
        stage = [[] for _ in range(N + 1)]
        starts = set(self.starts.tolist())
        for k in range(N):
            if k == 0 or k not in starts:
                stage[k].append((V[k][0] - E[k][0], np.zeros(1), np.zeros(1)))
        return gaps, stage

    def stagewise_bounds(self):
        """(state lb, ub) (2, N+1): a_0 = 0 and T_min <= a_N <= T_max (s); (control lb, ub) (1, N): the
        duration bounds (s) of each interval's segment."""
        N = self.N
        lb, ub = np.full((2, N + 1), -np.inf), np.full((2, N + 1), np.inf)
        lb[1, 0] = ub[1, 0] = 0.0
        lb[1, -1], ub[1, -1] = self.T_min, self.T_max
        return (lb, ub), (self.lb[self.seg_of][None, :], self.ub[self.seg_of][None, :])

    def stagewise_values(self, v):
        """Stage-wise states (s_k, a_k) (2, N+1) and controls d_k (1, N), all in s, at segment durations v (s)."""
        v = np.asarray(v, float).ravel()
        d = v[self.seg_of]
        s = np.concatenate([d[:1], d])
        a = np.concatenate([[0.0], np.cumsum(d * self.scale)])
        return np.vstack([s, a]), d[None, :]

    def from_stagewise(self, E, V) -> np.ndarray:
        """Segment durations (M,) (s) from the stage-wise controls V: d_k at the first interval of each segment."""
        return np.asarray(V, float)[0, self.starts]

    def stagewise_substitute(self, v, E, V, k):
        """(symbols, replacements) turning the duration v[j] (s) of stage k's segment into its control d_k."""
        if k >= self.N:
            return [], []
        j = int(self.seg_of[k])
        return [v[j]], [V[k][0]]
