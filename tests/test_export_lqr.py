"""The exported hover LQR (`export_model(..., controller="lqr")`) on the emulated STM32F405: the
same pwm as quadopt.lqr's Python law over random states, the documented statuses, and the safe
output for non-finite input; and, without a compiler, the exported casadi Function, its gain
structure, docs and guard, the random inputs and the README section."""
import re

import casadi as ca
import numpy as np
import pytest

from quadopt import propulsion
from quadopt.codegen import firmware as fwm
from quadopt.dynamics import build_model
from quadopt.export import export_model
from quadopt.export_lqr import law_inputs
from quadopt.lqr import hover_law, hover_lqr
from quadopt.vehicle import load_vehicle
from toolchain_gate import need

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
    need(fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU)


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


@pytest.mark.embedded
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


@pytest.mark.embedded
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


# ------------------------------------------------------------------ the exported function (no compiler needed)
#
# The C is generated from the casadi Function of the ExportedFunction; these evaluate it in double
# against quadopt.lqr's own Python law, and check its docs, guard and the README section.


def _controller(attitude, rate_hz=250.0):
    from quadopt import export
    from quadopt.export_lqr import hover_controller
    v = load_vehicle("fpv250")
    m = build_model(v, attitude, "thrust")
    return v, m, hover_controller(v, attitude, lambda what: export._state_docs(m, what), export._wrench_docs(),
                                  lambda pattern, unit, meaning: export._rotor_docs(v, pattern, unit, meaning), rate_hz)


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_exported_law_is_the_python_law_in_double(attitude):
    v, model, (law, res) = _controller(attitude)
    ref, _, _, _ = hover_lqr(v, 250.0, attitude=attitude)
    np.testing.assert_array_equal(res.K, ref.K)
    py = hover_law(build_model(v, attitude, "pwm"), ref.K)
    u_ref = np.asarray(propulsion.thrust_to_pwm(v, model.u_hover), float)
    fn = law.function
    assert fn.name() == "lqr_hover" and fn.name_in() == ["x", "x_ref", "u_ref"] and fn.name_out() == ["pwm_us", "thrust_N"]
    x, xr, w = (np.vstack(p) for p in zip(law_inputs(model, 10, 1, 0.05), law_inputs(model, 10, 2, 3.0)))
    for k in range(len(x)):
        pwm, thrust = (np.asarray(o, float).ravel() for o in fn(x[k], xr[k], w[k]))
        want = np.asarray(py(x[k], xr[k], u_ref), float).ravel()
        t_want = np.asarray(propulsion.pwm_to_thrust(v, want), float)
        np.testing.assert_allclose(thrust, t_want, rtol=0, atol=1e-9)
        above = t_want > THRUST_FLOOR_N  # pwm = f(sqrt(T)): infinitely steep at T = 0
        np.testing.assert_allclose(pwm[above], want[above], rtol=0, atol=1e-6)
    # at the trim the error is zero: the hover thrust through eq. 2.38 and the rpm map
    xh = model.x_hover()
    pwm, thrust = (np.asarray(o, float).ravel() for o in fn(xh, xh, build_model(v, attitude, "wrench").u_hover))
    np.testing.assert_allclose(thrust, v.weight_N / 4, rtol=1e-12)


