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
    np.testing.assert_array_equal(ref32, tab.ref_knots.astype(np.float32))
    np.testing.assert_array_equal(gain32, tab.gain_knots.astype(np.float32))
    assert ref32.dtype == gain32.dtype == np.float64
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
    np.testing.assert_allclose(dev[:, 0:3].std(), 0.1, rtol=0.15)
    np.testing.assert_allclose(dev[:, 3:6].std(), 0.3, rtol=0.15)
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


def _small_export(tmp_path, plan, every=4, gain_every=6):
    return export_model(V, tmp_path / "pkg", attitude=plan.model.attitude, track=plan, track_every=every,
                        track_gain_every=gain_every, measure_cost=False)


def test_step_symbol_names_the_lookup_with_its_inputs_and_files(tmp_path):
    """The harness's view of `<pkg>_track_step`: t (1) and x (nx) in, pwm_us and thrust_N (a value per
    rotor) out, the glue's header and source; its reference function is the law (the lookup is C)."""
    plan = _varying_plan(30, "quaternion")
    pkg = _small_export(tmp_path, plan)
    tab = track_tables(plan, RATE, 4, 6)
    sym = step_symbol(pkg, tab, V)
    law = pkg.symbol("fpv250_track_law")
    assert sym.c_name == "fpv250_track_step" and sym.function is law.function
    assert [(a.name, a.size) for a in sym.inputs] == [("t", 1), ("x", 13)]
    assert [(a.name, a.size) for a in sym.outputs] == [("pwm_us", 4), ("thrust_N", 4)]
    assert sym.header == pkg.out_dir / "include" / "fpv250_track_step.h" and sym.header.is_file()
    assert sym.source == pkg.out_dir / "src" / "fpv250_track_step.c" and sym.source.is_file()
    assert (sym.core_name, sym.sz_w, sym.guard) == (law.core_name, law.sz_w, law.guard)  # the law's work


def _fake_harness(monkeypatch, insns_of):
    """fwm's build and run with the cross tools present, recording what track_cost asks for and
    counting insns_of(t, x) instructions per call."""
    seen = {}

    def build(package, suites, build_dir, **kw):
        seen.update(package=package, suites=suites, build_dir=build_dir, **kw)
        # what the real build writes first: the cases and the tolerance they are checked against
        seen["cases"] = fwm._cases_source(package, suites, kw["rtol"], kw["atol"])
        return build_dir / "fw.elf"

    def run(elf, **kw):
        seen.update(elf=elf, run=kw)
        (suite,) = seen["suites"]
        t, x = suite["inputs"]
        res = fwm.HarnessResult(0, 0, 0)
        res.suites[suite["label"]] = fwm.SuiteResult(suite["label"], np.zeros((len(t), 8)), np.zeros(len(t), int), 0, 4,
                                                     insns=np.asarray(insns_of(t[:, 0], x), np.int64))
        return res
    monkeypatch.setattr(fwm, "toolchain", lambda: {fwm.ARM_GCC: "gcc", fwm.ARM_NM: "nm", fwm.ARM_SIZE: "size",
                                                   fwm.QEMU: "qemu", "gcc": "gcc"})
    monkeypatch.setattr(fwm, "build_harness", build)
    monkeypatch.setattr(fwm, "run_harness", run)
    return seen


