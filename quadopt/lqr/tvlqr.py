"""Time-varying LQR along a planned flight: the plan resampled at the control rate, linearised in
error coordinates at every control step (exact ZOH), and the discrete Riccati equation recursed
backwards to a gain schedule K_k.

A plan is t (N+1,), x (N+1, nx) and u (N, nu) held over each interval, with the model it was
planned on: a `quadopt.ocp` Solution (its public arrays only) or a saved result folder.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..dynamics import INPUT_KINDS, Model, build_model
from ..errors import QuadoptError
from ..integrators import discretise
from ..vehicle import load_vehicle
from .hover import wrench_model
from .linearise import discrete_error_dynamics
from .riccati import check_weights
from .weights import bryson_from_vehicle


@dataclass(frozen=True)
class Plan:
    """A planned flight: t (s, N+1), x (N+1, nx), u (N, nu) on `model` (its state order, input kind)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    model: Model
    waypoints: tuple = ()  # ((position_m, tolerance_m), ...) when the plan passes waypoints
    name: str = "plan"
    pass_times_s: tuple | None = None  # when the plan passes each waypoint (s), if known


def _input_kind(input_names) -> str:
    for kind, (names, _) in INPUT_KINDS.items():
        first = names[0] if isinstance(names, tuple) else names.format(i=1)
        if input_names[0] == first:
            return kind
    raise QuadoptError(f"inputs {list(input_names)} are none of the input kinds {', '.join(INPUT_KINDS)}")


def plan_from_solution(solution, model: Model | None = None) -> Plan:
    """A Plan from a quadopt.ocp Solution: its t (s), states (NED position, body velocity, attitude,
    body rates), inputs and model file, attitude and inputs."""
    x = getattr(solution, "x", None)
    x = solution.X if x is None else x
    u = getattr(solution, "u", None)
    u = solution.U if u is None else u
    if model is None:
        model = build_model(load_vehicle(solution.model_file), solution.attitude, _input_kind(solution.input_names))
    wps = tuple((tuple(w.position_m), float(w.tolerance_m)) for w in getattr(solution, "waypoints", ()) or ())
    passes = getattr(solution, "passes", None) or []
    times = tuple(p.get("time_s") for p in passes)
    times = times if times and None not in times else None
    return Plan(np.asarray(solution.t, float), np.asarray(x, float), np.asarray(u, float), model, wps,
                getattr(solution, "problem", "plan"), times)


def load_plan(folder, waypoints_from_problem: bool = False) -> Plan:
    """A Plan from a result folder written by `quadopt solve` (solution.npz and summary.json): t (s),
    states and inputs in the model's SI units, waypoints as ((position_m, tolerance_m), ...) in m, NED.
    With `waypoints_from_problem`, the waypoints are read from the problem the summary names when
    it is found (quadopt.ocp.spec) and has as many as the summary's passes."""
    folder = Path(folder)
    if not folder.is_dir():
        raise QuadoptError(f"{folder}: result folder not found")
    npz, summary = folder / "solution.npz", folder / "summary.json"
    for f in (npz, summary):
        if not f.is_file():
            raise QuadoptError(f"{f}: missing (not a `quadopt solve` result folder)")
    try:
        info = json.loads(summary.read_text())
        vehicle_file, attitude = info["model"], info["attitude"]
    except (ValueError, KeyError, TypeError) as e:
        raise QuadoptError(f"{summary}: corrupt, expected JSON with keys 'model' and 'attitude' ({e})") from None
    try:
        with np.load(npz) as d:
            t, X, U = d["t"].astype(float), d["X"].astype(float), d["U"].astype(float)
            names = tuple(str(n) for n in d["input_names"])
            state_names = tuple(str(n) for n in d["state_names"])
    except Exception as e:  # a damaged zip raises several kinds of error
        raise QuadoptError(f"{npz}: corrupt ({type(e).__name__}: {e})") from None
    model = build_model(load_vehicle(vehicle_file), attitude, _input_kind(names))
    N = len(t) - 1
    if (N < 1 or X.shape != (N + 1, model.nx) or U.shape != (N, model.nu) or state_names != model.state_names
            or not np.all(np.isfinite(X)) or not np.all(np.isfinite(U)) or np.any(np.diff(t) <= 0)):
        raise QuadoptError(f"{npz}: corrupt: expected t (N+1,) increasing, X (N+1, {model.nx}), U (N, {model.nu}) "
                           f"finite, states {' '.join(model.state_names)}")
    name = str(info.get("problem", folder.name))
    waypoints, times = (), None
    if waypoints_from_problem and info.get("passes"):
        from ..ocp.spec import load_problem
        try:
            spec = load_problem(name)
        except QuadoptError:
            spec = None
        if spec is not None and len(spec.waypoints) == len(info["passes"]):
            waypoints = tuple((tuple(w.position_m), float(w.tolerance_m)) for w in spec.waypoints)
            times = tuple(p.get("time_s") for p in info["passes"])
            times = None if None in times else times
    return Plan(t, X, U, model, waypoints, name, times)


