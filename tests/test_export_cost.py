"""The instruction-cost inputs and report of the STM32 export (`quadopt.export_cost`): the
manoeuvre is the documented flight of the model's own RK4 step, the hover inputs are an
equilibrium, the adversarial sweep reaches the paths its docstring names, and the README table
gives the documented bound. The flight-grade QEMU checks are tests/test_export_flight.py; one
small measurement on the emulated M4F here checks what `measure` returns."""

import numpy as np
import pytest

from quadopt import propulsion
from quadopt.codegen import firmware as fwm
from quadopt.codegen.embedded import TRIG_ACCURATE_RAD
from quadopt.dynamics import build_model
from quadopt.export import H_MAX_S, model_functions
from quadopt.export_cost import (ACCURACY, BOUND_MARGIN, MANOEUVRE_H_S, adversarial_inputs, bound, hover_inputs,
                                 manoeuvre, measure, readme_section, trajectory_errors, typical_inputs)
from quadopt.integrators import discretise
from quadopt.vehicle import load_vehicle
from toolchain_gate import need

V = load_vehicle("fpv250")


def _models(attitude="euler123"):
    return build_model(V, attitude, "thrust"), build_model(V, attitude, "wrench")


def _fit(signal, t, freqs):
    """Least-squares amplitudes of a constant plus a sine of each frequency (Hz, any phase)."""
    cols = [np.ones_like(t)] + [f(2 * np.pi * hz * t) for hz in freqs for f in (np.sin, np.cos)]
    c = np.linalg.lstsq(np.column_stack(cols), signal, rcond=None)[0]
    return c[0], np.hypot(c[1::2], c[2::2]), np.column_stack(cols) @ c - signal