def test_gain_keeps_only_the_couplings_the_vehicle_has():
    """The symmetric '+' frame decouples the axes: of K's 48 entries (wrench per error) the gain keeps
    the 12 couplings (T on z and w; l on y, v, roll, p; m on x, u, pitch, q; n on yaw and r) as
    structure and drops the round-off of the others exactly."""
    from quadopt.export_lqr import K_ZERO, _sparse_gain
    v, _, (law, res) = _controller("euler123")
    G = _sparse_gain(res.K)
    dense = np.array(ca.densify(G))
    couplings = {0: (2, 5), 1: (1, 4, 6, 9), 2: (0, 3, 7, 10), 3: (8, 11)}  # wrench row: error columns
    assert G.nnz() == 12 and {r: tuple(np.flatnonzero(dense[r])) for r in range(4)} == couplings
    keep = np.abs(res.K) >= K_ZERO * np.abs(res.K).max()
    np.testing.assert_array_equal(dense[keep], res.K[keep]) and np.testing.assert_array_equal(dense[~keep], 0)
    assert keep.sum() == 12 and (np.abs(res.K[~keep]) < 1e-9 * np.abs(res.K).max()).all()
    K = np.array([[2.0, 2e-10, 2e-9, 4e-9], [0.0, -2.0, 1e-9, 1.9e-9]])  # K_ZERO * max |K| = 2e-9: below it, at it, above
    assert np.array(ca.densify(_sparse_gain(K))).tolist() == [[2.0, 0.0, 2e-9, 4e-9], [0.0, -2.0, 0.0, 0.0]]
    assert _sparse_gain(K).nnz() == 4


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_docs_and_guard_of_the_exported_law(attitude):
    v, model, (law, res) = _controller(attitude, 200.0)
    assert res.rate_hz == 200.0
    idle = float(propulsion.pwm_to_thrust(v, v.pwm_min_us))
    g = law.guard
    assert g.safe == {"pwm_us": [v.pwm_min_us] * 4, "thrust_N": [idle] * 4}
    assert g.saturation == ("thrust_N", v.thrust_min_N, v.thrust_max_N)
    assert f"pwm_us = {v.pwm_min_us:g} us, thrust_N = {idle:.6g} N" in g.doc
    assert [(d.name, d.size) for d in law.inputs] == [("x", model.nx), ("x_ref", model.nx), ("u_ref", 4)]
    assert [(d.name, d.size) for d in law.outputs] == [("pwm_us", 4), ("thrust_N", 4)]
    assert law.inputs[0].elements[0][2].endswith(" (current state)")
    assert law.inputs[1].elements[0][2].endswith(" (reference state)")
    assert law.inputs[2].elements[0][:2] == ("T", "N") and law.inputs[2].elements[3][2].endswith(" (feed-forward)")
    assert law.outputs[0].elements[0][:2] == ("pwm1", "us") and law.outputs[1].elements[3][:2] == ("thrust4", "N")
    assert "desaturated thrust" in law.outputs[1].elements[0][2]
    assert "discrete LQR at 200 Hz" in law.doc and "rotor limits [0, 2.35359] N" in law.doc
    assert "u_ref = the hover wrench (3.33426, 0, 0, 0)" in law.doc
    assert ("rotation vector of the quaternion error" in law.doc) == (attitude == "quaternion")
    assert ("angles wrapped" in law.doc) == (attitude == "euler123")


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_law_inputs_scatter_about_hover_as_documented(attitude):
    v = load_vehicle("fpv250")
    model = build_model(v, attitude, "thrust")
    n = 4000
    x, xr, w = law_inputs(model, n, 0, 0.5)
    xh = model.x_hover()
    assert x.shape == xr.shape == (n, model.nx) and w.shape == (n, 4)
    np.testing.assert_array_equal(w, np.tile(build_model(v, attitude, "wrench").u_hover, (n, 1)))
    nx = model.nx
    for cols, sd in ((slice(0, 3), 0.5), (slice(3, 6), 0.5), (slice(nx - 3, nx), 0.5)):
        np.testing.assert_allclose((x[:, cols] - xh[cols]).std(axis=0), sd, rtol=0.06)
    if attitude == "quaternion":
        np.testing.assert_allclose(np.linalg.norm(x[:, 6:10], axis=1), 1, atol=1e-15)
        # the vector part over the scalar part: the half-angle errors, 0.5 * 0.3 rad * spread * N(0, 1)
        np.testing.assert_allclose((x[:, 7:10] / x[:, 6:7]).std(axis=0), 0.15 * 0.5, rtol=0.06)
        assert (x[:, 6] > 0).all()
        np.testing.assert_array_equal(xr[:, 3:], np.tile(xh[3:], (n, 1)))
    else:
        np.testing.assert_allclose((x[:, 6:9] - xh[6:9]).std(axis=0), 0.15, rtol=0.06)
        assert np.abs(xr[:, 8]).max() <= 0.5 and xr[:, 8].min() < -0.45 and xr[:, 8].max() > 0.45  # reference yaw
        np.testing.assert_allclose(xr[:, 8].std(), 1 / np.sqrt(3) * 0.5, rtol=0.06)  # uniform on [-0.5, 0.5]
        np.testing.assert_array_equal(xr[:, 3:8], np.tile(xh[3:8], (n, 1)))
    off = xr[:, 0:3] - xh[0:3]
    assert np.abs(off).max() <= 0.5 and off.min() < -0.45 and off.max() > 0.45  # up to min(1 m, spread)
    np.testing.assert_allclose(off.std(axis=0), 0.5 / np.sqrt(3), rtol=0.06)  # uniform on [-0.5, 0.5] m
    big = law_inputs(model, n, 0, 3.0)[1][:, 0:3] - xh[0:3]
    assert np.abs(big).max() <= 1.0 and np.abs(big).max() > 0.95
    np.testing.assert_array_equal(law_inputs(model, 5, 7, 0.5)[0], law_inputs(model, 5, 7, 0.5)[0])
    assert not np.array_equal(law_inputs(model, 5, 7, 0.5)[0], law_inputs(model, 5, 8, 0.5)[0])


