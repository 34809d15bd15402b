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
# # 7. STM32 export: export, build, run on the emulated STM32F405, compare, track a solved flight
#
# `quadopt.export.export_model` writes the vehicle's model as a C99 package for the Cortex-M4F in
# single precision (the same CasADi functions the Python side simulates, through CasADi's code
# generator). Here the package is compiled with `arm-none-eabi-gcc`, run on QEMU's `netduinoplus2`
# machine (an STM32F405) over semihosting, fed its own output for 1000 steps of an aggressive
# manoeuvre, and compared with the double-precision model in Python. QEMU's instruction-counting
# plugin then gives the exact guest instructions per call (instructions, not cycles).
#
# This needs `arm-none-eabi-gcc` (with newlib), `qemu-system-arm` and a host `gcc`; the first cell
# says plainly which are missing.

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from quadopt import build_model, load_vehicle
from quadopt.codegen import firmware as fwm
from quadopt.export import export_model
from quadopt.export_cost import ACCURACY, manoeuvre, measure, trajectory_errors

missing = [tool for tool, path in fwm.toolchain().items() if path is None]
print("toolchain:", {tool: path or "MISSING" for tool, path in fwm.toolchain().items()})
assert not missing, (f"this notebook needs the ARM toolchain and QEMU; missing: {', '.join(missing)} "
                     "(install gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm)")

# %%
vehicle = load_vehicle("fpv250")
work = Path(tempfile.mkdtemp(prefix="quadopt_nb07_"))
pkg = export_model(vehicle, work / "fpv250", attitude="euler123", measure_cost=False)
print(f"exported {pkg.package_name} ({pkg.precision}) to {pkg.out_dir}:")
print("  functions:", ", ".join(s.c_name for s in pkg.symbols))
sizes = fwm.export_sizes(pkg, work / "sizes")
print(f"  flash {sizes['flash']} B, static RAM {sizes['ram']} B (linked alone against newlib's libm)")
guard = fwm.forbidden_symbols(pkg, work / "guard")
print(f"  forbidden symbols (heap, printf, soft double): {guard['forbidden'] or 'none'}; "
      f"mutable global state: {guard['writable_bytes']} B")
assert guard["forbidden"] == [] and fwm.elf_forbidden_symbols(sizes["elf"]) == []

# %% [markdown]
# ## 1000 steps on the emulated M4F against the double model
#
# The reference is the model's RK4 step in double precision (CasADi, in Python); the target runs the
# exported float step, each call fed the target's own previous output.

# %%
model = build_model(vehicle, "euler123", "thrust")
x0, U, X = manoeuvre(model)  # 1000 steps of 1 ms; X[k + 1] = step(X[k], U[k]) in double
n, h = len(U), 1e-3
step = pkg.symbol(f"{pkg.package_name}_rk4_step")
suite = fwm.trajectory_cases(step, [np.tile(x0, (n, 1)), U, np.full((n, 1), h)], X[1:], np.float32)
elf = fwm.build_harness(pkg, [suite], work / "traj", rtol=1e30, atol=1e30)
run = fwm.run_harness(elf, timeout=120)
got = run.suites[step.c_name]
assert run.exit_code == 0 and not got.rcs.any()
errors = trajectory_errors(got.outputs, X[1:], model.nx)
for k, e in errors.items():
    print(f"  largest error, {k:13s}: {e:.2e}  (documented bound {ACCURACY[k]:g})")

t = np.arange(1, n + 1) * h
fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True, constrained_layout=True)
for i, name in enumerate(("x", "y", "z")):
    a1.plot(t, X[1:, i], lw=2, alpha=0.5, label=f"{name}, Python (double)")
    a1.plot(t, got.outputs[:, i], "k:", lw=1)
a1.plot([], [], "k:", label="STM32F405 (float, QEMU)")
a1.set_ylabel("position (m, NED)")
a1.legend(fontsize=8, ncol=2)
err = np.abs(got.outputs - X[1:])
a2.semilogy(t, np.maximum(err[:, :3].max(axis=1), 1e-12), label="position (m)")
a2.semilogy(t, np.maximum(err[:, 6:9].max(axis=1), 1e-12), label="Euler angles (rad)")
a2.semilogy(t, np.maximum(err[:, 9:].max(axis=1), 1e-12), label="body rates (rad/s)")
a2.set_xlabel("t (s)")
a2.set_ylabel("|target - Python|")
a2.legend(fontsize=8)
for a in (a1, a2):
    a.grid(alpha=0.3, which="both")
