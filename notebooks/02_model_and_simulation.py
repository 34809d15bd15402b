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
# # 2. Model and simulation (the quick tour)
#
# One CasADi model of the FPV250 (seed chapter 2): `build_model` gives `f(x, u) -> xdot` for an
# attitude parametrisation and an input kind. Everything else — simulation, C export, optimal
# control — consumes that one Function. Frames: NED inertial, body front-right-down; altitude is −z.

# %%
import matplotlib.pyplot as plt
import numpy as np

import quadopt

vehicle = quadopt.load_vehicle("fpv250")
model = quadopt.build_model(vehicle, attitude="euler123", inputs="thrust")
print(model.f)
print("states:", " ".join(model.state_names))
print("hover thrust per rotor (N):", model.u_hover)

# %% [markdown]
# ## Hover is an equilibrium
#
# At the hover state and thrust, every derivative is zero, and each rotor carries a quarter of the weight.

# %%
x_hover = model.x_hover((0, 0, -5))
xdot = np.array(model.f(x_hover, model.u_hover)).ravel()
print("max |f(x*, u*)| =", np.abs(xdot).max())
assert np.abs(xdot).max() < 1e-12
assert np.allclose(model.u_hover, vehicle.mass_kg * vehicle.gravity_m_s2 / 4)

# %% [markdown]
# ## A step in the rotor commands
#
# All four rotors step to 110 % of hover thrust. The net force is 0.1 × weight upwards, so the
# vehicle climbs with acceleration 0.1 g: after t seconds it has risen 0.05 g t².

# %%
step = quadopt.simulate(model, x_hover, duration_s=1.0, step_s=1e-3, inputs=1.1 * model.u_hover,
                        compiled=False)
climb = -(step.position()[:, 2] - x_hover[2])
expected = 0.5 * 0.1 * vehicle.gravity_m_s2 * step.t**2
print(f"climb after 1 s: {climb[-1]:.6f} m (0.05 g t^2 = {expected[-1]:.6f} m)")
assert np.allclose(climb, expected, atol=1e-9)

# %% [markdown]
# ## A roll pulse, and the Euler model against the quaternion model
#
# The `hover-step` scenario pulses rotors 1 and 3 for 0.1 s: the vehicle rolls and drifts sideways.
# The same flight with the quaternion model lands on the same path.

# %%
from quadopt.plotting.simulation import plot_trajectory
from quadopt import rotations

scenario = quadopt.load_scenario("hover-step")
m123 = scenario.model()
x0 = scenario.x0(m123)
pulse = quadopt.simulate(m123, x0, scenario.duration_s, scenario.step_s,
                         inputs=scenario.input_schedule(m123), compiled=False)
mq = quadopt.build_model(vehicle, "quaternion", "thrust")
xq = np.r_[x0[:6], rotations.euler123_to_quat(x0[6:9]), x0[9:]]
pulse_q = quadopt.simulate(mq, xq, scenario.duration_s, scenario.step_s,
                           inputs=scenario.input_schedule(mq), compiled=False)
gap = np.abs(pulse.position() - pulse_q.position()).max()
print(f"roll after the pulse: {np.degrees(pulse.euler123()[-1, 0]):.2f} deg; Euler vs quaternion gap {gap:.1e} m")
assert gap < 1e-9 and abs(pulse.euler123()[-1, 0]) > np.radians(1)
plot_trajectory(pulse, "hover-step: a 0.1 s roll pulse", input_limits=(m123.u_lb, m123.u_ub), input_unit="N");

# %% [markdown]
# ## A minimum-time hop
#
# `problems/hop.toml`: 10 m north, hover to hover, as fast as the rotors allow (multiple shooting,
# IPOPT). Notebook 4 compares it with the minimum-energy flight.

# %%
from quadopt.ocp import solve

sol = solve("hop", intervals=50, compiled=False)
print(sol.status, f"T = {sol.final_time_s:.4f} s, energy {sol.energy_J:.1f} J, "
      f"re-simulation error {sol.max_resimulation_error_m:.1e} m")
assert sol.success and 1.2 < sol.final_time_s < 1.5
