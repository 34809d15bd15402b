"""Tracking a planned flight in closed-loop simulation (TVLQR), with the open-loop replay beside it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..simulation import Trajectory, simulate
from .closedloop import closed_loop
from .law import scheduled_law
from .plant import Mismatch, plant_model, plant_state
from .tvlqr import Plan, Schedule, gain_schedule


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
        return np.array([tol for _, tol in self.plan.waypoints])

    def summary(self) -> dict:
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


def _deviation(traj: Trajectory, schedule: Schedule, plan: Plan) -> np.ndarray:
    ref = np.vstack([schedule.x_ref[:, :3], plan.x[-1, :3]])
    return np.linalg.norm(traj.x[:, :3] - ref, axis=1)


def _passes(traj: Trajectory, plan: Plan) -> np.ndarray:
    """Closest approach to each waypoint, searched within +-half the time to the neighbouring
    passes of the plan (so a track that visits a point twice is judged at the right visit)."""
    if not plan.waypoints:
        return np.zeros(0)
    fine = plan.x[:, :3]
    t_pass, start = [], 0
    for pos, _ in plan.waypoints:  # the plan's own passes, in order
        d = np.linalg.norm(fine[start:] - np.asarray(pos), axis=1)
        j = start + int(np.argmin(d))
        t_pass.append(plan.t[j])
        start = j
    t_pass = np.array(t_pass)
    edges = np.concatenate([[-np.inf], 0.5 * (t_pass[1:] + t_pass[:-1]), [np.inf]])
    out = []
    for j, (pos, _) in enumerate(plan.waypoints):
        rows = (traj.t >= edges[j]) & (traj.t <= edges[j + 1])
        out.append(np.min(np.linalg.norm(traj.x[rows, :3] - np.asarray(pos), axis=1)))
    return np.array(out)


def track(plan: Plan, rate_hz: float = 250.0, mismatch: Mismatch = Mismatch(), Q=None, R=None,
          substeps: int = 4) -> TrackResult:
    """Fly `plan` with TVLQR at `rate_hz` on the vehicle as `mismatch` says, and replay its inputs
    open loop on the same vehicle for comparison; both from the plan's initial state."""
    schedule = gain_schedule(plan, rate_hz, Q, R)
    law = scheduled_law(plan.model)
    x0 = plan.x[0]
    duration = len(schedule.t) / rate_hz
    closed = closed_loop(plan.model, law, x0, duration, rate_hz, schedule.reference, mismatch, substeps)
    open_ = open_loop(plan, mismatch)
    open_dev = np.linalg.norm(open_.x[::OPEN_LOOP_SUBSTEPS, :3] - plan.x[:, :3], axis=1)
    return TrackResult(plan, schedule, mismatch, closed, open_, _deviation(closed, schedule, plan),
                       open_dev, _passes(closed, plan), _passes(open_, plan))


OPEN_LOOP_SUBSTEPS = 16  # RK4 steps per plan interval in the open-loop replay


def open_loop(plan: Plan, mismatch: Mismatch = Mismatch()) -> Trajectory:
    """The plan's inputs replayed on its own grid (each held over its interval) on the vehicle as
    `mismatch` says, from the plan's initial state; x[::OPEN_LOOP_SUBSTEPS] are the plan's nodes."""
    plant = plant_model(plan.model, mismatch)
    steps = np.repeat(np.diff(plan.t) / OPEN_LOOP_SUBSTEPS, OPEN_LOOP_SUBSTEPS)
    traj = simulate(plant, plant_state(plan.model, plant, plan.x[0]), None, steps,
                    inputs=np.repeat(plan.u, OPEN_LOOP_SUBSTEPS, axis=0), switching=False)
    traj.x = traj.x[:, :plan.model.nx]
    return traj