assert np.abs(X[:, 9:]).max() > 5  # an aggressive flight: several rad/s
for k, bound in ACCURACY.items():
    assert errors[k] <= bound, (k, errors[k], bound)  # the export agrees with Python

# %% [markdown]
# ## Instructions per call
#
# Counted by quadopt's QEMU plugin between probe markers around each call: at the hover trim, along
# the manoeuvre ("typical"), and over an adversarial sweep that takes every data-dependent path
# (wound-up angles, overflow, subnormals, out-of-range inputs). A real Cortex-M4 needs roughly 1.5-2
# cycles per instruction; at 168 MHz one 1 kHz control period is 168 000 cycles.

# %%
costs = measure(pkg, vehicle, "euler123", work / "cost", n_adversarial=1000)
names = list(costs)
fig, ax = plt.subplots(figsize=(8, 3.5), constrained_layout=True)
w = 0.27
for j, (key, label) in enumerate((("hover", "hover"), ("typical_max", "typical (max)"), ("worst", "adversarial (max)"))):
    ax.bar(np.arange(len(names)) + (j - 1) * w, [costs[f][key] for f in names], w, label=label)
ax.set_xticks(np.arange(len(names)), names)
ax.set_ylabel("instructions per call")
ax.legend()
ax.grid(axis="y", alpha=0.3)
for f in names:
    c = costs[f]
    print(f"  {f:14s} hover {c['hover']:6d}  typical mean {c['typical_mean']:8.0f}  max {c['typical_max']:6d}  "
          f"worst of {c['n_adversarial']} {c['worst']:6d}")
    assert 0 < c["hover"] and c["typical_mean"] <= c["typical_max"]
most = {f: max(c["hover"], c["typical_max"], c["worst"]) for f, c in costs.items()}  # of every call counted
tick = most["control_law"] + most["mixer"] + most["rk4_step"]
print(f"control law + mixer + one RK4 step, the most counted: {tick} instructions "
      f"(<= {2 * tick} cycles at 2 cycles/instruction, {2 * tick / 168e3:.1%} of a 1 ms period at 168 MHz)")
assert 2 * tick < 168_000  # the fixed-rate loop fits a 1 kHz period with margin

# %% [markdown]
# ## The hover LQR on the target
#
# `export_model(..., controller="lqr")` (`quadopt export-c --controller lqr`) adds
# `fpv250_lqr_hover(x, x_ref, u_ref) -> (pwm, thrust)`: the error state, the baked-in hover LQR gain,
# the prioritised desaturation and the pwm map in one call. Its rotor thrusts on the emulated MCU
# against the Python law (`quadopt.lqr.hover_law` on the pwm-input model, in double), over random
# states near hover and far enough off to saturate the rotors:

# %%
from quadopt import propulsion
from quadopt.export_lqr import law_inputs, lqr_cost
from quadopt.lqr import hover_law, hover_lqr

lqr_pkg = export_model(vehicle, work / "fpv250_lqr", controller="lqr", measure_cost=False)
lqr = lqr_pkg.symbol(f"{lqr_pkg.package_name}_lqr_hover")
x, xr, w = (np.vstack(p) for p in zip(law_inputs(model, 60, 1, 0.05), law_inputs(model, 60, 2, 3.0)))
x, xr, w = (np.asarray(a, np.float32).astype(float) for a in (x, xr, w))  # what the MCU sees
cases = {"symbol": lqr, "inputs": [x, xr, w], "expected": np.zeros((len(x), 8)), "label": "lqr"}
res_c = fwm.run_harness(fwm.build_harness(lqr_pkg, [cases], work / "lqr", rtol=1e30, atol=1e30), timeout=120)
thrust_c = res_c.suites["lqr"].outputs[:, 4:8]
law = hover_law(build_model(vehicle, "euler123", "pwm"), hover_lqr(vehicle, 250.0)[0].K)
hover_pwm = np.asarray(propulsion.thrust_to_pwm(vehicle, model.u_hover), float)
pwm_py = np.array([np.asarray(law(x[k], xr[k], hover_pwm), float).ravel() for k in range(len(x))])
thrust_py = np.asarray(propulsion.pwm_to_thrust(vehicle, pwm_py), float)
gap = np.abs(thrust_c - thrust_py).max()
saturated = ((thrust_py <= vehicle.thrust_min_N + 1e-4) | (thrust_py >= vehicle.thrust_max_N - 1e-4)).any(axis=1)
print(f"{len(x)} states ({saturated.sum()} saturating a rotor): largest thrust difference {gap:.1e} N")
cost = lqr_cost(lqr_pkg, vehicle, "euler123", work / "lqr_cost", n=100)
print("instructions per LQR update:", {k: v for k, v in cost.items() if isinstance(v, (int, float))})