def test_track_cost_counts_random_states_along_the_flight_and_splits_knots_from_between(tmp_path, monkeypatch):
    """The statistics of the counted calls: max, mean, median over all; at_knot_max over the calls whose
    step carries a knot of both tables (no interpolation, the lookup's early return), between_max over
    the rest. The inputs are along_flight_inputs rounded to float, as the MCU receives them."""
    from quadopt.export_track import knot_steps, step_index, track_cost
    plan = _varying_plan(30, "quaternion")
    pkg = _small_export(tmp_path, plan)
    tab = track_tables(plan, RATE, 4, 6)
    S = tab.n_steps
    both = set(knot_steps(S, 4).tolist()) & set(knot_steps(S, 6).tolist())
    assert both == {0, 12, 24, 29}
    step = lambda t: step_index(t, RATE, S)  # noqa: E731
    seen = _fake_harness(monkeypatch, lambda t, x: 1000 + 7 * step(t) + np.isin(step(t), list(both)) * 500)
    cost = track_cost(pkg, tab, V, tmp_path / "b", n=60, seed=3)
    (suite,) = seen["suites"]
    t, x = along_flight_inputs(tab, 60, 3)
    np.testing.assert_array_equal(suite["inputs"][0], np.asarray(t, np.float32).astype(float)[:, None])
    np.testing.assert_array_equal(suite["inputs"][1], np.asarray(x, np.float32).astype(float))
    assert suite["symbol"].c_name == "fpv250_track_step" and suite["expected"].shape == (60, 8)
    assert seen["platform"] == "qemu" and seen["run"]["platform"] == "qemu" and seen["run"]["count"] is True
    assert seen["package"] is pkg and seen["build_dir"] == tmp_path / "b" and seen["elf"] == tmp_path / "b" / "fw.elf"
    k = step(np.asarray(t, np.float32))
    ins = 1000 + 7 * k + np.isin(k, list(both)) * 500
    on = np.isin(k, list(both))
    assert 0 < on.sum() < 60
    assert cost == {"max": int(ins.max()), "mean": float(ins.mean()), "median": float(np.median(ins)),
                    "at_knot_max": int(ins[on].max()), "between_max": int(ins[~on].max()), "n": 60}
    assert isinstance(cost["max"], int) and isinstance(cost["at_knot_max"], int) and isinstance(cost["n"], int)
    # the expected outputs are placeholders (zeros): the harness's check must accept any command
    assert seen["atol"] + seen["rtol"] * 0.0 >= 10 * V.pwm_max_us and "qh_atol" in seen["cases"]
    # the defaults: 200 calls, seed 0
    track_cost(pkg, tab, V, tmp_path / "c")
    np.testing.assert_array_equal(seen["suites"][0]["inputs"][0][:, 0],
                                  np.asarray(along_flight_inputs(tab, 200, 0)[0], np.float32).astype(float))
    # at full rate every step is a knot: nothing between
    full = track_tables(plan, RATE, 1, 1)
    assert track_cost(pkg, full, V, tmp_path / "d", n=30)["between_max"] is None
    # and a draw with no call on a knot of both tables: nothing at a knot
    seed = next(s for s in range(100) if not np.isin(step(np.asarray(along_flight_inputs(tab, 4, s)[0], np.float32)),
                                                     list(both)).any())
    few = track_cost(pkg, tab, V, tmp_path / "e", n=4, seed=seed)
    assert few["at_knot_max"] is None and few["between_max"] == few["max"] > 0


@pytest.mark.parametrize("missing", [fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU])
def test_track_cost_is_none_without_the_cross_tools(tmp_path, monkeypatch, missing):
    from quadopt.export_track import track_cost
    plan = _varying_plan(10)
    tab = track_tables(plan, RATE, 2, 2)
    seen = _fake_harness(monkeypatch, lambda t, x: np.ones(len(t)))
    tools = {fwm.ARM_GCC: "gcc", fwm.ARM_NM: "nm", fwm.ARM_SIZE: "size", fwm.QEMU: "qemu", "gcc": "gcc", missing: None}
    monkeypatch.setattr(fwm, "toolchain", lambda: tools)
    assert track_cost(object(), tab, V, tmp_path) is None and not seen


def _turning_plan(n_steps):
    """A quaternion hover plan whose heading turns 1.5 rad over the flight: x* between knots a few
    steps apart is a chord of the unit quaternions, shorter than 1."""
    m = build_model(V, "quaternion", "thrust")
    t = np.linspace(0, n_steps / RATE, 11)
    x = np.array([m.x_hover((1.0, -2.0, -3.0), yaw=0.15 * j) for j in range(11)])
    return Plan(t, x, np.tile(m.u_hover, (10, 1)), m, name="turn")