def test_readme_section_and_the_export_with_the_controller(tmp_path, monkeypatch):
    from quadopt import export_lqr
    from quadopt.export_lqr import readme_section
    _, _, (_, res) = _controller("euler123")
    text = readme_section("quad", res, None)
    lines = text.split("\n")  # Markdown: the heading, a blank line, one paragraph, a blank line
    assert lines[0] == "## Hover controller (LQR)" and lines[1] == lines[3] == "" and len(lines) == 4
    assert "`quad_lqr_hover(x, x_ref, u_ref, pwm_us, thrust_N, &work)`" in text
    assert "discrete LQR at 250 Hz" in text and "Instructions per update" not in text
    for sentence in ("(Bryson weights from the vehicle file), baked in as float constants; the chain is the same casadi "
                     "Functions quadopt.lqr simulates. Call it at that rate with the state estimate, the hover setpoint "
                     "in x_ref and the hover wrench in u_ref; write pwm_us to the ESC timers.",
                     "Status: OK, SATURATED (a rotor at a limit: the wrench is not met exactly), ERR_NONFINITE / "
                     "ERR_OVERFLOW (every motor at pwm_min)."):
        assert sentence in lines[2], sentence
    cost = {"hover": 600, "unsaturated_max": 610, "n_unsaturated": 150, "saturated_max": 640, "n_saturated": 50,
            "worst": 650, "n_adversarial": 1000}
    assert ("Instructions per update on the emulated STM32F405: hover 600; no rotor saturated (max of 150 random "
            "states near hover) 610; rotors saturated (max of 50) 640; worst over those and 1000 adversarial "
            "inputs 650.") in readme_section("quad", res, cost)
    c = readme_section("quad", res, cost).split("\n")  # and the cost as a paragraph of its own
    assert len(c) == 6 and c[3] == c[5] == "" and c[4].startswith("Instructions per update")
    # export_model measures it on a float STM32 export unless told not to, and writes the section
    from quadopt import export_cost
    calls = []
    monkeypatch.setattr(export_lqr, "lqr_cost", lambda *a, **k: calls.append(a[2]) or cost)
    monkeypatch.setattr(export_cost, "measure", lambda *a, **k: None)  # the model's own counts: not here
    pkg = export_model("fpv250", tmp_path / "a", controller="lqr", controller_rate_hz=125.0)
    readme = (pkg.out_dir / "README.md").read_text()
    assert calls == ["euler123"] and "hover 600;" in readme and "discrete LQR at 125 Hz" in readme
    assert pkg.symbol("fpv250_lqr_hover").function.name_in() == ["x", "x_ref", "u_ref"]
    pkg = export_model("fpv250", tmp_path / "b", controller="lqr", measure_cost=False)
    readme = (pkg.out_dir / "README.md").read_text()
    assert "## Hover controller (LQR)" in readme and "Instructions per update" not in readme and len(calls) == 1
    with pytest.raises(Exception, match="unknown controller 'mpc'; valid: lqr"):
        export_model("fpv250", tmp_path / "c", controller="mpc", measure_cost=False)


# ------------------------------------------------------------------ lqr_cost without the emulator
#
# tests/fake_m4f.py stands in for the cross compiler and QEMU: the suites lqr_cost prepares are
# checked against its docstring, and the counts it reads back are made up per case, so that every
# figure of the result can be worked out here from its definition.


def _lqr_package(tmp_path, attitude="euler123"):
    return export_model("fpv250", tmp_path / "pkg", attitude=attitude, controller="lqr", measure_cost=False)


