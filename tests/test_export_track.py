"""The exported TVLQR tracker (`export_model(..., track=plan)`, `quadopt export-c --track`): its tables,
the same commands as quadopt.lqr's Python law along the flight on the emulated STM32F405, and the
whole hop flown closed loop on the emulated MCU (exported law against the exported float model)
against the Python closed loop."""
import re
import subprocess

import numpy as np
import pytest

from cli_inprocess import run_cli
from quadopt import propulsion
from quadopt.codegen import firmware as fwm
from quadopt.dynamics import build_model
from quadopt.errors import QuadoptError
from quadopt.export import export_model
from quadopt.export_track import (GAIN_EVERY, TABLE_BUDGET_BYTES, along_flight_inputs, auto_spacing, interpolate,
                                  step_symbol, table_bytes, track_tables)
from quadopt.lqr import scheduled_law
from quadopt.lqr.tracking import track
from quadopt.lqr.tvlqr import Plan, load_plan
from quadopt.vehicle import load_vehicle
from toolchain_gate import need

V = load_vehicle("fpv250")
RATE = 250.0
# float tolerance as in test_export_lqr (a few dozen float operations on values of order 1e3 us and
# a few N; pwm compared where the thrust is clear of 0, where sqrt's slope is infinite)
PWM_TOL_US = 0.01
THRUST_TOL_N = 2e-5
THRUST_FLOOR_N = 1e-3
N = 150  # random states along the flight


def _need():
    need(fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU)


@pytest.fixture(scope="module")
def hop_dir(tmp_path_factory):
    from quadopt.ocp import solve
    from quadopt.ocp.spec import load_problem
    sol = solve(load_problem("hop").with_changes(thrust_reserve=0.15))
    assert sol.success
    return sol.save(tmp_path_factory.mktemp("plan") / "hop")


def _hover_plan(n_steps):
    m = build_model(V, "quaternion", "thrust")
    t = np.linspace(0, n_steps / RATE, 11)
    return Plan(t, np.tile(m.x_hover((1.0, -2.0, -3.0)), (11, 1)), np.tile(m.u_hover, (10, 1)), m)