def test_manoeuvre_is_the_documented_flight_of_the_rk4_step():
    """Collective +-50 % of hover at 2 Hz, each rotor a further +-15 % of its range at its own
    frequency in 3-7 Hz (out of phase), and X the model's own RK4 flight from hover."""
    model, _ = _models()
    x0, U, X = manoeuvre(model)
    assert U.shape == (1000, 4) and X.shape == (1001, 12)
    np.testing.assert_array_equal(x0, model.x_hover()) and np.testing.assert_array_equal(X[0], x0)
    assert U.min() >= V.thrust_min_N and U.max() <= V.thrust_max_N
    t = np.arange(1000) * MANOEUVRE_H_S
    hover = V.weight_N / 4
    freqs = [2.0, 3.0, 4.3, 5.1, 6.7]
    for i in range(4):  # no rotor reaches a limit on this vehicle, so each is the sum of two sines exactly
        mean, amp, resid = _fit(U[:, i], t, freqs)
        assert abs(mean - hover) < 1e-9 and np.abs(resid).max() < 1e-9
        np.testing.assert_allclose(amp[0], 0.5 * hover, rtol=1e-9)
        own = np.argmax(amp[1:])
        assert 3 <= freqs[1 + own] <= 7 and amp[1 + own] == pytest.approx(0.15 * (V.thrust_max_N - V.thrust_min_N))
        assert own == i and np.delete(amp[1:], own).max() < 1e-9  # its own frequency, one per rotor
    assert np.corrcoef(U[:, 0] - U[:, 1], U[:, 2] - U[:, 3])[0, 1] < 0.9  # out of phase
    step = discretise(model.f, "rk4", 1)
    for k in (0, 1, 500, 999):
        np.testing.assert_allclose(X[k + 1], np.asarray(step(X[k], U[k], MANOEUVRE_H_S), float).ravel(),
                                   rtol=1e-12, atol=1e-12)
    # aggressive: tens of degrees of roll and pitch, several rad/s
    assert np.abs(X[:, 6:8]).max() > np.radians(20) and np.abs(X[:, 9:12]).max() > 3
    x0s, Us, Xs = manoeuvre(model, n_steps=20, h=2e-3)
    assert Us.shape == (20, 4) and Xs.shape == (21, 12)
    np.testing.assert_allclose(Xs[20], np.asarray(step(Xs[19], Us[19], 2e-3), float).ravel(), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_hover_inputs_are_the_trim_of_every_function(attitude):
    model, wm = _models(attitude)
    inp = hover_inputs(model, wm)
    assert sorted(inp) == ["control_law", "mixer", "pwm_to_thrust", "rhs", "rk4_step"]
    fns = {f.function.name(): f.function for f in model_functions(V, attitude=attitude)}
    for name, args in inp.items():
        assert [a.shape for a in args] == [(1, fns[name].numel_in(i)) for i in range(fns[name].n_in())], name
    x, u = inp["rhs"]
    np.testing.assert_allclose(np.asarray(fns["rhs"](x[0], u[0]), float), 0, atol=1e-12)  # an equilibrium
    np.testing.assert_array_equal(inp["rk4_step"][2], [[MANOEUVRE_H_S]])
    np.testing.assert_allclose(np.asarray(fns["rk4_step"](*[a[0] for a in inp["rk4_step"]]), float).ravel(), x[0],
                               atol=1e-12)
    np.testing.assert_allclose(u[0], [V.weight_N / 4] * 4, rtol=1e-12)
    w = inp["mixer"][0][0]
    np.testing.assert_allclose(w, [V.weight_N, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.asarray(fns["mixer"](w)[0], float).ravel(), u[0], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(fns["pwm_to_thrust"](inp["pwm_to_thrust"][0][0]), float).ravel(), u[0],
                               rtol=1e-12)
    np.testing.assert_array_equal(inp["control_law"][0], x) and np.testing.assert_array_equal(inp["control_law"][1], x)
    np.testing.assert_array_equal(inp["control_law"][2][0], w)


def test_typical_inputs_are_calls_along_the_manoeuvre():
    model, wm = _models()
    _, U, X = manoeuvre(model)
    inp = typical_inputs(model, wm, n=50)
    x, u = inp["rhs"]
    assert x.shape == (50, 12) and u.shape == (50, 4)
    rows = [int(np.flatnonzero((X == xi).all(axis=1))[0]) for xi in x]
    assert rows[0] == 0 and rows[-1] == 999 and np.all(np.diff(rows) > 0)  # spread over the whole flight
    np.testing.assert_array_equal(u, U[rows])  # the thrust that was applied in that state
    np.testing.assert_array_equal(inp["rk4_step"][0], x) and np.testing.assert_array_equal(inp["rk4_step"][1], u)
    np.testing.assert_array_equal(inp["rk4_step"][2], np.full((50, 1), MANOEUVRE_H_S))
    w = inp["mixer"][0]
    np.testing.assert_allclose(w[:, 0], u.sum(axis=1), rtol=1e-12)  # total thrust
    np.testing.assert_allclose(w, u @ propulsion.mixer_matrix(V).T, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(propulsion.pwm_to_thrust(V, inp["pwm_to_thrust"][0]), float), u, rtol=1e-9)
    xs, xr, wl = inp["control_law"]
    np.testing.assert_array_equal(xs, x) and np.testing.assert_array_equal(wl, w)
    np.testing.assert_array_equal(xr, X[np.array(rows) + 1])  # the reference: the next state of the flight


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_adversarial_inputs_reach_the_unusual_paths(attitude):
    model, wm = _models(attitude)
    n = 1000
    inp = adversarial_inputs(model, wm, n, seed=0)
    for name, args in inp.items():
        assert all(a.shape[0] == n and np.isfinite(a).all() for a in args), name
        assert all(np.abs(a).max() <= 3e38 for a in args), name  # finite in float too
    x, u = inp["rhs"]
    assert x.shape == (n, model.nx) and u.shape == (n, 4)
    for cols in ((0, 1, 2), (3, 4, 5), (model.nx - 3, model.nx - 2, model.nx - 1)):
        g = np.abs(x[:, cols])
        wild = g.max(axis=1) > 20
        assert 0.25 < wild.mean() < 0.5  # half the cases physical (|v| <= 20), half wild (some of them small)
        assert g.max() > 1e28 and (g[wild] < 1e-30).any() and (g == 0).any()  # huge, tiny, zero
        assert (x[:, cols] < -1e10).any() and (x[:, cols] > 1e10).any()  # both signs
        nz = g[(g > 0)]
        assert (nz < 1.17e-38).any()  # float subnormals
    if attitude == "euler123":
        a = x[:, 6:9]
        octant = np.abs(a / (np.pi / 4) - np.round(a / (np.pi / 4))) * np.pi / 4
        assert ((octant > 0) & (octant < 1e-3) & (np.abs(a) > 10)).mean() > 0.05  # next to k pi/4, far out
        assert (np.abs(np.abs(a) - TRIG_ACCURATE_RAD) < 5).mean() > 0.1  # around the reduction's clamp
        assert (np.abs(np.abs(x[:, 7]) - np.pi / 2) < 2e-2).mean() > 0.1  # near theta = +-90 deg
        assert np.abs(a).max() > 1e25 and (np.abs(a) < np.pi).mean() > 0.1  # wound up, and ordinary
    else:
        norms = np.linalg.norm(x[:, 6:10], axis=1)
        assert norms.min() < 1e-15 and norms.max() > 1e15  # quaternions of every length
    assert (u < 0).any() and (u > V.thrust_max_N).any() and np.abs(u).max() > 1e20
    assert ((u >= V.thrust_min_N) & (u <= V.thrust_max_N)).mean() > 0.2
    h = inp["rk4_step"][2][:, 0]
    assert (h > H_MAX_S).any() and (h < 1e-20).any() and ((h > 0) & (h <= H_MAX_S)).mean() > 0.5
    assert (h > 0).all()
    w = inp["mixer"][0]
    assert (np.abs(w) > np.abs(wm.u_ub)).any(axis=0).all() and np.abs(w).max() > 1e20
    pwm = inp["pwm_to_thrust"][0]
    assert (pwm < V.pwm_min_us).any() and (pwm > V.pwm_max_us).any() and np.abs(pwm).max() > 1e20
    xs, xr, wl = inp["control_law"]
    np.testing.assert_array_equal(xs, x) and np.testing.assert_array_equal(wl, w)
    assert not (xr == x).all(axis=1).all()  # another case's state as the reference
    assert sorted(map(tuple, xr)) == sorted(map(tuple, x))
    np.testing.assert_array_equal(adversarial_inputs(model, wm, n, seed=0)["rhs"][0], x)  # reproducible
    assert not np.array_equal(adversarial_inputs(model, wm, n, seed=1)["rhs"][0], x)
    assert adversarial_inputs(model, wm, 7)["mixer"][0].shape == (7, 4)


def test_bound_is_the_margin_over_the_sweep_rounded_up():
    assert BOUND_MARGIN == 1.02
    assert bound(1000) == 1020 and bound(1001) == 1022 and bound(50) == 51 and bound(0) == 0


def test_trajectory_errors_are_per_state_group_maxima():
    for nx, att in ((12, slice(6, 9)), (13, slice(6, 10))):
        expected = np.zeros((5, nx))
        got = expected.copy()
        got[1, 0], got[3, 2] = 0.5, -0.7  # position
        got[2, 4] = 0.2  # velocity
        got[4, att.stop - 1], got[0, att.start] = -0.03, 0.01  # attitude
        got[0, nx - 1], got[1, nx - 3] = 0.004, -0.006  # rates
        e = trajectory_errors(got, expected + 0.0, nx)
        assert e == {"position_m": 0.7, "velocity_m_s": 0.2, "attitude": 0.03, "rates_rad_s": 0.006}
        assert trajectory_errors(expected + 1.0, expected + 1.0, nx) == dict.fromkeys(e, 0.0)


def test_readme_section_gives_the_accuracy_and_the_cost_table():
    text = readme_section(None, "quad")
    assert "## Accuracy on the STM32F405" in text and "## Cost (instructions per call on the STM32F405)" in text
    assert f"position {ACCURACY['position_m'] * 1e6:g} um" in text and "velocity 8e-05 m/s" in text
    assert "1000 steps at 1000 Hz" in text
    assert "Not measured at export" in text and "| function |" not in text
    costs = {"rhs": {"hover": 1000, "typical_mean": 1010.4, "typical_max": 1020, "worst": 1100, "n_adversarial": 7}}
    text = readme_section(costs, "quad")
    assert "Not measured" not in text
    assert "| `quad_rhs` | 1000 | 1010 / 1020 | 1100 (7 cases) | 1122 | 1.12 |" in text
    assert "the documented bound is 1.02 x the sweep's worst" in text


@pytest.mark.embedded
def test_measure_counts_instructions_on_the_emulated_m4f(tmp_path, monkeypatch):
    need(fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU)
    from quadopt.export import export_model
    pkg = export_model(V, tmp_path / "p", measure_cost=False)
    got = measure(pkg, V, "euler123", tmp_path / "b", n_adversarial=12, functions=("pwm_to_thrust", "mixer"))
    assert sorted(got) == ["mixer", "pwm_to_thrust"]
    for c in got.values():
        assert sorted(c) == ["hover", "n_adversarial", "typical_max", "typical_mean", "worst"]
        assert c["n_adversarial"] == 12 and all(isinstance(c[k], int) for k in ("hover", "typical_max", "worst"))
        assert 50 < c["hover"] < 2000 and c["typical_mean"] <= c["typical_max"] < 2 * c["hover"]
        assert 0.5 * c["hover"] < c["worst"] < 2 * c["hover"]
    assert got["mixer"]["hover"] > got["pwm_to_thrust"]["hover"]  # the mixer maps pwm and more
    monkeypatch.setattr(fwm, "toolchain", lambda: {t: None for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.ARM_SIZE, fwm.QEMU)})
    assert measure(pkg, V, "euler123", tmp_path / "c", n_adversarial=3) is None


# ------------------------------------------------------------------ measure without the emulator
#
# tests/fake_m4f.py stands in for the cross compiler and QEMU: the suites `measure` prepares are
# checked against the module doc (hover, typical, adversarial per function, in the package's
# precision) and the counts it reads back are made up per case, so that each figure of the result
# follows here from its definition.

FUNCTIONS = ("rhs", "rk4_step", "mixer", "pwm_to_thrust", "control_law")


def _cost_counts(label, k):
    name, kind = label.split(":")
    return 1000 * (1 + FUNCTIONS.index(name)) + {"hover": 0, "typical": 100, "adversarial": 300}[kind] + (5 * k) % 17


def _rounded(arrays, dtype):
    return [np.asarray(a, dtype).astype(float) for a in arrays]


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_measure_runs_the_three_input_sets_of_every_function(attitude, tmp_path, monkeypatch):
    import fake_m4f
    from quadopt.export import export_model
    pkg = export_model(V, tmp_path / "p", attitude=attitude, measure_cost=False)
    rec = fake_m4f.install(monkeypatch, _cost_counts)
    got = measure(pkg, V, attitude, tmp_path / "b", n_adversarial=20, seed=4)
    (b,), (r,) = rec["builds"], rec["runs"]
    # one build of all suites for the emulated STM32 (counts only: no comparison can fail), one counting run
    assert b["package"] is pkg and b["build_dir"] == tmp_path / "b" and b["platform"] == "qemu"
    assert b["rtol"] >= 1e30 and b["atol"] >= 1e30 and (tmp_path / "b" / "cases.c").is_file()
    assert r["exe"] == b["exe"] and r["platform"] == "qemu" and r["count"] is True and r["timeout"] >= 60
    model, wm = _models(attitude)
    sets = {"hover": hover_inputs(model, wm), "typical": typical_inputs(model, wm),
            "adversarial": adversarial_inputs(model, wm, 20, 4)}
    assert [st["label"] for st in b["suites"]] == [f"{f}:{k}" for f in FUNCTIONS for k in sets]
    for st in b["suites"]:
        name, kind = st["label"].split(":")
        assert st["symbol"] is pkg.symbol(f"{pkg.package_name}_{name}")
        want = _rounded(sets[kind][name], np.float32)  # a float package: what the MCU sees
        assert len(st["inputs"]) == len(want)
        for a, w in zip(st["inputs"], want):
            np.testing.assert_array_equal(a, w)
    n = {"hover": 1, "typical": 200, "adversarial": 20}
    counts = {(f, k): np.array([_cost_counts(f"{f}:{k}", i) for i in range(n[k])]) for f in FUNCTIONS for k in n}
    assert got == {f: {"hover": int(counts[f, "hover"][0]),
                       "typical_mean": pytest.approx(counts[f, "typical"].mean(), rel=1e-12),
                       "typical_max": int(counts[f, "typical"].max()), "worst": int(counts[f, "adversarial"].max()),
                       "n_adversarial": 20} for f in FUNCTIONS}
    assert all(type(v) is int for c in got.values() for k, v in c.items() if k != "typical_mean")
    assert all(type(c["typical_mean"]) is float for c in got.values())


def test_measure_in_double_with_runtime_parameters(tmp_path, monkeypatch):
    """A double package gets its inputs unrounded; with runtime parameters each function that takes
    them gets the file's values at hover and along the manoeuvre, and values scaled by 1e-3..1e3
    (per case and parameter) in the adversarial sweep."""
    import fake_m4f
    from quadopt.export import export_model
    pkg = export_model(V, tmp_path / "p", precision="double", parameters="runtime", measure_cost=False)
    rec = fake_m4f.install(monkeypatch, _cost_counts)
    got = measure(pkg, V, "euler123", tmp_path / "b", n_adversarial=400, seed=2,
                  functions=("mixer", "rk4_step", "control_law"))
    assert sorted(got) == ["control_law", "mixer", "rk4_step"]
    suites = {st["label"]: st for st in rec["builds"][0]["suites"]}
    assert list(suites) == [f"{f}:{k}" for f in ("mixer", "rk4_step", "control_law")
                            for k in ("hover", "typical", "adversarial")]
    model, wm = _models()
    adv = adversarial_inputs(model, wm, 400, 2)
    p0 = build_model(V, "euler123", "thrust", symbolic_params=True).p0
    assert len(p0) > 3
    for name in ("mixer", "rk4_step"):
        sym = pkg.symbol(f"{pkg.package_name}_{name}")
        assert sym.inputs[-1].struct  # the parameters, the last input
        st = suites[f"{name}:adversarial"]
        assert len(st["inputs"]) == len(adv[name]) + 1
        for a, w in zip(st["inputs"], adv[name]):
            np.testing.assert_array_equal(a, w)  # in double: not rounded
        assert (st["inputs"][0] != np.asarray(adv[name][0], np.float32)).any()
        scale = st["inputs"][-1] / p0
        assert scale.shape == (400, len(p0))
        assert 1e-3 <= scale.min() and scale.max() <= 1e3
        assert np.log10(scale).min() < -2.9 and np.log10(scale).max() > 2.9 and abs(np.log10(scale).mean()) < 0.2
        assert np.log10(scale).std(axis=1).min() > 0  # each parameter scaled on its own
        assert len({tuple(row) for row in scale}) == 400
        for kind, k in (("hover", 1), ("typical", 200)):
            np.testing.assert_array_equal(suites[f"{name}:{kind}"]["inputs"][-1], np.tile(p0, (k, 1)))
    law = suites["control_law:adversarial"]  # no parameters: the law's own three inputs
    assert len(law["inputs"]) == 3 and not any(d.struct for d in pkg.symbol(f"{pkg.package_name}_control_law").inputs)
    # a second sweep of the same seed scales the parameters alike, another seed does not
    measure(pkg, V, "euler123", tmp_path / "c", n_adversarial=400, seed=2, functions=("mixer",))
    measure(pkg, V, "euler123", tmp_path / "d", n_adversarial=400, seed=3, functions=("mixer",))
    again, other = (rec["builds"][i]["suites"][2]["inputs"][-1] for i in (1, 2))
    np.testing.assert_array_equal(again, suites["mixer:adversarial"]["inputs"][-1])
    assert not np.array_equal(other, again)


def test_measure_leaves_out_a_law_of_another_signature_and_needs_the_tools(tmp_path, monkeypatch):
    import casadi as ca

    import fake_m4f
    from quadopt.codegen.embedded import ArgDoc, ExportedFunction
    from quadopt.export import export_model
    x, xr, ur, k = ca.SX.sym("x", 12), ca.SX.sym("x_ref", 12), ca.SX.sym("u_ref", 4), ca.SX.sym("K", 48)
    fn = ca.Function("gain_law", [x, xr, ur, k], [ur - ca.mtimes(ca.reshape(k, 4, 12), x - xr)])
    doc = lambda name, n: ArgDoc(name, n, [(f"{name}{i}", "-", "element") for i in range(n)])  # noqa: E731
    law = ExportedFunction(fn, "u = u_ref - K (x - x_ref), K an input",
                           [doc("x", 12), doc("x_ref", 12), doc("u_ref", 4), doc("K", 48)], [doc("u", 4)])
    pkg = export_model(V, tmp_path / "p", control_law=law, measure_cost=False)
    rec = fake_m4f.install(monkeypatch, _cost_counts)
    got = measure(pkg, V, "euler123", tmp_path / "b", n_adversarial=5, functions=("control_law", "mixer"))
    assert list(got) == ["mixer"] and got["mixer"]["n_adversarial"] == 5
    assert [st["label"] for st in rec["builds"][0]["suites"]] == ["mixer:hover", "mixer:typical", "mixer:adversarial"]
    for missing in (fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU):
        tools = dict.fromkeys(fake_m4f.TOOLS, "/usr/bin/true")
        tools[missing] = None
        monkeypatch.setattr(fwm, "toolchain", lambda tools=tools: tools)
        assert measure(pkg, V, "euler123", tmp_path / "c", n_adversarial=5, functions=("mixer",)) is None
    assert len(rec["builds"]) == 1
