"""Ordered waypoints passed within a tolerance, passing times free: fixed node assignment with free
segment times, warm-started from a point-mass solve.

Formulation, and why not CPC. Foehn et al.'s complementary progress constraints (CPC) give every
node a progress variable per waypoint plus complementarity constraints; DESIGN §5 measured a plain
CasADi version needing 69 s at N = 200, minutes at N = 400, poor local optima, and gates missed
through the relaxation. Here instead:

* the flight is cut into one *segment* per waypoint; segment j owns N_j shooting intervals and
  waypoint j is the last node k_j of it, with the smooth inequality ||p(k_j) - w_j|| <= tol_j
  (minus `PASS_MARGIN`, see below); a fixed final position (`[final] position_m`) adds one more
  segment, from the last waypoint to it, ending at node N with the final conditions;
* every interval of segment j lasts dt_j, a free decision variable (intervals of one segment are
  tied equal by linear equalities), so every passing time t_j = sum of segment durations is free;
* N_j comes from a point-mass minimum-time solve (`quadopt.ocp.pointmass`, the same segment
  formulation, < 1 s) proportionally to its segment times, and that solve is also the initial guess
  (positions, velocities, attitude from the thrust direction, rotor thrust from its magnitude);
  the guessed attitude starts from the fixed initial one and stays sign-continuous (see
  `guess_from_point_mass`: getting this wrong cost 2.4 % on the circuit, a local optimum);
* one solve, no re-allocation. A second solve on nodes re-allocated from the first solution's
  segment times was tried (removed): it gained about 0.1 %, and at N = 240 IPOPT did not converge
  from the interpolated point. With the guess fixed, N = 300 is within 0.1 % of N = 1200 anyway.

`quadopt.ocp.solve.build_problem` dispatches specs with waypoints here (`build_waypoint_problem` ->
`WaypointFlight`, whose `solve()` gives a `Solution` subclass carrying the pass report), and the
registered builder `constraints.waypoints` adds the waypoint rows (`add_waypoint_constraints`) on
this segment transcription. With `solver="fatrop"` the same NLP is solved by fatrop, the segment
time ties and the total time written stage-wise (`quadopt.ocp.fatrop_waypoints`).

No progress variables, no complementarity, no relaxation: the NLP is as smooth and small as a
free-time hop with M - 1 extra scalars; the only combinatorial choice (which node passes which gate)
is made by a solve that is exact for the point mass. In the limit of fine grids its optimum is the
CPC optimum (passing times are free in both).

How time enters the transcription without changing it. `Transcription` steps with one h = T/N.
The model is *time-scaled* (`time_scaled_model`): an extra input sigma_k per interval, and
f_s(x, (u, sigma)) = sigma * DT_ref * f(x, u) integrated over a unit step, which is exactly RK on f
with step sigma_k * DT_ref. The transcription runs with a fixed time T = N (h = 1); sigma is bounded
like any input. (A native per-interval time in `Transcription` would remove the N extra inputs.)

What "passes within tolerance" means (`check_passes`): on the continuous re-simulated path p(t)
(RK4 with fine substeps of the optimal inputs, no quaternion renormalisation), there are times
t_1 < t_2 < ... < t_M with ||p(t_j) - w_j|| <= tol_j. It is decided greedily (the earliest entry
into ball j after t_{j-1}) on the polyline through the fine samples, with exact point-to-segment
distances. The NLP asks the node to be within tol_j - PASS_MARGIN so that the re-simulation error
(under 1 cm on the shipped grids; the open-loop error grows along a long flight) cannot push a pass over the tolerance.
"""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np

from .. import rotations
from ..dynamics import build_model
from ..errors import ProblemError
from ..vehicle import load_vehicle
from ..naming import c_identifier
from . import constraints, objectives
from .pointmass import PointMassResult, allocate_nodes, solve_point_mass
from .solution import Solution, max_position_error, resimulate
from .spec import ProblemSpec, Waypoint, load_problem
from .transcription import Transcription

