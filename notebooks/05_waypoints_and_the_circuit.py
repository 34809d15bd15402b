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
# # 5. Waypoints and the circuit
#
# `problems/circuit.toml` is a figure-eight race track of 10 gates, flown twice (20 waypoints) with the
# quaternion model. Each waypoint gets a fixed node and each segment a free duration, so the passing
# times are the solver's choice; a solve counts only if the *re-simulated* path passes every gate in
# order within its tolerance.
#
# The full circuit (`quadopt solve circuit --plot`) compiles its step derivatives once per machine
# (about 40 s). Here we fly **one lap** (the first 10 gates) on a coarse grid in the CasADi VM, which
# needs no compilation.

# %%
import matplotlib.pyplot as plt
import numpy as np

from quadopt.ocp import load_problem, solve
from quadopt.plotting.ocp import inertial_velocity, plot_path, plot_rotors

circuit = load_problem("circuit")
lap = circuit.with_changes(name="circuit-lap1", waypoints=circuit.waypoints[:10], intervals=100, substeps=2)
sol = solve(lap, compiled=False)
passed = [p["passed"] for p in sol.passes]
print(f"{sol.status}: lap {sol.final_time_s:.2f} s, {sum(passed)} of {len(passed)} gates passed on the "
      f"re-simulated path, re-simulation error {sol.max_resimulation_error_m:.1e} m")
assert sol.success and all(passed)

# %% [markdown]
# ## The path
#
# Top and side views show the gate tolerances true to scale; start and end are marked.

# %%
plot_path(sol);

# %% [markdown]
# ## Speed along the path, and where the rotors saturate
#
# A minimum-time flight is bang-bang: most of the time at least one rotor sits on a thrust limit.

# %%
v = inertial_velocity(sol)
lo, hi = sol.thrust_limits_N
at_limit = np.any((sol.rotor_thrust_N > hi - 1e-3) | (sol.rotor_thrust_N < lo + 1e-3), axis=1)
fig, ax = plt.subplots(figsize=(8, 3), constrained_layout=True)
ax.plot(sol.t, np.linalg.norm(v, axis=1), label="speed")
ax.fill_between(sol.t[:-1], 0, 1, where=at_limit, step="post", transform=ax.get_xaxis_transform(),
                color="tab:red", alpha=0.15, label="a rotor at a thrust limit")
for p in sol.passes:
    ax.axvline(p["time_s"], color="0.5", lw=0.6)
ax.set_xlabel("t (s)  (grey: gate passes)")
ax.set_ylabel("speed (m/s)")
ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1))
ax.grid(alpha=0.3)
print(f"top speed {np.linalg.norm(v, axis=1).max():.1f} m/s; a rotor at a limit in "
      f"{at_limit.mean():.0%} of the intervals")
assert at_limit.mean() > 0.3  # bang-bang, as minimum time must be

# %%
plot_rotors(sol);
