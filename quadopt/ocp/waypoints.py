"""Ordered waypoints passed within a tolerance, passing times free: fixed node assignment with free
segment times, warm-started from a point-mass solve.

Formulation, and why not CPC. Foehn et al.'s complementary progress constraints (CPC) give every
node a progress variable per waypoint plus complementarity constraints; a plain CasADi version,
measured on this machine (`quadopt bench circuit` lists the figures), needed 69 s at N = 200,
minutes at N = 400, with poor local optima and gates missed through the relaxation. Here instead:

* the flight is cut into one *segment* per waypoint; segment j owns N_j shooting intervals and
  waypoint j is the last node k_j of it, with the smooth inequality ||p(k_j) - w_j|| <= tol_j
  (minus `PASS_MARGIN`, see below); a fixed final position (`[final] position_m`) adds one more
  segment, from the last waypoint to it, ending at node N with the final conditions;
* segment j lasts D_j, a free decision variable of the time grid (`quadopt.ocp.grid.SegmentedGrid`:
  every interval of segment j lasts D_j / N_j), so every passing time is free; the total time is
  free in [min_s, max_s] or fixed (`[time] fixed_s` / `fixed_from`, e.g. an energy-optimal flight in
  a given time);
* N_j comes from a point-mass minimum-time solve (`quadopt.ocp.pointmass`, the same segment
  formulation, < 1 s) proportionally to its segment times, and that solve is also the initial guess
  (positions, velocities, attitude from the thrust direction, rotor thrust from its magnitude);
  the guessed attitude starts from the fixed initial one and stays sign-continuous (see
  `guess_from_point_mass`: getting this wrong cost 2.4 % on the circuit, a local optimum);
* what is solved after that (a watched first solve, a continuation from coarser grids when it
  fails, re-allocation rounds on request, several starts) is `quadopt.ocp.strategy`'s; measured
  there, re-allocating the nodes from the solved segment times gains 0.01-0.02 % at N = 300.

This module is a client of the transcription like any other: `plan_flight` gives the segmented
grid and the initial guess, `quadopt.ocp.solve.build_problem` builds the usual transcription on that
grid, and the registered builder `constraints.waypoints` adds the waypoint rows at the grid's
segment ends. Objectives (time, energy, effort) and both backends work as for any problem.

No progress variables, no complementarity, no relaxation: the NLP is as smooth and small as a
free-time hop with M - 1 extra scalars; the only combinatorial choice (which node passes which gate)
is made by a solve that is exact for the point mass. In the limit of fine grids its optimum is the
CPC optimum (passing times are free in both).

What "passes within tolerance" means (`quadopt.ocp.acceptance.check_passes`): on the re-simulated
path p(t), restarted at every node (RK4 with fine substeps of the optimal inputs, no quaternion
renormalisation), there are times
t_1 < t_2 < ... < t_M with ||p(t_j) - w_j|| <= tol_j. It is decided greedily (the earliest entry
into ball j after t_{j-1}) on the polyline through the fine samples, with exact point-to-segment
distances. The NLP asks the node to be within tol_j - PASS_MARGIN so that the re-simulation error
(at most `RESIM_TOL_M` = 1 cm per interval in an accepted flight) cannot push a pass over the
tolerance.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .. import interrupt, rotations
from ..errors import ProblemError
from .constraints import planning_margin_m, waypoint_arrays
from .grid import SegmentedGrid
from .pointmass import PointMassResult, allocate_nodes, solve_point_mass
from .spec import ProblemSpec, attitude_states

MIN_INTERVALS_PER_SEGMENT = 3
H_MIN_S = 1e-4  # the shortest interval a segment duration allows (s): keeps every h_k > 0


# ------------------------------------------------------------------------------------------------
# initial guess from the point mass
# ------------------------------------------------------------------------------------------------
def _attitude_from_thrust(f: np.ndarray, yaw: float) -> np.ndarray:
    """R_v^b whose body -z axis points along the thrust acceleration f, heading close to `yaw`."""
    n = np.linalg.norm(f)
    zb = -f / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])
    c = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    xb = c - c.dot(zb) * zb
    if np.linalg.norm(xb) < 1e-6:
        xb = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
        xb = xb - xb.dot(zb) * zb
    xb /= np.linalg.norm(xb)
    yb = np.cross(zb, xb)
    return np.column_stack([xb, yb, zb]).T  # rows = body axes in NED: R_v^b


def guess_from_point_mass(model, pm: PointMassResult, seg_nodes: np.ndarray, yaw: float = 0.0,
                          initial_attitude=None):
    """States (N+1, nx) and inputs (N, nu) for `model` on the segment grid `seg_nodes`, sampled from
    the point-mass flight segment by segment (same fraction of each segment's duration).

    `initial_attitude` (a quaternion for the quaternion model, Euler angles otherwise; None = free)
    is the fixed start attitude: the guessed attitude sequence starts from it and stays continuous,
    q and -q being told apart by the sign nearest the previous node. Without that, a start at yaw
    180 deg (q = (0, 0, 0, 1), on the hemisphere boundary of `dcm_to_quat`) got guesses on the far
    hemisphere: the solver then rotated 360 - 70 deg the long way, over the top (measured on the
    circuit at N <= 300: a first segment 0.95 s instead of 0.71 s, a local optimum 2.4 % slow)."""
    t_pass = np.concatenate([[0.0], pm.t[pm.pass_nodes]])
    taus = [np.array([0.0])]
    for j, n in enumerate(seg_nodes):
        s = np.arange(1, n + 1) / n
        taus.append(t_pass[j] + s * (t_pass[j + 1] - t_pass[j]))
    tau = np.concatenate(taus)
    p, v, _ = pm.sample(tau)
    f_int = pm.sample(0.5 * (tau[:-1] + tau[1:]))[2]  # thrust over each interval
    f_node = np.vstack([f_int[:1], 0.5 * (f_int[:-1] + f_int[1:]), f_int[-1:]])
    N = tau.size - 1
    X = np.zeros((N + 1, model.nx))
    X[:, 0:3] = p
    kind, sl = model.attitude_kind, model.layout
    A = np.zeros((N + 1, kind.size))
    for k in range(N + 1):
        R = _attitude_from_thrust(f_node[k], yaw)
        X[k, sl.velocity] = R @ v[k]
        A[k] = np.asarray(kind.from_dcm(R), float).ravel()
    if initial_attitude is not None:  # the fixed start (free components keep the guess)
        a0 = np.asarray(initial_attitude, float).ravel()
        A[0] = np.where(np.isfinite(a0), a0, A[0])
    A = kind.continuous(A)  # no 2 pi jumps in an angle, no q -> -q
    X[:, sl.attitude] = A
    if kind.unit_norm:  # body rates from consecutive quaternions (Euler guesses keep zero rates)
        dt = np.diff(tau)
        for k in range(N):
            conj = A[k] * np.array([1, -1, -1, -1])
            dq = np.asarray(rotations.quat_multiply(conj, A[k + 1]), float).ravel()
            X[k, sl.rates] = 2.0 * dq[1:] / max(dt[k], 1e-9)
        X[N, sl.rates] = X[N - 1, sl.rates]
    m = model.vehicle.mass_kg
    U = np.repeat(model.u_hover[None, :], N, axis=0)
    if model.inputs == "thrust":
        per_rotor = m * np.linalg.norm(f_int, axis=1) / len(model.u_hover)
        U = np.clip(per_rotor[:, None] * np.ones((1, model.nu)), model.u_lb, model.u_ub)
    return X, U, np.diff(tau)


# ------------------------------------------------------------------------------------------------
# the problem
# ------------------------------------------------------------------------------------------------
def _check_spec(spec: ProblemSpec) -> None:
    if not spec.waypoints:
        raise ProblemError(f"{spec.path}: key 'waypoints': expected at least one [[waypoints]] table")
    if spec.rotation_rad:
        raise ProblemError(f"{spec.path}: key 'rotation': not supported together with waypoints")
    if spec.initial.position_m is None or any(v is None for v in spec.initial.position_m):
        raise ProblemError(f"{spec.path}: key 'initial.position_m': waypoint problems need a full start position")
    for w in spec.waypoints:
        if w.tolerance_m <= planning_margin_m(spec):
            raise ProblemError(f"{spec.path}: key 'waypoints.tolerance_m': expected > {planning_margin_m(spec):g} m "
                               f"(2 cm for the re-simulation plus gate_margin_m)")
    N = spec.intervals
    M = len(spec.waypoints) + (final_point(spec) is not None)  # segments
    if N < M * MIN_INTERVALS_PER_SEGMENT:
        raise ProblemError(f"{spec.path}: key 'grid.intervals': expected >= {M * MIN_INTERVALS_PER_SEGMENT} "
                           f"({MIN_INTERVALS_PER_SEGMENT} per segment, one per waypoint and one to a "
                           f"fixed final position), got {N}")


def max_thrust_acceleration(model) -> float:
    """The largest thrust acceleration (m/s^2) of the vehicle: all rotors at thrust_max_N over mass_kg."""
    veh = model.vehicle
    return veh.n_rotors * veh.thrust_max_N / veh.mass_kg


def final_point(spec: ProblemSpec) -> np.ndarray | None:
    """The fixed final position (3,) (m, NED) of a waypoint spec, or None when the end is free.

    With a final position the flight gets one more segment, from the last waypoint to it: the last
    node is then the final point's, not the last waypoint's (the two conditions would otherwise
    fall on the same node and contradict each other)."""
    p = spec.final.position_m
    if p is None or all(v is None for v in p):
        return None
    if any(v is None for v in p):
        raise ProblemError(f"{spec.path}: key 'final.position_m': with waypoints, give all three "
                           f"components or none (got {list(p)})")
    return np.asarray(p, float)


def point_mass_for(spec: ProblemSpec, model, N: int) -> PointMassResult:
    """The point-mass minimum-time flight of a waypoint spec (same start, waypoints, tolerances),
    ending exactly at the final position if the spec fixes one; positions in m, NED, times in s."""
    W, tol = waypoint_arrays(spec)
    tol = tol - planning_margin_m(spec)
    pf = final_point(spec)
    if pf is not None:
        W, tol = np.vstack([W, pf]), np.append(tol, 0.0)
    v0 = np.zeros(3)  # waypoint problems start at hover or at rest
    end_v = np.zeros(3) if spec.final.hover else None
    return solve_point_mass(np.array(spec.initial.position_m, float), W, tol,
                            max_thrust_acceleration(model), start_velocity=v0, end_velocity=end_v,
                            gravity=np.array([0.0, 0.0, model.vehicle.gravity_m_s2]), N=N)


# ------------------------------------------------------------------------------------------------
# solve
# ------------------------------------------------------------------------------------------------
def _initial_attitude(spec: ProblemSpec, model, yaw_guess: float = 0.0):
    """The start attitude of the guess in the model's attitude states: the fixed one (NaN where
    free), level at `yaw_guess` (rad) when only the yaw is free and free angles leave no state free
    on their own (the quaternion), None when the start attitude is free."""
    b = spec.initial
    if b.quaternion is not None:  # only quaternion models accept one (quadopt.ocp.spec)
        return np.asarray(b.quaternion, float)
    if b.euler_rad is None:
        return None
    a = attitude_states(model.attitude_kind, b.euler_rad)
    if a is None and b.yaw_free:
        return model.attitude_kind.level(yaw_guess)
    return a




@dataclasses.dataclass
class WaypointPlan:
    """What a waypoint flight brings to the transcription: its segmented grid, the initial guess
    (states (N+1, nx), inputs (N, nu), interval lengths (N,) s) and the point-mass flight both come
    from, with the wall time that solve took (s)."""

    grid: SegmentedGrid
    guess: tuple
    point_mass: PointMassResult
    point_mass_time_s: float

    @property
    def segment_nodes(self) -> np.ndarray:
        """Intervals per segment (integers) of the plan's grid."""
        return self.grid.segment_nodes