PASS_MARGIN_M = 0.02  # NLP tolerance = tol - margin: absorbs a re-simulation error up to 2 cm
MIN_INTERVALS_PER_SEGMENT = 3
SIGMA_BOUNDS = (0.02, 50.0)  # interval length / DT_ref
RESIM_SUBSTEPS = 32
# IPOPT: quadopt.ocp.solve.IPOPT_OPTIONS with the adaptive barrier. Measured on the circuit (iterations,
# IPOPT s): adaptive N=300 68, 2.5 s; N=600 117, 8.8 s; N=1200 170, 32 s, all solved. monotone:
# N=200 hit 3000 iterations (failed), N=300 103, 4.0 s, N=1200 2345 iterations, 399 s.
IPOPT_OVERRIDES = {"mu_strategy": "adaptive"}


def waypoint_arrays(spec: ProblemSpec) -> tuple[np.ndarray, np.ndarray]:
    W = np.array([w.position_m for w in spec.waypoints], float).reshape(-1, 3)
    tol = np.array([w.tolerance_m for w in spec.waypoints], float)
    return W, tol


# ------------------------------------------------------------------------------------------------
# time-scaled model
# ------------------------------------------------------------------------------------------------
def time_scaled_model(model, dt_ref: float):
    """The model with one more input sigma: f_s(x, (u, sigma)) = sigma * dt_ref * f(x, u)."""
    x = ca.SX.sym("x", model.nx)
    u = ca.SX.sym("u", model.nu + 1)
    extra = [ca.SX.sym("p", model.f.sparsity_in(2).shape)] if model.f.n_in() == 3 else []
    xdot = u[-1] * dt_ref * model.f.call([x, u[:-1]] + extra)[0]
    names = ["x", "u"] + (["p"] if extra else [])
    f = ca.Function("f_ts", [x, u] + extra, [xdot], names, ["xdot"])
    return dataclasses.replace(
        model, f=f, inputs=model.inputs + "_ts", input_names=model.input_names + ("sigma",),
        input_units=model.input_units + ("1",),
        u_lb=np.append(model.u_lb, SIGMA_BOUNDS[0]), u_ub=np.append(model.u_ub, SIGMA_BOUNDS[1]),
        u_hover=np.append(model.u_hover, 1.0))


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
    qs = []
    q_init = None
    if initial_attitude is not None and model.attitude == "quaternion":
        q_init = np.asarray(initial_attitude, float).ravel()
    for k in range(N + 1):
        R = _attitude_from_thrust(f_node[k], yaw)
        X[k, 3:6] = R @ v[k]
        if model.attitude == "quaternion":
            q = np.asarray(rotations.dcm_to_quat(R), float).ravel()
            if k == 0 and q_init is not None:
                q = q_init
            if qs and np.dot(q, qs[-1]) < 0:
                q = -q
            qs.append(q)
            X[k, 6:10] = q
        elif model.attitude == "euler123":
            X[k, 6:9] = np.asarray(rotations.dcm_to_euler123(R), float).ravel()
        else:
            X[k, 6:9] = np.asarray(rotations.dcm_to_euler121(R), float).ravel()
    if model.attitude != "quaternion":  # continuous angles (no 2 pi jumps), from the start attitude
        A = X[:, 6:9]
        if initial_attitude is not None:
            a0 = np.asarray(initial_attitude, float).ravel()
            A[0] = np.where(np.isfinite(a0), a0, A[0])
        X[:, 6:9] = np.unwrap(A, axis=0)
    if model.attitude == "quaternion":  # body rates from consecutive attitudes
        Q = np.array(qs)
        dt = np.diff(tau)
        for k in range(N):
            conj = Q[k] * np.array([1, -1, -1, -1])
            dq = np.asarray(rotations.quat_multiply(conj, Q[k + 1]), float).ravel()
            X[k, 10:13] = 2.0 * dq[1:] / max(dt[k], 1e-9)
        X[N, 10:13] = X[N - 1, 10:13]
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
    if not spec.free_time:
        raise ProblemError(f"{spec.path}: key 'time': waypoint problems need free = true (passing times are free)")
    for term, w in spec.objective:
        if term != "time" and w > 0:
            raise ProblemError(f"{spec.path}: key 'objective.{term}': waypoint problems support only "
                               f"objective.time so far (got {term} = {w})")
    if spec.rotation_rad:
        raise ProblemError(f"{spec.path}: key 'rotation': not supported together with waypoints")
    if spec.initial.position_m is None or any(v is None for v in spec.initial.position_m):
        raise ProblemError(f"{spec.path}: key 'initial.position_m': waypoint problems need a full start position")
    for w in spec.waypoints:
        if w.tolerance_m <= PASS_MARGIN_M:
            raise ProblemError(f"{spec.path}: key 'waypoints.tolerance_m': expected > {PASS_MARGIN_M} m")


