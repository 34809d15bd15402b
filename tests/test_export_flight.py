"""Flight-grade checks of the STM32F4 export on the emulated STM32F405 (QEMU netduinoplus2): a 1000-step
trajectory against the double model, mutations of the vehicle's constants caught by that check, bad
input giving the documented status and safe output, and an adversarial sweep within the README's
documented worst-case instruction count. Euler 123 and quaternion exports."""
import dataclasses
import re

import casadi as ca
import numpy as np
import pytest

from quadopt import propulsion
from quadopt.codegen import firmware as fwm
from quadopt.codegen.embedded import TRIG_ACCURATE_RAD
from quadopt.dynamics import build_model
from quadopt.export import H_MAX_S, export_model
from quadopt.export_cost import ACCURACY, adversarial_inputs, trajectory_errors
from quadopt.integrators import discretise
from quadopt.vehicle import load_vehicle
from toolchain_gate import need

CROSS = (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE, fwm.QEMU)
STEPS, H = 1000, 1e-3
pytestmark = pytest.mark.embedded


def _need():
    need(*CROSS, "gcc")


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("fpv250")


@pytest.fixture(scope="module", params=["euler123", "quaternion"])
def exported(request, vehicle, tmp_path_factory):
    _need()
    d = tmp_path_factory.mktemp(f"flight_{request.param}")
    pkg = export_model(vehicle, d / "pkg", attitude=request.param)  # measures the cost into the README
    return {"attitude": request.param, "pkg": pkg, "dir": d}


def flight(vehicle, attitude):
    """The test's own aggressive manoeuvre and its double reference (the library's model and RK4)."""
    model = build_model(vehicle, attitude, "thrust")
    t = np.arange(STEPS) * H
    rng_range = vehicle.thrust_max_N - vehicle.thrust_min_N
    U = np.clip(model.u_hover * (1 + 0.4 * np.sin(2 * np.pi * 1.5 * t))[:, None]
                + 0.12 * rng_range * np.sin(2 * np.pi * np.outer(t, [2.5, 3.9, 5.3, 6.1]) + [0, 1, 2, 3]),
                vehicle.thrust_min_N, vehicle.thrust_max_N)
    x0 = model.x_hover()
    F = discretise(model.f, "rk4", 1).mapaccum("roll", STEPS)
    X = np.array(F(x0, U.T, np.full((1, STEPS), H))).T
    return model, x0, U, X


def run_trajectory(pkg, x0, U, X, build_dir):
    sym = pkg.symbol(f"{pkg.package_name}_rk4_step")
    st = fwm.trajectory_cases(sym, [np.tile(x0, (STEPS, 1)), U, np.full((STEPS, 1), H)], X, np.float32)
    res = fwm.run_harness(fwm.build_harness(pkg, [st], build_dir, rtol=1e30, atol=1e30), timeout=120)
    got = res.suites[sym.c_name]
    assert res.exit_code == 0 and not got.rcs.any(), (res.exit_code, set(got.rcs))
    return trajectory_errors(got.outputs, X, len(x0))


def test_1000_steps_agree_with_the_double_model(exported, vehicle):
    model, x0, U, X = flight(vehicle, exported["attitude"])
    assert np.abs(X[:, 9 if exported["attitude"] == "euler123" else 10:]).max() > 5  # several rad/s: aggressive
    errs = run_trajectory(exported["pkg"], x0, U, X, exported["dir"] / "traj")
    assert ACCURACY["position_m"] <= 20e-6
    for k, bound in ACCURACY.items():
        assert errs[k] <= bound, (k, errs)
    readme = (exported["pkg"].out_dir / "README.md").read_text()
    assert f"position {ACCURACY['position_m'] * 1e6:g} um" in readme  # the documented bound is the one tested