@dataclass(frozen=True)
class Schedule:
    """The plan at the control rate and its gains: row k of `reference` is [x_ref_k, u_ref_k, K_k]
    for `quadopt.lqr.scheduled_law` (u_ref in the plan's input kind, K_k 4 x 12 column-major). t (s) the control
    instants, `rate_hz` (Hz)."""

    t: np.ndarray  # (S,) control instants, s
    x_ref: np.ndarray  # (S, nx)
    u_ref: np.ndarray  # (S, nu)
    K: np.ndarray  # (S, 4, 12)
    rate_hz: float

    @property
    def reference(self) -> np.ndarray:
        """Rows [x_ref_k, u_ref_k, K_k] (S, nx + nu + 48) for `closed_loop(reference=...)`: states in the
        model order (NED position, body velocity, attitude, body rates), u_ref in the input kind, K_k
        column-major (wrench per error: N and N·m per m, m/s, rad, rad/s)."""
        return np.hstack([self.x_ref, self.u_ref, self.K.transpose(0, 2, 1).reshape(len(self.t), -1)])


def plan_states(plan: Plan, times, substeps: int = 4) -> np.ndarray:
    """The plan's state at `times` (s, within [t_0, t_N]): integrated (RK4, `substeps`) from the
    start node of the interval holding each time under that interval's input, (len(times), nx)."""
    times = np.atleast_1d(np.asarray(times, float))
    i = np.clip(np.searchsorted(plan.t, times, side="right") - 1, 0, len(plan.u) - 1)
    F = discretise(plan.model.f, "rk4", substeps).map(times.size)
    return np.array(F(plan.x[i].T, plan.u[i].T, (times - plan.t[i])[None, :])).T


def resample(plan: Plan, rate_hz: float, substeps: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_k, x*_k, u*_k) at the control instants k / rate_hz (s) covering [0, T] (the last period may
    reach past T, where the last input is held): x*_k is integrated (RK4,
    `substeps`) from the start node of the interval holding t_k under that interval's input; u*_k
    is the plan's input averaged over [t_k, t_k + 1 / rate_hz]."""
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise QuadoptError(f"the control rate must be > 0 Hz, got {rate_hz}")
    T = plan.t[-1] - plan.t[0]
    S = int(np.ceil(T * rate_hz - 1e-9))  # the last period may end up to one period after t_N
    if S < 1:
        raise QuadoptError(f"the control rate {rate_hz} Hz gives no step within the {T:.3g} s plan")
    tk = plan.t[0] + np.arange(S) / rate_hz
    xk = plan_states(plan, tk, substeps)
    # u*_k: the plan's input averaged over the control period (its integral is piecewise linear),
    # so a switch inside a period is held for the right share of it
    cum = np.vstack([np.zeros(plan.u.shape[1]), np.cumsum(plan.u * np.diff(plan.t)[:, None], axis=0)])
    t_end = np.minimum(tk + 1.0 / rate_hz, plan.t[-1])
    uk = np.column_stack([(np.interp(t_end, plan.t, c) - np.interp(tk, plan.t, c)) for c in cum.T]) \
        / np.maximum(t_end - tk, 1e-300)[:, None]
    uk[t_end - tk < 1e-12] = plan.u[-1]
    return tk, xk, uk


def gain_schedule(plan: Plan, rate_hz: float = 250.0, Q=None, R=None, Q_final=None) -> Schedule:
    """TVLQR gains along `plan` at `rate_hz` (Hz): for each control step the error dynamics of one
    control period about (x*_k, wrench*_k) with the input held (ZOH; `discrete_error_dynamics`), then P_k = Q + Phi'P_{k+1}(Phi - Gamma K_k),
    K_k = (R + Gamma'P_{k+1}Gamma)^-1 Gamma'P_{k+1}Phi backwards from P_S = Q_final (default Q).
    Q, R default to Bryson's rule from the vehicle file ([control] with its [control.tracking]
    overrides)."""
    tk, xk, uk = resample(plan, rate_hz)
    m = plan.model
    if Q is None or R is None:
        b = bryson_from_vehicle(m.vehicle, "tracking")
        Q = b.Q if Q is None else Q
        R = b.R if R is None else R
    Q, R = check_weights(Q, R, 12, 4)
    Pn = Q if Q_final is None else check_weights(Q_final, R, 12, 4)[0]
    S = len(tk)
    wrench = np.array(m.wrench.map(S)(uk.T)).T
    dt = 1.0 / rate_hz
    AB = discrete_error_dynamics(wrench_model(m), dt).map(S)
    A_all, B_all = (np.array(M) for M in AB(xk.T, wrench.T))
    A_all = A_all.reshape(12, S, 12).transpose(1, 0, 2)
    B_all = B_all.reshape(12, S, 4).transpose(1, 0, 2)
    K = np.empty((S, 4, 12))
    P = Pn
    for k in range(S - 1, -1, -1):
        Ad, Bd = A_all[k], B_all[k]
        BtP = Bd.T @ P
        K[k] = np.linalg.solve(R + BtP @ Bd, BtP @ Ad)
        P = Q + Ad.T @ P @ (Ad - Bd @ K[k])
        P = 0.5 * (P + P.T)
    return Schedule(tk, xk, uk, K, rate_hz)