def test_fly_tables_at_full_rate_is_quadopt_track_of_the_plan():
    """The full-rate tables are the schedule rounded to float: flying them (wrench model) gives the
    closed loop of quadopt.lqr.tracking.track (thrust model, double schedule) to float round-off, with
    the same mismatch."""
    from quadopt.export_track import fly_tables
    from quadopt.lqr.plant import Mismatch
    plan = _varying_plan(30)
    tab = track_tables(plan, RATE)
    flights = []
    for mm in (Mismatch(), Mismatch(mass_scale=1.2, wind_N=(0.3, 0.0, 0.0))):
        got = fly_tables(plan, tab, mm, compiled=False)
        want = track(plan, RATE, mm, compiled=False).closed
        np.testing.assert_allclose(got.t, want.t, rtol=0, atol=1e-15)
        assert got.t[-1] == pytest.approx(30 / RATE)
        np.testing.assert_allclose(got.x, want.x, rtol=0, atol=1e-5)
        flights.append(got)
    assert np.abs(flights[1].x[-1, :3] - flights[0].x[-1, :3]).max() > 1e-3  # the mismatch matters


def test_fly_tables_flies_the_interpolated_tables_with_a_unit_quaternion():
    """Knots 10 steps apart on a turning plan: the loop's reference is the stored knots, linear in
    between (np.interp per column here), with x*'s quaternion renormalised as the C law does; the
    mismatch and the substeps reach the loop."""
    from quadopt.export_track import fly_tables, knot_steps
    from quadopt.lqr.closedloop import closed_loop
    from quadopt.lqr.hover import wrench_model
    from quadopt.lqr.plant import Mismatch
    plan = _turning_plan(30)
    tab = track_tables(plan, RATE, every=10, gain_every=7)
    S, k = tab.n_steps, np.arange(tab.n_steps)
    ref, gain = tab.stored()
    lin = lambda knots, D: np.column_stack([np.interp(k, knot_steps(S, D), c) for c in knots.T])  # noqa: E731
    rows = np.hstack([lin(ref, 10), lin(gain, 7)])
    q = rows[:, 6:10]
    assert np.linalg.norm(q, axis=1).min() < 0.999  # the premise: the chords are short
    rows[:, 6:10] = q / np.linalg.norm(q, axis=1)[:, None]
    wm = wrench_model(plan.model)
    law = scheduled_law(wm)
    mm = Mismatch(mass_scale=1.2, motor_tau_s=0.02)  # a lag: substeps of RK4 show
    want = closed_loop(wm, law, plan.x[0], S / RATE, RATE, rows, mm)  # its defaults: 4 substeps, compiled
    got = fly_tables(plan, tab, mm)
    np.testing.assert_allclose(got.x, want.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-9)
    want = closed_loop(wm, law, plan.x[0], S / RATE, RATE, rows, mm, 1, False)
    other = closed_loop(wm, law, plan.x[0], S / RATE, RATE, rows, mm, 4, False)
    assert np.abs(want.x - other.x).max() > 1e-8  # the premise
    np.testing.assert_allclose(fly_tables(plan, tab, mm, 1, False).x, want.x, rtol=0, atol=1e-13)


