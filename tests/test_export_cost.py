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


# ------------------------------------------------------------------ the documented inputs, in detail


def test_manoeuvre_clips_each_rotor_to_its_limits_by_the_documented_formula():
    """On a vehicle whose limits the flight reaches (0.3..1.2 N per rotor, hover 0.83 N), each rotor
    is the documented sum of sines clipped to [T_min, T_max]."""
    import dataclasses
    v = dataclasses.replace(V, thrust_min_N=0.3, thrust_max_N=1.2)
    model = build_model(v, "euler123", "thrust")
    _, U, X = manoeuvre(model, n_steps=400)
    t = np.arange(400) * MANOEUVRE_H_S
    hover = v.weight_N / 4
    f = np.array([3.0, 4.3, 5.1, 6.7])
    want = hover * (1 + 0.5 * np.sin(2 * np.pi * 2.0 * t))[:, None] + 0.15 * (1.2 - 0.3) * np.sin(
        2 * np.pi * f * t[:, None] + np.pi * np.arange(4) / 3)
    np.testing.assert_allclose(U, np.clip(want, 0.3, 1.2), rtol=0, atol=1e-12)
    assert (U == 0.3).any() and (U == 1.2).any()  # both limits reached
    step = discretise(model.f, "rk4", 1)
    np.testing.assert_allclose(X[400], np.asarray(step(X[399], U[399], MANOEUVRE_H_S), float).ravel(),
                               rtol=1e-12, atol=1e-12)


def test_trajectory_errors_assign_every_column_to_its_group():
    for nx in (12, 13):
        groups = ["position_m"] * 3 + ["velocity_m_s"] * 3 + ["attitude"] * (nx - 9) + ["rates_rad_s"] * 3
        for c in range(nx):
            got = np.zeros((3, nx))
            got[1, c] = -2.0
            e = trajectory_errors(got, np.zeros((3, nx)), nx)
            assert e == {g: (2.0 if g == groups[c] else 0.0) for g in ACCURACY}, (nx, c)


def test_readme_section_is_the_documented_text():
    model, wm = _models()
    assert len(typical_inputs(model, wm)["rhs"][0]) == 200  # "Typical: 200 calls along a 1 s ... manoeuvre"
    assert len(manoeuvre(model)[1]) * MANOEUVRE_H_S == pytest.approx(1.0)
    head = ["## Accuracy on the STM32F405", "",
            "1000 steps at 1000 Hz of an aggressive manoeuvre (collective thrust +-50 %, each rotor +-15 % of its "
            "range at 3-7 Hz; the vehicle flips, rates to 14 rad/s), the float step fed its own output on the "
            "emulated M4F, agree with the double model within: position 8 um, velocity 8e-05 m/s, attitude 5e-05 "
            "(rad, or quaternion units), body rates 5e-05 rad/s (the test suite checks this on every run).", "",
            "## Cost (instructions per call on the STM32F405)", ""]
    assert readme_section(None, "quad").split("\n") == head + [
        "Not measured at export (needs arm-none-eabi-gcc, qemu-system-arm and a host C compiler); "
        "`quadopt bench stm32` measures it.", ""]
    assert readme_section({}, "quad") == readme_section(None, "quad")
    costs = {"rhs": {"hover": 1000, "typical_mean": 1010.4, "typical_max": 1020, "worst": 1100, "n_adversarial": 7},
             "mixer": {"hover": 200, "typical_mean": 200.5, "typical_max": 201, "worst": 250, "n_adversarial": 9}}
    assert readme_section(costs, "quad").split("\n") == head + [
        "Exact guest instructions per call on QEMU netduinoplus2 (a Cortex-M4F; QEMU is not cycle-accurate: "
        "cycles on a real M4 are roughly 1.5-2x). Hover: the trim. Typical: 200 calls along a 1 s aggressive "
        "manoeuvre. Worst: the largest count over a sweep of finite adversarial inputs (angles wound to 1e30 rad "
        "and at the trig reduction's octant boundaries and clamp, theta near +-90 deg, rates, speeds and "
        "positions to 1e30, subnormals, steps and thrusts out of range). The code has no data-dependent loop, "
        "so its paths are few; the documented bound is 1.02 x the sweep's worst, rounded up (goal: at most "
        "1.3 x hover).", "",
        "| function | hover | typical (mean / max) | worst in sweep | bound | bound / hover |",
        "|---|---|---|---|---|---|",
        "| `quad_rhs` | 1000 | 1010 / 1020 | 1100 (7 cases) | 1122 | 1.12 |",
        "| `quad_mixer` | 200 | 200 / 201 | 250 (9 cases) | 255 | 1.27 |", ""]


