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
# # 1. Frames and Euler sequences
#
# quadopt works in the seed chapter's frames: a North-East-Down (NED) inertial frame and a
# front-right-down body frame. Attitude is a sequence of three elementary rotations (seed eqs. 2.4–2.6).
# The chapter uses two sequences:
#
# - **123**: yaw ψ about z, pitch θ about y, roll φ about x: $R_v^b = R_x(φ)R_y(θ)R_z(ψ)$ (eq. 2.8);
# - **121**: $R_x(φ_1)R_y(θ_1)R_x(ψ_1)$ (eq. 2.13).
#
# Both are singular somewhere: the Euler rates cannot be recovered from the body rates. This notebook
# shows where, and how the simulator gets past it by switching sequence.

# %%
import matplotlib.pyplot as plt
import numpy as np

import quadopt
from quadopt import rotations

angles = np.radians([20.0, -35.0, 110.0])
for name, dcm in (("123", rotations.euler123_to_dcm), ("121", rotations.euler121_to_dcm)):
    R = dcm(angles)
    print(f"R_{name}: orthonormal {np.allclose(R @ R.T, np.eye(3))}, det {np.linalg.det(R):.12f}")
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and abs(np.linalg.det(R) - 1) < 1e-12

# %% [markdown]
# ## Where each sequence is singular
#
# The body rates are $[p, q, r] = B(\text{angles})\,\dot{\text{angles}}$ (eq. 2.11 for 123, with the
# seed's sign misprint corrected). Its determinant is $\cos θ$ for 123 and $\sin θ_1$ for 121: 123 fails
# at θ = ±90° (nose straight up), 121 at θ₁ = 0° and 180° — that is, level flight.

# %%
theta = np.radians(np.linspace(-180, 180, 721))
det123 = [np.linalg.det(rotations.body_rates_matrix_123([0.3, t, 0.2])) for t in theta]
det121 = [np.linalg.det(rotations.body_rates_matrix_121([0.3, t, 0.2])) for t in theta]
assert np.allclose(det123, np.cos(theta), atol=1e-12)  # the mathematics, checked
assert np.allclose(np.abs(det121), np.abs(np.sin(theta)), atol=1e-12)

fig, ax = plt.subplots(figsize=(7, 3))
ax.plot(np.degrees(theta), np.abs(det123), label="|det B| sequence 123 = |cos θ|")
ax.plot(np.degrees(theta), np.abs(det121), label="|det B| sequence 121 = |sin θ₁|")
ax.set_xlabel("pitch angle of the sequence (deg)")
ax.set_ylabel("|det B|")
ax.set_xticks(range(-180, 181, 45))
ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1))
ax.grid(alpha=0.3)
ax.set_title("each sequence is singular where the other is not");

# %% [markdown]
# ## A loop through θ = 90°
#
# The `loop` scenario (`problems/simulate/loop.toml`) pitches the vehicle over. The Euler-123 model
# switches to the 121 sequence when |θ| passes 75° and back below 60°; the quaternion model has no
# singularity and is the reference. Both run in the CasADi VM here (no compilation).

# %%
scenario = quadopt.load_scenario("loop")
model = scenario.model()
loop = quadopt.simulate(model, scenario.x0(model), scenario.duration_s, scenario.step_s,
                        inputs=scenario.input_schedule(model), method=scenario.method, compiled=False)
quat = quadopt.build_model(model.vehicle, "quaternion", scenario.inputs)
x0_q = np.r_[scenario.x0(model)[:6], rotations.euler123_to_quat(scenario.x0(model)[6:9]), scenario.x0(model)[9:]]
ref = quadopt.simulate(quat, x0_q, scenario.duration_s, scenario.step_s,
                       inputs=scenario.input_schedule(quat), method=scenario.method, compiled=False)
gap = np.abs(loop.position() - ref.position()).max()
print(f"{len(loop.switch_times)} switches at {np.round(loop.switch_times, 3)} s; "
      f"largest position gap to the quaternion model {gap:.2e} m")
assert len(loop.switch_times) >= 2 and gap < 1e-6

# %%
fig, ax = plt.subplots(figsize=(8, 3.5))
pitch = np.degrees(np.unwrap(loop.euler123()[:, 1]))
ax.plot(loop.t, np.degrees(loop.x[:, 7]), label="model's own 2nd angle (θ or θ₁)")
ax.plot(loop.t, np.degrees(ref.euler123()[:, 1]), "--", label="pitch θ from the quaternion model")
ax.fill_between(loop.t, 0, 1, where=loop.sequence == "121", transform=ax.get_xaxis_transform(),
                color="orange", alpha=0.15, label="121 sequence active")
ax.set_xlabel("t (s)")
ax.set_ylabel("angle (deg)")
ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1))
ax.grid(alpha=0.3)
ax.set_title("the switch keeps the Euler model away from its singularity");
