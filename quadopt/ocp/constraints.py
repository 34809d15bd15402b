"""Constraint builders: each is `builder(tr, spec)` and adds variable bounds or general
constraints to a `Transcription` (see its docstring for the API they may use).

`BUILDERS` is the ordered registry `build_problem` runs. To add a constraint family (waypoints,
more obstacle shapes, ...) write a builder and append it here; it may add decision variables with
`tr.add_variables`, constraints with `tr.add_constraint`, objectives with `tr.add_objective`.

Boundary conditions and boxes are variable bounds (IPOPT treats them exactly and removes fixed
variables). Quaternion end attitudes are general constraints that accept q and -q:

- full attitude q_t: the vector part of conj(q_t) ⊗ q_N is zero (3 equations, linear in q_N);
  with |q_N| = 1 this holds exactly for q_N = ±q_t, and its Jacobian has full rank on the unit
  sphere (unlike 1 - (q_N·q_t)^2, whose gradient is radial there).
- level with free yaw: the body z axis is the inertial z axis: R_b^v[0,2] = R_b^v[1,2] = 0 and
  R_b^v[2,2] >= 0.5 (which excludes upside down); at the start node, which no step renormalises,
  qx = qy = 0 and qw^2 + qz^2 = 1 instead.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .. import rotations
from ..dynamics import POSITION, RATES, VELOCITY
from ..errors import ProblemError
from .spec import attitude_states


def rotor_limits(tr, spec) -> None:
    """Bound the inputs of every interval by `reserved_input_bounds` (the rotor thrust range (N) less
    the spec's `thrust_reserve` at each end, in the model's input kind and units)."""
    lb, ub = reserved_input_bounds(tr.model, spec.thrust_reserve)
    tr.lbw[tr.layout.U] = lb[:, None]
    tr.ubw[tr.layout.U] = ub[:, None]


def reserved_input_bounds(model, reserve: float):
    """Input bounds with `reserve` of the per-rotor thrust range kept free at each end (for a
    tracking controller): rotor thrust in [lo + r (hi - lo), hi - r (hi - lo)] (N), in the model's input
    kind and units (for wrench inputs, the box of those thrusts: N and N·m)."""
    if reserve == 0:
        return model.u_lb, model.u_ub
    from ..dynamics import _thrust_to_input, _wrench_box
    from ..propulsion import mixer_matrix
    v = model.vehicle
    span = v.thrust_max_N - v.thrust_min_N
    lo = np.full(v.n_rotors, v.thrust_min_N + reserve * span)
    hi = np.full(v.n_rotors, v.thrust_max_N - reserve * span)
    kind = model.inputs.split("_ts")[0]  # a time-scaled model (waypoints) appends sigma: kept as is
    if kind == "wrench":
        lb, ub = _wrench_box(mixer_matrix(v), lo, hi)
    else:
        to_input = _thrust_to_input(v, kind)
        lb, ub = np.asarray(to_input(lo), float), np.asarray(to_input(hi), float)
    n = lb.size
    return np.concatenate([lb, model.u_lb[n:]]), np.concatenate([ub, model.u_ub[n:]])


def _node(which: str, N: int) -> int:
    return 0 if which == "initial" else N


def boundary_conditions(tr, spec) -> None:
    """Fix the initial (node 0) and final (node N) states the spec gives: position (m, NED), hover
    (zero body velocity and rates), body velocity u, v, w (m/s, body FRD), attitude (rad or quaternion)
    and named states; rest to rest is refused when thrust-to-weight is below 1."""
    m, N = tr.model, tr.N
    check_rest_to_rest(m.vehicle, spec)
    for which, b in (("initial", spec.initial), ("final", spec.final)):
        k = _node(which, N)
        if b.position_m:
            for n, v in zip(POSITION, b.position_m):
                if v is not None:
                    tr.fix_state(n, v, k)
        if b.hover:
            for n in VELOCITY + RATES:
                tr.fix_state(n, 0.0, k)
        if b.velocity_m_s:
            for n, v in zip(VELOCITY, b.velocity_m_s):
                if v is not None:
                    tr.fix_state(n, v, k)
        _attitude_condition(tr, spec, which, b, k)
        for n, v in b.states:
            tr.fix_state(n, v, k)


def check_rest_to_rest(veh, spec) -> None:
    """From rest to rest needs thrust-to-weight >= 1: with less, the vertical speed only grows
    downward (dw/dt >= g - n T_max / m > 0 in NED), so it cannot be zero again at the end."""
    tw = veh.n_rotors * veh.thrust_max_N / (veh.mass_kg * veh.gravity_m_s2)
    if spec.initial.hover and spec.final.hover and tw < 1.0:
        raise ProblemError(f"{spec.path}: key 'final.hover': unreachable: vehicle '{veh.name}' cannot hover "
                           f"(thrust-to-weight {tw:.2f} < 1), so a flight from rest cannot end at rest")


def _attitude_condition(tr, spec, which, b, k) -> None:
    m = tr.model
    if b.euler_rad is None and b.quaternion is None:
        return
    kind = m.attitude_kind
    if not kind.unit_norm:  # Euler angles: the conditions are bounds on the angle states
        a = attitude_states(kind, b.euler_rad)
        if a is None:
            raise ProblemError(f"{spec.path}: key '{which}.yaw_free': not supported by the {kind.name} model")
        for n, v in zip(kind.state_names, a):
            if np.isfinite(v):
                tr.fix_state(n, float(v), k)
        return
    q_idx = [m.index(n) for n in kind.state_names]
    q = tr.X[q_idx, k]
    if b.quaternion is None and b.euler_rad[2] is None and k == 0:  # level, any yaw, at the start
        # q = (cos psi/2, 0, 0, sin psi/2): qx = qy = 0 and a unit norm. The start node is no step's
        # output, so nothing else fixes its norm: with only "level" rows its scale was free and
        # IPOPT diverged (the circuit with yaw_free: Diverging_Iterates, 0.26 m interval errors).
        for n in kind.state_names[1:3]:
            tr.fix_state(n, 0.0, 0)
        tr.add_constraint(f"{which}_unit", q[0] ** 2 + q[3] ** 2, 1.0, 1.0)
        return
    if b.quaternion is None and b.euler_rad[2] is None:  # level, any yaw (q_N: unit by the step)
        R = kind.dcm(q).T  # R_b^v
        tr.add_constraint(f"{which}_level", ca.vertcat(R[0, 2], R[1, 2]), 0.0, 0.0)
        tr.add_constraint(f"{which}_upright", R[2, 2], 0.5, 1.0)
        return
    qt = np.asarray(b.quaternion if b.quaternion is not None
                    else kind.from_euler123(np.array(b.euler_rad, float)), float).ravel()
    if k == 0:  # the initial node is fixed exactly (a unit quaternion: the sign is a convention)
        for i, v in zip(q_idx, qt):
            tr.lbw[tr.layout.X[i, 0]] = tr.ubw[tr.layout.X[i, 0]] = v
        return
    conj = ca.DM([qt[0], -qt[1], -qt[2], -qt[3]])
    err = rotations.quat_multiply(conj, q)
    tr.add_constraint(f"{which}_attitude", err[1:4], 0.0, 0.0)


def state_bounds(tr, spec) -> None:
    """Bound named states at nodes 1..N to the spec's [lo, hi] (SI: m, m/s, rad, rad/s); rate bounds
    (rad/s, body) shrink by `thrust_reserve`, left to a tracking controller."""
    for n, lo, hi in spec.bounds:
        if n in RATES:  # the thrust reserve keeps the same share of the rate bounds for the tracker
            lo, hi = lo * (1 - spec.thrust_reserve), hi * (1 - spec.thrust_reserve)
        tr.bound_states(n, lo, hi, slice(1, None))


def speed_limit(tr, spec) -> None:
    """Keep the speed |(u, v, w)| (m/s, body velocity) at nodes 1..N at most `speed_max_m_s`, when set."""
    if spec.speed_max_m_s is None:
        return
    V = tr.X[3:6, 1:]
    tr.add_constraint("speed", ca.sum1(V**2), -np.inf, spec.speed_max_m_s**2)


def total_rotation(tr, spec) -> None:
    """Integral of a body rate over the flight (trapezoid on the nodes) equals a given angle."""
    for rate, total in spec.rotation_rad:
        r = tr.state(rate)
        if tr.grid.segmented:
            integral = ca.sum2(tr.h_row * (r[0, :tr.N] + r[0, 1:])) / 2
        else:  # one h: written as before the grids, so IPOPT takes the same steps (same optimum)
            integral = tr.h_row[0, 0] * (ca.sum2(r) - 0.5 * (r[0] + r[-1]))
        tr.add_constraint(f"rotation_{rate}", integral, total, total)


def obstacles(tr, spec) -> None:
    """Keep every node's NED position outside each sphere / vertical cylinder (about the down axis) of
    radius + margin (m)."""
    for i, ob in enumerate(spec.obstacles):
        r = ob.radius_m + ob.margin_m
        if ob.kind == "sphere":
            d = tr.X[0:3, 1:] - ca.repmat(ca.DM(ob.center_m), 1, tr.N)
        else:
            d = tr.X[0:2, 1:] - ca.repmat(ca.DM(ob.center_m[:2]), 1, tr.N)
        tr.add_constraint(f"obstacle_{i}", ca.sum1(d**2), r * r, np.inf)


PASS_MARGIN_M = 0.02  # NLP tolerance = tol - margin: absorbs a re-simulation error up to 2 cm


def planning_margin_m(spec) -> float:
    """How far inside its tolerance (m) each waypoint is planned: PASS_MARGIN_M plus the problem's
    `gate_margin_m` (room left for a tracking controller; acceptance is judged at the tolerance)."""
    return PASS_MARGIN_M + float(getattr(spec, "gate_margin_m", 0.0))


def waypoint_arrays(spec) -> tuple[np.ndarray, np.ndarray]:
    """Waypoint positions (M, 3) (m, NED) and tolerances (M,) (m) of a spec."""
    W = np.array([w.position_m for w in spec.waypoints], float).reshape(-1, 3)
    tol = np.array([w.tolerance_m for w in spec.waypoints], float)
    return W, tol


def waypoints(tr, spec) -> None:
    """Ordered waypoints with free passing times: waypoint j at the end node of grid segment j
    (`tr.grid.segment_ends`; a segmented grid gives every segment its own free duration, see
    `quadopt.ocp.waypoints`), inside the margin-reduced ball ||p - w_j|| <= tol_j - planning_margin_m(spec)
    (m, NED positions). A grid with fewer segments than waypoints cannot hold them and is refused."""
    if not spec.waypoints:
        return
    W, tol = waypoint_arrays(spec)
    ends = np.asarray(tr.grid.segment_ends, int)
    if not getattr(tr.grid, "segmented", False) or ends.size < len(W):
        raise ProblemError(f"{spec.path}: key 'waypoints': waypoint problems need a segmented time grid with a "
                           "segment per waypoint (build them with quadopt.ocp.solve.build_problem)")
    for j, k in enumerate(ends[:len(W)]):  # a final segment, if any, ends at [final]
        d = tr.X[0:3, int(k)] - ca.DM(W[j])
        tr.add_constraint(f"waypoint_{j}", ca.sumsqr(d) / (tol[j] - planning_margin_m(spec)) ** 2, -np.inf, 1.0)


BUILDERS = [rotor_limits, boundary_conditions, state_bounds, speed_limit, total_rotation, obstacles,
            waypoints]