def _lqr_counts(label, k):
    """Made-up instruction counts, distinct per suite and case (the adversarial set the largest)."""
    base = {"lqr_hover:hover": 600, "lqr_hover:small": 620, "lqr_hover:large": 700, "lqr_hover:adversarial": 900}
    return base[label] + (7 * k) % 31


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_lqr_cost_runs_the_documented_inputs_and_reads_the_counts(attitude, tmp_path, monkeypatch):
    import fake_m4f
    from quadopt import export_cost
    from quadopt.export_lqr import lqr_cost
    v = load_vehicle("fpv250")
    pkg = _lqr_package(tmp_path, attitude)
    rec = fake_m4f.install(monkeypatch, _lqr_counts)
    n, seed = 9, 3
    got = lqr_cost(pkg, v, attitude, tmp_path / "build", n=n, seed=seed)
    # one build of every suite for the emulated STM32 (counts only: no comparison can fail), one counting run
    (b,), (r,) = rec["builds"], rec["runs"]
    assert b["package"] is pkg and b["build_dir"] == tmp_path / "build" and b["platform"] == "qemu"
    assert b["rtol"] >= 1e30 and b["atol"] >= 1e30
    assert r["exe"] == b["exe"] and r["platform"] == "qemu" and r["count"] is True and r["timeout"] >= 60
    suites = {st["label"]: st for st in b["suites"]}
    assert list(suites) == ["lqr_hover:hover", "lqr_hover:small", "lqr_hover:large", "lqr_hover:adversarial"]
    sym = pkg.symbol(f"{pkg.package_name}_lqr_hover")
    assert all(st["symbol"] is sym for st in suites.values())
    model = build_model(v, attitude, "thrust")
    wm = build_model(v, attitude, "wrench")
    f32 = lambda arrays: [np.asarray(a, np.float32).astype(float) for a in arrays]  # noqa: E731  what the MCU sees
    want = {"hover": f32([[model.x_hover()], [model.x_hover()], [wm.u_hover]]),
            "small": f32(law_inputs(model, n, seed, 0.05)), "large": f32(law_inputs(model, n, seed + 1, 3.0)),
            "adversarial": f32(export_cost.adversarial_inputs(model, wm, 1000, seed)["control_law"])}
    for kind, arrays in want.items():
        st = suites[f"lqr_hover:{kind}"]
        assert len(st["inputs"]) == 3
        for a, w in zip(st["inputs"], arrays):
            np.testing.assert_array_equal(a, w)
        np.testing.assert_array_equal(st["expected"], fwm.reference_outputs(sym, st["inputs"]))
    assert (b["build_dir"] / "cases.c").is_file()
    # the counts: hover its one case; the random states split by the status the wrapper returns
    rcs = {k: fake_m4f.status_of(sym, suites[f"lqr_hover:{k}"]["expected"]) for k in ("small", "large")}
    counts = {k: np.array([_lqr_counts(f"lqr_hover:{k}", i) for i in range(n)]) for k in ("small", "large")}
    ok = np.concatenate([counts[k][rcs[k] == 0] for k in ("small", "large")])
    sat = np.concatenate([counts[k][rcs[k] == 1] for k in ("small", "large")])
    assert 0 < len(ok) < 2 * n and len(sat) == 2 * n - len(ok)  # both statuses occur
    assert got == {"hover": 600, "unsaturated_max": int(ok.max()),
                   "unsaturated_mean": pytest.approx(ok.mean(), rel=1e-12), "n_unsaturated": len(ok),
                   "saturated_max": int(sat.max()), "n_saturated": len(sat), "worst": 900 + 30, "n_adversarial": 1000}
    assert all(type(got[k]) is int for k in got if k != "unsaturated_mean") and type(got["unsaturated_mean"]) is float


