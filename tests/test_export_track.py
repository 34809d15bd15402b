"""The exported TVLQR tracker (`export_model(..., track=plan)`, `quadopt export-c --track`): its tables,
the same commands as quadopt.lqr's Python law along the flight on the emulated STM32F405, and the
whole hop flown closed loop on the emulated MCU (exported law against the exported float model)
against the Python closed loop."""
import os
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

REQUIRE = bool(os.environ.get("QUADOPT_REQUIRE_EMBEDDED"))
V = load_vehicle("fpv250")
RATE = 250.0
# float tolerance as in test_export_lqr (a few dozen float operations on values of order 1e3 us and
# a few N; pwm compared where the thrust is clear of 0, where sqrt's slope is infinite)
PWM_TOL_US = 0.01
THRUST_TOL_N = 2e-5
THRUST_FLOOR_N = 1e-3
N = 150  # random states along the flight


def _need():
    missing = [t for t in (fwm.ARM_GCC, fwm.ARM_NM, fwm.QEMU) if not fwm.toolchain()[t]]
    if missing:
        if REQUIRE:
            pytest.fail(f"QUADOPT_REQUIRE_EMBEDDED is set but {missing} are missing")
        pytest.skip(f"toolchain missing: {missing}")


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
