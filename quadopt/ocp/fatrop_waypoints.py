"""Waypoint flights for fatrop: the segment times as stage-wise states.

The waypoint NLP (`quadopt.ocp.waypoints`) has two kinds of rows that fatrop cannot take: the
`segment_time_equal` rows sigma_k - sigma_{k+1} = 0 tie adjacent intervals, and the `time_range`
row (and the objective) DT_ref * sum_k sigma_k couples all of them. `SegmentClock` gives every node
two more states and writes the same NLP stage-wise (`quadopt.ocp.fatrop.Stagewise` extension):

    s_{k+1} = sigma_k                      (gap; s_k is the time scale of the interval just flown, 1)
    a_{k+1} = a_k + DT_ref * sigma_k       (gap; a_k is the elapsed time at node k, s)
    sigma_k - s_k = 0                      (stage k, for every interval k that does not start a
                                            segment, and for k = 0, where it only defines s_0)
    a_0 = 0,  time_min_s <= a_N <= time_max_s   (variable bounds)
    objective a_N

Eliminating s and a gives back the original rows exactly (sigma_k = s_k = sigma_{k-1} inside a
segment; a_N = DT_ref * sum sigma), so the optimum is the same. sigma_k stays the input of the
time-scaled model's step, with its bounds: the per-interval step is IPOPT's own
(`transcription.step_functions`), generated with the rest into fatrop's oracle library.

Measured on the circuit (N = 300, `quadopt bench circuit-fatrop`, warm cache,
shared 2-core machine, median of 3 solves after a first one, 5 runs): fatrop 88 iterations,
2.7-2.8 s (one run 6.6 s), 8.75776 s; IPOPT 68 iterations, 2.5-3.5 s, 8.76124 s: as fast, within
this machine's noise; both pass all 20 gates. The NLP is non-convex and the two end in different
local optima from the same guess (the positions agree to 1.5 cm, the headings differ); IPOPT started at fatrop's optimum stays there (8.757758 s). On the
4-gate test problem both reach the same optimum (1e-7 relative).
"""

from __future__ import annotations

import numpy as np


class SegmentClock:
    """`Stagewise` extension of a waypoint transcription: states e_k = (s_k [1], a_k [s])."""

    n_states = 2
    replaces = ("segment_time_equal", "time_range")

    def __init__(self, seg_nodes, dt_ref: float, time_min_s: float, time_max_s: float):
        """seg_nodes: intervals per segment; dt_ref: the reference step (s) sigma scales;
        time_min_s, time_max_s: bounds on the total time (s)."""
        seg_nodes = np.asarray(seg_nodes, int)
        self.starts = set(np.concatenate([[0], np.cumsum(seg_nodes)[:-1]]).tolist())
        self.dt_ref, self.time_min_s, self.time_max_s = float(dt_ref), float(time_min_s), float(time_max_s)

    @staticmethod
    def _sigma(st):
        return st.tr.U[st.model.nu - 1, :]  # the time-scaled model's last input, SX 1 x N

    def rows(self, st):
        sigma, E, N = self._sigma(st), st.E, st.N
        gaps = [[E[k + 1][0] - sigma[k], E[k + 1][1] - E[k][1] - self.dt_ref * sigma[k]] for k in range(N)]
        stage = [[] for _ in range(N + 1)]
        for k in range(N):
            if k == 0 or k not in self.starts:
                stage[k].append((sigma[k] - E[k][0], np.zeros(1), np.zeros(1)))
        return gaps, stage

    def bounds(self, st):
        lb, ub = np.full((2, st.N + 1), -np.inf), np.full((2, st.N + 1), np.inf)
        lb[1, 0] = ub[1, 0] = 0.0
        lb[1, -1], ub[1, -1] = self.time_min_s, self.time_max_s
        return lb, ub

    def values(self, st, w):
        sigma = np.asarray(w, float).ravel()[st.tr.layout.U[st.model.nu - 1]]
        s = np.concatenate([sigma[:1], sigma])
        a = self.dt_ref * np.concatenate([[0.0], np.cumsum(sigma)])
        return np.vstack([s, a])

    def objective(self, st):
        return st.E[st.N][1]