def test_lqr_cost_worst_case_and_the_missing_status(tmp_path, monkeypatch):
    """The worst case is over the random and the adversarial states (here the large ones cost most);
    with no state of a status its max and mean are None; without the cross tools nothing is measured."""
    import fake_m4f
    from quadopt.export_lqr import lqr_cost
    v = load_vehicle("fpv250")
    pkg = _lqr_package(tmp_path)
    rec = fake_m4f.install(monkeypatch, lambda label, k: {"lqr_hover:hover": 500, "lqr_hover:small": 510 + k,
                                                          "lqr_hover:large": 2000 + k}.get(label, 800))
    got = lqr_cost(pkg, v, "euler123", tmp_path / "b", n=4, seed=0)
    assert got["worst"] == 2003 and got["hover"] == 500
    # by default 200 states of each spread, seeds 0 and 1
    got = lqr_cost(pkg, v, "euler123", tmp_path / "b0")
    model = build_model(v, "euler123", "thrust")
    small, large = (rec["builds"][-1]["suites"][i]["inputs"] for i in (1, 2))
    for a, b in zip(small + large, law_inputs(model, 200, 0, 0.05) + law_inputs(model, 200, 1, 3.0)):
        np.testing.assert_array_equal(a, np.asarray(b, np.float32).astype(float))
    assert got["n_unsaturated"] + got["n_saturated"] == 400 and got["worst"] == 2199
    # a fake that reports every state OK, or every one SATURATED
    for rc, empty in ((0, "saturated"), (1, "unsaturated")):
        monkeypatch.setattr(fake_m4f, "status_of", lambda sym, out, rc=rc: np.full(len(out), rc))
        got = lqr_cost(pkg, v, "euler123", tmp_path / f"d{rc}", n=3, seed=0)
        assert got[f"{empty}_max"] is None and got[f"n_{empty}"] == 0
        other = "unsaturated" if empty == "saturated" else "saturated"
        assert got[f"n_{other}"] == 6 and got[f"{other}_max"] == 2002
        assert (got["unsaturated_mean"] is None) == (empty == "unsaturated")
    for missing in (fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU):
        n_builds = len(rec["builds"])
        tools = dict.fromkeys(fake_m4f.TOOLS, "/usr/bin/true")
        tools[missing] = None
        monkeypatch.setattr(fwm, "toolchain", lambda tools=tools: tools)
        assert lqr_cost(pkg, v, "euler123", tmp_path / "e", n=3) is None
        assert len(rec["builds"]) == n_builds


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_law_doc_names_the_attitude_error_and_the_rotor_elements(attitude):
    v, _, (law, _) = _controller(attitude)
    kind = "rotation vector of the quaternion error" if attitude == "quaternion" else "angles wrapped"
    assert f"(12 errors: position, body velocity, attitude ({kind}), body rates) -> wrench" in law.doc
    for i in range(4):
        where = f"of rotor {i + 1} at ("
        assert law.outputs[0].elements[i][2].startswith(f"pwm pulse width {where}")
        assert law.outputs[1].elements[i][2].startswith(f"desaturated thrust {where}")


def test_law_doc_gives_a_hover_wrench_below_1_N():
    """A light vehicle (80 g: 0.78 N of weight) documents its own hover thrust, not a rounded zero."""
    import dataclasses

    from quadopt import export
    from quadopt.export_lqr import hover_controller
    v = dataclasses.replace(load_vehicle("fpv250"), mass_kg=0.08)
    m = build_model(v, "euler123", "thrust")
    law, _ = hover_controller(v, "euler123", lambda what: export._state_docs(m, what), export._wrench_docs(),
                              lambda pattern, unit, meaning: export._rotor_docs(v, pattern, unit, meaning))
    assert f"u_ref = the hover wrench ({0.08 * v.gravity_m_s2:.6g}, 0, 0, 0)" in law.doc


@pytest.mark.embedded
def test_lqr_cost_counts_instructions_on_the_emulated_m4f(tmp_path):
    """The real measurement (the fake above stands in for it in the other tests): an update costs about
    600 instructions, the same order on every path (no data-dependent loop)."""
    _need()
    from quadopt.export_lqr import lqr_cost
    v = load_vehicle("fpv250")
    got = lqr_cost(_lqr_package(tmp_path), v, "euler123", tmp_path / "b", n=20)
    assert sorted(got) == sorted(["hover", "unsaturated_max", "unsaturated_mean", "n_unsaturated", "saturated_max",
                                  "n_saturated", "worst", "n_adversarial"])
    assert got["n_unsaturated"] > 0 and got["n_saturated"] > 0 and got["n_unsaturated"] + got["n_saturated"] == 40
    assert got["n_adversarial"] == 1000
    assert 300 < got["hover"] < 1200 and got["unsaturated_mean"] <= got["unsaturated_max"]
    assert max(got["unsaturated_max"], got["saturated_max"]) <= got["worst"] < 2 * got["hover"]
