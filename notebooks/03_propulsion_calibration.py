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
# # 3. Propulsion calibration
#
# The seed chapter (§2.4) maps each rotor from pwm to rpm to thrust and torque with bench
# measurements (its Figs. 2.6–2.9), but the curves are not in the text. `quadopt calibrate` fits them
# to your bench CSV: thrust = c ω² and torque = a ω² through the origin, rpm against pwm above a dead
# band, and compares c with the dynamic thrust formula (eq. 2.38) for the model's propeller.
#
# The sample data here is **synthetic** (`models/bench/README.md`): made from eq. 2.38 with known
# coefficients and noise, so that we can check the fit recovers them.

# %%
import tempfile
from pathlib import Path

import numpy as np

import quadopt
from quadopt.calibration import calibrate, read_bench_csv, sample_bench_path
from quadopt.calibration.synthetic import load_spec
from quadopt.cli import main

bench_csv = sample_bench_path()
print("\n".join(read_bench_csv(bench_csv).comments))

# %% [markdown]
# ## The command
#
# `quadopt calibrate BENCH.csv --model fpv250 --out models/fpv250-calibrated.toml` prints each
# coefficient with its 95 % confidence interval and writes the calibrated vehicle file and the figures.
# (Here the outputs go to a temporary folder.)

# %%
out = Path(tempfile.mkdtemp()) / "fpv250-calibrated.toml"
assert main(["calibrate", str(bench_csv), "--model", "fpv250", "--out", str(out), "--no-plots"]) == 0

# %% [markdown]
# ## Figs. 2.6–2.9 from the data, with fits and residuals

# %%
from quadopt.plotting.calibration import calibration_figures

vehicle = quadopt.load_vehicle("fpv250")
cal = calibrate(read_bench_csv(bench_csv), vehicle)
figures = calibration_figures(cal)
print(list(figures))

# %% [markdown]
# ## Did it recover the truth?
#
# The generating numbers are in `models/bench/fpv250-synthetic.toml`: thrust from eq. 2.38 for the
# 5×3 in propeller, torque = 0.012 m × thrust. Each 95 % interval should cover its true value.

# %%
spec = load_spec(bench_csv.with_suffix(".toml"))
c_true = cal.c_eq238  # the data was generated from eq. 2.38
kappa_true = spec.torque["torque_to_thrust_m"]
report = cal.report()["coefficients"]
for name, truth in (("c", c_true), ("a", kappa_true * c_true), ("torque_to_thrust_m", kappa_true),
                    ("rpm_per_us2", spec.rpm_map["curvature_rpm_per_us2"])):
    r = report[name]
    print(f"{name:20s} fit {r['value']:.5g} in [{r['ci_low']:.5g}, {r['ci_high']:.5g}], truth {truth:.5g}")
    assert r["ci_low"] <= truth <= r["ci_high"]
print(f"dead band edge {cal.rpm_map.dead_band_edge_us:.1f} us (truth {spec.rpm_map['dead_band_edge_us']:g} us)")
assert abs(cal.rpm_map.dead_band_edge_us - spec.rpm_map["dead_band_edge_us"]) < 3

# %% [markdown]
# ## The calibrated model in use
#
# The new file loads like any vehicle. Its pwm map now has the measured dead band and curvature, so
# the hover pwm moves; the hover thrust does not (it is the weight).

# %%
calibrated = quadopt.load_vehicle(out)
from quadopt import propulsion

for v in (vehicle, calibrated):
    hover = v.mass_kg * v.gravity_m_s2 / 4
    print(f"{v.name:20s} hover {hover:.3f} N per rotor at {propulsion.thrust_to_pwm(v, hover):.0f} us, "
          f"{propulsion.thrust_to_rpm(v, hover):.0f} rpm")
model = quadopt.build_model(calibrated, "euler123", "pwm")
xdot = np.array(model.f(model.x_hover(), model.u_hover)).ravel()
assert np.abs(xdot).max() < 1e-9  # the pwm-input model of the calibrated vehicle hovers
