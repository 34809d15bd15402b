"""The acceptance check of a solved flight: does the grid resolve the continuous dynamics?

One rule for every problem (`check`):

- **Re-simulation, restarted at every node.** Each interval k is integrated again from its NLP node
  x_k under its input u_k with the fine integrator (RK4, `RESIM_SUBSTEPS` steps per interval, the
  continuous model, no quaternion renormalisation). The distance of that end point from the next
  node x_{k+1} is the error of the discretisation itself, one figure per interval; the largest is
  `max_resimulation_error_m`. An interval whose error exceeds `RESIM_TOL_M` fails the flight.
- **Waypoints** are checked on that node-restarted path (`check_passes`): every waypoint in order,
  within its tolerance.
- **Open-loop drift**, information and not a verdict: the inputs replayed open loop from x_0 over
  the whole flight. A quadrotor is open-loop unstable, so every per-interval error, however small,
  grows along the flight: a long, correct flight drifts far (tracking in closed loop is what tells
  whether it can be flown). Its largest distance from the nodes is `open_loop_drift_m`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..integrators import discretise
from ..simulation import simulate
from .constraints import waypoint_arrays
from .transcription import MODEL_CACHE_SIZE

RESIM_SUBSTEPS = 16  # RK4 substeps per shooting interval in the re-simulation
RESIM_TOL_M = 0.01  # largest per-interval position error (m) of an accepted flight
RESIM_FAILED_STATUS = "Resimulation_Error_Above_Tolerance"
MISSED_STATUS = "Waypoint_Missed_On_Resimulation"


@dataclass
class Acceptance:
    """The acceptance check of a solution: the re-simulation restarted at every node (`resim_t` in s,
    `resim_X` in the model state order: NED position, body velocity, attitude, body rates) and its
    per-interval position error `interval_error_m` (m), the open-loop replay from x_0 and its drift
    `open_loop_drift_m` (m), and, for waypoint flights, the passes, `pass_times_s` and `lap_times_s` (s)."""
    resim_t: np.ndarray  # (N*(M+1)+1,) times of the node-restarted path (node times appear twice)
    resim_X: np.ndarray  # its states
    interval_error_m: np.ndarray  # (N,) |p_k(end of interval) - p_{k+1}|
    open_loop_t: np.ndarray
    open_loop_X: np.ndarray
    open_loop_drift_m: float
    passes: list = field(default_factory=list)
    pass_times_s: np.ndarray | None = None
    lap_times_s: list = field(default_factory=list)

    @property
    def max_resimulation_error_m(self) -> float:
        """The largest per-interval position error (m) of the node-restarted re-simulation (0 for N = 0);
        the flight is accepted when it is at most RESIM_TOL_M."""
        return float(np.max(self.interval_error_m)) if self.interval_error_m.size else 0.0

    @property
    def failure(self) -> str | None:
        """None when accepted, else the status that says why not: a per-interval re-simulation error
        above RESIM_TOL_M (m), or a waypoint whose tolerance ball (m) the re-simulated path missed."""
        if not self.max_resimulation_error_m <= RESIM_TOL_M:
            return RESIM_FAILED_STATUS
        if self.passes and not all(p["passed"] for p in self.passes):
            return MISSED_STATUS
        return None


def resimulate(model, x0: np.ndarray, U: np.ndarray, h, substeps: int = RESIM_SUBSTEPS):
    """Integrate the continuous model (no quaternion renormalisation) open loop from x0 under the
    piecewise-constant inputs U (N, nu), with RK4 and `substeps` steps per interval of length h (s;
    a scalar or one per interval), through `quadopt.simulation.simulate` (compiled loop).

    Returns (t_fine, X_fine) with N*substeps + 1 samples; X_fine[::substeps] are the nodes.
    """
    N = U.shape[0]
    steps = np.repeat(np.broadcast_to(np.asarray(h, float), (N,)) / substeps, substeps)
    traj = simulate(model, x0, None, steps, inputs=np.repeat(U, substeps, axis=0), switching=False)
    return traj.t, traj.x


_RESTART_CACHE: dict = {}


def _restart_function(model, substeps: int, N: int) -> ca.Function:
    """(X_k (nx, N), U (nu, N*M), h (1, N*M)) -> the M substep states of every interval (nx, N*M)."""
    key = (id(model.f), substeps, N)
    hit = _RESTART_CACHE.get(key)
    if hit is not None and hit[0] is model.f:
        return hit[1]
    fn = discretise(model.f, "rk4", 1).mapaccum(substeps).map(N)
    _RESTART_CACHE[key] = (model.f, fn)
    while len(_RESTART_CACHE) > MODEL_CACHE_SIZE:
        del _RESTART_CACHE[next(iter(_RESTART_CACHE))]
    return fn


def node_restarted(model, X: np.ndarray, U: np.ndarray, h: np.ndarray, substeps: int = RESIM_SUBSTEPS):
    """Every interval re-integrated from its node: (t, path, per-interval position error (m)).

    X (N+1, nx) nodes, U (N, nu) inputs, h (N,) interval lengths (s). The path lists, per interval
    k, the node x_k and the `substeps` fine states after it, then x_N: (N*(M+1)+1, nx)."""
    N, M = U.shape[0], int(substeps)
    h = np.asarray(h, float).ravel()
    fn = _restart_function(model, M, N)
    sub = np.asarray(fn(X[:-1].T, np.repeat(U, M, axis=0).T, np.repeat(h / M, M)[None, :])).T  # (N*M, nx)
    sub = sub.reshape(N, M, -1)
    err = np.linalg.norm(sub[:, -1, 0:3] - X[1:, 0:3], axis=1)
    path = np.concatenate([X[:-1, None, :], sub], axis=1).reshape(N * (M + 1), -1)
    path = np.vstack([path, X[-1:]])
    t0 = np.concatenate([[0.0], np.cumsum(h)])
    tt = t0[:-1, None] + np.arange(M + 1)[None, :] * (h / M)[:, None]
    t = np.concatenate([tt.ravel(), t0[-1:]])
    return t, path, err


def check(spec, model, X: np.ndarray, U: np.ndarray, h: np.ndarray, substeps: int = RESIM_SUBSTEPS,
          pass_nodes=None) -> Acceptance:
    """The acceptance check of a flight (nodes X (N+1, nx), inputs U (N, nu), lengths h (N,) s):
    node-restarted re-simulation, waypoint passes on it, open-loop drift (see the module docstring).
    `pass_nodes`: the node assigned to each waypoint (for `pass_times_s`)."""
    t, path, err = node_restarted(model, X, U, h, substeps)
    t_ol, X_ol = resimulate(model, X[0], U, h, substeps)
    drift = float(np.max(np.linalg.norm(X_ol[::substeps, 0:3] - X[:, 0:3], axis=1)))
    acc = Acceptance(resim_t=t, resim_X=path, interval_error_m=err, open_loop_t=t_ol, open_loop_X=X_ol,
                     open_loop_drift_m=drift)
    if spec.waypoints:
        W, tol = waypoint_arrays(spec)
        acc.passes = check_passes(t, path[:, 0:3], W, tol)
        if pass_nodes is not None:
            t_nodes = np.concatenate([[0.0], np.cumsum(h)])
            acc.pass_times_s = t_nodes[np.asarray(pass_nodes, int)]
            acc.lap_times_s = lap_times(spec, acc.pass_times_s)
    return acc


def _segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Distance from c to each segment [a_i, b_i], and the parameter in [0, 1] of the closest point."""
    d = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    s = np.clip(np.einsum("ij,ij->i", c - a, d) / L2, 0.0, 1.0)
    return np.linalg.norm(a + s[:, None] * d - c, axis=1), s