def plan_flight(spec: ProblemSpec, model, T_fixed: float | None = None) -> WaypointPlan:
    """The point-mass solve, the node allocation (a segmented grid) and the guess of a waypoint spec.
    `T_fixed` (s): a fixed total time (the guess is the point-mass flight slowed down to it). The
    guess heads at the initial yaw (0 when it is free; `guess_at_yaw` gives others)."""
    _check_spec(spec)
    N = spec.intervals
    t0 = time.perf_counter()
    with interrupt.deferred("interrupt: stopping after the point-mass solve (well under a second)"):
        pm = point_mass_for(spec, model, N)
        if interrupt.requested():  # its iterate is only a guess: nothing worth saving
            raise KeyboardInterrupt
    pm_time = time.perf_counter() - t0
    if not pm.success:
        raise ProblemError(f"{spec.path}: the point-mass guess did not solve ({pm.status}); "
                           "are the waypoints reachable?")
    if T_fixed is not None and T_fixed < pm.total_time:
        raise ProblemError(f"{spec.path}: key 'time': a fixed time of {T_fixed:.4g} s is below the point-mass "
                           f"lower bound {pm.total_time:.4g} s: no flight can pass the waypoints in it")
    seg_nodes = allocate_nodes(pm.segment_times, N, MIN_INTERVALS_PER_SEGMENT)
    T_min, T_max = (spec.time_min_s, spec.time_max_s) if T_fixed is None else (T_fixed, T_fixed)
    grid = SegmentedGrid(seg_nodes, T_min, T_max, D_min=H_MIN_S * seg_nodes, D_max=T_max)
    plan = WaypointPlan(grid=grid, guess=None, point_mass=pm, point_mass_time_s=pm_time)
    plan.guess = guess_at_yaw(spec, model, plan, initial_yaw(spec))
    grid.guess = grid.values_from_h(plan.guess[2])
    return plan


def initial_yaw(spec: ProblemSpec) -> float:
    """The fixed initial yaw (rad), 0 when it is free."""
    e = spec.initial.euler_rad
    return e[2] if e and e[2] is not None else 0.0


def guess_at_yaw(spec: ProblemSpec, model, plan: WaypointPlan, yaw: float) -> tuple:
    """The guess (states (N+1, nx), inputs (N, nu), lengths (N,) s) of a plan's point-mass flight on
    its grid, its attitude heading at `yaw` (rad; a free start yaw starts level there), slowed down
    to a fixed total time if the grid has one."""
    X, U, h = guess_from_point_mass(model, plan.point_mass, plan.grid.segment_nodes, yaw,
                                    _initial_attitude(spec, model, yaw))
    T_fixed = plan.grid.T_fixed
    if T_fixed is not None:  # the same path flown slower: lengths stretched, speeds and rates shrunk
        c = T_fixed / float(np.sum(h))
        h = h * c
        X = X.copy()
        X[:, model.layout.velocity] /= c
        X[:, model.layout.rates] /= c
    return X, U, h