@pytest.mark.parametrize("constant", ["gravity", "mass", "Ixx"])
def test_a_1e5_change_of_one_constant_is_caught(constant, vehicle, tmp_path):
    _need()
    if constant == "gravity":
        wrong = dataclasses.replace(vehicle, gravity_m_s2=vehicle.gravity_m_s2 * (1 + 1e-5))
    elif constant == "mass":
        wrong = dataclasses.replace(vehicle, mass_kg=vehicle.mass_kg * (1 + 1e-5))
    else:
        inertia = vehicle.inertia_kg_m2.copy()
        inertia[0, 0] *= 1 + 1e-5
        wrong = dataclasses.replace(vehicle, inertia_kg_m2=inertia)
    pkg = export_model(wrong, tmp_path / "pkg", measure_cost=False)
    _, x0, U, X = flight(vehicle, "euler123")  # the reference keeps the true vehicle
    errs = run_trajectory(pkg, x0, U, X, tmp_path / "traj")
    assert any(errs[k] > b for k, b in ACCURACY.items()), errs


def _suite(sym, rows, expected):
    """A table of hand-made cases with expected outputs from the documentation (not from the code)."""
    return {"symbol": sym, "inputs": [np.asarray(a, float) for a in rows], "expected": np.asarray(expected, float)}


def test_bad_input_gives_the_documented_status_and_safe_output(exported, vehicle):
    pkg, att = exported["pkg"], exported["attitude"]
    model = build_model(vehicle, att, "thrust")
    P = pkg.package_name
    status = dict(re.findall(rf"#define {P.upper()}_(\w+) \(?(-?\d+)\)?",
                             (pkg.out_dir / "include" / f"{P}_status.h").read_text()))
    status = {k: int(v) for k, v in status.items()}
    xh, uh = model.x_hover(), model.u_hover
    x1 = xh.copy()
    x1[:3] = [1.0, -2.0, -3.0]
    bad = [np.nan, np.inf, -np.inf]
    # rk4_step: non-finite x (-> trim), non-finite u or h (-> x held), h out of range (-> x held)
    cases, expect, want = [], [], []
    for b in bad:
        x = x1.copy(); x[4] = b
        cases.append((x, uh, H)); expect.append(xh); want.append("ERR_NONFINITE")
        u = uh.copy(); u[2] = b
        cases.append((x1, u, H)); expect.append(x1); want.append("ERR_NONFINITE")
        cases.append((x1, uh, b)); expect.append(x1); want.append("ERR_NONFINITE")
    for h in (0.0, -1e-3, H_MAX_S * 1.01, 1e30):
        cases.append((x1, uh, h)); expect.append(x1); want.append("ERR_STEP")
    step = _suite(pkg.symbol(f"{P}_rk4_step"), [np.array([c[0] for c in cases]), np.array([c[1] for c in cases]),
                                                  np.array([[c[2]] for c in cases])], expect)
    # mixer: non-finite wrench -> every motor at pwm_min; far beyond the limits -> SATURATED at the limits
    pwm_min = vehicle.pwm_min_us
    idle = float(propulsion.pwm_to_thrust(vehicle, pwm_min))
    c = propulsion.thrust_coeff_N_per_rad2(vehicle)
    safe_mix = np.r_[[idle] * 4, [idle / c] * 4, [pwm_min] * 4]
    full = vehicle.thrust_max_N
    w_rows = [[np.nan, 0, 0, 0], [3.0, np.inf, 0, 0], [3.0, 0, 0, -np.inf], [10 * 4 * full, 0, 0, 0]]
    mix_expect = [safe_mix] * 3 + [np.r_[[full] * 4, [full / c] * 4, [vehicle.pwm_max_us] * 4]]
    mix = _suite(pkg.symbol(f"{P}_mixer"), [np.array(w_rows)], mix_expect)
    res = fwm.run_harness(fwm.build_harness(pkg, [step, mix], exported["dir"] / "bad", rtol=1e-6, atol=1e-6),
                          timeout=60)
    assert res.failures == 0, res.stdout[-1500:]  # every output is the documented one
    assert list(res.suites[f"{P}_rk4_step"].rcs) == [status[w] for w in want]
    assert list(res.suites[f"{P}_mixer"].rcs) == [status["ERR_NONFINITE"]] * 3 + [status["SATURATED"]]
    assert res.errors == len(want) + 3  # the harness counts the negative statuses as errors


def _documented_bounds(readme: str) -> dict:
    rows = re.findall(r"^\| `\w+?_(\w+)` \| (\d+) \| [\d ]+/ \d+ \| \d+ \(\d+ cases\) \| (\d+) \|", readme, re.M)
    return {name: (int(hover), int(bound)) for name, hover, bound in rows}