def test_wild_values_span_every_magnitude_as_documented():
    from quadopt.export_cost import _wild
    v = _wild(np.random.default_rng(1), (50000, 2))
    assert v.shape == (50000, 2) and np.isfinite(v).all()
    assert abs((v == 0).mean() - 0.05) < 0.005  # 5 % zeros
    nz = v[v != 0]
    assert abs((nz < 0).mean() - 0.5) < 0.01  # either sign
    e = np.log10(np.abs(nz))
    assert e.min() >= -45 and e.max() <= 30 and e.min() < -44.9 and e.max() > 29.9  # 10^U(-45, 30)
    assert abs(e.mean() + 7.5) < 0.2 and abs(e.std() - 75 / np.sqrt(12)) < 0.2
    assert (np.abs(nz) < 1.17e-38).any()  # float subnormals (and below)
    big = _wild(np.random.default_rng(2), 20000, top=45)  # clipped to the float range
    assert big.max() == 3e38 and big.min() == -3e38 and (np.abs(big) == 3e38).mean() > 0.05


def _in(a, lo, hi):
    return (a >= lo) & (a <= hi)


def test_angles_take_the_five_documented_families():
    from quadopt.export_cost import _angles
    n = 1000000
    a = _angles(np.random.default_rng(3), n)
    assert a.shape == (n,) and np.isfinite(a).all()
    s = np.abs(a)
    # U(-pi, pi): the only family below 1 rad (but for octant k = 0, 1 in 21000)
    small = a[s < 1]
    assert abs(len(small) / n - 0.2 / np.pi) < 0.003
    assert abs(small.mean()) < 0.02 and abs(small.std() - 1 / np.sqrt(3)) < 0.02
    # wound up: 10^U(0, 30), the only family past the octants' 10500 pi / 4 = 8247 rad
    wound = a[s > 8300]
    assert abs(len(wound) / n - 0.2 * (30 - np.log10(8300)) / 30) < 0.0025
    e = np.log10(np.abs(wound))
    assert e.max() <= 30 and e.max() > 29.9 and abs(e.mean() - (30 + np.log10(8300)) / 2) < 0.15
    assert abs((wound < 0).mean() - 0.5) < 0.02
    # within 0.02 rad of +-pi/2 (theta near +-90 deg), either sign, spread over the band
    for sign in (-1, 1):
        off = a[np.abs(a - sign * np.pi / 2) <= 0.02] - sign * np.pi / 2
        assert abs(len(off) / n - 0.1) < 0.005
        assert abs(off.mean()) < 0.001 and abs(off.std() - 0.04 / np.sqrt(12)) < 0.001
    # within 5 rad of +-TRIG_ACCURATE_RAD, either sign, spread over the band, and not beyond
    for sign in (-1, 1):
        off = a[np.abs(a - sign * TRIG_ACCURATE_RAD) <= 6] - sign * TRIG_ACCURATE_RAD
        near = off[np.abs(off) <= 5]
        assert abs(len(near) / n - 0.1) < 0.005
        assert abs(near.mean()) < 0.1 and abs(near.std() - 10 / np.sqrt(12)) < 0.1
        assert (np.abs(off) > 5).sum() < 100  # 5..6 rad away: only octant cases (about 12 per rad here)
    # next to k pi/4 (4 rad < |a| < the clamp band): 1e-7..1e-1 rad away (log-uniform), either side,
    # every octant residue k mod 8 alike
    mid = a[(s > 4) & (s < TRIG_ACCURATE_RAD - 6)]
    k = np.round(mid / (np.pi / 4))
    d = mid - k * np.pi / 4
    octant = np.abs(d) <= 0.1
    assert abs(octant.sum() / n - 0.2 * (TRIG_ACCURATE_RAD - 10) / 8247) < 0.01
    dd = d[octant]
    for side in (dd < 0, dd > 0):
        e = np.log10(np.abs(dd[side]))
        assert abs(side.mean() - 0.5) < 0.02
        assert e.min() >= -7 - 1e-9 and e.min() < -6.9 and e.max() > -1.05
        assert abs(np.median(e) + 4) < 0.15
    res = np.bincount((k[octant] % 8).astype(int), minlength=8) / octant.sum()
    assert np.abs(res - 1 / 8).max() < 0.01
    assert len(np.unique(k[octant])) > 10000  # many octants, up to the clamp
    assert (mid[octant] < 0).mean() == pytest.approx(0.5, abs=0.02)
    # the octants end at -10500 <= k < 10500 (about 10 cases per octant here; no other family there)
    for k_end, present in ((-10501, False), (-10500, True), (10499, True), (10500, False)):
        assert (np.abs(a - k_end * np.pi / 4) <= 0.1).any() == present, k_end


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_adversarial_sweep_has_the_documented_shares_and_ranges(attitude):
    model, wm = _models(attitude)
    n = 20000
    inp = adversarial_inputs(model, wm, n, seed=0)
    x, u = inp["rhs"]
    nx = model.nx
    for c in (0, 1, 2, 3, 4, 5, nx - 3, nx - 2, nx - 1):  # positions, velocities, rates
        v = x[:, c]
        assert np.abs(v).max() <= 1e30 and np.abs(v).max() > 1e29
        ordinary = v[_in(np.abs(v), 1, 20)]  # the physical half, U(-20, 20) (and 1 % of the wild ones)
        assert abs(len(ordinary) / n - 0.5 * 19 / 20) < 0.02, c
        assert abs(ordinary.mean()) < 0.5 and abs(ordinary.std() - np.sqrt((20 ** 3 - 1) / 57)) < 0.3
        assert (_in(np.abs(v), 20 + 1e-9, 21)).mean() < 0.003  # not beyond 20
    if attitude == "euler123":
        for c in (6, 7, 8):  # each angle from _angles: wound up, and at the clamp
            a = np.abs(x[:, c])
            assert a.max() > 1e28 and abs(_in(a, TRIG_ACCURATE_RAD - 5, TRIG_ACCURATE_RAD + 5).mean() - 0.2) < 0.02
    else:
        q = x[:, 6:10]
        norm = np.linalg.norm(q, axis=1)
        assert -20.7 < np.log10(norm).min() < -19 and 19 < np.log10(norm).max() < 20.8  # 10^+-20 times N(0, I4)'s
        d = q / norm[:, None]
        np.testing.assert_allclose(d.mean(axis=0), 0, atol=0.02)  # any direction
        np.testing.assert_allclose((d ** 2).mean(axis=0), 0.25, atol=0.01)
    T = V.thrust_max_N
    for col in u.T:  # thrusts: 70 % U(-1, 2) T_max
        ordinary = col[_in(np.abs(col), T / 1000, 2 * T)]
        assert abs(len(ordinary) / n - 0.71) < 0.02 and ordinary.max() > 1.99 * T and ordinary.min() < -0.99 * T
        assert abs((ordinary < 0).mean() - 1 / 3) < 0.02
        assert _in(col, 2 * T + 1e-9, 3 * T).mean() < 0.005 and _in(col, -2 * T, -T - 1e-9).mean() < 0.005
    h = inp["rk4_step"][2][:, 0]  # steps: 70 % U(1e-6, 0.06) s, the rest 10^U(-30, 3) s
    assert h.min() >= 1e-30 and h.max() <= 1e3 and h.min() < 1e-29 and h.max() > 900
    ordinary = h[_in(h, 1e-3, 0.06)]
    assert abs(len(ordinary) / n - 0.704) < 0.02 and abs(ordinary.std() - 0.059 / np.sqrt(12)) < 0.001
    w = inp["mixer"][0]  # wrench components: 70 % U(-3, 3) (|upper bound| + 1e-3)
    r = w / (np.abs(wm.u_ub) + 1e-3)
    for col in r.T:
        ordinary = col[_in(np.abs(col), 1e-2, 3)]
        assert abs(len(ordinary) / n - 0.7) < 0.02 and ordinary.max() > 2.99 and ordinary.min() < -2.99
        assert abs(ordinary.mean()) < 0.05 and abs(ordinary.std() - np.sqrt(3)) < 0.05
        assert _in(np.abs(col), 3 + 1e-9, 4).mean() < 0.003
    pwm = inp["pwm_to_thrust"][0]  # pwm: 70 % U(0, 3000) us
    for col in pwm.T:
        ordinary = col[_in(col, 1, 3000)]
        assert abs(len(ordinary) / n - 0.707) < 0.02 and abs(ordinary.std() - 3000 / np.sqrt(12)) < 20
    # the defaults are measure's sweep: 1000 cases of seed 0
    for name, args in adversarial_inputs(model, wm).items():
        for a, b in zip(args, adversarial_inputs(model, wm, 1000, 0)[name]):
            np.testing.assert_array_equal(a, b)


def test_measure_sweeps_the_default_adversarial_inputs_by_default(tmp_path, monkeypatch):
    import fake_m4f
    from quadopt.export import export_model
    pkg = export_model(V, tmp_path / "p", measure_cost=False)
    rec = fake_m4f.install(monkeypatch, _cost_counts)
    got = measure(pkg, V, "euler123", tmp_path / "b", functions=("mixer",))
    assert got["mixer"]["n_adversarial"] == 1000
    model, wm = _models()
    np.testing.assert_array_equal(rec["builds"][0]["suites"][2]["inputs"][0],
                                  _rounded(adversarial_inputs(model, wm)["mixer"], np.float32)[0])