def reference_step(dt: float) -> float:
    """The power of two nearest to dt: sigma = dt_k / DT_ref stays near 1 (IPOPT scaling), and the
    time-scaled step Functions (which contain DT_ref) are the same, so compiled once, for every
    problem and grid with a similar step."""
    return float(2.0 ** np.round(np.log2(dt)))


def max_thrust_acceleration(model) -> float:
    veh = model.vehicle
    return veh.n_rotors * veh.thrust_max_N / veh.mass_kg


def final_point(spec: ProblemSpec) -> np.ndarray | None:
    """The fixed final position (3,) of a waypoint spec, or None when the end is free.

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
    ending exactly at the final position if the spec fixes one."""
    W, tol = waypoint_arrays(spec)
    tol = tol - PASS_MARGIN_M
    pf = final_point(spec)
    if pf is not None:
        W, tol = np.vstack([W, pf]), np.append(tol, 0.0)
    v0 = np.zeros(3)  # waypoint problems start at hover or at rest
    end_v = np.zeros(3) if spec.final.hover else None
    return solve_point_mass(np.array(spec.initial.position_m, float), W, tol,
                            max_thrust_acceleration(model), start_velocity=v0, end_velocity=end_v,
                            gravity=np.array([0.0, 0.0, model.vehicle.gravity_m_s2]), N=N)


class SegmentTranscription(Transcription):
    """`Transcription` on the time-scaled model, with the non-dynamics terms kept in the VM.

    Those terms (objective gradient, waypoint rows, time ties) are sparse and cheap, but their
    compiled size grows with N, and so does gcc's time: measured on a cold cache, nlp_grad_f alone
    (6,016 instructions at N = 300) took 8 s to compile and the N = 1200 terms minutes, again for
    every new N, for no gain (IPOPT 2.55 s at N = 300 either way). The per-interval step Functions
    (independent of N) are still compiled and cached."""

    def _maybe_compile(self, f):
        return f


def add_waypoint_constraints(tr, spec: ProblemSpec) -> None:
    """The waypoint rows on a segment transcription (`tr.segment_nodes` set by `WaypointProblem`):
    interval lengths tied equal within each segment, and the last node of segment j inside the
    (margin-reduced) ball of waypoint j. `constraints.waypoints` (the registered builder) calls this."""
    seg_nodes = np.asarray(tr.segment_nodes, int)
    sigma = tr.U[tr.model.nu - 1, :]  # the time-scaled model's last input
    seg_of = np.repeat(np.arange(len(seg_nodes)), seg_nodes)
    same = np.nonzero(seg_of[1:] == seg_of[:-1])[0]
    if same.size:
        tr.add_constraint("segment_time_equal", sigma[0, same.tolist()] - sigma[0, (same + 1).tolist()], 0.0, 0.0)
    W, tol = waypoint_arrays(spec)
    for j, k in enumerate(np.cumsum(seg_nodes)[:len(W)]):  # a final segment, if any, ends at [final]
        d = tr.X[0:3, int(k)] - ca.DM(W[j])
        tr.add_constraint(f"waypoint_{j}", ca.sumsqr(d) / (tol[j] - PASS_MARGIN_M) ** 2, -np.inf, 1.0)