def test_the_gains_are_the_riccati_recursion_with_the_weights_given():
    """Custom Q, R reach the schedule: on a hover plan (the same error dynamics of one control period
    A, B at every step) the gains are the backward Riccati recursion from P = Q written out here,
    K_k = (R + B'P B)^-1 B'P A, P <- Q + A'P (A - B K_k), and they approach the infinite-horizon gain
    (scipy's discrete algebraic Riccati solution) at the start. Without weights the vehicle file's
    Bryson limits for tracking are used."""
    import scipy.linalg
    from quadopt.lqr import bryson_from_vehicle, flatten_gains
    from quadopt.lqr.hover import wrench_model
    from quadopt.lqr.linearise import discrete_error_dynamics
    S = 100
    plan = _hover_plan(S)
    m = plan.model
    Q = np.diag([40.0, 40.0, 300.0, 2.0, 2.0, 5.0, 30.0, 30.0, 8.0, 0.5, 0.5, 0.3])
    R = np.diag([0.5, 300.0, 300.0, 900.0])
    tab = track_tables(plan, RATE, every=1, Q=Q, R=R)
    wrench = propulsion.mixer_matrix(V) @ m.u_hover
    A, B = (np.array(M) for M in discrete_error_dynamics(wrench_model(m), 1 / RATE)(m.x_hover((1.0, -2.0, -3.0)), wrench))
    K = tab.gain_knots.reshape(-1, 12, 4).transpose(0, 2, 1)  # rows are column-major 4 x 12
    P = Q
    for k in range(S - 1, -1, -1):
        Kk = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        np.testing.assert_allclose(K[k], Kk, rtol=0, atol=1e-9 * np.abs(Kk).max())
        P = Q + A.T @ P @ (A - B @ Kk)
    P_inf = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K_inf = np.linalg.solve(R + B.T @ P_inf @ B, B.T @ P_inf @ A)
    gap = lambda Kk: np.abs(Kk - K_inf).max() / np.abs(K_inf).max()  # noqa: E731
    assert gap(K[0]) < 0.2 * gap(K[-1])
    b = bryson_from_vehicle(V, "tracking")
    short = _hover_plan(20)
    np.testing.assert_array_equal(track_tables(short, RATE).gain_knots, track_tables(short, RATE, Q=b.Q, R=b.R).gain_knots)
    assert np.abs(track_tables(short, RATE, Q=Q, R=R).gain_knots - track_tables(short, RATE).gain_knots).max() > 1e-3
    np.testing.assert_array_equal(flatten_gains(tab.schedule.K), tab.gain_knots)


def test_auto_spacing_always_fits_and_is_full_rate_exactly_when_that_fits():
    for S, nx in ((40, 12), (40, 13), (97, 12)):
        full = table_bytes(S, nx, 1, 1)
        assert full == S * (nx + 4 + 48) * 4
        for budget in range(full - 3000, full + 200, 97):
            if budget < table_bytes(S, nx, S, S):
                with pytest.raises(QuadoptError, match=f"a tracking table of {S} steps does not fit {budget} bytes"):
                    auto_spacing(S, nx, budget=budget)
                continue
            D, G = auto_spacing(S, nx, budget=budget)
            assert table_bytes(S, nx, D, G) <= budget and ((D, G) == (1, 1)) == (full <= budget)
            if (D, G) != (1, 1):
                assert G == max(D, GAIN_EVERY) and (D == 1 or table_bytes(S, nx, D - 1, max(D - 1, GAIN_EVERY)) > budget)
    # the coarsest there is: the first and the last step alone, for both tables
    assert table_bytes(40, 12, 39, 39) == 2 * (16 + 48) * 4 == 512
    assert auto_spacing(40, 12, budget=512) == (39, 39)


def test_track_tables_takes_both_spacings_from_auto_spacing_when_none_is_given(monkeypatch):
    from quadopt import export_track
    plan = _varying_plan(60)
    real = export_track.auto_spacing
    budget = table_bytes(60, 12, 5, GAIN_EVERY)
    monkeypatch.setattr(export_track, "auto_spacing", lambda S, nx: real(S, nx, budget=budget))
    assert real(60, 12, budget=budget) == (5, GAIN_EVERY)  # the premise: a coarse pair
    tab = track_tables(plan, RATE)
    assert (tab.every, tab.gain_every) == (5, GAIN_EVERY) and tab.bytes <= budget
    assert (track_tables(plan, RATE, gain_every=3).every, track_tables(plan, RATE, gain_every=3).gain_every) == (5, 3)
    monkeypatch.undo()
    default = track_tables(plan)  # 250 Hz unless told
    assert default.rate_hz == 250.0 and default.n_steps == 60


