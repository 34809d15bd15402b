# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 6. LQR: hover recovery and tracking a solved flight
#
# `quadopt.lqr` linearises the one CasADi model about a trim (casadi Jacobians), discretises it
# exactly (zero-order hold at the control rate) and solves the discrete Riccati equation; the
# weights come from Bryson's rule on the vehicle file's `[control]` table. The control law is a
# CasADi function `law(x, x_ref, u_ref) -> u`, flown in closed loop on the nonlinear model, here
# with the vehicle heavier than the controller believes.

# %%
import math

import matplotlib.pyplot as plt
import numpy as np

from quadopt import build_model, load_vehicle
from quadopt.lqr import Mismatch, closed_loop, hover_law, hover_lqr

vehicle = load_vehicle("fpv250")
model = build_model(vehicle, "euler123", "thrust")
res, *_ = hover_lqr(vehicle, 250.0)  # discrete LQR at 250 Hz about hover at the origin
rho = np.abs(res.closed_loop_eigenvalues).max()
print(f"K is {res.K.shape[0]} x {res.K.shape[1]}; closed-loop spectral radius at 250 Hz: {rho:.4f}")
# an independent check of the design: the eigenvalues of A - B K, and stability
assert np.allclose(np.sort(np.abs(np.linalg.eigvals(res.A - res.B @ res.K))), np.sort(np.abs(res.closed_loop_eigenvalues)))
assert rho < 1

# %% [markdown]
# ## Hover recovery: 45° roll, 1 m north of the set point, mass +15 %
#
# The start saturates the rotors; the prioritised desaturation keeps roll and pitch before thrust
# and yaw. The controller's trim is the file's hover thrust, so the extra 15 % of weight has to be
# carried by the position error until the loop settles.

# %%
x0 = model.x_hover((1.0, 0.0, 0.0))
x0[6] = math.radians(45.0)  # roll (phi), rad
law = hover_law(model, res.K)
runs = {s: closed_loop(model, law, x0, 5.0, 250.0, mismatch=Mismatch(mass_scale=s), compiled=False)
        for s in (1.0, 1.15)}
fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True, constrained_layout=True)
for s, traj in runs.items():
    axes[0].plot(traj.t, traj.x[:, 0], label=f"north x, mass x{s:g}")
    axes[0].plot(traj.t, -traj.x[:, 2], "--", label=f"altitude -z, mass x{s:g}")
    axes[1].plot(traj.t, np.degrees(traj.euler123()[:, 0]), label=f"roll, mass x{s:g}")
heavy = runs[1.15]
for i in range(4):
    axes[2].step(heavy.t[:-1], heavy.u[:, i], where="post", lw=0.8, label=model.input_names[i])
for lim in (vehicle.thrust_min_N, vehicle.thrust_max_N):
    axes[2].axhline(lim, color="k", ls=":", lw=0.8)
for ax, label in zip(axes, ("position (m)", "roll (deg)", "rotor thrust, mass x1.15 (N)")):
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=8)
axes[2].set_xlabel("t (s)");
for s, traj in runs.items():
    print(f"mass x{s:g}: final position error {np.linalg.norm(traj.x[-1, :3]) * 100:.2f} cm, "
          f"final attitude {np.degrees(np.abs(traj.euler123()[-1])).max():.3f} deg")
    assert np.linalg.norm(traj.x[-1, :3]) < 0.01  # back within 1 cm of the set point
    assert np.degrees(np.abs(traj.euler123()[-1])).max() < 1.0
    assert np.all(traj.u >= vehicle.thrust_min_N) and np.all(traj.u <= vehicle.thrust_max_N)
assert np.isclose(heavy.u.max(), vehicle.thrust_max_N)  # the start really saturates the rotors

# %% [markdown]
# ## Tracking a solved flight with TVLQR
#
# A minimum-time plan uses every newton the rotors have, so there is nothing left for a tracker.
# Solving `hop` with a 15 % thrust reserve keeps the plan inside the reduced range; the
# time-varying LQR (backward Riccati recursion along the plan) then flies it on a vehicle 10 %
# heavier than planned. The open-loop replay of the planned inputs on the same heavy vehicle is
# shown beside it.

# %%
from quadopt.lqr.tracking import track
from quadopt.lqr.tvlqr import plan_from_solution
from quadopt.ocp import solve
from quadopt.ocp.spec import load_problem

sol = solve(load_problem("hop").with_changes(thrust_reserve=0.15), compiled=False)
print(f"{sol.problem} with 15 % reserve: {sol.status}, T = {sol.final_time_s:.3f} s")
assert sol.success
result = track(plan_from_solution(sol), 250.0, Mismatch(mass_scale=1.10), compiled=False)
plan, closed, replay = result.plan, result.closed, result.open

fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), constrained_layout=True)
for P, style, label in ((plan.x, "k--", "planned"), (closed.x, "b-", "flown, TVLQR"),
                        (replay.x, "r:", "flown, open-loop replay")):
    a1.plot(P[:, 0], -P[:, 2], style, label=label)
a1.set_xlabel("north x (m)")
a1.set_ylabel("altitude -z (m)")
a1.set_title("hop, mass x1.10: planned against flown")
a1.legend()
a2.semilogy(closed.t, np.maximum(result.closed_deviation_m, 1e-6), label="TVLQR")
a2.semilogy(plan.t, np.maximum(result.open_deviation_m, 1e-6), "r:", label="open-loop replay")
a2.set_xlabel("t (s)")
a2.set_ylabel("position error from the plan (m)")
a2.legend()
for a in (a1, a2):
    a.grid(alpha=0.3, which="both")
c, o = result.closed_deviation_m.max(), result.open_deviation_m.max()
print(f"largest deviation from the plan: TVLQR {c * 100:.2f} cm, open loop {o:.2f} m")
assert c < 0.05  # closed loop within 5 cm of the plan with mass +10 %
assert o > 0.5  # while the open-loop replay drifts by more than half a metre
assert np.all(closed.u >= vehicle.thrust_min_N) and np.all(closed.u <= vehicle.thrust_max_N)