class WaypointProblem:
    """Time-scaled transcription + solver for a waypoint spec on a given node allocation: IPOPT, or
    fatrop on the same NLP written stage-wise (`quadopt.ocp.fatrop_waypoints`; no progress line)."""

    def __init__(self, spec: ProblemSpec, model, seg_nodes, dt_ref: float, compiled: bool = True,
                 ipopt_options: dict | None = None, progress: bool = False, solver: str = "ipopt",
                 fatrop_options: dict | None = None):
        from .solve import IPOPT_OPTIONS, _Progress
        t0 = time.perf_counter()
        self.spec, self.model, self.dt_ref = spec, model, float(dt_ref)
        self.seg_nodes = np.asarray(seg_nodes, int)
        self.pass_nodes = np.cumsum(self.seg_nodes)[:len(spec.waypoints)]
        N = int(self.seg_nodes.sum())
        self.N = N
        self.ts_model = time_scaled_model(model, self.dt_ref)
        tr = SegmentTranscription(self.ts_model, N, spec.integrator, spec.substeps, free_time=False,
                           T_fixed=float(N), compiled=compiled)
        tr.segment_nodes = self.seg_nodes  # read by constraints.waypoints -> add_waypoint_constraints
        for builder in constraints.BUILDERS:
            builder(tr, spec)
        total = self.dt_ref * ca.sum2(tr.U[model.nu, :])
        tr.add_constraint("time_range", total, spec.time_min_s, spec.time_max_s)
        tr.add_objective("time", total, 1.0)
        self.tr = tr
        self.solver_name, self.fatrop, self.progress = solver, None, None
        if solver == "fatrop":
            from .fatrop import FatropProblem
            from .fatrop_waypoints import SegmentClock
            clock = SegmentClock(self.seg_nodes, self.dt_ref, spec.time_min_s, spec.time_max_s)
            self.fatrop = FatropProblem(spec, self.ts_model, tr, fatrop_options, 0.0, extension=clock)
            self.build_time = time.perf_counter() - t0
            return
        parts = tr.nlp_functions()
        self.lbg, self.ubg = tr.bounds_g()
        opts = {"grad_f": parts["grad_f"], "jac_g": parts["jac_g"], "hess_lag": parts["hess_lag"],
                "print_time": False, "error_on_fail": False}
        opts.update({f"ipopt.{k}": v for k, v in {**IPOPT_OPTIONS, **IPOPT_OVERRIDES,
                                                   **(ipopt_options or {})}.items()})
        if progress:
            self.progress = _Progress(tr.layout.n_w, len(self.lbg), self.lbg, self.ubg)
            opts["iteration_callback"] = self.progress
        self.solver = ca.nlpsol(c_identifier(f"ocp_wp_{spec.name}"), "ipopt", parts["nlp"], opts)
        self.build_time = time.perf_counter() - t0

    def pack(self, X: np.ndarray, U: np.ndarray, dt: np.ndarray) -> np.ndarray:
        """w from states (N+1, nx), inputs (N, nu) and interval lengths (N,), clipped to the bounds."""
        tr = self.tr
        w = tr.w0.copy()
        w[tr.layout.X] = X.T
        Ue = np.column_stack([U, np.asarray(dt, float) / self.dt_ref])
        w[tr.layout.U] = Ue.T
        return np.clip(w, tr.lbw, tr.ubw)

    def unpack(self, w) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        X, Ue, _ = self.tr.layout.unpack(w)
        return X.T.copy(), Ue[:-1].T.copy(), Ue[-1] * self.dt_ref

    def solve(self, w0: np.ndarray) -> tuple[np.ndarray, dict, float]:
        """One solve from w0 -> (w, solver stats, solve wall time in s)."""
        if self.fatrop is not None:
            w, _, stats, secs = self.fatrop.run(w0)
            return w, stats, secs
        if self.progress is not None:
            self.progress.reset()
        t0 = time.perf_counter()
        r = self.solver(x0=w0, lbx=self.tr.lbw, ubx=self.tr.ubw, lbg=self.lbg, ubg=self.ubg)
        return np.asarray(r["x"]).ravel(), self.solver.stats(), time.perf_counter() - t0


# ------------------------------------------------------------------------------------------------
# re-simulation and the pass check
# ------------------------------------------------------------------------------------------------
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


def lap_times(spec: ProblemSpec, pass_times: np.ndarray) -> list[float]:
    """Times between consecutive passes of the same waypoint position (one per repeated gate)."""
    W, _ = waypoint_arrays(spec)
    laps = []
    for j in range(len(W)):
        prev = [i for i in range(j) if np.allclose(W[i], W[j])]
        if prev:
            laps.append(float(pass_times[j] - pass_times[prev[-1]]))
    return laps


# ------------------------------------------------------------------------------------------------
# solve
# ------------------------------------------------------------------------------------------------
@dataclasses.dataclass
class WaypointFlightSolution(Solution):
    """A `Solution` (same summary keys, files and plots) plus the pass report on the re-simulated
    path; `summary.json` (from `details()`) also lists the passes and lap times."""

    passes: list = dataclasses.field(default_factory=list)
    pass_times_s: np.ndarray | None = None  # at the nodes k_j
    lap_times_s: list = dataclasses.field(default_factory=list)
    segment_nodes: np.ndarray | None = None

    @property
    def all_passed(self) -> bool:
        return bool(self.passes) and all(p["passed"] for p in self.passes)

    def details(self) -> dict:
        d = super().details()
        d.update(waypoints_passed=sum(p["passed"] for p in self.passes), waypoints_total=len(self.passes),
                 lap_times_s=[float(v) for v in self.lap_times_s], passes=self.passes,
                 segment_intervals=[int(n) for n in self.segment_nodes])
        return d