def test_step_index_is_an_integer_step_in_double_arithmetic():
    from quadopt.export_track import step_index
    S = 40
    k = step_index(np.arange(S) / RATE, RATE, S)
    assert np.issubdtype(k.dtype, np.integer) and k.tolist() == list(range(S))
    assert _hover_plan(S).x[k[:3]].shape == (3, 13)  # a step indexes arrays
    # float t: the product in double, not in float (where 2.99 + 0.01 rounds up to the next step)
    t = np.float32(2.99 / RATE)
    assert np.float32(t) * np.float32(RATE) + np.float32(0.01) >= np.float32(3.0)  # the premise, in float
    assert float(t) * RATE + 0.01 < 3.0 and step_index(np.array([t]), RATE, S).tolist() == [2]


def test_interpolate_at_the_last_step_is_the_last_knot():
    """Whatever the spacing, the last step is a knot: a last interval of one step (28 -> 29), a spacing
    that lands on it (every 29 and every 1), or none of these."""
    plan = _varying_plan(30)
    for every, gain_every in ((4, 4), (29, 1), (1, 29), (7, 3), (2, 2)):
        tab = track_tables(plan, RATE, every, gain_every)
        knots = (tab.ref_knots, tab.gain_knots)
        last = interpolate(tab, 29, knots)[0]
        want = np.concatenate([tab.ref_knots[-1], tab.gain_knots[-1]])
        np.testing.assert_allclose(last, want, rtol=1e-14, atol=1e-14 * np.abs(want).max())
        # whole numbers as floats are the same steps
        np.testing.assert_array_equal(interpolate(tab, np.arange(30.0), knots), interpolate(tab, np.arange(30), knots))
    tab = track_tables(plan, RATE, 4, 4)
    np.testing.assert_array_equal(interpolate(tab, [28], (tab.ref_knots, tab.gain_knots))[0, :16], tab.ref_knots[7])


def _result_folder(path, plan, problem="wiggle"):
    """What `quadopt solve` writes, as load_plan reads it: solution.npz and summary.json."""
    import json
    path.mkdir()
    m = plan.model
    np.savez(path / "solution.npz", t=plan.t, X=plan.x, U=plan.u, input_names=np.array(m.input_names),
             state_names=np.array(m.state_names))
    (path / "summary.json").write_text(json.dumps({"model": "fpv250", "attitude": m.attitude, "problem": problem}))
    return path


def test_plan_for_reads_a_result_folder_and_a_solution(tmp_path):
    from types import SimpleNamespace
    from quadopt.export_track import plan_for
    plan = _varying_plan(10)
    for track_arg in (_result_folder(tmp_path / "r", plan), str(tmp_path / "r")):
        got = plan_for(track_arg, V, "euler123")
        assert got.name == "wiggle" and got.model.attitude == "euler123"
        np.testing.assert_array_equal(got.x, plan.x)
        np.testing.assert_array_equal(got.u, plan.u)
        np.testing.assert_array_equal(got.t, plan.t)
    sol = SimpleNamespace(t=plan.t, X=plan.x, U=plan.u, model_file="fpv250", attitude="euler123",
                          input_names=plan.model.input_names, problem="from-solution")
    got = plan_for(sol, V, "euler123")
    assert got.name == "from-solution"
    np.testing.assert_array_equal(got.x, plan.x)
    np.testing.assert_array_equal(got.u, plan.u)
    with pytest.raises(QuadoptError, match=r"planned for vehicle 'fpv250' with attitude euler123"):
        plan_for(sol, V, "quaternion")