fig, ax = plt.subplots(figsize=(5, 4.5), constrained_layout=True)
ax.plot(thrust_py.ravel(), thrust_c.ravel(), ".", ms=3)
ax.plot([vehicle.thrust_min_N, vehicle.thrust_max_N], [vehicle.thrust_min_N, vehicle.thrust_max_N], "k:", lw=0.8)
ax.set_xlabel("rotor thrust, Python law in double (N)")
ax.set_ylabel("rotor thrust, lqr_hover on the STM32F405 (N)")
ax.grid(alpha=0.3)
assert res_c.exit_code == 0
assert gap <= 2e-5  # float on the MCU against double in Python: the same law
assert 0 < saturated.sum() < len(x)  # both paths of the desaturation were taken

# %% [markdown]
# ## A solved flight, tracked on the target
#
# `export_model(..., track=RESULT)` (`quadopt export-c --track RESULT_DIR`) bakes the time-varying LQR
# schedule of a solved flight into the package as float tables and adds
# `fpv250_track_step(t, x) -> (pwm, thrust)`. Its `make qemu` flies the whole flight on the emulated
# STM32F405: the exported tracker at 250 Hz against the exported float model (4 RK4 substeps per
# control period). Here the hop, planned with a 15 % thrust reserve, flown on the MCU against the
# same closed loop in Python (`quadopt.lqr.tracking.track`, double, the full-rate schedule):

# %%
import re
import subprocess

from quadopt.lqr.tracking import track
from quadopt.lqr.tvlqr import load_plan
from quadopt.ocp import solve
from quadopt.ocp.spec import load_problem

sol = solve(load_problem("hop").with_changes(thrust_reserve=0.15), progress=False)
assert sol.success
plan = load_plan(sol.save(work / "hop"))
trk_pkg = export_model(vehicle, work / "fpv250_track", track=work / "hop", measure_cost=False)
make = subprocess.run(["make", "-s", "qemu"], cwd=trk_pkg.out_dir, capture_output=True, text=True, timeout=300)
assert make.returncode == 0, make.stdout[-2000:] + make.stderr
loop = re.search(r"track: (\d+) ticks at 250 Hz in (\d+) ticks, overruns (\d+), errors (\d+)", make.stdout)
print(loop.group(0))
P_mcu = np.array([[float(v) for v in ln.split()[2:]] for ln in make.stdout.splitlines() if ln.startswith("p ")])
py = track(plan, 250.0).closed
gap = np.linalg.norm(P_mcu - py.x[1:, :3], axis=1)
print(f"{len(P_mcu)} control steps: MCU against Python, largest position gap {gap.max() * 1e3:.3f} mm, "
      f"final {gap[-1] * 1e3:.3f} mm; the MCU ends at x = {P_mcu[-1, 0]:.4f} m (the hop is 10 m)")

fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, constrained_layout=True)
a1.plot(py.t[1:], py.x[1:, 0], lw=3, alpha=0.4, label="x, Python closed loop (double)")
a1.plot(py.t[1:], -py.x[1:, 2], lw=3, alpha=0.4, label="altitude -z, Python closed loop")
a1.plot(py.t[1:], P_mcu[:, 0], "k:", lw=1, label="STM32F405 (float, QEMU)")
a1.plot(py.t[1:], -P_mcu[:, 2], "k:", lw=1)
a1.set_ylabel("position (m, NED)")
a1.legend(fontsize=8)
a2.semilogy(py.t[1:], np.maximum(gap, 1e-9))
a2.set_xlabel("t (s)")
a2.set_ylabel("|MCU - Python| position (m)")
for a in (a1, a2):
    a.grid(alpha=0.3, which="both")
assert loop.group(3) == "0" and loop.group(4) == "0"  # no overrun, no error status on the way
assert P_mcu.shape == (len(py.t) - 1, 3) and gap.max() < 0.01  # the same flight, to float round-off
assert abs(P_mcu[-1, 0] - 10.0) < 0.01  # and it is the hop: 10 m forward

# %% [markdown]
# The package above lived in a temporary folder; `quadopt export-c fpv250 --out DIR` writes the
# same package where you want it, with its README (accuracy and these counts), Makefile and
# `make qemu` fixed-rate loop.

# %%
import shutil

shutil.rmtree(work)