@dataclasses.dataclass
class WaypointSolution:
    """A waypoint solve: the `Solution`, the pass report on the re-simulated path, the point-mass
    bound, node allocation and per-stage figures."""

    solution: WaypointFlightSolution
    passes: list
    pass_times_s: np.ndarray  # at the nodes k_j
    lap_times_s: list
    point_mass: PointMassResult
    segment_nodes: np.ndarray
    stages: list  # per solve stage: dict(kind, seconds, iterations, status, final_time_s)
    total_time_s: float  # wall time of everything (point mass, build, solve, re-simulation)

    @property
    def all_passed(self) -> bool:
        return all(p["passed"] for p in self.passes)

    @property
    def final_time_s(self) -> float:
        return self.solution.final_time_s

    @property
    def iterations(self) -> int:
        return sum(s["iterations"] for s in self.stages if s["kind"] == "full")


def _initial_attitude(spec: ProblemSpec, model):
    """The fixed start attitude in the model's attitude coordinates (None where free)."""
    b = spec.initial
    if model.attitude == "quaternion":
        if b.quaternion is not None:
            return np.asarray(b.quaternion, float)
        if b.euler_rad is not None and None not in b.euler_rad:
            return np.asarray(rotations.euler123_to_quat(np.array(b.euler_rad, float)), float).ravel()
        return None
    if b.euler_rad is None:
        return None
    e = np.array([np.nan if v is None else v for v in b.euler_rad], float)
    if model.attitude == "euler121":
        return np.asarray(rotations.euler123_to_euler121(np.nan_to_num(e)), float).ravel()
    return e


MISSED_STATUS = "Waypoint_Missed_On_Resimulation"