def _law_and_glue(plan, every=3, gain_every=4, **kw):
    from quadopt import export
    from quadopt.export_track import track_functions
    m = plan.model
    tab = track_tables(plan, RATE, every=every, gain_every=gain_every)
    law, glue = track_functions("quad", tab, plan.name, lambda what: export._state_docs(m, what), export._wrench_docs(),
                                lambda p, u, mm: export._rotor_docs(V, p, u, mm), **kw)
    return tab, law, glue


@pytest.mark.parametrize("attitude", ["euler123", "quaternion"])
def test_track_law_documents_its_chain_and_every_argument(attitude):
    """The law's doc (the header comment of track_law) names the chain in its order and the rotor
    limits; every element of x, x_ref, K and of the outputs is documented with its unit."""
    from quadopt.export import STATE_DOCS
    from quadopt.lqr.errorstate import ERROR_NAMES
    tab, law, _ = _law_and_glue(_varying_plan(20, attitude))
    renorm = ", x_ref's quaternion renormalised first" if attitude == "quaternion" else ""
    assert law.doc == ("TVLQR tracking law at one control step: delta = error of x from x_ref (12 errors" + renorm
                       + ") -> wrench = u_ref - K delta -> prioritised desaturation (roll and pitch first, then thrust, "
                       "then yaw; rotor limits [0, 2.35359] N) -> rotor thrust -> pwm. quad_track_step calls it with "
                       "the tables of the exported flight; call it yourself for another reference.")
    names = tab.model.state_names
    assert law.inputs[0].elements == [(n, STATE_DOCS[n][0], STATE_DOCS[n][1] + " (current state)") for n in names]
    assert law.inputs[1].elements == [(n, STATE_DOCS[n][0], STATE_DOCS[n][1] + " (reference state)") for n in names]
    assert [e[1] for e in law.inputs[2].elements] == ["N", "N*m", "N*m", "N*m"]
    wrench = "T, l, m, n"
    assert law.inputs[3].elements == [(f"K{c % 4}_{c // 4}", "N or N*m per error unit",
                                       f"gain of wrench element {c % 4} ({wrench}) on error {ERROR_NAMES[c // 4]}")
                                      for c in range(48)]
    assert len(set(ERROR_NAMES)) == 12
    rotor = [f"rotor {i + 1} at ({', '.join(f'{c:g}' for c in r.position_m)}) m body FRD, spins {r.spin} seen from above"
             for i, r in enumerate(V.rotors)]
    assert law.outputs[0].elements == [(f"pwm{i + 1}", "us", f"pwm pulse width of {rotor[i]}") for i in range(4)]
    assert law.outputs[1].elements == [(f"thrust{i + 1}", "N", f"desaturated thrust of {rotor[i]}") for i in range(4)]


def _comment(text):
    """The first /* ... */ block of C text as words: its lines without the leading ' * '."""
    lines = text.split("*/", 1)[0].split("/*", 1)[1].rstrip().split("\n")
    assert all(ln.startswith(" *") for ln in lines[1:]), lines  # a well-formed block comment
    return " ".join(ln[3:] if ln.startswith(" * ") else ln.strip(" *") for ln in lines).split()


def test_track_step_header_documents_the_call():
    tab, _, glue = _law_and_glue(_varying_plan(20, "quaternion"))
    h = glue["include/quad_track_step.h"]
    want = ("quad_track_step.h -- the TVLQR tracker of the flight 'wiggle', generated by quadopt. "
            "quad_track_step(t, x, pwm_us, thrust_N, &work): one control update at time t (s from the start of the plan) "
            "from the state estimate x (13 states, the model's order and units). It picks the control step "
            "k = floor(t * 250 Hz + 0.01) (clamped to the plan's 20 steps: before the start the first, after the end "
            "the last is held), interpolates the reference x*, u* (planned wrench) and the gain K_k linearly between "
            "the knots around k (a reference knot every 3 step(s), a gain knot every 4) and calls quad_track_law. "
            "Call it at 250 Hz; write pwm_us to the ESC timers. Returns the status of quad_track_law; "
            "QUAD_ERR_NONFINITE (and the safe output: every motor at pwm_min) for a non-finite t; QUAD_ERR_WORK for a "
            "NULL work.")
    assert _comment(h) == want.split()
    assert h.split("\n")[1] == " *" and h.endswith("\n#endif /* QUAD_TRACK_STEP_H */\n")


