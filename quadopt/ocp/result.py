"""One function from a backend's `RawResult` to the `Solution`, for every problem family.

`make_solution(problem, raw)` reads the problem's transcription (grid, layout, objective terms)
and model, runs the acceptance check (`quadopt.ocp.acceptance.check`: node-restarted
re-simulation, waypoint passes, open-loop drift) and sets the status: solved means the solver
succeeded *and* the check accepts the flight; otherwise the solver's status, or the check's
(`RESIM_FAILED_STATUS`, `MISSED_STATUS`). A Ctrl-C (during the solve, or during the check, which
is then skipped) raises `quadopt.interrupt.SolveInterrupted` carrying the Solution at the solver's
point, status `interrupt.INTERRUPTED_STATUS` (or `INTERRUPTED_GUESS_STATUS`: the start guess).
"""

from __future__ import annotations

import numpy as np

from .. import interrupt
from . import acceptance, objectives
from .backend import RawResult
from .solution import Solution


def make_solution(prob, raw: RawResult) -> Solution:
    """`prob`: anything with `spec`, `model`, `tr` (the Transcription), `terms` (its objective-terms
    Function), `build_time` (s) and `plan` (a waypoint plan or None)."""
    tr, model, spec, plan = prob.tr, prob.model, prob.spec, prob.plan
    Xc, Uc, v = tr.layout.unpack(raw.w)
    X, U = Xc.T.copy(), Uc.T.copy()
    h = tr.grid.h_values(v)
    t = np.concatenate([[0.0], np.cumsum(h)])
    out = prob.terms(raw.w)
    out = out if isinstance(out, (list, tuple)) else [out]
    terms = {o[0]: float(val) for o, val in zip(tr.objectives, out)}
    pass_nodes = tr.grid.segment_ends[:len(spec.waypoints)] if spec.waypoints else None
    status, success = raw.status, raw.success
    try:
        acc = acceptance.check(spec, model, X, U, h, pass_nodes=pass_nodes)
    except KeyboardInterrupt:  # Ctrl-C during the re-simulation: the solver's point, unchecked, is kept
        acc = acceptance.Acceptance(None, None, np.full(len(U), np.nan), None, None, float("nan"))  # not checked
        if status not in interrupt.INTERRUPTED_STATUSES:
            status = interrupt.INTERRUPTED_STATUS
        success = False
    if success and acc.failure is not None:
        status, success = acc.failure, False
    pre = plan.point_mass_time_s if plan is not None else 0.0  # the point-mass solve is the guess
    return interrupt.raise_if_interrupted(Solution(
        problem=spec.name, model_file=str(model.vehicle.path), attitude=model.attitude,
        state_names=tuple(model.state_names), input_names=tuple(model.input_names),
        t=t, X=X, U=U, rotor_thrust_N=np.array(model.rotor_thrust.map(len(U))(U.T)).T,
        u_lb=model.u_lb, u_ub=model.u_ub,
        thrust_limits_N=(model.vehicle.thrust_min_N, model.vehicle.thrust_max_N),
        objective=raw.f, objective_terms=terms, energy_J=objectives.energy_J(model, U, h),
        success=success, return_status=status, iterations=raw.iterations,
        solve_time_s=pre + raw.solve_time_s, build_time_s=prob.build_time, history=raw.history,
        solver=raw.solver, fallback=raw.fallback, resim_t=acc.resim_t, resim_X=acc.resim_X,
        max_resimulation_error_m=acc.max_resimulation_error_m, waypoints=spec.waypoints,
        obstacles=spec.obstacles, interval_error_m=acc.interval_error_m, open_loop_t=acc.open_loop_t,
        open_loop_X=acc.open_loop_X, open_loop_drift_m=acc.open_loop_drift_m, passes=acc.passes,
        pass_times_s=acc.pass_times_s, lap_times_s=acc.lap_times_s,
        segment_nodes=tr.grid.segment_nodes.copy() if tr.grid.segmented else None))
