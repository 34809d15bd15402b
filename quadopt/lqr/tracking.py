"""Tracking a planned flight in closed-loop simulation (TVLQR), with the open-loop replay beside it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..simulation import Trajectory, simulate
from .closedloop import closed_loop
from .law import scheduled_law
from .plant import Mismatch, plant_model, plant_state
from .tvlqr import Plan, Schedule, gain_schedule, plan_states


@dataclass
class TrackResult:
    """Closed-loop and open-loop flights of a plan. Deviations are position errors (m) against the
    plan resampled at the control rate; waypoint passes are the closest approach (m) to each
    waypoint within the part of the flight where the plan passes it."""

    plan: Plan
    schedule: Schedule
    mismatch: Mismatch
    closed: Trajectory
    open: Trajectory
    closed_deviation_m: np.ndarray  # (S+1,)
    open_deviation_m: np.ndarray
    closed_passes_m: np.ndarray  # (n_waypoints,)
    open_passes_m: np.ndarray

    @property
    def tolerances_m(self) -> np.ndarray:
        """The plan's waypoint tolerances (m), one per waypoint."""
        return np.array([tol for _, tol in self.plan.waypoints])

    def summary(self) -> dict:
        """JSON-ready figures, units in the names: rate_hz (Hz), duration_s (s), the mismatch (mass and
        inertia scales, wind_N in N along NED, motor_tau_s in s) and, per loop, max/final deviation (m) and
        waypoint passes (m)."""
        tol = self.tolerances_m
        out = {"plan": self.plan.name, "rate_hz": self.schedule.rate_hz, "duration_s": float(self.schedule.t[-1]
               + 1 / self.schedule.rate_hz), "mass_scale": self.mismatch.mass_scale,
               "inertia_scale": self.mismatch.inertia_scale, "wind_N": list(self.mismatch.wind_N),
               "motor_tau_s": self.mismatch.motor_tau_s}
        for which in ("closed", "open"):
            dev = getattr(self, f"{which}_deviation_m")
            passes = getattr(self, f"{which}_passes_m")
            out[which + "_loop"] = {"max_deviation_m": float(dev.max()), "final_deviation_m": float(dev[-1]),
                                    "waypoint_passes_m": passes.tolist(),
                                    "waypoints_passed": int(np.sum(passes <= tol)), "waypoints": int(tol.size)}
        return out


