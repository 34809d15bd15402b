"""The exported hover LQR (`export_model(..., controller="lqr")`) on the emulated STM32F405: the
same pwm as quadopt.lqr's Python law over random states, the documented statuses, and the safe
output for non-finite input."""
import os
import re

import numpy as np
import pytest

from quadopt import propulsion
from quadopt.codegen import firmware as fwm
from quadopt.dynamics import build_model
from quadopt.export import export_model
from quadopt.export_lqr import law_inputs
from quadopt.lqr import hover_law, hover_lqr
from quadopt.vehicle import load_vehicle

REQUIRE = bool(os.environ.get("QUADOPT_REQUIRE_EMBEDDED"))
pytestmark = pytest.mark.embedded
# Float tolerance: the chain is a few dozen float operations on values of order 1e3 us (float
# resolution 1.2e-4 us there) and N (3e-7 N at the 2.35 N limit). pwm = f(sqrt(T)) has an infinite
# slope at T = 0, so a rotor at its zero-thrust limit may differ by a fraction of a us in pwm while
# its thrust agrees; pwm is therefore compared where T > THRUST_FLOOR_N, thrust everywhere.
# Measured on 150 states per attitude: pwm 9e-4 us (above the floor), thrust 9e-7 N.
PWM_TOL_US = 0.01
THRUST_TOL_N = 2e-5
THRUST_FLOOR_N = 1e-3
N = 150  # random states per attitude kind, half near hover and half with rotors saturating


def _need():
    missing = [t for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU) if not fwm.toolchain()[t]]
    if missing:
        if REQUIRE:
            pytest.fail(f"QUADOPT_REQUIRE_EMBEDDED is set but {missing} are missing")
        pytest.skip(f"toolchain missing: {missing}")


@pytest.fixture(scope="module", params=["euler123", "quaternion"])
def exported(request, tmp_path_factory):
    _need()
    v = load_vehicle("fpv250")
    d = tmp_path_factory.mktemp(f"lqr_{request.param}")
    pkg = export_model(v, d / "pkg", attitude=request.param, controller="lqr", measure_cost=False)
    return {"v": v, "attitude": request.param, "pkg": pkg, "dir": d}


def _run(exported, inputs, label):
    pkg = exported["pkg"]
    sym = pkg.symbol(f"{pkg.package_name}_lqr_hover")
    inputs = [np.asarray(a, np.float32).astype(float) for a in inputs]  # what the MCU sees
    st = {"symbol": sym, "inputs": inputs, "expected": np.zeros((len(inputs[0]), 8)), "label": label}
    res = fwm.run_harness(fwm.build_harness(pkg, [st], exported["dir"] / label, rtol=1e30, atol=1e30), timeout=120)
    got = res.suites[label]
    return got.outputs[:, :8], got.rcs, inputs


def _status(pkg):
    text = (pkg.out_dir / "include" / f"{pkg.package_name}_status.h").read_text()
    return {k: int(v) for k, v in re.findall(rf"#define {pkg.package_name.upper()}_(\w+) \(?(-?\d+)\)?", text)}


def test_same_pwm_as_the_python_law_over_random_states(exported):
    v, att = exported["v"], exported["attitude"]
    model = build_model(v, att, "thrust")
    x, xr, w = (np.vstack(p) for p in zip(law_inputs(model, N // 2, 1, 0.05), law_inputs(model, N // 2, 2, 3.0)))
    out, rcs, (x, xr, w) = _run(exported, [x, xr, w], "random")
    pwm_c, thrust_c = out[:, :4], out[:, 4:]
    # the reference: the Python closed-loop law on the pwm-input model, in double, its own design
    res, _, _, _ = hover_lqr(v, 250.0, attitude=att)
    pwm_model = build_model(v, att, "pwm")
    law = hover_law(pwm_model, res.K)
    u_ref = np.asarray(propulsion.thrust_to_pwm(v, model.u_hover), float)  # hover pwm == hover wrench w
    pwm_py = np.array([np.asarray(law(x[k], xr[k], u_ref), float).ravel() for k in range(len(x))])
    thrust_py = np.asarray(propulsion.pwm_to_thrust(v, pwm_py), float)
    assert np.abs(thrust_c - thrust_py).max() <= THRUST_TOL_N, np.abs(thrust_c - thrust_py).max()
    above = thrust_py > THRUST_FLOOR_N
    err = np.abs(pwm_c - pwm_py)[above].max()
    assert err <= PWM_TOL_US, err
    assert above.mean() > 0.5
    # both paths are exercised: saturated and not, and the status says which
    at_limit = ((thrust_py <= v.thrust_min_N + 1e-4) | (thrust_py >= v.thrust_max_N - 1e-4)).any(axis=1)
    clear = ((thrust_py > v.thrust_min_N + 1e-3) & (thrust_py < v.thrust_max_N - 1e-3)).all(axis=1)
    st = _status(exported["pkg"])
    assert at_limit.sum() >= 20 and clear.sum() >= 20, (at_limit.sum(), clear.sum())
    assert (rcs[at_limit] == st["SATURATED"]).all()
    assert (rcs[clear] == st["OK"]).all()


def test_hover_gives_the_hover_pwm_and_bad_input_gives_pwm_min(exported):
    v, att = exported["v"], exported["attitude"]
    model = build_model(v, att, "thrust")
    wm = build_model(v, att, "wrench")
    xh = model.x_hover()
    rows = [(xh, xh, wm.u_hover)]
    for bad in (np.nan, np.inf, -np.inf):
        x = xh.copy(); x[4] = bad
        xr = xh.copy(); xr[0] = bad
        w = wm.u_hover.copy(); w[3] = bad
        rows += [(x, xh, wm.u_hover), (xh, xr, wm.u_hover), (xh, xh, w)]
    out, rcs, _ = _run(exported, [np.array(c) for c in zip(*rows)], "bad")
    pwm = out[:, :4]
    st = _status(exported["pkg"])
    # at the trim the error is zero: the hover thrust of each rotor, through eq. 2.38 and the rpm map
    hover_pwm = np.asarray(propulsion.thrust_to_pwm(v, model.u_hover), float)
    assert rcs[0] == st["OK"] and np.abs(pwm[0] - hover_pwm).max() <= PWM_TOL_US
    assert (rcs[1:] == st["ERR_NONFINITE"]).all()
    assert (pwm[1:] == v.pwm_min_us).all()


@pytest.mark.parametrize("rate", ["0", "-5", "nan"])
def test_cli_rejects_a_rate_that_is_not_positive(rate, tmp_path):
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "quadopt", "export-c", "--model", "fpv250", "--out", str(tmp_path / "o"),
                        "--controller", "lqr", "--rate", rate, "--no-cost"], capture_output=True, text=True)
    assert p.returncode == 2 and "--rate" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not (tmp_path / "o").exists()