def test_adversarial_sweep_stays_within_the_documented_bound(exported, vehicle):
    """A sweep of its own (another seed, plus hand-picked extremes) against the README's bounds."""
    pkg, att = exported["pkg"], exported["attitude"]
    bounds = _documented_bounds((pkg.out_dir / "README.md").read_text())
    assert set(bounds) == {"rhs", "rk4_step", "mixer", "pwm_to_thrust", "control_law"}
    for hover, bound in bounds.values():
        assert bound <= 1.3 * hover
    model, wmodel = build_model(vehicle, att, "thrust"), build_model(vehicle, att, "wrench")
    sweep = adversarial_inputs(model, wmodel, n=400, seed=12345)
    x = sweep["rk4_step"][0]
    ang = [model.index(n) for n in ("phi", "theta", "psi")] if att == "euler123" else []
    for k, a in enumerate([1101.0, 30262.0, TRIG_ACCURATE_RAD, TRIG_ACCURATE_RAD * (1 + 1e-6), np.pi / 2, -np.pi / 2 + 1e-7, 3.7, 1e30]):
        x[k, ang] = a  # the wound-up angles, the clamp, the singularity
    x[10:20, -3:] = 1e19  # rates whose squares overflow float
    suites = []
    for name, inputs in sweep.items():
        st = fwm.make_cases(pkg.symbol(f"{pkg.package_name}_{name}"), inputs, np.float32)
        st["label"] = name
        suites.append(st)
    res = fwm.run_harness(fwm.build_harness(pkg, suites, exported["dir"] / "sweep", rtol=1e30, atol=1e30),
                          timeout=120, count=True)
    for name, (hover, bound) in bounds.items():
        counts = res.suites[name].insns
        assert len(counts) == 400 and counts.max() <= bound, (name, counts.max(), bound)
    # the sweep reached the overflow path (safe output written) and, for Euler, the singularity
    rcs = set(res.suites["rk4_step"].rcs)
    assert -4 in rcs and (2 in rcs or att != "euler123"), rcs


def test_quaternion_step_renormalises(tmp_path, vehicle):
    """The exported quaternion step returns a unit quaternion even from a non-unit one (host double),
    and otherwise equals the model's RK4 step with q scaled to unit norm."""
    if not fwm.toolchain()["gcc"]:
        pytest.skip("no host gcc")
    pkg = export_model(vehicle, tmp_path / "q", target="host", attitude="quaternion")
    model = build_model(vehicle, "quaternion", "thrust")
    rng = np.random.default_rng(3)
    n = 32
    x = np.tile(model.x_hover(), (n, 1)) + rng.normal(0, 0.3, (n, 13))
    u = np.tile(model.u_hover, (n, 1)) * rng.uniform(0.5, 1.5, (n, 4))
    h = np.full((n, 1), 5e-3)
    F = discretise(model.f, "rk4", 1)
    ref = np.array([np.array(F(x[k], u[k], h[k])).ravel() for k in range(n)])
    ref[:, 6:10] /= np.linalg.norm(ref[:, 6:10], axis=1, keepdims=True)
    st = _suite(pkg.symbol("fpv250_rk4_step"), [x, u, h], ref)
    res = fwm.run_harness(fwm.build_harness(pkg, [st], tmp_path / "b", platform="host", rtol=1e-12, atol=1e-12),
                          platform="host")
    got = res.suites["fpv250_rk4_step"].outputs
    assert res.failures == 0 and res.errors == 0, res.stdout[-800:]
    np.testing.assert_allclose(np.linalg.norm(got[:, 6:10], axis=1), 1.0, rtol=0, atol=1e-14)