def test_track_step_source_documents_the_lookup_and_holds_float_literals():
    """The default real type is float: every literal of the tables, the rate, EARLY_S and the safe
    output is a float hex literal of the value rounded to float."""
    from quadopt.export_track import EARLY_S
    tab, _, glue = _law_and_glue(_varying_plan(20, "quaternion"))
    c = glue["src/quad_track_step.c"]
    assert _comment(c) == ("quad_track_step.c -- generated by quadopt: the tracker's tables (knots of [x*, u*] and of K, "
                           "float) and their lookup; the law itself is the generated track_law.").split()
    lookup = c.split("*/\n", 2)[1].rsplit("/*", 1)[1]
    assert lookup.split() == ("the row of step k of a table with a knot every `every` steps (and at the last step): "
                              "the knot itself on a knot, else written into out, linear between the knots around k").split()
    f = lambda v: float(np.float32(v)).hex() + "f"  # noqa: E731
    assert f"s = t * {f(RATE)} + {f(EARLY_S)};" in c and f"k = s <= {f(0.0)} ? 0 :" in c
    assert f"pwm_us[i] = {f(V.pwm_min_us)}; thrust_N[i] = {f(0.0)};" in c
    for name, knots in (("ref", tab.ref_knots), ("gain", tab.gain_knots)):
        body = c.split(f"{name}_table[", 1)[1].split("= {", 1)[1].split("};", 1)[0]
        lits = [s.strip() for s in body.replace("\n", "").split(",") if s.strip()]
        assert all(s.endswith("f") for s in lits)
        np.testing.assert_array_equal([float.fromhex(s[:-1]) for s in lits], knots.astype(np.float32).ravel())