def check_passes(t: np.ndarray, P: np.ndarray, W: np.ndarray, tol: np.ndarray) -> list[dict]:
    """For each waypoint in order: does the path (the polyline through samples P at times t) enter
    its tolerance ball after the previous waypoint's entry? The first such visit gives `closest_m`
    (closest distance during that visit) and `time_s` (the time of that closest approach).
    `passed` is False (and the remaining ones are not checked) if it never gets within tolerance.
    Searching from the earliest entry is what makes the greedy order check exact: if any increasing
    sequence of passing times exists, this one does."""
    out, i0 = [], 0
    for j in range(len(W)):
        a, b = P[i0:-1], P[i0 + 1:]
        dist, s = _segment_distance(a, b, W[j])
        inside = np.nonzero(dist <= tol[j])[0]
        if inside.size == 0:
            out.append({"index": j, "passed": False, "time_s": None, "closest_m": float(dist.min()),
                        "tolerance_m": float(tol[j])})
            for jj in range(j + 1, len(W)):
                out.append({"index": jj, "passed": False, "time_s": None, "closest_m": None,
                            "tolerance_m": float(tol[jj])})
            return out
        i = inside[0]
        # the closest approach while still in the ball's vicinity (until the path leaves it)
        leave = np.nonzero(dist[i:] > tol[j])[0]
        stop = i + (leave[0] if leave.size else dist.size - i)
        kbest = i + int(np.argmin(dist[i:stop]))
        tt = t[i0 + kbest] + s[kbest] * (t[i0 + kbest + 1] - t[i0 + kbest])
        out.append({"index": j, "passed": True, "time_s": float(tt), "closest_m": float(dist[kbest]),
                    "tolerance_m": float(tol[j])})
        i0 = i0 + i
    return out


def lap_times(spec, pass_times: np.ndarray) -> list[float]:
    """Times (s) between consecutive passes of the same waypoint position (one per repeated gate);
    `pass_times` (s) per waypoint."""
    W, _ = waypoint_arrays(spec)
    laps = []
    for j in range(len(W)):
        prev = [i for i in range(j) if np.allclose(W[i], W[j])]
        if prev:
            laps.append(float(pass_times[j] - pass_times[prev[-1]]))
    return laps