def test_table_size_and_the_knot_spacing_that_fits_the_budget():
    """nx + 4 floats per reference knot, 48 per gain knot, ceil((S - 1) / D) + 1 knots at spacing D;
    full rate where it fits, else K every GAIN_EVERY steps and x* as fine as fits."""
    knots = lambda S, D: -(-(S - 1) // D) + 1  # noqa: E731
    assert table_bytes(365, 12, 1) == 365 * 64 * 4  # the hop at 250 Hz, full rate: 93,440 B
    assert auto_spacing(365, 12) == (1, 1)
    S = 2435  # the circuit at 250 Hz
    assert table_bytes(S, 13, 1) == S * 65 * 4 > 4 * 128 * 1024  # the full-rate circuit does not fit 128 KiB
    assert table_bytes(S, 13, 3, 16) == (knots(S, 3) * 17 + knots(S, 16) * 48) * 4
    gains = knots(S, GAIN_EVERY) * 48 * 4
    want = next(D for D in range(1, S) if knots(S, D) * 17 * 4 + gains <= TABLE_BUDGET_BYTES)
    assert auto_spacing(S, 13) == (want, GAIN_EVERY) and want > 1
    assert table_bytes(S, 13, want - 1, GAIN_EVERY) > TABLE_BUDGET_BYTES


def test_interpolated_rows_are_the_schedule_at_knots_and_linear_between():
    tab = track_tables(_hover_plan(40), RATE, every=7, gain_every=7)
    rows = np.hstack([tab.schedule.x_ref, np.zeros((40, 4)), tab.schedule.K.transpose(0, 2, 1).reshape(40, -1)])
    exact = interpolate(tab, np.arange(40), (tab.ref_knots, tab.gain_knots))
    for k in (0, 7, 14, 35):  # knots
        np.testing.assert_array_equal(exact[k, :13], rows[k, :13])
        np.testing.assert_array_equal(exact[k, 17:], rows[k, 17:])
    tol = 1e-12 * np.abs(rows[:, 17:]).max()
    np.testing.assert_allclose(exact[39, 17:], rows[39, 17:], rtol=1e-12, atol=tol)  # the last step, a knot
    # step 38 lies between the knots at 35 and 39 (the last, nearer): 3/4 of the way
    np.testing.assert_allclose(exact[38, 17:], 0.25 * rows[35, 17:] + 0.75 * rows[39, 17:], rtol=1e-12, atol=tol)
    # the gains on a spacing of their own (knots at 0, 5, 10, ...): step 10 is a knot, step 12 is 2/5 of
    # the way from 10 to 15; the reference (knots at 0, 7, 14) is 5/7 of the way from 7 to 14 there
    tab2 = track_tables(_hover_plan(40), RATE, every=7, gain_every=5)
    got = interpolate(tab2, [10, 12], (tab2.ref_knots, tab2.gain_knots))
    np.testing.assert_array_equal(got[0, 17:], rows[10, 17:])
    np.testing.assert_allclose(got[1, 17:], 0.6 * rows[10, 17:] + 0.4 * rows[15, 17:], rtol=1e-12, atol=tol)
    np.testing.assert_allclose(got[1, :13], (2 * rows[7, :13] + 5 * rows[14, :13]) / 7, rtol=1e-12, atol=1e-12)
    with pytest.raises(QuadoptError, match="knot spacing"):
        track_tables(_hover_plan(40), RATE, every=0)
    with pytest.raises(QuadoptError, match="gain knot spacing"):
        track_tables(_hover_plan(40), RATE, every=2, gain_every=-1)


@pytest.fixture(scope="module", params=[(1, 1), (3, 5)], ids=["full-rate", "knots"])
def exported(request, hop_dir, tmp_path_factory):
    _need()
    every, gain_every = request.param
    d = tmp_path_factory.mktemp(f"track_{every}")
    pkg = export_model(V, d / "pkg", track=hop_dir, track_every=every, track_gain_every=gain_every,
                       measure_cost=False)
    return {"pkg": pkg, "dir": d, "every": every, "gain_every": gain_every, "plan": load_plan(hop_dir),
            "tables": track_tables(load_plan(hop_dir), RATE, every, gain_every)}


def _python_commands(tab, every, gain_every, t, x):
    """The Python law at each (t, x): the schedule row of the step holding t (rows of the knots
    around it, linear, when the spacing is > 1), rounded to float as the MCU holds it, through
    quadopt.lqr.scheduled_law on the pwm model."""
    sched = tab.schedule
    S = len(sched.t)
    f32 = lambda a: np.asarray(a, np.float32).astype(float)  # noqa: E731
    pm = build_model(V, "euler123", "pwm")
    law = scheduled_law(pm)
    K = f32(sched.K.transpose(0, 2, 1).reshape(S, -1))
    X, U = f32(sched.x_ref), f32(sched.u_ref)
    pwm = []
    for ti, xi in zip(t, x):
        k = min(int(np.floor(np.float32(ti) * RATE + 0.01)), S - 1)

        def mix(A, D):
            k0 = k - k % D
            k1 = min(k0 + D, S - 1)
            w = (k - k0) / (k1 - k0) if k1 > k0 else 0.0
            return (1 - w) * A[k0] + w * A[k1]
        u_ref = propulsion.thrust_to_pwm(V, mix(U, every))
        pwm.append(np.asarray(law(xi, mix(X, every), u_ref, mix(K, gain_every)), float).ravel())
    pwm = np.array(pwm)
    return pwm, np.asarray(propulsion.pwm_to_thrust(V, pwm), float)


def test_track_step_gives_the_python_commands_along_the_flight(exported):
    pkg, tab, every = exported["pkg"], exported["tables"], exported["every"]
    t, x = along_flight_inputs(tab, N, seed=4)
    t = np.asarray(t, np.float32).astype(float)
    x = np.asarray(x, np.float32).astype(float)
    bad_t = np.array([np.nan, np.inf, -np.inf])
    sym = step_symbol(pkg, tab, V)
    T = np.concatenate([t, bad_t])[:, None]
    Xs = np.vstack([x, np.tile(x[:1], (3, 1))])
    st = {"symbol": sym, "inputs": [T, Xs], "expected": np.zeros((len(T), 8)), "label": "along"}
    res = fwm.run_harness(fwm.build_harness(pkg, [st], exported["dir"] / "along", rtol=1e30, atol=1e30),
                          timeout=120)
    got = res.suites["along"]
    pwm_c, thrust_c, rcs = got.outputs[:N, :4], got.outputs[:N, 4:], got.rcs
    pwm_py, thrust_py = _python_commands(tab, every, exported["gain_every"], t, x)
    assert np.abs(thrust_c - thrust_py).max() <= THRUST_TOL_N, np.abs(thrust_c - thrust_py).max()
    above = thrust_py > THRUST_FLOOR_N
    assert np.abs(pwm_c - pwm_py)[above].max() <= PWM_TOL_US and above.mean() > 0.5
    # the states reach both paths, and the status says which
    at_limit = ((thrust_py <= V.thrust_min_N + 1e-4) | (thrust_py >= V.thrust_max_N - 1e-4)).any(axis=1)
    assert 10 <= at_limit.sum() <= N - 10
    assert set(rcs[:N][at_limit]) == {1} and set(rcs[:N][~at_limit]) == {0}
    # a non-finite time: ERR_NONFINITE and every motor at pwm_min
    assert list(rcs[N:]) == [-2] * 3 and (got.outputs[N:, :4] == V.pwm_min_us).all()


def test_the_tracked_hop_on_the_mcu_ends_within_1_cm_of_the_python_closed_loop(exported):
    """`make qemu`: the hop flown on the emulated STM32F405, track_step against the exported float
    rk4_step (4 substeps per control period), position after every control step against
    `quadopt.lqr.tracking.track` (double, the full-rate schedule)."""
    out = exported["pkg"].out_dir
    p = subprocess.run(["make", "-s", "qemu"], cwd=out, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr
    m = re.search(r"track: (\d+) ticks at 250 Hz in (\d+) ticks, overruns (\d+), errors (\d+)", p.stdout)
    assert m and m.group(3) == "0" and m.group(4) == "0", p.stdout[-500:]
    P = np.array([[float(v) for v in ln.split()[2:]] for ln in p.stdout.splitlines() if ln.startswith("p ")])
    py = track(exported["plan"], RATE).closed
    assert P.shape == (len(py.t) - 1, 3) == (365, 3)
    gap = np.linalg.norm(P - py.x[1:, :3], axis=1)
    assert gap[-1] < 0.01 and gap.max() < 0.01, (gap[-1], gap.max())
    assert abs(P[-1, 0] - 10.0) < 0.01  # it flew the 10 m hop
    if exported["every"] == 1:  # the full-rate tables are the schedule itself: float round-off only
        assert gap.max() < 1e-4, gap.max()


def test_cli_export_track_writes_the_tables_and_refuses_bad_input(capsys, hop_dir, tmp_path):
    r = run_cli(capsys, "export-c", "--track", hop_dir, "--out", tmp_path / "o", "--no-cost")
    assert r.returncode == 0, r.stderr
    assert "fpv250_track_law" in r.stdout and (tmp_path / "o" / "src" / "fpv250_track_step.c").is_file()
    readme = (tmp_path / "o" / "README.md").read_text()
    assert "93,440 B" in readme  # 365 knots of 64 floats
    header = (tmp_path / "o" / "include" / "fpv250.h").read_text()
    assert '#include "fpv250_track_step.h"' in header
    for argv, message in [(("--track", tmp_path / "none"), "result folder not found"),
                          (("--track", hop_dir, "--attitude", "quaternion"), "planned for vehicle"),
                          (("--track", hop_dir, "--track-every", "0"), "--track-every"),
                          (("--track", hop_dir, "--gain-every", "-2"), "--gain-every")]:
        r = run_cli(capsys, "export-c", *argv, "--out", tmp_path / "bad", "--no-cost")
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_the_circuit_fits_128_kib_and_its_tracked_flight_on_the_mcu_passes_every_gate(tmp_path):
    """The circuit (reserve 0.15, gate margin 5 cm) exported with the default knots: export and
    tables within 128 KiB of flash; flown on the emulated MCU it stays within 1 cm of the Python
    closed loop of the same tables and passes all 20 gates of 0.3 m."""
    _need()
    from quadopt.export_track import FLASH_BYTES, fly_tables
    from quadopt.lqr.tracking import deviation_and_passes
    from quadopt.lqr.tvlqr import plan_from_solution
    from quadopt.ocp import solve
    from quadopt.ocp.spec import load_problem

    sol = solve(load_problem("circuit").with_changes(thrust_reserve=0.15, gate_margin_m=0.05))
    assert sol.success
    plan = plan_from_solution(sol)
    pkg = export_model(V, tmp_path / "pkg", attitude="quaternion", track=plan, measure_cost=False)
    tab = track_tables(plan, RATE)
    assert tab.bytes <= TABLE_BUDGET_BYTES and (tab.every, tab.gain_every) != (1, 1)
    size = fwm.export_sizes(pkg, tmp_path / "size", roots=["fpv250_track_step"])
    assert tab.bytes < size["flash"] <= FLASH_BYTES
    p = subprocess.run(["make", "-s", "qemu"], cwd=pkg.out_dir, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr
    P = np.array([[float(v) for v in ln.split()[2:]] for ln in p.stdout.splitlines() if ln.startswith("p ")])
    py = fly_tables(plan, tab)
    assert np.linalg.norm(P - py.x[1:, :3], axis=1).max() < 0.01
    py.x[1:, :3] = P  # the MCU's flight, judged like the Python one
    _, passes = deviation_and_passes(py, tab.schedule, plan)
    assert passes.size == 20 and np.all(passes <= 0.3), passes


# ------------------------------------------------------------------ tables, lookup and law (no compiler needed)


def _varying_plan(n_steps, attitude="euler123"):
    """A plan whose planned thrusts differ per rotor and vary in time (so the wrench column means something)."""
    m = build_model(V, attitude, "thrust")
    t = np.linspace(0, n_steps / RATE, 11)
    u = m.u_hover * (1 + 0.1 * np.sin(np.outer(np.arange(10), [1.0, 2.0, 3.0, 4.0])))
    return Plan(t, np.tile(m.x_hover((1.0, -2.0, -3.0), yaw=0.2), (11, 1)), u, m, name="wiggle")


def test_knot_steps_and_the_bytes_they_take():
    from quadopt.export_track import knot_steps
    assert knot_steps(10, 3).tolist() == [0, 3, 6, 9] and knot_steps(11, 3).tolist() == [0, 3, 6, 9, 10]
    assert knot_steps(5, 1).tolist() == [0, 1, 2, 3, 4] and knot_steps(1, 4).tolist() == [0]
    assert knot_steps(4, 10).tolist() == [0, 3]
    assert table_bytes(11, 12, 3) == (5 * 16 + 5 * 48) * 4 == table_bytes(11, 12, 3, 3)
    assert table_bytes(11, 12, 3, 5) == (5 * 16 + 3 * 48) * 4
    assert auto_spacing(10, 12, budget=10 * 64 * 4) == (1, 1)
    assert auto_spacing(40, 12, budget=40 * 16 * 4 + 4 * 48 * 4) == (1, GAIN_EVERY)  # gains at 0, 16, 32, 39
    with pytest.raises(QuadoptError, match="a tracking table of 40 steps does not fit 100 bytes"):
        auto_spacing(40, 12, budget=100)


def test_tables_hold_the_schedule_at_the_knots_with_the_planned_wrench():
    from quadopt.lqr import flatten_gains
    from quadopt.propulsion import mixer_matrix
    plan = _varying_plan(30)
    tab = track_tables(plan, RATE, every=4, gain_every=6)
    S = 30
    assert (tab.every, tab.gain_every, tab.n_steps, tab.rate_hz, tab.nx, tab.ref_size) == (4, 6, S, RATE, 12, 16)
    ref_steps, gain_steps = [0, 4, 8, 12, 16, 20, 24, 28, 29], [0, 6, 12, 18, 24, 29]
    sched = tab.schedule
    np.testing.assert_array_equal(tab.ref_knots[:, :12], sched.x_ref[ref_steps])
    np.testing.assert_allclose(tab.ref_knots[:, 12:], sched.u_ref[ref_steps] @ mixer_matrix(V).T, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(tab.gain_knots, flatten_gains(sched.K)[gain_steps])
    assert tab.bytes == (9 * 16 + 6 * 48) * 4 == table_bytes(S, 12, 4, 6)
    ref32, gain32 = tab.stored()
    np.testing.assert_array_equal(ref32, tab.ref_knots.astype(np.float32)) and gain32.dtype == float
    assert np.abs(ref32 - tab.ref_knots).max() > 0  # rounded to float, as the MCU holds them
    same = track_tables(plan, RATE, every=4)
    assert same.gain_every == 4 and len(same.gain_knots) == 9
    auto = track_tables(plan, RATE)  # fits: full rate
    assert (auto.every, auto.gain_every) == (1, 1) and len(auto.ref_knots) == S
    assert track_tables(plan, RATE, gain_every=3).gain_every == 3 and track_tables(plan, RATE, every=np.int64(2)).every == 2
    for bad in (True, 1.5, 0):
        with pytest.raises(QuadoptError, match=rf"the reference knot spacing must be an integer >= 1 control steps, got {bad!r}"):
            track_tables(plan, RATE, every=bad)


def test_step_index_takes_the_instant_just_before_a_step_as_that_step():
    from quadopt.export_track import EARLY_S, step_index
    assert EARLY_S == 0.01
    period = 1 / RATE
    t = np.array([-1.0, 0.0, 3 * period, 3 * period - 0.005 * period, 3 * period - 0.02 * period, 3.7 * period, 99.0])
    assert step_index(t, RATE, 40).tolist() == [0, 0, 3, 3, 2, 3, 39]
    assert step_index(0.5, RATE, 200).tolist() == 125 and step_index([39.995 * period], RATE, 40).tolist() == [39]


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_track_law_is_the_python_scheduled_law(attitude):
    """track_law(x, x_ref, u_ref, K) evaluated in double: quadopt.lqr's scheduled law on the pwm model,
    with a shortened x_ref quaternion (an interpolated one) renormalised first."""
    from quadopt import export
    from quadopt.export_track import step_index, track_functions
    plan = _varying_plan(20, attitude)
    tab = track_tables(plan, RATE, every=3, gain_every=4)
    m = plan.model
    law, glue = track_functions("quad", tab, "wiggle", lambda what: export._state_docs(m, what), export._wrench_docs(),
                                lambda p, u, mm: export._rotor_docs(V, p, u, mm))
    fn = law.function
    assert fn.name() == "track_law" and fn.name_in() == ["x", "x_ref", "u_ref", "K"]
    assert fn.name_out() == ["pwm_us", "thrust_N"]
    py = scheduled_law(build_model(V, attitude, "pwm"))
    rng = np.random.default_rng(2)
    t, xs = along_flight_inputs(tab, 12, seed=3)
    for k, x in zip(step_index(t, RATE, tab.n_steps), xs):
        row = interpolate(tab, k)[0]
        xr, w, K = row[:m.nx], row[m.nx:m.nx + 4], row[m.nx + 4:]
        if attitude == "quaternion":
            xr = xr.copy()
            xr[6:10] *= 0.9 + 0.1 * rng.random()  # an interpolated quaternion is short of unit length
        pwm, thrust = (np.asarray(o, float).ravel() for o in fn(x, xr, w, K))
        xr_unit = xr.copy()
        if attitude == "quaternion":
            xr_unit[6:10] /= np.linalg.norm(xr_unit[6:10])
        u_pwm = np.asarray(propulsion.thrust_to_pwm(V, np.linalg.pinv(propulsion.mixer_matrix(V)) @ w), float)
        want = np.asarray(py(x, xr_unit, u_pwm, K), float).ravel()
        t_want = np.asarray(propulsion.pwm_to_thrust(V, want), float)
        np.testing.assert_allclose(thrust, t_want, rtol=0, atol=1e-9)
        above = t_want > THRUST_FLOOR_N
        np.testing.assert_allclose(pwm[above], want[above], rtol=0, atol=1e-6)
    # K's 48 elements are column-major: element c is the gain of wrench c % 4 on error c // 4
    names = [e[0] for e in law.inputs[3].elements]
    assert names[:5] == ["K0_0", "K1_0", "K2_0", "K3_0", "K0_1"] and len(names) == 48
    assert "wrench element 2 (T, l, m, n) on error" in law.inputs[3].elements[6][2]
    assert sorted(glue) == ["include/quad_track_step.h", "src/quad_track_step.c"]


def test_track_law_docs_guard_and_the_glue_tables():
    from quadopt import export
    from quadopt.export_track import _hex, track_functions
    plan = _varying_plan(20, "quaternion")
    tab = track_tables(plan, RATE, every=3, gain_every=4)
    m = plan.model
    law, glue = track_functions("quad", tab, "wiggle", lambda what: export._state_docs(m, what), export._wrench_docs(),
                                lambda p, u, mm: export._rotor_docs(V, p, u, mm), "double")
    idle = float(propulsion.pwm_to_thrust(V, V.pwm_min_us))
    assert law.guard.safe == {"pwm_us": [V.pwm_min_us] * 4, "thrust_N": [idle] * 4}
    assert law.guard.saturation == ("thrust_N", V.thrust_min_N, V.thrust_max_N)
    assert law.guard.doc == f"every motor at pwm_min: pwm_us = {V.pwm_min_us:g} us, thrust_N = {idle:.6g} N."
    assert [(d.name, d.size) for d in law.inputs] == [("x", 13), ("x_ref", 13), ("u_ref", 4), ("K", 48)]
    assert [(d.name, d.size) for d in law.outputs] == [("pwm_us", 4), ("thrust_N", 4)]
    assert law.inputs[2].elements[0][2].endswith(" (planned wrench)") and "renormalised" in law.doc
    assert "rotor limits [0, 2.35359] N" in law.doc and "quad_track_step calls it" in law.doc
    h, c = glue["include/quad_track_step.h"], glue["src/quad_track_step.c"]
    for define in ("X_SIZE 13", "PWM_US_SIZE 4", "RATE_HZ 250", "N_STEPS 20", "EVERY 3", "N_REF_KNOTS 8", "REF_ROW 17",
                   "GAIN_EVERY 4", "N_GAIN_KNOTS 6", "GAIN_ROW 48", f"TABLE_BYTES {tab.bytes}"):
        assert f"#define QUAD_TRACK_STEP_{define}\n" in h, define
    assert "the flight 'wiggle'" in h and "k = floor(t * 250 Hz + 0.01)" in h
    # the tables, exact: every knot value as a hex literal of the package's real type
    body = c.split("ref_table[QUAD_TRACK_STEP_N_REF_KNOTS * QUAD_TRACK_STEP_REF_ROW] = {", 1)[1].split("};", 1)[0]
    np.testing.assert_array_equal(np.array([float.fromhex(s) for s in body.replace("\n", "").split(",") if s.strip()]),
                                  tab.ref_knots.ravel())
    assert "s = t * " + float(RATE).hex() + " + " + float(0.01).hex() + ";" in c
    assert _hex(0.1) == float(np.float32(0.1)).hex() + "f" and float.fromhex(_hex(0.1, "double")) == 0.1


def test_plan_for_refuses_another_vehicle_or_attitude():
    from quadopt.export_track import plan_for
    plan = _varying_plan(10)
    assert plan_for(plan, V, "euler123") is plan
    with pytest.raises(QuadoptError, match=r"the flight 'wiggle' was planned for vehicle 'fpv250' with attitude "
                                           r"euler123: export it for that \(got 'fpv250', quaternion\)"):
        plan_for(plan, V, "quaternion")
    with pytest.raises(QuadoptError, match=r"\(got 'fpv250x', euler123\)"):
        plan_for(plan, load_vehicle("fpv250x"), "euler123")


def test_along_flight_inputs_and_the_readme_section(tmp_path, monkeypatch):
    from quadopt import export_track
    from quadopt.export_track import readme_section
    tab = track_tables(_varying_plan(30, "quaternion"), RATE, every=4, gain_every=6)
    t, x = along_flight_inputs(tab, 300, seed=1)
    k = np.rint(t * RATE).astype(int)
    on_instant = np.abs(t * RATE - np.round(t * RATE)) < 1e-9
    assert 0.55 < on_instant.mean() < 0.75 and (t >= 0).all() and (t < 30 / RATE).all()  # every third inside a period
    kk = np.floor(t * RATE + 1e-9).astype(int)
    dev = x - tab.schedule.x_ref[kk]
    np.testing.assert_allclose(dev[:, 0:3].std(), 0.1, rtol=0.15) and np.testing.assert_allclose(dev[:, 3:6].std(), 0.3, rtol=0.15)
    np.testing.assert_allclose(dev[:, 10:13].std(), 1.0, rtol=0.15)
    np.testing.assert_allclose(np.linalg.norm(x[:, 6:10], axis=1), 1, atol=1e-15)
    assert len(k) == 300
    text = readme_section("quad", tab, "wiggle", None)
    assert "`quad_track_step(t, x, pwm_us, thrust_N, &work)` flies the plan `wiggle` (30 control steps at 250 Hz, 0.120 s)" in text
    assert f"9 knots of x*, u* (17 floats), one every 4 control step(s), and 6 of K (48 floats), one every 6; linear in between: {tab.bytes:,} B of the 128 KiB budget" in text
    assert f"(the full-rate schedule would be {30 * (17 + 48) * 4:,} B)" in text and "Instructions" not in text
    assert "median 500, max 640." in readme_section("quad", tab, "wiggle", {"n": 9, "median": 500.0, "max": 640})
    full = track_tables(_varying_plan(30), RATE)
    assert "one every 1; linear" not in readme_section("quad", full, "w", None)
    # export_model measures the tracker on a float STM32 export unless told not to
    from quadopt import export_cost
    calls = []
    monkeypatch.setattr(export_cost, "measure", lambda *a, **k: None)  # the model's own counts: not here
    monkeypatch.setattr(export_track, "track_cost", lambda pkg, tables, vehicle, d: calls.append(tables.n_steps) or
                        {"n": 9, "median": 512.0, "max": 700})
    pkg = export_model(V, tmp_path / "p", track=_varying_plan(30), track_every=4, track_gain_every=6)
    readme = (pkg.out_dir / "README.md").read_text()
    assert calls == [30] and "median 512, max 700." in readme and "one every 4 control step(s)" in readme
    assert (pkg.out_dir / "src" / "fpv250_track_step.c").is_file() and "fpv250_track_step" in \
        (pkg.out_dir / "firmware" / "main.c").read_text()
    pkg = export_model(V, tmp_path / "q", track=_varying_plan(30), measure_cost=False)
    assert "Instructions" not in (pkg.out_dir / "README.md").read_text() and calls == [30]