def deviation_and_passes(traj: Trajectory, schedule: Schedule, plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """(position deviation (m) from the plan at each control instant, closest approach (m) to each
    waypoint) of a closed-loop flight `traj` of `plan` flown with `schedule`'s rate."""
    return _deviation(traj, schedule, plan), _passes(traj, plan)


def _deviation(traj: Trajectory, schedule: Schedule, plan: Plan) -> np.ndarray:
    t_end = schedule.t[-1] + 1 / schedule.rate_hz  # the last sample, less than one period after t_N
    ref = np.vstack([schedule.x_ref[:, :3], plan_states(plan, [t_end])[:, :3]])
    return np.linalg.norm(traj.x[:, :3] - ref, axis=1)


def _plan_pass_times(plan: Plan) -> np.ndarray:
    """When the plan passes each waypoint: its own pass times if it carries them, else the closest
    node of the first visit within tolerance after the previous pass (nearest node if none)."""
    if plan.pass_times_s is not None and len(plan.pass_times_s) == len(plan.waypoints):
        return np.asarray(plan.pass_times_s, float)
    P, out, start = plan.x[:, :3], [], 0
    for pos, tol in plan.waypoints:
        d = np.linalg.norm(P[start:] - np.asarray(pos), axis=1)
        inside = np.nonzero(d <= tol)[0]
        if inside.size:
            i = inside[0]
            leave = np.nonzero(d[i:] > tol)[0]
            stop = i + (leave[0] if leave.size else d.size - i)
            j = start + i + int(np.argmin(d[i:stop]))
        else:
            j = start + int(np.argmin(d))
        out.append(plan.t[j])
        start = j
    return np.array(out)


def _passes(traj: Trajectory, plan: Plan) -> np.ndarray:
    """Closest approach (m) to each waypoint within the part of the flight between the midpoints
    to the neighbouring planned passes (so a gate visited on two laps is judged at the right visit)."""
    if not plan.waypoints:
        return np.zeros(0)
    t_pass = _plan_pass_times(plan)
    edges = np.concatenate([[-np.inf], 0.5 * (t_pass[1:] + t_pass[:-1]), [np.inf]])
    out = []
    for j, (pos, _) in enumerate(plan.waypoints):
        rows = (traj.t >= edges[j]) & (traj.t <= edges[j + 1])
        idx = np.nonzero(rows)[0]
        if idx.size == 0:  # a window between two samples: the nearest sample
            idx = np.array([int(np.argmin(np.abs(traj.t - t_pass[j])))])
        lo, hi = max(idx[0] - 1, 0), min(idx[-1] + 1, len(traj.t) - 1)
        out.append(_polyline_distance(traj.x[lo:hi + 1, :3], np.asarray(pos, float)))
    return np.array(out)


def _polyline_distance(P: np.ndarray, w: np.ndarray) -> float:
    """Smallest distance (m) from point w to the polyline through the samples P (the flown path
    between samples is closer to straight than to the samples alone)."""
    if len(P) == 1:
        return float(np.linalg.norm(P[0] - w))
    a, b = P[:-1], P[1:]
    ab = b - a
    s = np.clip(np.einsum("ij,ij->i", w - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
    return float(np.min(np.linalg.norm(a + s[:, None] * ab - w, axis=1)))


def track(plan: Plan, rate_hz: float = 250.0, mismatch: Mismatch = Mismatch(), Q=None, R=None,
          substeps: int = 4, compiled: bool = True) -> TrackResult:
    """Fly `plan` with TVLQR at `rate_hz` (Hz) on the vehicle as `mismatch` says, and replay its inputs
    open loop on the same vehicle for comparison; both from the plan's initial state. `compiled`:
    run the loops as compiled C (False: the casadi VM, same results)."""
    schedule = gain_schedule(plan, rate_hz, Q, R)
    law = scheduled_law(plan.model)
    x0 = plan.x[0]
    duration = len(schedule.t) / rate_hz
    closed = closed_loop(plan.model, law, x0, duration, rate_hz, schedule.reference, mismatch, substeps, compiled)
    open_ = open_loop(plan, mismatch, compiled)
    open_dev = np.linalg.norm(open_.x[::OPEN_LOOP_SUBSTEPS, :3] - plan.x[:, :3], axis=1)
    return TrackResult(plan, schedule, mismatch, closed, open_, _deviation(closed, schedule, plan),
                       open_dev, _passes(closed, plan), _passes(open_, plan))


OPEN_LOOP_SUBSTEPS = 16  # RK4 steps per plan interval in the open-loop replay


def open_loop(plan: Plan, mismatch: Mismatch = Mismatch(), compiled: bool = True) -> Trajectory:
    """The plan's inputs replayed on its own grid (each held over its interval) on the vehicle as
    `mismatch` says, from the plan's initial state; x[::OPEN_LOOP_SUBSTEPS] are the plan's nodes (t in s,
    states in the model order: NED position, body velocity, attitude, body rates)."""
    plant = plant_model(plan.model, mismatch)
    steps = np.repeat(np.diff(plan.t) / OPEN_LOOP_SUBSTEPS, OPEN_LOOP_SUBSTEPS)
    traj = simulate(plant, plant_state(plan.model, plant, plan.x[0]), None, steps,
                    inputs=np.repeat(plan.u, OPEN_LOOP_SUBSTEPS, axis=0), switching=False, compiled=compiled)
    traj.x = traj.x[:, :plan.model.nx]
    return traj