def test_make_qemu_boots_the_fixed_rate_loop(exported, vehicle):
    """`make qemu` (the README's command) builds the firmware and runs 1000 SysTick-paced ticks of
    control_law -> mixer -> step from hover: no overrun, no error, hover held, hover pwm."""
    import subprocess

    out = exported["pkg"].out_dir
    p = subprocess.run(["make", "-s", "qemu"], cwd=out, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    m = re.search(r"loop: 1000 ticks at 1000 Hz in (\d+) ticks, overruns (\d+), errors (\d+), warnings (\d+)", p.stdout)
    assert m and int(m.group(1)) >= 1000 and m.groups()[1:] == ("0", "0", "0"), p.stdout
    pos = [float(v) for v in re.search(r"x (\S+) m, y (\S+) m, z (\S+) m", p.stdout).groups()]
    assert np.all(np.abs(pos) < 1e-3), pos
    pwm = [float(v) for v in re.search(r"pwm: (.*) us", p.stdout).group(1).split()]
    hover_pwm = float(propulsion.thrust_to_pwm(vehicle, vehicle.weight_N / 4))
    np.testing.assert_allclose(pwm, hover_pwm, rtol=1e-5)
    assert "make qemu" in (out / "README.md").read_text()


def test_runtime_parameters_match_a_retuned_vehicle(vehicle, tmp_path):
    """--parameters runtime: one export, a struct of a re-tuned vehicle (heavier, other inertia and
    yaw coefficient) gives that vehicle's step and mixer, checked against the baked-in library
    model of the re-tuned vehicle file; the thrust coefficient scales thrust as T = k rpm^2."""
    _need()
    pkg = export_model(vehicle, tmp_path / "rt", parameters="runtime", measure_cost=False)
    inertia = vehicle.inertia_kg_m2.copy()
    inertia[np.diag_indices(3)] *= [1.3, 0.8, 1.1]
    retuned = dataclasses.replace(vehicle, mass_kg=vehicle.mass_kg * 1.2, inertia_kg_m2=inertia,
                                  torque_to_thrust_m=vehicle.torque_to_thrust_m * 0.7)
    k_file = propulsion.thrust_coeff_N_per_rpm2(vehicle)
    p = np.array([retuned.mass_kg, *np.diag(inertia), retuned.torque_to_thrust_m, k_file])
    n = 64
    rng = np.random.default_rng(5)
    model = build_model(retuned, "euler123", "thrust")
    x = np.tile(model.x_hover(), (n, 1)) + rng.uniform(-1, 1, (n, 12))
    u = rng.uniform(vehicle.thrust_min_N, vehicle.thrust_max_N, (n, 4))
    h = rng.uniform(1e-3, 1e-2, (n, 1))
    P = np.tile(p, (n, 1))
    F = discretise(model.f, "rk4", 1)
    step = fwm.make_cases(dataclasses.replace(pkg.symbol("fpv250_rk4_step"), function=ca.Function(
        "ref", [xs := ca.SX.sym("x", 12), us := ca.SX.sym("u", 4), hs := ca.SX.sym("h"), ca.SX.sym("p", 6)],
        [F(xs, us, hs)])), [x, u, h, P], np.float32)
    w = np.column_stack([rng.uniform(1, 6, n), rng.uniform(-0.05, 0.05, (n, 3))])
    ws = ca.SX.sym("w", 4)
    mix = fwm.make_cases(dataclasses.replace(pkg.symbol("fpv250_mixer"), function=ca.Function(
        "ref", [ws, ca.SX.sym("p", 6)], propulsion.allocation_function(retuned)(ws))), [w, P], np.float32)
    pwm = rng.uniform(vehicle.pwm_min_us, vehicle.pwm_max_us, (n, 4))
    pw = ca.SX.sym("pwm", 4)
    p_k = p.copy()
    p_k[5] *= 1.1
    thrust = fwm.make_cases(dataclasses.replace(pkg.symbol("fpv250_pwm_to_thrust"), function=ca.Function(
        "ref", [pw, ca.SX.sym("p", 6)], [1.1 * propulsion.pwm_to_thrust(vehicle, pw)])),
        [pwm, np.tile(p_k, (n, 1))], np.float32)
    res = fwm.run_harness(fwm.build_harness(pkg, [step, mix, thrust], tmp_path / "b", rtol=1e-5, atol=1e-6),
                          timeout=60)
    assert res.exit_code == 0 and res.failures == 0 and res.errors == 0, res.stdout[-800:]
    # the exported default struct holds the vehicle file's numbers
    text = (pkg.out_dir / "src" / "fpv250_params.c").read_text()
    default = [float(v.rstrip("f")) for v in re.search(r"_default = \{(.*)\};", text).group(1).split(",")]
    file_values = [vehicle.mass_kg, *np.diag(vehicle.inertia_kg_m2), vehicle.torque_to_thrust_m, k_file]
    np.testing.assert_allclose(default, file_values, rtol=1e-15)