class WaypointFlight:
    """What `quadopt.ocp.solve.build_problem` returns for a spec with waypoints: the point-mass
    solve (node allocation and guess) and the built `WaypointProblem`; `solve()` gives a
    `WaypointFlightSolution`, like `Problem.solve()` gives a `Solution`.

    Status: solved means the solver (IPOPT or fatrop) solved *and* every waypoint is passed in order
    on the re-simulated path; a solver success with a miss is reported failed with `MISSED_STATUS`."""

    def __init__(self, spec: ProblemSpec, *, compiled: bool = True, ipopt_options: dict | None = None,
                 progress: bool = False, solver: str = "ipopt", fatrop_options: dict | None = None):
        t0 = time.perf_counter()
        _check_spec(spec)
        N = spec.intervals
        M = len(spec.waypoints) + (final_point(spec) is not None)  # segments
        if N < M * MIN_INTERVALS_PER_SEGMENT:
            raise ProblemError(f"{spec.path}: key 'grid.intervals': expected >= {M * MIN_INTERVALS_PER_SEGMENT} "
                               f"({MIN_INTERVALS_PER_SEGMENT} per segment, one per waypoint and one to a "
                               f"fixed final position), got {N}")
        self.spec, self.solver_name = spec, solver
        self.model = model = build_model(load_vehicle(spec.vehicle), spec.model, spec.inputs)
        self.stages = []
        t1 = time.perf_counter()
        self.point_mass = pm = point_mass_for(spec, model, N)
        self.point_mass_time = time.perf_counter() - t1
        self.stages.append({"kind": "point_mass", "seconds": self.point_mass_time, "iterations": pm.iterations,
                            "status": pm.status, "final_time_s": pm.total_time})
        if not pm.success:
            raise ProblemError(f"{spec.path}: the point-mass guess did not solve ({pm.status}); "
                               "are the waypoints reachable?")
        yaw0 = (spec.initial.euler_rad[2] if spec.initial.euler_rad and spec.initial.euler_rad[2] is not None
                else 0.0)
        self.segment_nodes = allocate_nodes(pm.segment_times, N, MIN_INTERVALS_PER_SEGMENT)
        self.guess = guess_from_point_mass(model, pm, self.segment_nodes, yaw0, _initial_attitude(spec, model))
        self.problem = WaypointProblem(spec, model, self.segment_nodes, reference_step(pm.total_time / N),
                                       compiled, ipopt_options, progress, solver, fatrop_options)
        self.tr = self.problem.tr
        self.build_time = time.perf_counter() - t0 - self.point_mass_time

    def solve(self, w0=None) -> WaypointFlightSolution:
        from .solve import SOLVED_STATUSES
        spec, model, prob = self.spec, self.model, self.problem
        w, stats, secs = prob.solve(prob.pack(*self.guess) if w0 is None else w0)
        X, U, dt = prob.unpack(w)
        status = stats.get("return_status", "unknown")
        self.stages = self.stages[:1] + [
            {"kind": "full", "seconds": secs, "build_s": self.build_time,
             "iterations": int(stats.get("iter_count", 0)), "status": status, "final_time_s": float(dt.sum())}]
        t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
        t_fine, X_fine = resimulate(model, X[0], U, dt, RESIM_SUBSTEPS)
        W, tol = waypoint_arrays(spec)
        passes = check_passes(t_fine, X_fine[:, 0:3], W, tol)
        ok = status in SOLVED_STATUSES
        if ok and not all(p["passed"] for p in passes):
            ok, status = False, MISSED_STATUS
        pass_t = t_nodes[prob.pass_nodes]
        it = stats.get("iterations", {})
        return WaypointFlightSolution(
            problem=spec.name, model_file=str(model.vehicle.path), attitude=model.attitude,
            state_names=tuple(model.state_names), input_names=tuple(model.input_names),
            t=t_nodes, X=X, U=U, rotor_thrust_N=np.array(model.rotor_thrust.map(len(U))(U.T)).T,
            u_lb=model.u_lb, u_ub=model.u_ub,
            thrust_limits_N=(model.vehicle.thrust_min_N, model.vehicle.thrust_max_N),
            objective=float(dt.sum()), objective_terms={"time": float(dt.sum())}, energy_J=objectives.energy_J(model, U, dt),
            success=ok, return_status=status, iterations=int(stats.get("iter_count", 0)),
            # solving = the point-mass solve (it is the guess) + the solver; building the NLP is apart
            solve_time_s=self.point_mass_time + secs, build_time_s=self.build_time,
            history={k: list(it.get(k, [])) for k in ("obj", "inf_pr", "inf_du", "mu")}, solver=self.solver_name,
            resim_t=t_fine, resim_X=X_fine, max_resimulation_error_m=max_position_error(X, X_fine, RESIM_SUBSTEPS),
            waypoints=spec.waypoints, obstacles=spec.obstacles,
            passes=passes, pass_times_s=pass_t, lap_times_s=lap_times(spec, pass_t),
            segment_nodes=self.segment_nodes.copy())


def build_waypoint_problem(spec: ProblemSpec, *, solver: str = "ipopt", progress: bool = False,
                           ipopt_options: dict | None = None, compiled: bool = True,
                           fatrop_options: dict | None = None) -> WaypointFlight:
    """`build_problem`'s path for specs with waypoints. `solver="fatrop"` solves the same NLP with the
    segment times as stage-wise states (`quadopt.ocp.fatrop_waypoints`); it has no progress line."""
    if solver not in ("ipopt", "fatrop"):
        raise ProblemError(f"{spec.path}: --solver: expected ipopt or fatrop for waypoint problems, got '{solver}'")
    return WaypointFlight(spec, compiled=compiled, ipopt_options=ipopt_options, progress=progress,
                          solver=solver, fatrop_options=fatrop_options)


def solve_waypoints(spec: ProblemSpec | str, *, intervals: int | None = None, compiled: bool = True,
                    ipopt_options: dict | None = None, progress: bool = False) -> WaypointSolution:
    """Minimum-time flight through the spec's waypoints (see the module docstring), end to end."""
    t_start = time.perf_counter()
    if not isinstance(spec, ProblemSpec):
        spec = load_problem(spec)
    if intervals is not None:
        spec = spec.with_changes(intervals=int(intervals))
    flight = WaypointFlight(spec, compiled=compiled, ipopt_options=ipopt_options, progress=progress)
    sol = flight.solve()
    return WaypointSolution(solution=sol, passes=sol.passes, pass_times_s=sol.pass_times_s,
                            lap_times_s=sol.lap_times_s, point_mass=flight.point_mass,
                            segment_nodes=flight.segment_nodes, stages=flight.stages,
                            total_time_s=time.perf_counter() - t_start)
