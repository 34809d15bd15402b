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
# # 4. Minimum time against minimum energy
#
# `hop` flies 10 m north, hover to hover, in the least time the rotors allow. `hop-energy` flies the
# same hop in twice that time with the least rotor energy (shaft power over the electrical
# efficiency). The first is bang-bang on the rotors; the second is smooth. Both are solved in the
# CasADi VM here (`compiled=False`) to keep the notebook free of compilation.

# %%
import matplotlib.pyplot as plt
import numpy as np

from quadopt.ocp import solve
from quadopt.plotting.ocp import inertial_velocity

grid = (40, 60, 90)  # intervals N: the last section plots time and energy against N
runs = {n: (solve("hop", intervals=n, compiled=False), solve("hop-energy", intervals=n, compiled=False))
        for n in grid}
fast, thrifty = runs[60]
for s in (fast, thrifty):
    print(f"{s.problem:11s} {s.status}: T = {s.final_time_s:.3f} s, energy {s.energy_J:7.1f} J, "
          f"re-simulation error {s.max_resimulation_error_m:.1e} m")
assert fast.success and thrifty.success
assert thrifty.energy_J < fast.energy_J  # the point of the energy objective
assert abs(thrifty.final_time_s - 2 * fast.final_time_s) < 1e-6

# %%
fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=False, constrained_layout=True)
for s, style in ((fast, "-"), (thrifty, "--")):
    v = inertial_velocity(s)
    axes[0].plot(s.t, s.X[:, 0], style, label=s.problem)
    axes[1].plot(s.t, np.linalg.norm(v, axis=1), style, label=s.problem)
    axes[2].step(s.t[:-1], s.rotor_thrust_N.sum(axis=1), style, where="post", label=s.problem)
axes[2].axhline(4 * fast.thrust_limits_N[1], color="k", lw=0.8, ls=":", label="4 x thrust_max")
for ax, label in zip(axes, ("north x (m)", "speed (m/s)", "total rotor thrust (N)")):
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1))
axes[2].set_xlabel("t (s)");

# %% [markdown]
# ## Energy and time against the number of intervals N
#
# The minimum time converges from above as the grid refines (a finer grid can only do as well or
# better, up to the integrator's error). The energy flight's time is fixed at twice the hop's at the
# same N.

# %%
T = np.array([runs[n][0].final_time_s for n in grid])
E = np.array([[runs[n][0].energy_J, runs[n][1].energy_J] for n in grid])
fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.5), constrained_layout=True)
a1.plot(grid, T, "o-")
a1.set_xlabel("N")
a1.set_ylabel("hop minimum time (s)")
a2.plot(grid, E[:, 0], "o-", label="hop (min time)")
a2.plot(grid, E[:, 1], "s--", label="hop-energy (min energy, 2 T)")
a2.set_xlabel("N")
a2.set_ylabel("energy (J)")
a2.legend()
for a in (a1, a2):
    a.grid(alpha=0.3)
print("T:", np.round(T, 4), " energy:", np.round(E, 1).tolist())
assert all(runs[n][0].success and runs[n][1].success for n in grid)
assert np.all(np.diff(T) < 1e-3)  # does not get slower as the grid refines
assert np.all(E[:, 1] < E[:, 0])
