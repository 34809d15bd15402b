"""Point-mass minimum-time flight through ordered waypoints: a cheap lower bound and initial guess.

The model is a point mass in NED under gravity, driven by a thrust acceleration f (3,) with
|f| <= a_max (the quadrotor's total maximum thrust over its mass). A quadrotor can point its thrust
anywhere only by rotating first, so this is a *relaxation* of the full model: the continuous
point-mass minimum time is a lower bound on the quadrotor's.

Transcription (the same one the full model uses, `quadopt.ocp.waypoints`): the flight is cut into
one segment per waypoint; segment j has N_j intervals of equal length T_j / N_j, and its last node
is the waypoint's node, where ||p - w_j|| <= tol_j. The segment times T_j are free, so every passing
time is free, and the NLP stays smooth and small (no progress variables, no complementarity).
With f piecewise constant the double integrator is discretised exactly:
p+ = p + h v + h^2/2 (f + g),  v+ = v + h (f + g).

`allocate_nodes` splits N intervals over the segments proportionally to weights (distances or
times), at least `min_per_segment` each (largest-remainder rounding).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

# IPOPT for a small smooth NLP: exact Hessian (SX), MUMPS; adaptive barrier (measured: it beats
# the monotone default on waypoint problems); quiet.
IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "ipopt.mu_strategy": "adaptive",
                 "ipopt.tol": 1e-8, "ipopt.max_iter": 1000, "ipopt.sb": "yes"}


MIN_PER_SEGMENT = 4  # intervals per segment of a point-mass solve allocated by distance


def allocate_nodes(weights, N: int, min_per_segment: int = 2) -> np.ndarray:
    """Integers n_j >= min_per_segment summing to N, proportional to `weights` (largest remainder)."""
    w = np.maximum(np.asarray(weights, float).ravel(), 0.0)
    M = w.size
    if M == 0:
        raise ValueError("no segments to allocate")
    if N < M * min_per_segment:
        raise ValueError(f"{N} intervals cannot give {M} segments {min_per_segment} intervals each")
    if w.sum() <= 0:
        w = np.ones(M)
    spare = N - M * min_per_segment
    share = w / w.sum() * spare
    n = np.floor(share).astype(int)
    rest = spare - n.sum()
    n[np.argsort(-(share - n), kind="stable")[:rest]] += 1
    return n + min_per_segment


@dataclass
class PointMassResult:
    """A point-mass flight: node times t (K+1,) (s), positions p (m) and velocities v (m/s) (K+1, 3) in
    the NED frame, thrust accelerations f (K, 3) (m/s^2, NED), per-segment times (s) and interval
    counts, the node index of each waypoint; `gravity` (m/s^2, NED)."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    f: np.ndarray
    segment_times: np.ndarray
    segment_nodes: np.ndarray
    pass_nodes: np.ndarray
    success: bool
    iterations: int
    status: str
    gravity: np.ndarray

    @property
    def total_time(self) -> float:
        """The flight time (s): the sum of the segment times."""
        return float(self.segment_times.sum())

    def sample(self, tau) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact (p (m), v (m/s), f (m/s^2)), NED, at times tau (s) (piecewise-constant f between nodes)."""
        tau = np.clip(np.asarray(tau, float).ravel(), 0.0, self.t[-1])
        k = np.clip(np.searchsorted(self.t, tau, side="right") - 1, 0, len(self.f) - 1)
        dt = (tau - self.t[k])[:, None]
        a = self.f[k] + self.gravity
        return self.p[k] + dt * self.v[k] + 0.5 * dt**2 * a, self.v[k] + dt * a, self.f[k]


def solve_point_mass(start_m, waypoints_m, tolerances_m, a_max: float, *, gravity,
                     start_velocity=(0.0, 0.0, 0.0), end_velocity=None, N: int | None = None,
                     segment_nodes=None, speed_guess: float | None = None) -> PointMassResult:
    """Minimum-time point mass from `start_m` (velocity `start_velocity`) through `waypoints_m`
    (M, 3) in order, each within its tolerance (0 = exactly), ending at the last one with
    `end_velocity` (None = free). `gravity` is the NED gravity vector (m/s^2), from the vehicle file.
    `N` intervals allocated by distance unless `segment_nodes` given."""
    start = np.asarray(start_m, float).ravel()
    W = np.atleast_2d(np.asarray(waypoints_m, float))
    M = W.shape[0]
    tol = np.broadcast_to(np.asarray(tolerances_m, float), (M,))
    g = np.asarray(gravity, float).ravel()
    if a_max <= 0:
        raise ValueError("a_max must be > 0")
    d = np.linalg.norm(np.diff(np.vstack([start, W]), axis=0), axis=1)
    if segment_nodes is None:
        segment_nodes = allocate_nodes(d, N if N is not None else 20 * M, MIN_PER_SEGMENT)
    nseg = np.asarray(segment_nodes, int)
    K = int(nseg.sum())
    seg_of = np.repeat(np.arange(M), nseg)
    pass_nodes = np.cumsum(nseg)

    P, V, F = ca.SX.sym("p", 3, K + 1), ca.SX.sym("v", 3, K + 1), ca.SX.sym("f", 3, K)
    Ts = ca.SX.sym("T", M)
    g_list, lbg, ubg = [], [], []

    def add(e, lo, hi):
        e = ca.vec(e)
        g_list.append(e)
        lbg.append(np.broadcast_to(lo, (e.numel(),)))
        ubg.append(np.broadcast_to(hi, (e.numel(),)))

    gd = ca.DM(g)
    for k in range(K):
        h = Ts[seg_of[k]] / nseg[seg_of[k]]
        a = F[:, k] + gd
        add(P[:, k + 1] - (P[:, k] + h * V[:, k] + 0.5 * h**2 * a), 0.0, 0.0)
        add(V[:, k + 1] - (V[:, k] + h * a), 0.0, 0.0)
        add(ca.sumsqr(F[:, k]) / a_max**2, -np.inf, 1.0)
    for j in range(M):
        e = P[:, pass_nodes[j]] - ca.DM(W[j])
        if tol[j] > 0:
            add(ca.sumsqr(e) / tol[j] ** 2, -np.inf, 1.0)
        else:
            add(e, 0.0, 0.0)
    w = ca.vertcat(ca.vec(P), ca.vec(V), ca.vec(F), Ts)
    nlp = {"x": w, "f": ca.sum1(Ts), "g": ca.vertcat(*g_list)}

    # bounds: start fixed, end velocity if given, segment times positive
    inf = np.inf
    lbP, ubP = np.full((3, K + 1), -inf), np.full((3, K + 1), inf)
    lbV, ubV = np.full((3, K + 1), -inf), np.full((3, K + 1), inf)
    lbP[:, 0] = ubP[:, 0] = start
    lbV[:, 0] = ubV[:, 0] = np.asarray(start_velocity, float)
    if end_velocity is not None:
        lbV[:, -1] = ubV[:, -1] = np.asarray(end_velocity, float)
    lbF, ubF = np.full((3, K), -a_max), np.full((3, K), a_max)
    lbT, ubT = np.full(M, 1e-3), np.full(M, inf)
    flat = lambda *a: np.concatenate([np.asarray(x).ravel(order="F") for x in a])
    lbw, ubw = flat(lbP, lbV, lbF, lbT), flat(ubP, ubV, ubF, ubT)

    # guess: along the polyline at a speed that a_max could reach over a typical segment
    vg = speed_guess or 0.5 * np.sqrt(a_max * max(np.median(d), 1e-3))
    T0 = np.maximum(d / vg, 0.05)
    P0, V0 = np.zeros((3, K + 1)), np.zeros((3, K + 1))
    P0[:, 0] = start
    pts = np.vstack([start, W])
    k0 = 0
    for j in range(M):
        s = np.arange(1, nseg[j] + 1) / nseg[j]
        P0[:, k0 + 1:k0 + nseg[j] + 1] = (pts[j][:, None] * (1 - s) + pts[j + 1][:, None] * s)
        V0[:, k0 + 1:k0 + nseg[j] + 1] = ((pts[j + 1] - pts[j]) / T0[j])[:, None]
        k0 += nseg[j]
    F0 = np.repeat(-g[:, None], K, axis=1)
    if np.linalg.norm(g) >= a_max:
        F0 *= 0.9 * a_max / np.linalg.norm(g)
    w0 = np.clip(flat(P0, V0, F0, T0), lbw, ubw)

    solver = ca.nlpsol("pointmass", "ipopt", nlp, IPOPT_OPTIONS)
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    st = solver.stats()
    x = np.asarray(sol["x"]).ravel()
    n3 = 3 * (K + 1)
    p = x[:n3].reshape(K + 1, 3)
    v = x[n3:2 * n3].reshape(K + 1, 3)
    f = x[2 * n3:2 * n3 + 3 * K].reshape(K, 3)
    T = x[2 * n3 + 3 * K:]
    h = T[seg_of] / nseg[seg_of]
    t = np.concatenate([[0.0], np.cumsum(h)])
    return PointMassResult(t=t, p=p, v=v, f=f, segment_times=T, segment_nodes=nseg, pass_nodes=pass_nodes,
                           success=bool(st["success"]), iterations=int(st["iter_count"]),
                           status=str(st["return_status"]), gravity=g)


def bang_bang_time(distance: float, a_accel: float, a_decel: float) -> float:
    """Rest-to-rest minimum time (s) over `distance` (m) along a line with accelerations a_accel then
    a_decel (m/s^2) (analytic)."""
    return float(np.sqrt(2.0 * distance * (a_accel + a_decel) / (a_accel * a_decel)))