@pytest.mark.parametrize("precision", ["float", "double"])
def test_the_exported_glue_compiles(tmp_path, precision):
    """gcc -fsyntax-only of the track step's source and header in the exported package, with the
    package's own warning flags (-Werror): the lookup and the tables are C."""
    import shutil
    cc = shutil.which("gcc")
    if cc is None:
        pytest.skip("no gcc")
    plan = _varying_plan(20, "quaternion")
    pkg = export_model(V, tmp_path / "p", target="host", precision=precision, attitude="quaternion", track=plan,
                       track_every=3, track_gain_every=4, measure_cost=False)
    src = pkg.out_dir / "src" / "fpv250_track_step.c"
    r = subprocess.run([cc, *pkg.cflags("host"), "-fsyntax-only", str(src)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    probe = tmp_path / "probe.c"  # the package header (which includes it), then the header again: its guard
    probe.write_text('#include "fpv250.h"\n#include "fpv250_track_step.h"\nint probe(void);\n'
                     "int probe(void) { fpv250_track_step_work_t w; return (int)sizeof w.ref + FPV250_TRACK_STEP_N_STEPS; }\n")
    r = subprocess.run([cc, *pkg.cflags("host"), "-fsyntax-only", str(probe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for header in sorted((pkg.out_dir / "include").glob("*.h")):  # each header alone: self-contained
        probe.write_text(f'#include "{header.name}"\nint probe(void);\nint probe(void) {{ return 0; }}\n')
        r = subprocess.run([cc, *pkg.cflags("host"), "-fsyntax-only", str(probe)], capture_output=True, text=True)
        assert r.returncode == 0, (header.name, r.stderr)


def test_readme_section_says_what_the_tables_hold():
    plan = _varying_plan(30, "quaternion")
    from quadopt.export_track import readme_section
    head = ("`quad_track_step(t, x, pwm_us, thrust_N, &work)` flies the plan `wiggle` (30 control steps at 250 Hz, 0.120 s): "
            "it looks up the reference state x*, the planned wrench u* and the TVLQR gain K_k of the control step "
            "holding t (`quadopt track`'s schedule: the plan linearised in error coordinates at every step, the discrete "
            "Riccati equation recursed backwards) and calls `quad_track_law`: state error -> wrench = u* - K delta -> "
            "prioritised desaturation -> rotor thrust -> pwm. Call it at that rate with t counted from the start of the plan.")
    full = 30 * (17 + 48) * 4
    for D, G, between in ((2, 2, "; linear in between"), (1, 1, ""), (1, 3, "; linear in between")):
        tab = track_tables(plan, RATE, D, G)
        nr, ng = -(-29 // D) + 1, -(-29 // G) + 1
        tables = (f"Tables (`src/quad_track_step.c`, const float in flash): {nr} knots of x*, u* (17 floats), one every "
                  f"{D} control step(s), and {ng} of K (48 floats), one every {G}{between}: {(nr * 17 + ng * 48) * 4:,} B "
                  f"of the 128 KiB budget (the full-rate schedule would be {full:,} B).")
        assert readme_section("quad", tab, "wiggle", None) == "\n".join(
            ["## Tracking a planned flight (TVLQR)", "", head, "", tables, ""])
    cost = {"n": 9, "median": 500.4, "max": 640}
    assert readme_section("quad", tab, "wiggle", cost) == "\n".join(
        ["## Tracking a planned flight (TVLQR)", "", head, "", tables, "",
         "Instructions per `quad_track_step` on the emulated STM32F405 (9 random states along the flight): "
         "median 500, max 640.", ""])


def _moving_plan(n_steps):
    """An euler123 plan flying north at 10 m/s (4 cm per control step) and turning at body rates
    (0.5, -0.3, 0.2) rad/s: x* differs from step to step."""
    m = build_model(V, "euler123", "thrust")
    t = np.linspace(0, n_steps / RATE, 11)
    x = np.array([m.x_hover((10.0 * tj, 0.0, -3.0)) for tj in t])
    x[:, 3], x[:, 9:12] = 10.0, [0.5, -0.3, 0.2]
    return Plan(t, x, np.tile(m.u_hover, (10, 1)), m, name="north")


def test_along_flight_inputs_are_small_perturbations_of_the_step_each_time_is_in():
    """Each t lies on a random step (all of them drawn), every third inside its period (between 5 %
    and 95 % of it, each its own); x is x* of that step plus spread times N(0, (0.1 m, 0.3 m/s, 0.1 rad,
    1 rad/s)); the same seed gives the same inputs."""
    tab = track_tables(_moving_plan(30), RATE, 4, 6)
    t, x = along_flight_inputs(tab, 300, seed=7, spread=0.01)
    s = t * RATE
    k = np.floor(s + 1e-9).astype(int)
    frac = s - k
    assert set(k.tolist()) == set(range(30))
    assert np.all(np.abs(frac[np.arange(300) % 3 != 0]) < 1e-9)
    inside = frac[::3]
    assert np.all((inside >= 0.05 - 1e-9) & (inside < 0.95)) and len(np.unique(np.round(inside, 12))) == 100
    dev = x - tab.schedule.x_ref[k]
    assert np.abs(dev[:, :3]).max() < 0.01  # 10 sigma; the neighbouring steps are 4 cm away
    for cols, sigma in ((slice(0, 3), 0.1), (slice(3, 6), 0.3), (slice(6, 9), 0.1), (slice(9, 12), 1.0)):
        np.testing.assert_allclose(dev[:, cols].std(), 0.01 * sigma, rtol=0.15)
        assert np.abs(dev[:, cols].mean()) < 0.01 * sigma * 0.2
    t2, x2 = along_flight_inputs(tab, 300, seed=7, spread=0.01)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_array_equal(x2, x)
    assert np.abs(along_flight_inputs(tab, 300, seed=8, spread=0.01)[1] - x).max() > 1e-3
